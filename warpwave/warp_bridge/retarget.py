"""Front end of the retarget: :class:`WarpRetargetPipeline`, ``T = T0 + synthesize(M . analyze(S - S0))``
batched (fused or multi-launch kernels) and a low-latency one-frame preview."""
from __future__ import annotations

import numpy as np
import warp as wp

from ..checks import check_int
from . import schedule
from .arrays import array_kind, frames_shape, host_out, host_view, real_array
from .coarse import CoarseForm, auto_takes_coarse, coarse_tables
from .fused import (KERNEL_CHOICES, PREVIEW_BLOCK_DIM, FusedChoice, bank_order, choose_fused, enqueue_fused,
                    fused_tables)
from .graphs import PreviewGraphs
from .grid import GridPreview
from .register import device_pointer
from .runner import DEFAULT_MAX_CHUNK_BYTES, _Runner
from .tables import bank_period, retarget_tables, vec3_table

# How a preview frame runs per device kind (WarpRetargetPipeline.preview_form): "fused" (one frame per
# block; on CUDA one block), "split" (CUDA: the multi-launch kernels with the update rows over several
# lanes), "grid" (CUDA: every stage in one launch over many blocks, grid barriers between) or "multi".
# Measured in one run each, host in / host out (bench/fused.py, bench/RESULTS.md): H200, paper scale
# grid 54.3 us, split 89.3, multi 108.2; production scale grid 364 us, split 398, multi 436.
PREVIEW_FORM = {"cpu": "fused", "cuda": "grid"}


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
    kernel : "auto" (default) | "fused" | "multi" | "coarse". "fused": one launch per chunk
        (:mod:`warpwave.kernels.fused`, a block of frames per thread block, held in shared memory on
        CUDA); "multi": the multi-launch kernels (:mod:`warpwave.kernels.lifting`): 2n analysis + 2n
        synthesis - 1 launches for n levels, fewer with lazy lifting; "coarse" (global details only: the
        maps past the base the identity): ``T = T0 + E + B (M - I) R E`` in two launches per chunk, a
        dense product onto the base and a sparse correction back (:mod:`warpwave.kernels.coarse`).
        "auto" takes the fused kernel on cpu (measured 2x the multi-launch kernels there) and on CUDA
        where a frame block fits the shared memory per block (up to 19,200 vertices for one frame on an
        H100; measured 1.55x the multi-launch kernels there with sliced-ELL tables,
        :func:`~.fused.cuda_auto`); elsewhere on CUDA the coarse form with global details (measured 1.75-1.9x
        the multi-launch kernels at 81,534 vertices, :func:`~.coarse.coarse_auto`), else the
        multi-launch kernels (see :func:`~.fused.choose_fused`). :attr:`fused` and :attr:`coarse` say
        which (both None: multi-launch).
    frames_per_block, block_dim : the fused kernel's frames per block (1, 2, 3, 4 or 8) and threads
        per block (CUDA); default: 8 frames, one lane on cpu; 3 frames, 512 threads on CUDA. A preview
        frame (:attr:`preview_form`: "grid" by default on CUDA, "fused" on cpu) runs every stage in one
        launch over many blocks (CUDA), the multi-launch kernels (with split update rows on CUDA), or the
        fused kernel (on CUDA one block of :data:`~.fused.PREVIEW_BLOCK_DIM` threads).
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
        self.source_neutral = vec3_table(s0, vn, "source_neutral", self.device)
        self.target_neutral = vec3_table(t0, vn, "target_neutral", self.device)
        # Residual of the target neutral at the finest level, r = T0_new - N T0_old, in float64, so the
        # last prediction can gather absolute positions (T0 + E) and stay exact in real arithmetic.
        top = self.sizes[-2]
        resid = np.zeros((vn, 3))
        resid[top:] = t0[top:] - self.prediction[-1] @ t0[:top]
        self.target_residual = wp.array(resid.astype(np.float32), dtype=wp.vec3, device=self.device)
        self._tables = retarget_tables(self.device, self.source_neutral, self.maps, self.map_details,
                                       self.target_neutral, self.target_residual)
        self._steps = schedule.retarget(self._lazy)
        self.fused = choose_fused(self.device, vn, kernel, frames_per_block, block_dim)
        self.coarse = None
        fits = self.fused is not None
        if kernel == "auto" and auto_takes_coarse(self.device.is_cuda, bool(self.map_details), v0, fits):
            kernel, self.fused = "coarse", None
        if kernel == "coarse":
            if self.map_details:
                raise ValueError("kernel='coarse' needs global details (maps the identity past the "
                                 f"{v0} base coefficients); details_identity_from is {k}")
            tables = coarse_tables(self.prediction, self.update, self.sizes, full[:v0], self.source_neutral,
                                   self.target_neutral, self.device, tiled=self.device.is_cuda)
            self.coarse = CoarseForm(tables, v0, self.device)
        self._fused_tables = None
        self._grid = None
        self._pinned_last = None        # (frame, out, pinned views) of the last pinned preview
        self._frame_shape = (vn, 3)
        if self.fused is not None:
            self._all_level_tables()
            # a preview frame: one frame per block (no idle rows); on CUDA all its work in one block
            self._preview_fused = FusedChoice(self.fused.capacity, 1, 1 if self.device.is_cpu else PREVIEW_BLOCK_DIM)
            for fz in (self.fused, self._preview_fused):
                wp.load_module(fz.kernel.module, device=self.device)
        self.preview_form = PREVIEW_FORM["cpu" if self.device.is_cpu else "cuda"]

    @classmethod
    def from_plan(cls, plan, device=None, **kwargs) -> "WarpRetargetPipeline":
        """From a :class:`warpwave.retarget.RetargetPlan`."""
        return cls(plan.prediction, plan.update, plan.coefficient_maps, plan.source_neutral,
                   plan.target_neutral, device=device, details_identity_from=plan.identity_from, **kwargs)

    def _enqueue(self, src, dst, record, slot: int = 0):
        """Launches of one chunk: source frames ``src`` (c, V_n) -> target frames ``dst`` (c, V_n): the
        coarse form's two (:attr:`coarse`), one fused launch (:attr:`fused`) or the multi-launch sequence.
        ``slot``: the cpu worker's index."""
        if self.coarse is not None:
            self.coarse.enqueue(src, dst, record)
        elif self.fused is not None:
            self._enqueue_fused(src, dst, record, slot)
        else:
            self._enqueue_multi(src, dst, record)

    PREVIEW_FORMS = ("fused", "split", "multi", "grid")

    @property
    def preview_form(self) -> str:
        """How a preview frame runs (:meth:`_enqueue_preview`): "fused", "split" (CUDA), "multi" or "grid" (CUDA);
        default :data:`PREVIEW_FORM` of the device's kind. Setting it drops the captured
        preview graphs, so the next preview runs the new form."""
        return self._preview_form

    @preview_form.setter
    def preview_form(self, form: str):
        if form not in self.PREVIEW_FORMS:
            raise ValueError(f"preview_form must be one of {self.PREVIEW_FORMS}, got {form!r}")
        self._preview_form = form
        grid = form == "grid" and self.device.is_cuda
        self._preview = PreviewGraphs(self.device, self.num_vertices(), self._enqueue_preview, direct_host=grid)
        if grid:
            # made now, not on the first preview: that runs inside a graph capture, where the tables'
            # uploads and the buffers' allocations would be captured into the graph
            self._grid_preview()

    def _enqueue_preview(self, src, dst, record):
        """The launches of one preview frame, by :attr:`preview_form`: ``"fused"``, the fused kernel
        with one frame per block (on CUDA with :data:`~.fused.PREVIEW_BLOCK_DIM` threads in its one
        block: the whole frame's work in one CTA; the multi-launch kernels where it does not fit);
        ``"split"`` (CUDA), the multi-launch kernels with each update row over several lanes
        (:mod:`warpwave.kernels.split`; equal to :meth:`retarget` to float32 rounding, not bit for bit);
        ``"multi"``, the multi-launch kernels; ``"grid"`` (CUDA), every stage in one launch over many
        blocks with a grid barrier between stages (:mod:`warpwave.kernels.preview`; to float32 rounding
        too). On cpu "split" and "grid" run the multi-launch kernels."""
        form = self.preview_form
        if form == "grid" and self.device.is_cuda:
            self._grid_preview().enqueue(src, dst, record)
        elif form == "fused" and self.fused is not None:
            self._enqueue_fused(src, dst, record, 0, self._preview_fused)
        elif form == "split" and self.device.is_cuda:
            self._run_steps(self._steps, src, dst, self._tables, record, split=True)
        else:
            self._enqueue_multi(src, dst, record)

    def _grid_preview(self) -> GridPreview:
        """The grid preview's state (made on first use; the all-level tables too where the batch does
        not run the fused kernel)."""
        if self._grid is None:
            self._grid = GridPreview(self._all_level_tables(), self.sizes, self.device)
        return self._grid

    def _all_level_tables(self):
        """The fused kernel's all-level tables on the device (uploaded on first use), which the fused
        batch, its preview and the grid preview read."""
        if self._fused_tables is None:
            # the CUDA fused kernel gathers from shared memory: entries ordered for its banks where
            # bank_order() says so (a period that divides 32 serves the one-frame preview, period 32, too)
            ordered = self.fused is not None and self.device.is_cuda and bank_order()
            self._fused_tables = self._level_tables(bank_period(self.fused.frames_per_block) if ordered else 0)
        return self._fused_tables

    def _level_tables(self, banks: int):
        """New all-level tables with their entries ordered for ``banks`` banks (0: CSR order); the probes
        time one order against another on one pipeline."""
        return fused_tables(self.prediction, self.update, self.sizes, self.maps, self.map_details,
                            self.source_neutral, self.target_neutral, self.device, banks)

    def _enqueue_fused(self, src, dst, record, slot: int = 0, fz: FusedChoice | None = None):
        """One launch, one block per ``frames_per_block`` frames (:mod:`warpwave.kernels.fused`)."""
        enqueue_fused(fz or self.fused, self._fused_tables, src, dst, self.device, record)

    def _enqueue_multi(self, src, dst, record, slot: int = 0):
        """The multi-launch sequence (:func:`.schedule.retarget`, :mod:`warpwave.kernels.lifting`); the
        coefficients live in ``dst`` in between (the whole transform runs in place in the output)."""
        self._run_steps(self._steps, src, dst, self._tables, record)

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

    @property
    def register_host(self) -> bool:
        """CUDA: page-lock the caller's float32 C-contiguous NumPy arrays in place (:mod:`.register`, once per
        array, until it is freed) instead of copying them through pinned staging buffers: ``retarget``'s
        input and ``out=`` go by DMA, and a ``preview(frame, out=...)`` of two such arrays in the grid form
        runs with no host copy (the kernel reads and writes them over the bus). Default
        ``NumpyCuda.register_host`` (False: it keeps the caller's pages locked, which should be the
        caller's choice). Always False on cpu, where there is nothing to register."""
        return bool(getattr(self._arrays.host, "register_host", False))

    @register_host.setter
    def register_host(self, on: bool):
        if self.device.is_cuda:
            self._arrays.host.register_host = bool(on)

    # -- preview ----------------------------------------------------------------------------------
    def preview(self, frame, out=None):
        """One frame with minimal latency: preallocated buffers reused; on CUDA the launches are a CUDA
        graph captured on the first call and replayed (:mod:`.graphs`): for host frames the copies
        through pinned memory too, or, in the grid form, the kernel reads and writes the pinned memory
        itself. The result equals ``retarget(frame)`` to float32 rounding, and bit for bit where
        ``preview_form`` runs the batch's kernels (the default on cpu: "fused" with the fused batch;
        "grid", the CUDA default, sums its update rows in another order).

        frame : (V_n, 3) NumPy (any real dtype), a warp array ((V_n,) vec3 or (V_n, 3) float32; on the
            host or this device), a torch tensor or another DLPack producer.
        out : None (a new array of the input's kind), or, for a host frame, the host array to write the
            result into and return: a float32 C-contiguous (V_n, 3) NumPy array or warp cpu array (a
            device frame with ``out`` is a ValueError, as for ``retarget``). A pinned host frame with a
            pinned ``out`` (:meth:`pinned_frames` rows) on CUDA runs with no host copy at all (a graph
            per buffer pair, kept for the last few pairs); so does a float32 NumPy frame with a NumPy
            ``out`` where :attr:`register_host` is on and the form is "grid" (both page-locked in
            place on first use; one launch per frame, no graph, so any number of frame buffers).

        Host frames wait for the result; device frames do not."""
        if out is None and type(frame) is np.ndarray and frame.dtype == np.float32 and frame.shape == self._frame_shape:
            return self._preview.run_host(frame)             # the common case, its checks in one line
        last = self._pinned_last
        if last is not None and frame is last[0] and out is last[1]:    # the same pinned pair again
            self._preview.run_pinned(last[2], last[3])
            return out
        v = self.num_vertices()
        kind = array_kind(frame)
        pinned_in = None
        frame_in = frame
        if kind == "warp" and frame.device.is_cpu and out is not None:    # into a host out: its NumPy view
            frame, pinned_in = host_view(frame, v, "frame")
            kind = "numpy"
        if kind != "numpy":
            if kind == "dlpack":
                frame = wp.from_dlpack(frame)
            shape = tuple(frame.shape)
            if kind in ("warp", "dlpack") and frame.dtype in (wp.vec3, wp.vec3d):
                shape = shape + (3,)
            if shape != (v, 3):
                raise ValueError(f"frame must have shape ({v}, 3), got {shape}")
            if self.device.is_cpu:
                return self.retarget(frame, out=out)
            return self._apply(frame, v, v, "frame", self._preview.device_step(), out)
        x = real_array(frame, "frame")
        _, single = frames_shape(x.shape, v, "frame")
        if not single:
            raise ValueError(f"frame must have shape ({v}, 3), got {x.shape}")
        if out is None:
            return self._preview.run_host(x)
        dst, pinned_out = host_out(out, 1, True, v)
        if self.device.is_cuda and pinned_in is not None and pinned_out is not None and x.dtype == np.float32:
            self._preview.run_pinned(pinned_in, pinned_out)
            # a loop passes the same two arrays again: the next call skips their checks and views (they
            # stay valid after a change of preview form: the pinned graphs are keyed by address)
            self._pinned_last = (frame_in, out, pinned_in, pinned_out)
        elif (mapped := self._registered_pair(x, dst[0], pinned_in is None and pinned_out is None)) is not None:
            self._preview.run_direct(*mapped)
        else:
            self._preview.run_host(x, dst[0])
        return out

    def _registered_pair(self, x: np.ndarray, out: np.ndarray, numpy_pair: bool):
        """(frame, result) device addresses of a NumPy frame and out= page-locked and mapped in place
        (:mod:`.register`), where the host adapter's ``register_host`` is on and the preview's kernel reads
        and writes host memory itself (the grid form on CUDA): the preview then makes no host copy.
        None otherwise (the staging copies)."""
        if not (numpy_pair and self._preview.zero_copy_here() and self.register_host
                and x.dtype == np.float32 and x.flags.c_contiguous):
            return None
        px = device_pointer(x, self.device)
        po = None if px is None else device_pointer(out, self.device)
        return None if po is None else (px, po)
