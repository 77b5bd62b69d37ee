"""Host data on a CUDA device: pinned staging, two buffer sets and three streams.

Frames go host -> device -> host in chunks of at most ``max_chunk_bytes``: the copy in, the kernels
and the copy out run on three streams with two buffer sets, so one chunk's copies overlap another's
compute and the device memory used is bounded for any frame count. Pinned host arrays (warp cpu
arrays with ``pinned=True``) are read and written by DMA directly; other host data goes through
pinned staging buffers, copied by up to :attr:`NumpyCuda.copy_threads` host threads (one core alone
reaches only part of the host's memory bandwidth). By default (:attr:`NumpyCuda.overlap_host_copies`)
the copy of one chunk's results out of its pinned buffer and the copy of a later chunk's input into
pinned memory run at once on those threads, instead of one after the other.
"""
from __future__ import annotations

from concurrent.futures import wait as _wait_futures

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

    # Host copy threads at most (fewer where available_cores() is lower): the staging copies of one chunk
    # are split over them. Measured on an H100's 16-core host (tools/probe_host_paths.py, NumPy in / out
    # with out=, overlapped copies, of the pinned copies' rate): 16 threads 59.9% / 54.9% (paper /
    # production scale), 8 threads 58.7% / 52.4%; one copy after the other, 8 threads 50.8% / 41.4%.
    copy_threads = 16
    # A staging copy of at least this many bytes is split over the copy threads (below, one thread
    # copies it: handing rows to the pool costs more than it saves).
    split_copy_bytes = 4 << 20
    # Run the copy of chunk n's input into pinned memory and the copy of chunk n - 2's results out of
    # the same buffer set's pinned output at once on the copy threads (each still split over them),
    # and issue the chunk's copy in and launches before the copy out of chunk n - 2 has finished; False:
    # one copy after the other, then the launches, as before (the A/B of tools/probe_host_paths.py).
    # Results are the same bit for bit either way.
    overlap_host_copies = True
    # Overlapped copies of fewer bytes together than this run one after the other on the calling thread
    # (a pool round trip, tens of us, is more than two small copies take).
    overlap_min_bytes = 1 << 20

    def host_copy_threads(self) -> int:
        return max(1, min(self.copy_threads, available_cores()))

    def copy_pieces(self, dst: np.ndarray, src: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """``(dst, src)`` (each (R, V, 3), same R) cut into the row ranges one thread each copies: one
        range below :attr:`split_copy_bytes`, else up to :meth:`host_copy_threads` about equal ones."""
        n = dst.shape[0]
        k = min(self.host_copy_threads(), n)
        if k <= 1 or dst.nbytes < self.split_copy_bytes:
            return [(dst, src)]
        cuts = np.linspace(0, n, k + 1).round().astype(int)
        return [(dst[a:b], src[a:b]) for a, b in zip(cuts[:-1], cuts[1:]) if b > a]

    def host_copy(self, dst: np.ndarray, src: np.ndarray):
        """``dst[...] = src`` (float32 cast) split over the host copy threads: NumPy releases the GIL in
        its copy loop, and one core alone reaches only part of the host's memory bandwidth."""
        pieces = self.copy_pieces(dst, src)
        if len(pieces) == 1:
            np.copyto(dst, src, casting="unsafe")
            return
        pool = self.workers()
        _wait_all([pool.submit(np.copyto, d, s, casting="unsafe") for d, s in pieces])

    def start_copies(self, pairs: list) -> list:
        """Start the host copies ``pairs`` (each ``(dst, src)`` as :meth:`host_copy`, or None) at once on
        the copy threads, every one split as :meth:`host_copy`, in list order (the pool takes them first
        in, first out); returns one ``wait()`` per pair that returns once that copy is done. The pairs
        must not overlap in memory (the caller checks). Below :attr:`overlap_min_bytes` together they
        are copied here, now, one after the other."""
        live = [p for p in pairs if p is not None]
        if sum(d.nbytes for d, _ in live) < self.overlap_min_bytes:
            for p in live:
                self.host_copy(*p)
            return [_done] * len(pairs)
        pool = self.workers()
        waits = []
        for p in pairs:
            if p is None:
                waits.append(_done)
                continue
            futs = [pool.submit(np.copyto, d, s, casting="unsafe") for d, s in self.copy_pieces(*p)]
            waits.append(lambda futs=futs: _wait_all(futs))
        return waits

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

        overlap = self.overlap_host_copies

        def drain_pair(st):
            """Wait for ``st``'s last copy out (its d_out and pinned output are free after); the host copy
            of those rows into ``out`` as (dst, src), or None where ``out`` is pinned (written by DMA)."""
            wp.synchronize_event(st["out_done"])
            st["out_done"] = None
            if out_pinned is not None:
                return None
            a, b = st["span"]
            return out[a:b], st["h_out"].numpy()[:b - a]

        def fill_pair(st, a, b):
            """Wait for ``st``'s last copy in (its pinned input is free after); the host copy of
            ``x[a:b]`` into that pinned input as (dst, src)."""
            if st["copied_in"] is not None:
                wp.synchronize_event(st["copied_in"])
            return st["h_in"].numpy()[:b - a], x[a:b]

        for n, (a, b) in enumerate(chunks):
            st = sets[n % len(sets)]
            c = b - a
            # This set's previous rows out of its pinned output (which also orders the set's reuse after
            # its last chunk), then this chunk's rows into its pinned input.
            drain = drain_pair(st) if st["out_done"] is not None else None
            if overlap:
                fill = None if direct_in else fill_pair(st, a, b)
                if drain is not None and fill is not None and np.may_share_memory(drain[0], fill[1]):
                    self.host_copy(*drain)      # out= overlaps these input rows: written first, as serially
                    drain = None
                wait_fill, wait_drain = self.start_copies([fill, drain])
            else:
                if drain is not None:
                    self.host_copy(*drain)
                if not direct_in:
                    self.host_copy(*fill_pair(st, a, b))
                wait_fill = wait_drain = _done
            wait_fill()                         # the copy in below reads the pinned input
            h_src = src_pinned[a:b] if direct_in else st["h_in"]
            if st["done"] is not None:
                s_in.wait_event(st["done"])     # this set's d_in is free once its last compute is done
            wp.copy(st["d_in"], h_src, count=c * v_in, stream=s_in)
            st["copied_in"] = s_in.record_event()
            compute.wait_event(st["copied_in"])
            enqueue(st["d_in"][:c], st["d_out"][:c], None)
            st["done"] = compute.record_event()
            s_out.wait_event(st["done"])
            wait_drain()                        # the copy out below overwrites the set's pinned output
            if out_pinned is not None:
                wp.copy(out_pinned[a:b], st["d_out"], count=c * v_out, stream=s_out)
            else:
                wp.copy(st["h_out"], st["d_out"], count=c * v_out, stream=s_out)
            st["out_done"] = s_out.record_event()
            st["span"] = (a, b)
        # the last chunk of each set, in frame order; overlapped: the earlier one copied while the later
        # one's copy out finishes
        rest = sorted((s for s in sets if s["out_done"] is not None), key=lambda s: s["span"][0])
        if overlap:
            for w in [self.start_copies([drain_pair(st)])[0] for st in rest]:
                w()
        else:
            for st in rest:
                pair = drain_pair(st)
                if pair is not None:
                    self.host_copy(*pair)


def _done():
    """The ``wait()`` of a copy already done (or of none)."""


def _wait_all(futs):
    """Wait for every future (no copy of the group runs on after this returns), then raise the first error."""
    _wait_futures(futs)
    for f in futs:
        f.result()
