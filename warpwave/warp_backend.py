"""Bridge to the Warp kernels (:mod:`warpwave.kernels.lifting`): upload tables once, launch, convert arrays.

Three objects, each built once from the float64 operators of the reference path and reused for any
number of frames:

- :class:`WarpWavelets` (prediction, update): multi-level analysis and synthesis, the ``backend="warp"``
  of :class:`warpwave.WaveletTransform`.
- :class:`WarpSubdivision` (prediction): Butterfly subdivision (synthesis with zero details).
- :class:`WarpRetargetPipeline` (prediction, update, coefficient maps, neutrals): the whole retarget
  ``T = T0 + synthesize(M . analyze(S - S0))`` of :class:`warpwave.Retargeter`, batched, plus a
  low-latency single-frame :meth:`~WarpRetargetPipeline.preview` (a CUDA graph on GPUs).

Arrays in and out (positions are ``(V, 3)`` single frames or ``(F, V, 3)`` batches):

- NumPy (or anything ``np.asarray`` takes): copied to the device once per chunk of frames, NumPy
  float32 comes back, or goes into ``out=`` (:meth:`WarpRetargetPipeline.retarget`). On the ``cpu``
  device a C-contiguous float32 input is read in place and the kernels write straight into the
  returned array (no copies at all).
- Host ``warp.array`` (``device="cpu"``) given to a CUDA pipeline: host data like NumPy; when it is
  pinned (``pinned=True``, e.g. :meth:`WarpRetargetPipeline.pinned_frames`) it is read, and a pinned
  ``out=`` written, by DMA with no staging copy.
- ``warp.array`` on the pipeline's device: ``vec3`` arrays of shape (F, V) / (V,) or float arrays of
  shape (F, V, 3) / (V, 3); the result is a new warp array of the same style on the same device,
  computed asynchronously on the device's current stream (no host synchronisation).
- PyTorch tensors: zero-copy through ``wp.from_torch``; kernels run on torch's current stream; a
  torch tensor comes back on the tensor's device. (torch is optional: only used if the input is one.)
- Other DLPack producers (``__dlpack__``, e.g. CuPy, JAX): zero-copy through ``wp.from_dlpack``; the
  result is a ``warp.array``, which itself exports ``__dlpack__``.

Precision. Everything on the device is float32: float64 inputs are rounded to float32 on the way in
(on the host for NumPy, on the device for warp float64 arrays, by torch for tensors), tables and maps
are rounded once at construction. Results are float32. The source neutral is subtracted per element
before any weight is applied, so intermediates stay at displacement scale.

Values are not checked for NaN or inf (a full extra pass on the hot path): a non-finite input value
gives non-finite output values in the same frame only (frames never mix).

Memory. Device-resident inputs are processed in place into the output (no work buffer). NumPy inputs
on a GPU go through one pinned host and one device buffer of at most ``max_chunk_bytes`` (default
256 MiB) each way, double-buffered, so the device memory used is bounded for any frame count; the
copy in, the kernels and the copy out run on three streams, so one chunk's copies overlap another's
compute, and the host-side copies into and out of the pinned buffers are split over up to 8 threads.
Launches are also split in chunks of at most ``2**31 - 1`` threads.

CPU threads. Warp runs a ``cpu`` launch on one core, but the launch releases the GIL, so
``cpu_threads=k`` runs k frame ranges of a NumPy input on k Python threads at once (each with its own
launches); the default is one thread per available core. Measured on 2 cores (``bench/RESULTS.md``,
paper scale, 5,214 vertices): 3,725 frames/s with 1 thread, 7,604 with 2; 1.78x with the 1- and
2-thread runs interleaved.

None of these objects is safe to call from several threads at once (they reuse buffers).
"""
from __future__ import annotations

import os
import sys
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import scipy.sparse as sp
import warp as wp

from .checks import check_int
from .kernels import lifting as K

try:        # the fused kernels need Warp's tile API (tile_scatter_masked, block_dim); older Warp: multi
    from .kernels import fused as FK
except (AttributeError, TypeError, ImportError):      # pragma: no cover - depends on the Warp version
    FK = None

__all__ = ["WarpWavelets", "WarpSubdivision", "WarpRetargetPipeline", "resolve_device"]

DEFAULT_MAX_CHUNK_BYTES = 256 << 20
_MAX_THREADS_PER_LAUNCH = 2**31 - 1
_VEC3_BYTES = 12


def _available_cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def resolve_device(device=None) -> wp.context.Device:
    """``"cpu"``, ``"cuda"``, ``"cuda:N"``, a ``warp`` Device, or None (the GPU when present, else cpu)."""
    wp.init()
    if device is None:
        device = "cuda" if wp.is_cuda_available() else "cpu"
    try:
        return wp.get_device(device)
    except (RuntimeError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"unknown or unavailable Warp device {device!r}: {exc}") from None


# ---------------------------------------------------------------------------------------------------
# host-side tables


def _csr(mat, shape: tuple[int, int], name: str) -> sp.csr_matrix:
    """Canonical CSR float64 copy of ``mat`` (sparse or dense) with the expected shape."""
    if mat is None:
        return sp.csr_matrix(shape, dtype=np.float64)
    m = sp.csr_matrix(mat, dtype=np.float64, copy=True)
    if m.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {m.shape}")
    m.sum_duplicates()
    m.eliminate_zeros()
    m.sort_indices()
    if not np.all(np.isfinite(m.data)):
        raise ValueError(f"{name} has non-finite weights")
    return m


def _level_sizes(prediction) -> list[int]:
    """[V_0, ..., V_n] from the shapes of the prediction blocks N^j (n_j, V_j)."""
    if not isinstance(prediction, (list, tuple)) or len(prediction) == 0:
        raise ValueError("prediction must be a non-empty list of (n_j, V_j) matrices, one per level")
    sizes = [int(prediction[0].shape[1])]
    for j, N in enumerate(prediction):
        if len(N.shape) != 2 or N.shape[1] != sizes[-1]:
            raise ValueError(f"prediction[{j}] must have shape (n_{j}, {sizes[-1]}), got {tuple(N.shape)}")
        sizes.append(sizes[-1] + int(N.shape[0]))
    return sizes


class _Level:
    """Device tables of one level j: prediction rows (per new vertex) and update rows (per old vertex)."""

    def __init__(self, N: sp.csr_matrix, alpha: sp.csr_matrix, v_old: int, device):
        self.v_old = v_old
        self.n_new = N.shape[0]
        self.lazy = alpha.nnz == 0
        self.p = _upload_csr(N, device)
        self.u = _upload_csr(alpha, device)


def _upload_csr(m: sp.csr_matrix, device) -> tuple:
    """(indptr int32, indices int32, weights float32) on ``device``; empty index arrays padded to one
    element so that every array has storage."""
    idx = m.indices.astype(np.int32) if m.nnz else np.zeros(1, np.int32)
    w = m.data.astype(np.float32) if m.nnz else np.zeros(1, np.float32)
    return (wp.array(m.indptr.astype(np.int32), dtype=wp.int32, device=device),
            wp.array(idx, dtype=wp.int32, device=device),
            wp.array(w, dtype=wp.float32, device=device))


def _vec3_table(x, n: int, name: str, device) -> wp.array:
    x = np.asarray(x, dtype=np.float64)
    if x.shape != (n, 3):
        raise ValueError(f"{name} must have shape ({n}, 3), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} has non-finite values (vertex {int(np.argwhere(~np.isfinite(x))[0, 0])})")
    return wp.array(x.astype(np.float32), dtype=wp.vec3, device=device)


def _fused_tables(prediction, update, sizes, maps, map_details: int, s0, t0, device) -> "FK.FusedTables":
    """All levels' tables in one :class:`~warpwave.kernels.fused.FusedTables` (global vertex indices)."""
    n = len(prediction)
    wide = [sp.csr_matrix((N.data, N.indices, N.indptr), shape=(N.shape[0], sizes[-1])) for N in prediction]
    p_ptr, p_idx, p_w = _upload_csr(sp.vstack(wide, format="csr"), device)   # old-vertex columns are global
    u_off, u_nnz, ptrs, idx, w = [], [], [np.zeros(1, np.int64)], [], []
    rows = 0
    for j, a in enumerate(update):
        u_off.append(rows)
        u_nnz.append(a.nnz)
        ptrs.append(a.indptr[1:].astype(np.int64) + sum(len(i) for i in idx))
        idx.append(a.indices.astype(np.int64) + sizes[j])           # local new-vertex -> global vertex
        w.append(a.data)
        rows += a.shape[0]
    u_idx = np.concatenate(idx) if sum(u_nnz) else np.zeros(1)
    u_w = np.concatenate(w) if sum(u_nnz) else np.zeros(1)
    t = FK.FusedTables()
    t.sizes = wp.array(np.asarray(sizes, np.int32), dtype=wp.int32, device=device)
    t.p_ptr, t.p_idx, t.p_w = p_ptr, p_idx, p_w
    t.u_off = wp.array(np.asarray(u_off, np.int32), dtype=wp.int32, device=device)
    t.u_nnz = wp.array(np.asarray(u_nnz, np.int32), dtype=wp.int32, device=device)
    t.u_ptr = wp.array(np.concatenate(ptrs).astype(np.int32), dtype=wp.int32, device=device)
    t.u_idx = wp.array(u_idx.astype(np.int32), dtype=wp.int32, device=device)
    t.u_w = wp.array(u_w.astype(np.float32), dtype=wp.float32, device=device)
    t.maps, t.map_details, t.s0, t.t0, t.num_levels = maps, int(map_details), s0, t0, n
    return t


# ---------------------------------------------------------------------------------------------------
# array kinds


def _torch():
    return sys.modules.get("torch")


def _kind(x) -> str:
    if isinstance(x, wp.array):
        return "warp"
    t = _torch()
    if t is not None and isinstance(x, t.Tensor):
        return "torch"
    if isinstance(x, np.ndarray) or not hasattr(x, "__dlpack__"):
        return "numpy"
    return "dlpack"


def _shape_error(name: str, v: int, shape) -> ValueError:
    return ValueError(f"{name} must have shape (F, {v}, 3) or ({v}, 3), got {tuple(shape)}")


def _real_array(x, name: str) -> np.ndarray:
    """``np.asarray(x)``; ValueError unless it holds real numbers (float or integer; a complex or bool
    array would otherwise be cast silently on the way to float32)."""
    x = np.asarray(x)
    if not (np.issubdtype(x.dtype, np.floating) or np.issubdtype(x.dtype, np.integer)):
        raise ValueError(f"{name} must be a float array, got dtype {x.dtype}")
    return x


def _frames_shape(shape, v: int, name: str) -> tuple[int, bool]:
    """(F, single) of a (V, 3) or (F, V, 3) shape; ValueError naming expected and actual shape."""
    shape = tuple(int(s) for s in shape)
    if len(shape) == 2 and shape == (v, 3):
        return 1, True
    if len(shape) == 3 and shape[1:] == (v, 3):
        return shape[0], False
    raise _shape_error(name, v, shape)


def _host_view(a: wp.array, v: int, name: str) -> tuple[np.ndarray, wp.array | None]:
    """(NumPy (F, v, 3) or (v, 3) view, the (F, v) vec3 warp array if pinned else None) of a warp cpu
    array of vec3 (F, v) / (v,) or float32 (F, v, 3) / (v, 3)."""
    if a.dtype in (wp.vec3, wp.float32, wp.vec3d, wp.float64) and a.is_contiguous:
        view = a.numpy()                              # vec3 arrays come back with a trailing axis of 3
        frames, _ = _frames_shape(view.shape, v, name)
        if a.dtype in (wp.vec3d, wp.float64) or not a.pinned:
            return view, None
        flat = a if a.dtype == wp.vec3 else a.view(wp.vec3)
        return view, flat.reshape((frames, v))
    raise ValueError(f"{name} must be a contiguous warp cpu array of vec3 or float (..., 3), got dtype {a.dtype}")


class _Runner:
    """Device, tables, array conversion and chunked launching shared by the three front ends."""

    def __init__(self, prediction, update, device, cpu_threads: int | None, max_chunk_bytes: int,
                 device_chunk_frames: int | None):
        self.device = resolve_device(device)
        self.device_chunk_frames = check_int("device_chunk_frames", device_chunk_frames, 1, none_ok=True)
        self.cpu_threads = check_int("cpu_threads", _available_cores() if cpu_threads is None else cpu_threads, 1)
        self.max_chunk_bytes = check_int("max_chunk_bytes", max_chunk_bytes, 1)
        self.sizes = _level_sizes(prediction)
        n = len(self.sizes) - 1
        if update is None:
            update = [None] * n
        if not isinstance(update, (list, tuple)) or len(update) != n:
            got = len(update) if isinstance(update, (list, tuple)) else type(update).__name__
            raise ValueError(f"update must be a list of {n} matrices (one per level), got {got}")
        self.prediction = [_csr(N, (self.sizes[j + 1] - self.sizes[j], self.sizes[j]), f"prediction[{j}]")
                           for j, N in enumerate(prediction)]
        self.update = [_csr(a, (self.sizes[j], self.sizes[j + 1] - self.sizes[j]), f"update[{j}]")
                       for j, a in enumerate(update)]
        self.levels = [_Level(self.prediction[j], self.update[j], self.sizes[j], self.device) for j in range(n)]
        # Stand-ins for table arguments that a launch does not read (flags off).
        self._no_vec3 = wp.zeros(1, dtype=wp.vec3, device=self.device)
        self._no_maps = wp.zeros(1, dtype=wp.mat33, device=self.device)
        self._pool = None
        self._staging = {}
        wp.load_module(K, device=self.device)

    # -- sizes ----------------------------------------------------------------------------------------
    @property
    def num_levels(self) -> int:
        return len(self.levels)

    def num_vertices(self, j: int | None = None) -> int:
        return self.sizes[-1 if j is None else j]

    def _chunk_frames(self, v: int) -> int:
        return max(1, min(self.max_chunk_bytes // (_VEC3_BYTES * v), _MAX_THREADS_PER_LAUNCH // v))

    # -- launching ------------------------------------------------------------------------------------
    def _launch(self, kernel, frames: int, count: int, inputs, record: list | None = None):
        """One 2-D launch over (frame blocks of K.FRAMES_PER_THREAD, count)."""
        if count == 0 or frames == 0:
            return
        blocks = -(-frames // K.FRAMES_PER_THREAD)
        cmd = wp.launch(kernel, dim=(blocks, count), inputs=inputs, device=self.device, record_cmd=record is not None)
        if record is not None:
            record.append(cmd)

    def _apply(self, x, v_in: int, v_out: int, name: str, enqueue, out=None):
        """Run ``enqueue(src (c, v_in), dst (c, v_out))`` over all frames of ``x`` in its own kind; the
        result goes into ``out`` where one is given (host data: NumPy or a warp cpu array)."""
        kind = _kind(x)
        if kind == "warp" and x.device.is_cpu and (self.device.is_cuda or out is not None):
            kind = "numpy"                       # host data (for a GPU pipeline: pinned is read by DMA)
        if out is not None and kind != "numpy":
            raise ValueError("out= takes host arrays (NumPy, or a warp cpu array) for host inputs; "
                             f"got a {kind} input")
        if kind == "numpy":
            return self._apply_numpy(x, v_in, v_out, name, enqueue, out)
        if kind == "torch":
            return self._apply_torch(x, v_in, v_out, name, enqueue)
        return self._apply_warp(x, v_in, v_out, name, enqueue, dlpack=(kind == "dlpack"))

    def _ranges(self, frames: int, v: int, parts: int = 1) -> list[list[tuple[int, int]]]:
        """Frame ranges: ``parts`` contiguous groups, each cut into chunks, so that the chunks in work at
        once hold at most ``max_chunk_bytes`` together."""
        parts = max(1, min(parts, frames))
        step = max(1, self._chunk_frames(v) // parts)
        bounds = np.linspace(0, frames, parts + 1).round().astype(int)
        return [[(a, min(a + step, hi)) for a in range(lo, hi, step)] for lo, hi in zip(bounds[:-1], bounds[1:])]

    def _apply_numpy(self, x, v_in, v_out, name, enqueue, out=None):
        src_pinned = None
        if isinstance(x, wp.array):              # a warp cpu array given to a GPU pipeline
            x, src_pinned = _host_view(x, v_in, name)
        x = _real_array(x, name)
        frames, single = _frames_shape(x.shape, v_in, name)
        x = x.reshape(frames, v_in, 3)
        out_np, out_pinned = self._host_out(out, frames, single, v_out)
        if frames == 0:
            pass
        elif self.device.is_cpu:
            self._numpy_cpu(x, out_np, v_in, v_out, enqueue)
        else:
            self._numpy_cuda(x, out_np, v_in, v_out, enqueue, src_pinned, out_pinned)
        if out is not None:
            return out
        return out_np[0] if single else out_np

    def _host_out(self, out, frames: int, single: bool, v: int) -> tuple[np.ndarray, wp.array | None]:
        """(F, v, 3) float32 NumPy view of the result buffer and, if it is pinned host memory, the warp
        array for DMA: ``out`` (checked) or a new array."""
        if out is None:
            return np.empty((frames, v, 3), dtype=np.float32), None
        want = (v, 3) if single else (frames, v, 3)
        pinned = None
        if isinstance(out, wp.array):
            if not out.device.is_cpu:
                raise ValueError(f"out must be a host array (NumPy or a warp cpu array), got one on {out.device}")
            arr, pinned = _host_view(out, v, "out")
        else:
            arr = out
        if not isinstance(arr, np.ndarray) or arr.dtype != np.float32 or not arr.flags.c_contiguous \
                or not arr.flags.writeable or tuple(arr.shape) != want:
            got = f"{arr.dtype} {tuple(arr.shape)}" if isinstance(arr, np.ndarray) else type(arr).__name__
            raise ValueError(f"out must be a writeable C-contiguous float32 array of shape {want}, got {got}")
        return arr.reshape(frames, v, 3), pinned

    def _numpy_cpu(self, x, out, v_in, v_out, enqueue):
        dst = wp.array(out, dtype=wp.vec3, device=self.device, copy=False)
        zero_copy = x.dtype == np.float32 and x.flags.c_contiguous
        src = wp.array(x, dtype=wp.vec3, device=self.device, copy=False) if zero_copy else None
        groups = self._ranges(x.shape[0], max(v_in, v_out), self.cpu_threads)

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
            for fut in [self._workers().submit(run, g, group) for g, group in enumerate(groups)]:
                fut.result()

    def _workers(self) -> ThreadPoolExecutor:
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=max(self.cpu_threads, self._host_copy_threads()))
        return self._pool

    def _host_copy_threads(self) -> int:
        return 1 if self.device.is_cpu else min(8, _available_cores())

    def _host_copy(self, dst: np.ndarray, src: np.ndarray):
        """``dst[...] = src`` (float32 cast) split over the host copy threads: NumPy releases the GIL in
        its copy loop, and one core alone reaches only part of the host's memory bandwidth."""
        n = dst.shape[0]
        k = min(self._host_copy_threads(), n)
        if k <= 1 or dst.nbytes < (4 << 20):
            np.copyto(dst, src, casting="unsafe")
            return
        cuts = np.linspace(0, n, k + 1).round().astype(int)
        futs = [self._workers().submit(np.copyto, dst[a:b], src[a:b], casting="unsafe")
                for a, b in zip(cuts[:-1], cuts[1:]) if b > a]
        for f in futs:
            f.result()

    def _buffers(self, key: str, rows: int, v: int, pinned: bool) -> wp.array:
        """Reused (rows, v) vec3 buffer, on the host (pinned) or on the device."""
        buf = self._staging.get(key)
        if buf is None or buf.shape[0] < rows or buf.shape[1] != v:
            dev = "cpu" if pinned else self.device
            buf = wp.empty((rows, v), dtype=wp.vec3, device=dev, pinned=pinned)
            self._staging[key] = buf
        return buf

    def _streams(self):
        """(copy-in stream, copy-out stream) of this pipeline's device, made once."""
        st = self._staging.get("streams")
        if st is None:
            st = self._staging["streams"] = (wp.Stream(self.device), wp.Stream(self.device))
        return st

    def _numpy_cuda(self, x, out, v_in, v_out, enqueue, src_pinned=None, out_pinned=None):
        """Host -> device -> host in chunks on three streams (copy in, compute, copy out), two buffer sets,
        so the copies of one chunk overlap the compute of the next. Pinned host arrays (``src_pinned``,
        ``out_pinned``: warp cpu arrays with ``pinned=True``) are read and written by DMA directly; other
        host data goes through pinned staging buffers, copied by several host threads."""
        chunks = self._ranges(x.shape[0], max(v_in, v_out))[0]
        rows = chunks[0][1] - chunks[0][0]
        direct_in = src_pinned is not None and x.dtype == np.float32
        compute = wp.get_stream(self.device)
        s_in, s_out = self._streams()
        sets = []
        for s in range(min(2, len(chunks))):
            sets.append(dict(h_in=None if direct_in else self._buffers(f"h_in{s}", rows, v_in, True),
                             d_in=self._buffers(f"d_in{s}", rows, v_in, False),
                             d_out=self._buffers(f"d_out{s}", rows, v_out, False),
                             h_out=None if out_pinned is not None else self._buffers(f"h_out{s}", rows, v_out, True),
                             copied_in=None, done=None, out_done=None, span=None))

        def drain(st):
            wp.synchronize_event(st["out_done"])
            a, b = st["span"]
            if out_pinned is None:
                self._host_copy(out[a:b], st["h_out"].numpy()[:b - a])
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
                self._host_copy(st["h_in"].numpy()[:c], x[a:b])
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

    def _warp_view(self, a: wp.array, v: int, name: str) -> tuple[wp.array, int, bool, bool]:
        """(vec3 float32 (F, v) array on the device, F, single, vec_style) of a warp array."""
        if a.device != self.device:
            raise ValueError(f"{name} is on device {a.device}, this backend runs on {self.device}")
        if a.dtype in (wp.vec3, wp.vec3d):
            if a.ndim == 1 and a.shape[0] == v:
                a, frames, single = a.reshape((1, v)), 1, True
            elif a.ndim == 2 and a.shape[1] == v:
                frames, single = a.shape[0], False
            else:
                raise ValueError(f"{name} must have shape (F, {v}) or ({v},) of vec3, got {a.shape}")
            vec_style = True
        elif a.dtype in (wp.float32, wp.float64):
            frames, single = _frames_shape(a.shape, v, name)
            a = a.reshape((frames, v, 3)) if single else a
            if not a.is_contiguous:
                raise ValueError(f"{name}: float arrays of shape (F, V, 3) must be contiguous")
            a = a.view(wp.vec3 if a.dtype == wp.float32 else wp.vec3d)
            vec_style = False
        else:
            raise ValueError(f"{name} must be a warp array of vec3 or float (..., 3), got dtype {a.dtype}")
        if a.dtype == wp.vec3d:
            b = wp.empty((frames, v), dtype=wp.vec3, device=self.device)
            self._launch(K.cast_vec3d, frames, v, [a, b])
            a = b
        return a, frames, single, vec_style

    def _enqueue_chunks(self, src, dst, frames, v, enqueue):
        """Device-resident arrays: the whole launch sequence per chunk of ``device_chunk_frames``
        frames (default: as many as one launch takes)."""
        step = min(self.device_chunk_frames or frames, _MAX_THREADS_PER_LAUNCH // v)
        for a in range(0, frames, max(1, step)):
            b = min(a + step, frames)
            enqueue(src[a:b], dst[a:b], None)

    def _apply_warp(self, x, v_in, v_out, name, enqueue, dlpack: bool):
        a = wp.from_dlpack(x) if dlpack else x
        src, frames, single, vec_style = self._warp_view(a, v_in, name)
        dst = wp.empty((frames, v_out), dtype=wp.vec3, device=self.device)
        self._enqueue_chunks(src, dst, frames, max(v_in, v_out), enqueue)
        if vec_style:
            return dst[0] if single else dst
        out = dst.view(wp.float32)
        return out.reshape((v_out, 3)) if single else out

    def _apply_torch(self, x, v_in, v_out, name, enqueue):
        torch = _torch()
        frames, single = _frames_shape(x.shape, v_in, name)
        home = x.device
        here = torch.device(wp.device_to_torch(self.device))
        t = x.detach().to(device=here, dtype=torch.float32).contiguous().reshape(frames, v_in, 3)
        out = torch.empty((frames, v_out, 3), dtype=torch.float32, device=here)
        src, dst = wp.from_torch(t, dtype=wp.vec3), wp.from_torch(out, dtype=wp.vec3)
        if self.device.is_cuda:
            with wp.ScopedStream(wp.stream_from_torch(here)):
                self._enqueue_chunks(src, dst, frames, max(v_in, v_out), enqueue)
        else:
            self._enqueue_chunks(src, dst, frames, max(v_in, v_out), enqueue)
        out = out[0] if single else out
        return out if home == here else out.to(home)


# ---------------------------------------------------------------------------------------------------
# front ends


class WarpWavelets(_Runner):
    """Multi-level lifting analysis and synthesis on a Warp device (float32).

    prediction : list of n sparse (n_j, V_j) Butterfly blocks N^j (anything ``scipy.sparse.csr_matrix``
        takes); level sizes follow from the shapes: V_{j+1} = V_j + n_j.
    update : list of n sparse (V_j, n_j) lifting updates alpha^j, or None / all-zero ("lazy").
    device : "cpu" | "cuda" | "cuda:N" | None (GPU if present, else cpu).
    cpu_threads : Python threads running frame ranges at once on the cpu device (default None: one per
        available core).
    max_chunk_bytes : bound of one host/device staging buffer (default 256 MiB).
    device_chunk_frames : for inputs already on the device, run the whole launch sequence on chunks
        of this many frames (e.g. small enough for a chunk to stay in the GPU's L2 cache between
        stages); default None: all frames in one sequence.

    Coefficient layout ("flat"): the analysed positions in place, (…, V_n, 3): coarse positions at
    vertices [0, V_0), level-j details at [V_j, V_{j+1}).
    """

    def __init__(self, prediction, update=None, device=None, *, cpu_threads: int | None = None,
                 max_chunk_bytes: int = DEFAULT_MAX_CHUNK_BYTES, device_chunk_frames: int | None = None):
        super().__init__(prediction, update, device, cpu_threads, max_chunk_bytes, device_chunk_frames)

    def _enqueue_analyze(self, src, dst, record, slot: int = 0):
        f = src.shape[0]
        top = self.num_levels - 1
        for j in range(top, -1, -1):
            lv = self.levels[j]
            inp = src if j == top else dst
            self._launch(K.analysis_predict, f, lv.n_new, [inp, self._no_vec3, 0, dst, *lv.p, lv.v_old], record)
            if j == top or not lv.lazy:       # the finest level also moves the old vertices into dst
                self._launch(K.analysis_update, f, lv.v_old, [inp, self._no_vec3, 0, dst, *lv.u, lv.v_old], record)

    def _enqueue_synthesize(self, src, dst, record, slot: int = 0):
        f = src.shape[0]
        for j, lv in enumerate(self.levels):
            old = src if j == 0 else dst
            if j == 0 or not lv.lazy:          # level 0 also moves the coarse vertices into dst
                self._launch(K.synthesis_update, f, lv.v_old,
                             [old, src, dst, *lv.u, lv.v_old, self._no_maps, 0, self._no_vec3, 0], record)
            self._launch(K.synthesis_predict, f, lv.n_new,
                         [src, dst, *lv.p, lv.v_old, self._no_maps, 0, self._no_vec3, 0], record)

    def analyze_flat(self, X):
        """Positions (V_n, 3) / (F, V_n, 3) -> coefficients in the flat layout, same shape and kind."""
        v = self.num_vertices()
        return self._apply(X, v, v, "X", self._enqueue_analyze)

    def synthesize_flat(self, C):
        """Inverse of :meth:`analyze_flat`."""
        v = self.num_vertices()
        return self._apply(C, v, v, "coefficients", self._enqueue_synthesize)

    def analyze(self, X):
        """:meth:`warpwave.WaveletTransform.analyze`: X -> (coarse (…, V_0, 3), details list of (…, n_j, 3))."""
        return self.split(self.analyze_flat(X))

    def synthesize(self, coarse, details):
        """:meth:`warpwave.WaveletTransform.synthesize`: (coarse, details) -> X (…, V_n, 3)."""
        return self.synthesize_flat(self.join(coarse, details))

    def split(self, C):
        """Flat coefficients -> (coarse, [details_0, ..., details_{n-1}]) as views of ``C`` (NumPy/torch)
        or new arrays (warp, whose column slices are not contiguous)."""
        s = self.sizes
        blocks = [(0, s[0])] + [(s[j], s[j + 1]) for j in range(self.num_levels)]
        if isinstance(C, wp.array):
            parts = [self._warp_columns(C, lo, hi) for lo, hi in blocks]
        else:
            parts = [C[..., lo:hi, :] for lo, hi in blocks]
        return parts[0], parts[1:]

    def join(self, coarse, details):
        """(coarse, details) -> flat coefficients, in the kind of ``coarse``; shapes are checked."""
        if not isinstance(details, (list, tuple)) or len(details) != self.num_levels:
            got = len(details) if isinstance(details, (list, tuple)) else type(details).__name__
            raise ValueError(f"details must be a list of {self.num_levels} arrays (one per level), got {got}")
        s = self.sizes
        parts = [(coarse, s[0], "coarse")] + [(d, s[j + 1] - s[j], f"details[{j}]") for j, d in enumerate(details)]
        kind = _kind(coarse)
        if kind == "warp":
            return self._warp_join(parts)
        shapes = [tuple(p.shape) for p, _, _ in parts]
        for (p, v, name), shape in zip(parts, shapes):
            if len(shape) != len(shapes[0]) or tuple(shape[:-2]) != tuple(shapes[0][:-2]) or shape[-2:] != (v, 3):
                lead = "" if len(shapes[0]) == 2 else f"{shapes[0][0]}, "
                raise ValueError(f"{name} must have shape ({lead}{v}, 3), got {shape}")
        if kind == "torch":
            torch = _torch()
            return torch.cat([torch.as_tensor(p).to(coarse.device, torch.float32) for p, _, _ in parts], dim=-2)
        return np.concatenate([np.asarray(p, dtype=np.float32) for p, _, _ in parts], axis=-2)

    def _warp_columns(self, C: wp.array, lo: int, hi: int) -> wp.array:
        src, frames, single, vec_style = self._warp_view(C, self.num_vertices(), "coefficients")
        dst = wp.empty((frames, hi - lo), dtype=wp.vec3, device=self.device)
        self._launch(K.copy_columns, frames, hi - lo, [src, lo, dst, 0])
        if not vec_style:
            dst = dst.view(wp.float32)
        return dst[0] if single else dst

    def _warp_join(self, parts) -> wp.array:
        views = [self._warp_view(p, v, name) for p, v, name in parts]
        frames, single, vec_style = views[0][1], views[0][2], views[0][3]
        for (_, f, sg, _), (_, _, name) in zip(views, parts):
            if f != frames or sg != single:
                raise ValueError(f"{name} has {f} frames, coarse has {frames}: all blocks need the same F")
        out = wp.empty((frames, self.num_vertices()), dtype=wp.vec3, device=self.device)
        for (a, _, _, _), lo in zip(views, [0] + self.sizes[:-1]):
            self._launch(K.copy_columns, frames, a.shape[1], [a, 0, out, lo])
        if not vec_style:
            out = out.view(wp.float32)
        return out[0] if single else out


class WarpSubdivision(_Runner):
    """Butterfly subdivision on a Warp device: ``X[V_j:V_{j+1}] = N^j X[:V_j]`` for j = 0..n-1.

    prediction : list of n sparse (n_j, V_j) blocks N^j; other arguments as :class:`WarpWavelets`.
    """

    def __init__(self, prediction, device=None, *, cpu_threads: int | None = None,
                 max_chunk_bytes: int = DEFAULT_MAX_CHUNK_BYTES, device_chunk_frames: int | None = None):
        super().__init__(prediction, None, device, cpu_threads, max_chunk_bytes, device_chunk_frames)

    def _enqueue(self, src, dst, record, slot: int = 0):
        f = src.shape[0]
        self._launch(K.copy_columns, f, self.sizes[0], [src, 0, dst, 0], record)
        for lv in self.levels:
            self._launch(K.subdivide_predict, f, lv.n_new, [dst, *lv.p, lv.v_old], record)

    def subdivide(self, coarse):
        """Base positions (V_0, 3) / (F, V_0, 3) -> finest positions (V_n, 3) / (F, V_n, 3), same kind."""
        return self._apply(coarse, self.sizes[0], self.num_vertices(), "coarse", self._enqueue)


KERNEL_CHOICES = ("auto", "fused", "multi")
# Block shapes of the fused kernel (frames per block, threads per block) per device kind. cpu: one lane
# per block (Warp's CPU tile semantics), four frames for independent accumulators.
# cuda: 3 frames, 256 threads, the fastest fused variant measured on an H100 (paper scale, F = 100k:
# 59.5 ms against 78.5 ms for 1 frame x 256 threads; bench/results/cuda-h100-2026-12-15-fused.json).
_FUSED_DEFAULTS = {"cpu": (8, 1), "cuda": (3, 256)}
# Threads of the one block that runs a preview frame on CUDA.
_PREVIEW_BLOCK_DIM = 1024


class _FusedChoice:
    """The fused kernel a pipeline runs: tile capacity ("cpu": a scratch row per thread), frames per block, threads
    per block."""

    def __init__(self, capacity, frames_per_block: int, block_dim: int):
        self.capacity, self.frames_per_block, self.block_dim = capacity, frames_per_block, block_dim
        self.kernel = FK.retarget_kernel(capacity, frames_per_block)
        self._scratch = {}           # cpu: thread id -> its (1, V_n) row of the frame-block type
        self._lock = threading.Lock()

    def scratch(self, vn: int, device) -> wp.array:
        """The calling thread's scratch row (cpu form): launches from several threads at once (the
        bridge's ``cpu_threads``, or a caller's own threads) never share one. Made on first use."""
        key = threading.get_ident()
        with self._lock:
            row = self._scratch.get(key)
            if row is None:
                row = self._scratch[key] = wp.zeros((1, vn), dtype=FK.block_type(self.frames_per_block),
                                                    device=device)
        return row

    def __repr__(self) -> str:
        return (f"fused(capacity={self.capacity}, frames_per_block={self.frames_per_block}, "
                f"block_dim={self.block_dim})")


def _choose_fused(device, vn: int, kernel: str, frames_per_block, block_dim) -> _FusedChoice | None:
    """The fused kernel where a frame block fits the device's shared memory per block, else None (the
    multi-launch kernels). ``auto``: on cpu always (a scratch row, no size limit); on CUDA the smallest
    tile capacity >= ``vn`` with the most frames per block, up to the default, that fit.
    ``kernel="fused"`` raises ValueError where it does not fit; ``"multi"`` returns None."""
    if kernel == "multi":
        return None
    if FK is None:
        if kernel == "fused":
            raise ValueError(f"the fused kernel needs a newer warp-lang (tile API), got {wp.__version__}")
        return None
    fpb_default, bd_default = _FUSED_DEFAULTS["cpu" if device.is_cpu else "cuda"]
    if frames_per_block is not None and frames_per_block not in FK.FRAMES_PER_BLOCK:
        raise ValueError(f"frames_per_block must be one of {FK.FRAMES_PER_BLOCK}, got {frames_per_block!r}")
    bd = bd_default if block_dim is None else block_dim
    bd = check_int("block_dim", bd, 1, 1024)
    if device.is_cpu:
        return _FusedChoice("cpu", frames_per_block or fpb_default, 1)
    if kernel == "auto":
        # Measured on an H100 (bench/results/cuda-h100-2026-12-15-fused.json, paper scale): the fused
        # kernel is no faster than the multi-launch ones in batch (59.5 ms at best against 61.0 ms for
        # 100k frames, 7.1% against 6.9% of the copy floor) and slower in preview (136 us against 104 us
        # host in / host out), so "auto" keeps the multi-launch kernels on CUDA; kernel="fused" asks.
        return None
    limit = int(device.max_shared_memory_per_block)
    if frames_per_block is not None and bd > FK.MAX_BLOCK_DIM[frames_per_block]:
        raise ValueError(f"block_dim must be at most {FK.MAX_BLOCK_DIM[frames_per_block]} with "
                         f"frames_per_block={frames_per_block} on CUDA, got {bd}")
    caps = [c for c in FK.CAPACITIES if c >= vn]
    tries = [frames_per_block] if frames_per_block is not None else list(range(fpb_default, 0, -1))
    for fpb in tries:
        if caps and FK.tile_bytes(caps[0], fpb) <= limit:
            return _FusedChoice(caps[0], fpb, int(min(bd, FK.MAX_BLOCK_DIM[fpb])))
    if kernel == "fused":
        fpb = tries[-1]
        raise ValueError(f"the fused kernel does not fit: {vn} vertices x {fpb} frames x 12 B of shared memory "
                         f"per block (tiles hold at most {FK.CAPACITIES[-1]} vertices; {device} allows {limit} B "
                         f"per block); use kernel='auto' or 'multi'")
    return None


class WarpRetargetPipeline(_Runner):
    """The whole retarget ``T = T0 + synthesize(M . analyze(S - S0))`` on a Warp device (float32).

    prediction, update : per-level N^j (n_j, V_j) and alpha^j (V_j, n_j) sparse matrices.
    coefficient_maps : (V_n, 3, 3) (or (V_0, 3, 3): base maps only) float maps ``c'_i = M_i c_i`` of
        every coefficient in finest-level vertex order (coarse at [0, V_0), details after).
    source_neutral, target_neutral : (V_n, 3) float.
    details_identity_from : maps of coefficients ``i >= details_identity_from`` are the identity and
        are not applied (``RetargetPlan.identity_from``: V_0 for global details, V_n for local).
        None: V_0 if ``coefficient_maps`` has V_0 rows, else V_n (all maps applied).
    device, cpu_threads, max_chunk_bytes, device_chunk_frames : as :class:`WarpWavelets`.
    kernel : "auto" (default) | "fused" | "multi". "fused": one launch per chunk
        (:mod:`warpwave.kernels.fused`, a block of frames per thread block, held in shared memory on
        CUDA); "multi": the multi-launch kernels (:mod:`warpwave.kernels.lifting`): 2n analysis + 2n
        synthesis - 1 launches for n levels, fewer with lazy lifting. "auto" takes the fused kernel on
        cpu (measured 2x the multi-launch kernels there) and the multi-launch kernels on CUDA (the fused
        one, where a frame block fits the shared memory per block, up to 19,200 vertices for one frame on
        an H100, measured no faster there: see :func:`_choose_fused`); :attr:`fused` says which (None:
        multi-launch).
    frames_per_block, block_dim : the fused kernel's frames per block (1, 2, 3, 4 or 8) and threads
        per block (CUDA); default: 8 frames, one lane on cpu; 3 frames, 256 threads on CUDA. A preview
        frame on CUDA runs in one block of :data:`_PREVIEW_BLOCK_DIM` threads.
    """

    def __init__(self, prediction, update, coefficient_maps, source_neutral, target_neutral, device=None,
                 details_identity_from: int | None = None, *, cpu_threads: int | None = None,
                 max_chunk_bytes: int = DEFAULT_MAX_CHUNK_BYTES, device_chunk_frames: int | None = None,
                 kernel: str = "auto", frames_per_block: int | None = None, block_dim: int | None = None):
        super().__init__(prediction, update, device, cpu_threads, max_chunk_bytes, device_chunk_frames)
        if kernel not in KERNEL_CHOICES:
            raise ValueError(f"kernel must be one of {KERNEL_CHOICES}, got {kernel!r}")
        v0, vn = self.sizes[0], self.num_vertices()
        maps = np.asarray(coefficient_maps, dtype=np.float64)
        if maps.ndim != 3 or maps.shape[1:] != (3, 3) or maps.shape[0] not in (v0, vn):
            raise ValueError(f"coefficient_maps must have shape ({vn}, 3, 3) or ({v0}, 3, 3), got {maps.shape}")
        if not np.all(np.isfinite(maps)):
            raise ValueError("coefficient_maps has non-finite values")
        k = (v0 if maps.shape[0] == v0 else vn) if details_identity_from is None else details_identity_from
        k = check_int("details_identity_from", k, v0, maps.shape[0])
        full = np.broadcast_to(np.eye(3), (vn, 3, 3)).copy()
        full[:k] = maps[:k]
        self.map_details = int(k > v0)
        self.maps = wp.array(full.astype(np.float32), dtype=wp.mat33, device=self.device)
        s0 = np.asarray(source_neutral, dtype=np.float64)
        t0 = np.asarray(target_neutral, dtype=np.float64)
        self.source_neutral = _vec3_table(s0, vn, "source_neutral", self.device)
        self.target_neutral = _vec3_table(t0, vn, "target_neutral", self.device)
        # Residual of the target neutral at the finest level, r = T0_new - N T0_old, in float64, so the
        # last prediction can gather absolute positions (T0 + E) and stay exact in real arithmetic.
        top = self.sizes[-2]
        resid = np.zeros((vn, 3))
        resid[top:] = t0[top:] - self.prediction[-1] @ t0[:top]
        self.target_residual = wp.array(resid.astype(np.float32), dtype=wp.vec3, device=self.device)
        self._preview = {}
        self.fused = _choose_fused(self.device, vn, kernel, frames_per_block, block_dim)
        self._fused_tables = None
        if self.fused is not None:
            self._fused_tables = _fused_tables(self.prediction, self.update, self.sizes, self.maps, self.map_details,
                                               self.source_neutral, self.target_neutral, self.device)
            # a preview frame: one frame per block (no idle rows); on CUDA all its work in one block
            self._preview_fused = _FusedChoice(self.fused.capacity, 1, 1 if self.device.is_cpu else _PREVIEW_BLOCK_DIM)
            for fz in (self.fused, self._preview_fused):
                wp.load_module(fz.kernel.module, device=self.device)

    @classmethod
    def from_plan(cls, plan, device=None, **kwargs) -> "WarpRetargetPipeline":
        """From a :class:`warpwave.retarget.RetargetPlan`."""
        return cls(plan.prediction, plan.update, plan.coefficient_maps, plan.source_neutral,
                   plan.target_neutral, device=device, details_identity_from=plan.identity_from, **kwargs)

    def _enqueue(self, src, dst, record, slot: int = 0):
        """Launches of one chunk: source frames ``src`` (c, V_n) -> target frames ``dst`` (c, V_n): one
        fused launch (:attr:`fused`) or the multi-launch sequence. ``slot``: the cpu worker's index."""
        if self.fused is not None:
            self._enqueue_fused(src, dst, record, slot)
        else:
            self._enqueue_multi(src, dst, record)

    def _enqueue_preview(self, src, dst, record):
        """The launches of one preview frame: the fused kernel with one frame per block (on CUDA with
        :data:`_PREVIEW_BLOCK_DIM` threads in its one block: the whole frame's work in one CTA)."""
        if self.fused is not None:
            self._enqueue_fused(src, dst, record, 0, self._preview_fused)
        else:
            self._enqueue(src, dst, record)

    def _enqueue_fused(self, src, dst, record, slot: int = 0, fz: _FusedChoice | None = None):
        """One launch, one block per ``frames_per_block`` frames (:mod:`warpwave.kernels.fused`)."""
        f = src.shape[0]
        if f == 0:
            return
        fz = fz or self.fused
        blocks = -(-f // fz.frames_per_block)
        if self.device.is_cpu:
            cmd = wp.launch(fz.kernel, dim=blocks, inputs=[src, dst, self._fused_tables,
                                                           fz.scratch(self.num_vertices(), self.device), 0],
                            device=self.device, record_cmd=record is not None)
        else:
            cmd = wp.launch_tiled(fz.kernel, dim=[blocks], inputs=[src, dst, self._fused_tables],
                                  block_dim=fz.block_dim, device=self.device, record_cmd=record is not None)
        if record is not None:
            record.append(cmd)

    def _enqueue_multi(self, src, dst, record, slot: int = 0):
        """The multi-launch sequence (:mod:`warpwave.kernels.lifting`); the coefficients live in ``dst``
        in between (the whole transform runs in place in the output)."""
        f = src.shape[0]
        n = self.num_levels
        md, maps, s0, t0 = self.map_details, self.maps, self.source_neutral, self.target_neutral
        for j in range(n - 1, -1, -1):
            lv = self.levels[j]
            first = j == n - 1
            inp, hn = (src, 1) if first else (dst, 0)
            self._launch(K.analysis_predict, f, lv.n_new, [inp, s0, hn, dst, *lv.p, lv.v_old], record)
            if j > 0:
                if first or not lv.lazy:
                    self._launch(K.analysis_update, f, lv.v_old, [inp, s0, hn, dst, *lv.u, lv.v_old], record)
            else:
                self._launch(K.analysis_update_map_synthesis, f, lv.v_old,
                             [inp, s0, hn, dst, *lv.u, lv.v_old, maps, md, t0, int(n == 1)], record)
        for j, lv in enumerate(self.levels):
            last = j == n - 1
            if j > 0 and (last or not lv.lazy):
                self._launch(K.synthesis_update, f, lv.v_old,
                             [dst, dst, dst, *lv.u, lv.v_old, maps, md, t0, int(last)], record)
            self._launch(K.synthesis_predict, f, lv.n_new,
                         [dst, dst, *lv.p, lv.v_old, maps, md, self.target_residual, int(last)], record)

    def retarget(self, source_frames, out=None):
        """Source frames (V_n, 3) / (F, V_n, 3) -> target frames of the same shape, float32, same kind.

        out : for host input (NumPy, or a warp cpu array), the float32 C-contiguous host array of the
            result's shape to write into (NumPy, or a warp cpu array of vec3 / float32; returned). A
            pinned warp cpu array (``wp.empty(..., device="cpu", pinned=True)``, see
            :meth:`pinned_frames`) is written by DMA without staging; so is a pinned float32 input read.
        """
        v = self.num_vertices()
        return self._apply(source_frames, v, v, "source_frames", self._enqueue, out)

    def pinned_frames(self, frames: int) -> wp.array:
        """A new (frames, V_n) vec3 host array in pinned (page-locked) memory when the pipeline runs on
        CUDA (plain host memory on cpu), for :meth:`retarget` input or ``out=``; ``.numpy()`` is its
        (frames, V_n, 3) float32 view."""
        return wp.empty((frames, self.num_vertices()), dtype=wp.vec3, device="cpu", pinned=self.device.is_cuda)

    # -- preview ----------------------------------------------------------------------------------
    def preview(self, frame):
        """One frame with minimal latency: preallocated buffers reused; on CUDA the whole launch
        sequence (and, for host arrays, the copies through pinned memory) is one CUDA graph captured
        on the first call and replayed. Returns a new array of the input's kind; the result equals
        ``retarget(frame)``. Host (NumPy) frames wait for the result; device frames do not."""
        v = self.num_vertices()
        kind = _kind(frame)
        if kind != "numpy":
            if kind == "dlpack":
                frame = wp.from_dlpack(frame)
            shape = tuple(frame.shape)
            if kind in ("warp", "dlpack") and frame.dtype in (wp.vec3, wp.vec3d):
                shape = shape + (3,)
            if shape != (v, 3):
                raise ValueError(f"frame must have shape ({v}, 3), got {shape}")
            if self.device.is_cpu:
                return self.retarget(frame)
            return self._preview_device(frame)
        x = _real_array(frame, "frame")
        _, single = _frames_shape(x.shape, v, "frame")
        if not single:
            raise ValueError(f"frame must have shape ({v}, 3), got {x.shape}")
        p = self._preview_host()
        np.copyto(p["h_in"], x, casting="unsafe")
        if self.device.is_cpu:
            for cmd in p["cmds"]:
                cmd.launch()
        else:
            wp.capture_launch(p["graph"])
            wp.synchronize_stream(wp.get_stream(self.device))
        return p["h_out"].copy()

    def _preview_host(self) -> dict:
        p = self._preview.get("host")
        if p is not None:
            return p
        v = self.num_vertices()
        pinned = self.device.is_cuda
        h_in = wp.zeros((1, v), dtype=wp.vec3, device="cpu", pinned=pinned)
        h_out = wp.zeros((1, v), dtype=wp.vec3, device="cpu", pinned=pinned)
        p = {"h_in_wp": h_in, "h_out_wp": h_out, "h_in": h_in.numpy()[0], "h_out": h_out.numpy()[0]}
        if self.device.is_cpu:
            p["cmds"] = []
            self._enqueue_preview(h_in, h_out, p["cmds"])
        else:
            d_in = wp.zeros((1, v), dtype=wp.vec3, device=self.device)
            d_out = wp.zeros((1, v), dtype=wp.vec3, device=self.device)
            with wp.ScopedDevice(self.device), wp.ScopedCapture(device=self.device) as cap:
                wp.copy(d_in, h_in)
                self._enqueue_preview(d_in, d_out, None)
                wp.copy(h_out, d_out)
            p.update(d_in=d_in, d_out=d_out, graph=cap.graph)
        self._preview["host"] = p
        return p

    def _preview_device(self, frame):
        """Device-resident frame on CUDA: copy into the captured input buffer, replay, copy out."""
        p = self._preview.get("device")
        v = self.num_vertices()
        if p is None:
            d_in = wp.zeros((1, v), dtype=wp.vec3, device=self.device)
            d_out = wp.zeros((1, v), dtype=wp.vec3, device=self.device)
            with wp.ScopedDevice(self.device), wp.ScopedCapture(device=self.device) as cap:
                self._enqueue_preview(d_in, d_out, None)
            p = self._preview["device"] = {"d_in": d_in, "d_out": d_out, "graph": cap.graph}

        def run(src, dst):      # src (1, v), dst (1, v) on the device, one frame
            wp.copy(p["d_in"], src)
            wp.capture_launch(p["graph"])
            wp.copy(dst, p["d_out"])

        return self._apply(frame, v, v, "frame", lambda s, d, *_: run(s, d))
