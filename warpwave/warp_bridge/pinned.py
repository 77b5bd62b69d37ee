"""Host data on a CUDA device: pinned staging, two buffer sets and three streams.

Frames go host -> device -> host in chunks of at most ``max_chunk_bytes``: the copy in, the kernels
and the copy out run on three streams with two buffer sets, so one chunk's copies overlap another's
compute and the device memory used is bounded for any frame count. Pinned host arrays (warp cpu
arrays with ``pinned=True``) are read and written by DMA directly; other host data goes through
pinned staging buffers, copied by up to 8 host threads (one core alone reaches only part of the
host's memory bandwidth).
"""
from __future__ import annotations

import numpy as np
import warp as wp

from .host import HostArrays
from .launch import available_cores
from .register import register


class NumpyCuda(HostArrays):
    """The host-data adapter of a CUDA device (reused staging buffers and streams, made on first use)."""

    # Page-lock the caller's float32 C-contiguous NumPy input and ``out=`` in place (register.py) and copy
    # them by DMA instead of through the staging buffers: ``NumpyCuda.register_host = True`` for every
    # pipeline, or on one adapter. Off by default: it keeps the caller's pages locked until the arrays are
    # freed (measured on an H100: 1.7-1.8x the staged ``out=`` path, bench/RESULTS.md).
    register_host = False

    def __init__(self, device, cpu_threads: int, max_chunk_bytes: int):
        super().__init__(device, cpu_threads, max_chunk_bytes)
        self._staging = {}

    def _registered_view(self, a: np.ndarray, v: int):
        """(F, v) vec3 warp view of ``a`` after registering it, or None (staged instead)."""
        if not (self.register_host and a.dtype == np.float32 and a.flags.c_contiguous and register(a, self.device)):
            return None
        return wp.array(a.reshape(-1, v, 3), dtype=wp.vec3, device="cpu", copy=False)

    def host_copy_threads(self) -> int:
        return min(8, available_cores())

    def host_copy(self, dst: np.ndarray, src: np.ndarray):
        """``dst[...] = src`` (float32 cast) split over the host copy threads: NumPy releases the GIL in
        its copy loop, and one core alone reaches only part of the host's memory bandwidth."""
        n = dst.shape[0]
        k = min(self.host_copy_threads(), n)
        if k <= 1 or dst.nbytes < (4 << 20):
            np.copyto(dst, src, casting="unsafe")
            return
        cuts = np.linspace(0, n, k + 1).round().astype(int)
        futs = [self.workers().submit(np.copyto, dst[a:b], src[a:b], casting="unsafe")
                for a, b in zip(cuts[:-1], cuts[1:]) if b > a]
        for f in futs:
            f.result()

    def buffers(self, key: str, rows: int, v: int, pinned: bool) -> wp.array:
        """Reused (rows, v) vec3 buffer, on the host (pinned) or on the device."""
        buf = self._staging.get(key)
        if buf is None or buf.shape[0] < rows or buf.shape[1] != v:
            dev = "cpu" if pinned else self.device
            buf = wp.empty((rows, v), dtype=wp.vec3, device=dev, pinned=pinned)
            self._staging[key] = buf
        return buf

    def streams(self):
        """(copy-in stream, copy-out stream) of this adapter's device, made once."""
        st = self._staging.get("streams")
        if st is None:
            st = self._staging["streams"] = (wp.Stream(self.device), wp.Stream(self.device))
        return st

    def run(self, x, out, v_in, v_out, enqueue, src_pinned=None, out_pinned=None):
        """x (F, V_in, 3) real -> out (F, V_out, 3) float32, in chunks on three streams (copy in,
        compute, copy out), two buffer sets, so the copies of one chunk overlap the compute of the next.
        ``src_pinned``, ``out_pinned``: the (F, V) vec3 warp views of pinned host arrays, or None."""
        if src_pinned is None:
            src_pinned = self._registered_view(x, v_in)
        if out_pinned is None:
            out_pinned = self._registered_view(out, v_out)
        chunks = self.ranges(x.shape[0], max(v_in, v_out))[0]
        rows = chunks[0][1] - chunks[0][0]
        direct_in = src_pinned is not None and x.dtype == np.float32
        compute = wp.get_stream(self.device)
        s_in, s_out = self.streams()
        sets = []
        for s in range(min(2, len(chunks))):
            sets.append(dict(h_in=None if direct_in else self.buffers(f"h_in{s}", rows, v_in, True),
                             d_in=self.buffers(f"d_in{s}", rows, v_in, False),
                             d_out=self.buffers(f"d_out{s}", rows, v_out, False),
                             h_out=None if out_pinned is not None else self.buffers(f"h_out{s}", rows, v_out, True),
                             copied_in=None, done=None, out_done=None, span=None))

        def drain(st):
            wp.synchronize_event(st["out_done"])
            a, b = st["span"]
            if out_pinned is None:
                self.host_copy(out[a:b], st["h_out"].numpy()[:b - a])
            st["out_done"] = None

        for n, (a, b) in enumerate(chunks):
            st = sets[n % len(sets)]
            if st["out_done"] is not None:
                drain(st)                       # also orders this set's reuse after its last chunk
            c = b - a
            if direct_in:
                h_src = src_pinned[a:b]
            else:
                if st["copied_in"] is not None:
                    wp.synchronize_event(st["copied_in"])
                self.host_copy(st["h_in"].numpy()[:c], x[a:b])
                h_src = st["h_in"]
            if st["done"] is not None:
                s_in.wait_event(st["done"])     # this set's d_in is free once its last compute is done
            wp.copy(st["d_in"], h_src, count=c * v_in, stream=s_in)
            st["copied_in"] = s_in.record_event()
            compute.wait_event(st["copied_in"])
            enqueue(st["d_in"][:c], st["d_out"][:c], None)
            st["done"] = compute.record_event()
            s_out.wait_event(st["done"])
            if out_pinned is not None:
                wp.copy(out_pinned[a:b], st["d_out"], count=c * v_out, stream=s_out)
            else:
                wp.copy(st["h_out"], st["d_out"], count=c * v_out, stream=s_out)
            st["out_done"] = s_out.record_event()
            st["span"] = (a, b)
        for st in sorted((s for s in sets if s["out_done"] is not None), key=lambda s: s["span"][0]):
            drain(st)
