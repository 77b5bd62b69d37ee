"""Host data (NumPy, anything ``np.asarray`` takes, warp cpu arrays): the shared checks and chunking,
and the adapter of the ``cpu`` device (the CUDA one is :mod:`.pinned`).

On the ``cpu`` device a C-contiguous float32 input is read in place and the kernels write straight
into the returned array (no copies). Warp runs a ``cpu`` launch on one core but releases the GIL, so
``cpu_threads`` Python threads run contiguous frame ranges at once, each with its own launches.
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import warp as wp

from .arrays import frames_shape, host_out, host_view, real_array
from .launch import MAX_THREADS_PER_LAUNCH

_VEC3_BYTES = 12


class HostArrays:
    """Checks, frame ranges and worker threads of host data; :meth:`run` (per device kind) moves the
    frames through the kernels."""

    def __init__(self, device, cpu_threads: int, max_chunk_bytes: int):
        self.device, self.cpu_threads, self.max_chunk_bytes = device, cpu_threads, max_chunk_bytes
        self._pool, self._pool_size = None, 0

    def apply(self, x, v_in: int, v_out: int, name: str, enqueue, out=None):
        """``x`` (V_in, 3) / (F, V_in, 3) -> float32 (V_out, 3) / (F, V_out, 3) NumPy, or ``out`` filled
        (NumPy or a warp cpu array, checked before any work). ``enqueue(src (c, V_in), dst (c, V_out),
        record, slot)`` enqueues the launches of one chunk of c frames (vec3 warp arrays)."""
        src_pinned = None
        if isinstance(x, wp.array):              # a warp cpu array given to a GPU pipeline
            x, src_pinned = host_view(x, v_in, name)
        x = real_array(x, name)
        frames, single = frames_shape(x.shape, v_in, name)
        x = x.reshape(frames, v_in, 3)
        out_np, out_pinned = host_out(out, frames, single, v_out)
        if frames:
            self.run(x, out_np, v_in, v_out, enqueue, src_pinned, out_pinned)
        if out is not None:
            return out
        return out_np[0] if single else out_np

    def run(self, x, out, v_in, v_out, enqueue, src_pinned, out_pinned):
        raise NotImplementedError

    def chunk_frames(self, v: int) -> int:
        """Frames of one chunk: at most ``max_chunk_bytes`` of vec3 rows and one launch's threads."""
        return max(1, min(self.max_chunk_bytes // (_VEC3_BYTES * v), MAX_THREADS_PER_LAUNCH // v))

    def ranges(self, frames: int, v: int, parts: int = 1) -> list[list[tuple[int, int]]]:
        """Frame ranges: ``parts`` contiguous groups, each cut into chunks, so that the chunks in work at
        once hold at most ``max_chunk_bytes`` together."""
        parts = max(1, min(parts, frames))
        step = max(1, self.chunk_frames(v) // parts)
        bounds = np.linspace(0, frames, parts + 1).round().astype(int)
        return [[(a, min(a + step, hi)) for a in range(lo, hi, step)] for lo, hi in zip(bounds[:-1], bounds[1:])]

    def host_copy_threads(self) -> int:
        return 1

    def workers(self) -> ThreadPoolExecutor:
        """The worker threads (made on first use): frame ranges on cpu, host copies on CUDA. Made again,
        larger, where :meth:`host_copy_threads` has grown since (a class attribute changed between calls;
        every earlier task has been waited for by then)."""
        need = max(self.cpu_threads, self.host_copy_threads())
        if self._pool is None or self._pool_size < need:
            if self._pool is not None:
                self._pool.shutdown(wait=False)
            self._pool, self._pool_size = ThreadPoolExecutor(max_workers=need), need
        return self._pool


class NumpyCpu(HostArrays):
    """Host data on the ``cpu`` device: zero-copy where the input is float32 C-contiguous, else one
    reused float32 buffer per thread; ``cpu_threads`` frame ranges at once."""

    def run(self, x, out, v_in, v_out, enqueue, src_pinned=None, out_pinned=None):
        """x (F, V_in, 3) real -> out (F, V_out, 3) float32 (pinned arrays mean nothing on cpu)."""
        dst = wp.array(out, dtype=wp.vec3, device=self.device, copy=False)
        zero_copy = x.dtype == np.float32 and x.flags.c_contiguous
        src = wp.array(x, dtype=wp.vec3, device=self.device, copy=False) if zero_copy else None
        groups = self.ranges(x.shape[0], max(v_in, v_out), self.cpu_threads)

        def run(slot, group):
            stage = None
            for a, b in group:
                if zero_copy:
                    s = src[a:b]
                else:      # convert one chunk at a time into a reused float32 buffer
                    if stage is None:
                        stage = np.empty((group[0][1] - group[0][0], v_in, 3), dtype=np.float32)
                    np.copyto(stage[:b - a], x[a:b], casting="unsafe")
                    s = wp.array(stage[:b - a], dtype=wp.vec3, device=self.device, copy=False)
                enqueue(s, dst[a:b], None, slot)

        if len(groups) == 1:
            run(0, groups[0])
        else:
            for fut in [self.workers().submit(run, g, group) for g, group in enumerate(groups)]:
                fut.result()
