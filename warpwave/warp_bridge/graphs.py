"""The preview's one-frame buffers and, on CUDA, its captured graphs (made on first use, then reused).

A preview frame on CUDA replays one CUDA graph: for host frames the copy into the device, the whole
launch sequence and the copy back through pinned buffers; for device frames the launch sequence
between two captured device buffers (the frame is copied in and the result out around the replay, so
the graph's buffer addresses never change; :attr:`PreviewGraphs.device_direct` instead relaunches the
grid form's one kernel with the frame's and result's addresses). On cpu the launches are recorded
once (``Launch`` commands) and replayed, which skips the per-launch argument packing.

Where the launches read their input once and write their output once (``direct_host``: the grid
preview, :mod:`warpwave.kernels.preview`), a host frame's graph has no copies at all: the kernel reads
the pinned input and writes the pinned output in place over the bus (CUDA maps pinned memory into the
device's address space at the same address), which saves the two copy nodes' latency (measured on an
H200, paper scale: 59.7 against 68.4 us host in / host out; production scale 325 against 335 us). The
two host copies of a frame (caller -> pinned, pinned -> result) stay on the calling thread: split over
a pool's threads they measured twice as slow at production scale (waking the threads costs more than
the copy of 1 MB). A pinned frame into a pinned result (:meth:`PreviewGraphs.run_pinned`) has neither,
nor has a registered NumPy frame into a registered NumPy result (:meth:`PreviewGraphs.run_direct`: the
grid form's one launch, relaunched with the two addresses, no graph). A new result of a large host frame
(no ``out=``) is no copy either: the kernel writes a pinned buffer of a small pool that is lent to the
caller as the returned array and comes back when the caller frees it (:class:`ResultLeases`).
"""
from __future__ import annotations

import collections
import weakref

import numpy as np
import warp as wp


class _Lease:
    """One pinned result buffer lent to the caller as a NumPy array: ``np.asarray(lease)`` is a (v, 3)
    float32 array over the buffer, whose base is this object, so every view of the result keeps it
    alive; when the last one is freed, the buffer goes back to its pool (:class:`ResultLeases`)."""

    def __init__(self, buf: wp.array, view: np.ndarray):
        self.__array_interface__ = view.__array_interface__
        self.buf = buf


class ResultLeases:
    """Pinned (1, v) vec3 result buffers for new preview results (CUDA, the kernel writes a result into
    pinned memory itself: :meth:`PreviewGraphs.zero_copy_here`), so a new result needs no copy out of
    one fixed pinned buffer. A buffer is lent as the returned array and comes back to the pool when the
    caller frees every view of it; at most ``limit`` exist, so a caller that keeps its results (a list
    of previews) gets the copy path once all are out, not ever more page-locked memory.
    :meth:`take` returns None then. ``pinned`` False: plain host buffers (the pool's logic alone, on a
    machine without CUDA)."""

    def __init__(self, v: int, limit: int, pinned: bool = True):
        self.v, self.limit, self.pinned = v, limit, pinned
        self._free = collections.deque()     # append / pop are atomic: a finalizer may run on any thread
        self._made = 0

    def take(self) -> tuple[wp.array, np.ndarray] | None:
        """(pinned buffer, the caller's (v, 3) array over it), or None where ``limit`` are out."""
        try:
            buf = self._free.pop()
        except IndexError:
            if self._made >= self.limit:
                return None
            buf = wp.empty((1, self.v), dtype=wp.vec3, device="cpu", pinned=self.pinned)
            self._made += 1
        lease = _Lease(buf, buf.numpy()[0])
        weakref.finalize(lease, self._free.append, buf)
        return buf, np.asarray(lease)

    def out(self) -> int:
        """Buffers lent now (made and not back)."""
        return self._made - len(self._free)


class PreviewGraphs:
    """Preview state of one pipeline of ``v`` vertices; ``enqueue(src (1, v), dst (1, v), record)``
    enqueues (``record`` None) or records (``record`` a list) the launches of one frame.
    ``direct_host``: the launches read ``src`` once and write ``dst`` once, so on CUDA they may take
    pinned host memory directly (:attr:`zero_copy`)."""

    # CUDA, ``direct_host``: host frames read and written by the kernel in pinned memory, no copy nodes.
    # False: the graph of copy in, launches, copy out (the A/B of tools/probe_host_paths.py).
    zero_copy = True
    # CUDA, ``direct_host``: device frames read and written in place by the form's one launch, relaunched
    # with their addresses (True), or copied into a captured buffer, the graph replayed, the result copied
    # out (False, the default). On H100s, 2026-12-24, equal bit for bit and faster in every alternating
    # A/B (tools/probe_host_paths.py --preview-only: paper scale 92.5 / 83.3 against 104.1 / 93.6 us,
    # production 128.0 against 141.0), but slower in one context, unexplained: bench.fused's default
    # pipeline at production scale, after the process's device batch and its own host preview rows,
    # 188-221 us against 128-143 (three runs; bench/RESULTS.md, 2026-12-24). Off until that is understood.
    device_direct = False
    # Graphs kept for pinned frame / pinned result pairs (:meth:`run_pinned`); the least recently used
    # pair's graph goes first.
    PINNED_GRAPHS = 4
    # A new result of a host frame (no ``out=``) at least this large (bytes) is a pinned buffer the kernel
    # wrote itself, lent to the caller (:class:`ResultLeases`), instead of a copy of the one pinned result
    # buffer: at production scale (81,534 vertices, 955 KB) that copy is one of the two host copies that
    # make most of the NumPy preview's time. Measured on an H200 (bench/RESULTS.md, 2026-12-25): 271 us
    # lent against 356 us copied at 955 KB, but 60.6 against 55.8 us at paper scale (61 KB), where the
    # copy is cheaper than the lease's wrapper and finalizer; the crossover lies between the two sizes
    # and was not measured. None: never.
    LEASE_MIN_BYTES = 256 << 10
    # Pinned result buffers lent at once at most, per pipeline (then new results are copies again).
    LEASES = 8

    def __init__(self, device, v: int, enqueue, direct_host: bool = False):
        self.device, self.v, self.enqueue, self.direct_host = device, v, enqueue, direct_host
        self._cache = {}
        self._leases = ResultLeases(v, self.LEASES, pinned=device.is_cuda)

    def zero_copy_here(self) -> bool:
        """Whether host frames go to the launches in pinned memory itself: ``direct_host``,
        :attr:`zero_copy`, and a device with unified addressing (pinned memory mapped at its host
        address; every 64-bit Linux CUDA device has it)."""
        uva = bool(getattr(self.device, "is_uva", False))
        return self.direct_host and self.zero_copy and self.device.is_cuda and uva

    def run_host(self, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """One checked (v, 3) real host frame -> ``out`` (a checked (v, 3) float32 array) or a new (v, 3)
        float32 array, the caller's to keep (a new one every call; at :attr:`LEASE_MIN_BYTES` and over,
        on CUDA in the grid form, a lent pinned buffer the kernel wrote: :class:`ResultLeases`); waits
        for the result."""
        p = self._cache.get("host") or self.host()
        np.copyto(p["h_in"], x, casting="unsafe")
        if out is None and self._lend_results():
            lent = self._leases.take()
            if lent is not None:
                self._run_lent(p, lent[0])
                return lent[1]
        if self.device.is_cpu:
            for cmd in p["cmds"]:
                cmd.launch()
        else:
            stream = p["stream"]
            wp.capture_launch(p["graph"], stream)
            wp.synchronize_stream(stream)
        if out is None:
            return p["h_out"].copy()
        np.copyto(out, p["h_out"])
        return out

    def _lend_results(self) -> bool:
        """Whether a new host result is a lent pinned buffer (:attr:`LEASE_MIN_BYTES`)."""
        least = self.LEASE_MIN_BYTES
        return least is not None and self.v * 12 >= least and self.zero_copy_here()

    def _run_lent(self, p: dict, buf: wp.array) -> None:
        """The host frame in ``p``'s pinned input -> the pool's pinned buffer ``buf``: one graph per pool
        buffer (at most :attr:`LEASES`, captured on the buffer's first use), kernel reading and writing
        the pinned memory in place. Waits for the result."""
        graphs = self._cache.setdefault("lent", {})
        entry = graphs.get(buf.ptr)
        if entry is None:
            entry = graphs[buf.ptr] = self._pinned_graph(p["h_in_wp"], buf)
        self._replay(entry)

    def run_pinned(self, src: wp.array, dst: wp.array) -> wp.array:
        """(CUDA) A pinned host frame ``src`` -> the pinned host result ``dst``, both (1, v) vec3 warp cpu
        arrays, with no host copy: one graph per (src, dst) pair, captured on its first use and kept for
        the :attr:`PINNED_GRAPHS` most recent pairs (a preview loop reuses its buffers); the launches
        read and write the pinned memory in place where ``direct_host`` (else the graph copies it
        through device buffers). Waits for the result; returns ``dst``."""
        key = (src.ptr, dst.ptr)
        pairs = self._cache.setdefault("pinned", {})
        entry = pairs.pop(key, None)
        if entry is None:
            entry = self._pinned_graph(src, dst)
            while len(pairs) >= self.PINNED_GRAPHS:
                pairs.pop(next(iter(pairs)))
        pairs[key] = entry                      # most recent last
        self._replay(entry)
        return dst

    def run_direct(self, src_ptr: int, dst_ptr: int) -> None:
        """(CUDA, :meth:`zero_copy_here`) One frame at device address ``src_ptr`` -> the result at
        ``dst_ptr`` ((v,) vec3 each, host memory mapped into the device: a registered NumPy array), with
        no graph and no copy: the launch (the grid form's one kernel) is recorded on the first call and
        relaunched with the two addresses set, so every new pair of buffers costs no capture (a preview
        loop over the frames of one registered animation). Waits for the result."""
        d = self._direct(src_ptr, dst_ptr)
        d["cmd"].launch(d["stream"])
        wp.synchronize_stream(d["stream"])

    def _direct(self, src_ptr: int, dst_ptr: int) -> dict:
        """The ``direct_host`` form's one launch, recorded on first use, with its two array arguments set
        to ``src_ptr`` and ``dst_ptr`` ((1, v) vec3 each, contiguous; device memory or host memory mapped
        into the device). The driver copies a launch's arguments when it is enqueued, so the next call
        may set new addresses while this launch is still running."""
        d = self._cache.get("direct")
        if d is None:
            rec = []
            src, dst = self._on_device(src_ptr), self._on_device(dst_ptr)
            with wp.ScopedDevice(self.device):
                self.enqueue(src, dst, rec)
            if len(rec) != 1:
                raise RuntimeError(f"a direct preview needs one launch per frame, its form records {len(rec)}")
            d = {"cmd": rec[0], "src": src.__ctype__(), "dst": dst.__ctype__(), "stream": wp.get_stream(self.device)}
            # the command reads its two array arguments from these structs, so a new address is one store
            d["cmd"].set_param_by_name_from_ctype("src", d["src"])
            d["cmd"].set_param_by_name_from_ctype("dst", d["dst"])
            self._cache["direct"] = d
        d["src"].data, d["dst"].data = src_ptr, dst_ptr
        return d

    def _on_device(self, ptr: int) -> wp.array:
        """A (1, v) vec3 device array at address ``ptr``: host memory mapped into the device (pinned, or
        registered), read and written over the bus."""
        return wp.array(ptr=ptr, shape=(1, self.v), dtype=wp.vec3, device=self.device)

    @staticmethod
    def _replay(entry: dict) -> None:
        """Launch a :meth:`_pinned_graph` entry's graph on its stream and wait for it."""
        wp.capture_launch(entry["graph"], entry["stream"])
        wp.synchronize_stream(entry["stream"])

    def _pinned_graph(self, src: wp.array, dst: wp.array) -> dict:
        """The captured graph of one pinned (src, dst) pair (it keeps both arrays alive)."""
        direct = self.zero_copy_here()
        p = None if direct else self.host()     # its device buffers (made before the capture)
        with wp.ScopedDevice(self.device), wp.ScopedCapture(device=self.device) as cap:
            if direct:
                self.enqueue(self._on_device(src.ptr), self._on_device(dst.ptr), None)
            else:
                wp.copy(p["d_in"], src)
                self.enqueue(p["d_in"], p["d_out"], None)
                wp.copy(dst, p["d_out"])
        return {"graph": cap.graph, "arrays": (src, dst), "stream": wp.get_stream(self.device)}

    def host(self) -> dict:
        """Host buffers (pinned on CUDA) with (v, 3) NumPy views; cpu: the recorded launches; CUDA: the
        device buffers and the graph of copy in, launches, copy out."""
        p = self._cache.get("host")
        if p is not None:
            return p
        v = self.v
        pinned = self.device.is_cuda
        h_in = wp.zeros((1, v), dtype=wp.vec3, device="cpu", pinned=pinned)
        h_out = wp.zeros((1, v), dtype=wp.vec3, device="cpu", pinned=pinned)
        p = {"h_in_wp": h_in, "h_out_wp": h_out, "h_in": h_in.numpy()[0], "h_out": h_out.numpy()[0]}
        if self.device.is_cpu:
            p["cmds"] = []
            self.enqueue(h_in, h_out, p["cmds"])
        elif self.zero_copy_here():
            # the pinned buffers as device arrays (the same addresses, reached over the bus)
            d_in, d_out = self._on_device(h_in.ptr), self._on_device(h_out.ptr)
            with wp.ScopedDevice(self.device), wp.ScopedCapture(device=self.device) as cap:
                self.enqueue(d_in, d_out, None)
            p.update(d_in=d_in, d_out=d_out, graph=cap.graph, zero_copy=True)
        else:
            d_in = wp.zeros((1, v), dtype=wp.vec3, device=self.device)
            d_out = wp.zeros((1, v), dtype=wp.vec3, device=self.device)
            with wp.ScopedDevice(self.device), wp.ScopedCapture(device=self.device) as cap:
                wp.copy(d_in, h_in)
                self.enqueue(d_in, d_out, None)
                wp.copy(h_out, d_out)
            p.update(d_in=d_in, d_out=d_out, graph=cap.graph, zero_copy=False)
        if self.device.is_cuda:
            p["stream"] = wp.get_stream(self.device)     # the stream it was captured on, replayed there
        self._cache["host"] = p
        return p

    def device_step(self):
        """(CUDA) An enqueue-style ``run(src (1, v), dst (1, v), *_)`` for a device-resident frame, on the
        device's current stream (torch's, for tensors), not waited for. ``direct_host`` (the grid form)
        and :attr:`device_direct`: its one launch relaunched with the frame's and the result's addresses
        (:meth:`_direct`), no copy and no graph. Otherwise: copy into the captured input buffer, replay
        the captured graph, copy out (all on the device)."""
        if self.direct_host and self.device_direct:
            def run_in_place(src, dst, *_):     # the device adapters hand contiguous (1, v) arrays
                d = self._direct(src.ptr, dst.ptr)
                d["cmd"].launch(wp.get_stream(self.device))

            return run_in_place
        p = self._cache.get("device")
        v = self.v
        if p is None:
            d_in = wp.zeros((1, v), dtype=wp.vec3, device=self.device)
            d_out = wp.zeros((1, v), dtype=wp.vec3, device=self.device)
            with wp.ScopedDevice(self.device), wp.ScopedCapture(device=self.device) as cap:
                self.enqueue(d_in, d_out, None)
            p = self._cache["device"] = {"d_in": d_in, "d_out": d_out, "graph": cap.graph}

        def run(src, dst, *_):      # src (1, v), dst (1, v) on the device, one frame
            wp.copy(p["d_in"], src)
            wp.capture_launch(p["graph"])
            wp.copy(dst, p["d_out"])

        return run
