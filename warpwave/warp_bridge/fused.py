"""The fused retarget kernel's side of the bridge (:mod:`warpwave.kernels.fused`): its tables (all
levels in one :class:`~warpwave.kernels.fused.FusedTables` struct), the choice between it and the
multi-launch kernels, and its launch."""
from __future__ import annotations

import os
import threading

import numpy as np
import scipy.sparse as sp
import warp as wp

from ..checks import check_int
from .launch import kernel_inputs
from .tables import GATHERS_IN_FLIGHT, sliced_ell, upload_csr

try:        # the fused kernels need Warp's tile API (tile_scatter_masked, block_dim); older Warp: multi
    from ..kernels import fused as FK
except (AttributeError, TypeError, ImportError):      # pragma: no cover - depends on the Warp version
    FK = None

# The tables the CUDA form reads (the kernel module's list): sliced ELL read by a C++ gather over (index,
# weight) pairs ("packed", the default) or over separate index and weight arrays ("native"), or by Warp's
# ("slice"), or CSR ("csr"); the others kept to time the forms on one card.
# A form with one lane per frame (48721ab) measured slower on an H200 and was removed.
LAYOUTS = FK.LAYOUTS if FK is not None else ("slice", "native", "packed", "csr")


def fused_tables(prediction, update, sizes, maps, map_details: int, s0, t0, device, banks: int = 0
                 ) -> "FK.FusedTables":
    """All levels' tables in one :class:`~warpwave.kernels.fused.FusedTables` (global vertex indices):
    CSR for the cpu form, sliced ELL (:func:`sliced_ell`) for the CUDA form, its entries ordered for
    ``banks`` shared-memory banks (:func:`~.tables.spread_banks`, widths in fours, the kernel's gathers;
    0: CSR order, all the grid preview, which reads global memory, and the cpu form need)."""
    n = len(prediction)
    wide = [sp.csr_matrix((N.data, N.indices, N.indptr), shape=(N.shape[0], sizes[-1])) for N in prediction]
    p_ptr, p_idx, p_w = upload_csr(sp.vstack(wide, format="csr"), device)   # old-vertex columns are global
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
    for name, mats, cols in (("pe", prediction, [0] * n), ("ue", update, sizes[:-1])):
        # widths in fours: the kernels gather four entries at a time (the native gather clamps none)
        arrays = sliced_ell([sp.csr_matrix(m) for m in mats], cols, int(FK.SLICE), banks, GATHERS_IN_FLIGHT)
        for suffix, a in zip(("lvl", "off", "idx", "w"), arrays):
            setattr(t, f"{name}_{suffix}", wp.array(a, dtype=wp.float32 if suffix == "w" else wp.int32, device=device))
        # the same entries as (index, weight bits) pairs, one 64-bit load each (the "packed" form)
        pairs = np.stack([arrays[2].astype(np.int32), arrays[3].astype(np.float32).view(np.int32)], axis=1)
        setattr(t, f"{name}_iw", wp.array(pairs.ravel(), dtype=wp.int32, device=device))
    t.maps, t.map_details, t.s0, t.t0, t.num_levels = maps, int(map_details), s0, t0, n
    return t


KERNEL_CHOICES = ("auto", "fused", "multi", "coarse")
# Block shapes of the fused kernel (frames per block, threads per block, form) per device kind. cpu: one lane
# per block (Warp's CPU tile semantics), eight frames for independent accumulators, CSR rows read by the
# C++ gather ("native", kernels/fused.py _ARRAY_GATHER) or Warp's ("csr"): the same sums in the same
# order, bit for bit; on this project's 2-core VM (paper scale, 2,000 frames, alternating, 2026-12-24)
# 102-126 ms against 143-151 ms, and bench.interleaved times both.
# cuda: 2 frames, 512 threads, the C++ gather over (index, weight bits) pairs ("packed": one 64-bit table
# load per entry) of the sliced-ELL tables ordered for the banks, the fastest measured on an H200 (paper
# scale, F = 100k, alternating in one process: 23.75 / 23.76 ms, 12.7% of the copy floor, against 24.03 /
# 23.91 for two 32-bit loads per entry ("native"), 24.76 / 24.75 for 16-bit indices with coded weights (since
# dropped), 30.2 for Warp's gather ("slice"); 26.4-27.2 ms at 3 x 512 and 3 x 1024; 54.2 ms for the
# multi-launch kernels; bench/results/cuda-h200-2026-12-24-packed-*.json; native was the default from
# bench/results/cuda-h200-2026-12-24-gather-*.json until then).
# Before (2026-12-21, H100): 3 x 512 with Warp's gather, 40.7 ms against 63.2 ms multi-launch.
FUSED_DEFAULTS = {"cpu": (8, 1, "native"), "cuda": (2, 512, "packed")}
# Threads of the one block that runs a preview frame on CUDA.
PREVIEW_BLOCK_DIM = 1024


def cuda_auto() -> str:
    """What ``kernel="auto"`` runs on CUDA where a frame block fits: ``"fused"`` or ``"multi"``.

    ``"fused"`` by measurement: on an H100 the fused kernel with sliced-ELL tables ran 100k paper-scale
    frames in 40.7 ms against 63.2 ms for the multi-launch kernels (10.5% against 6.7% of the copy
    floor), and a preview frame in 115.2 us against 115.3 us host in / host out
    (bench/results/cuda-h100-2026-12-21-sliced.json; with CSR tables it was no faster, 2026-12-15).
    The environment variable ``WARPWAVE_CUDA_AUTO`` (``fused`` | ``multi``) overrides it, so that one
    card can run the suite with either."""
    value = os.environ.get("WARPWAVE_CUDA_AUTO", CUDA_AUTO)
    if value not in ("multi", "fused"):
        raise ValueError(f"WARPWAVE_CUDA_AUTO must be 'multi' or 'fused', got {value!r}")
    return value


CUDA_AUTO = "fused"

# Whether the CUDA fused kernel's tables come ordered for its shared-memory banks
# (:func:`~.tables.spread_banks`). Measured on an H200 (2026-12-24, tools/gpu_banks.sh, paper scale, 100k
# frames, the orders alternating twice): 3 x 512 30.3 against 36.1-36.2 ms, 2 x 512 30.9 against 36.1-36.3,
# 1 x 1024 48.6 against 51.2; Nsight Compute's shared-load bank conflicts 295 M -> 24 M and wavefronts
# 521 M -> 250 M for 10k frames (the model, tables.gather_rounds: 2.4 -> 1.1 rounds per read).
BANK_ORDER = "on"


def bank_order() -> bool:
    """Whether the CUDA fused kernel reads its tables ordered for the banks: :data:`BANK_ORDER`, or the
    environment variable ``WARPWAVE_BANK_ORDER`` (``on`` | ``off``), so that one card can time both."""
    value = os.environ.get("WARPWAVE_BANK_ORDER", BANK_ORDER)
    if value not in ("on", "off"):
        raise ValueError(f"WARPWAVE_BANK_ORDER must be 'on' or 'off', got {value!r}")
    return value == "on"


class FusedChoice:
    """The fused kernel a pipeline runs: tile capacity ("cpu": a scratch row per thread), frames per block, threads
    per block."""

    def __init__(self, capacity, frames_per_block: int, block_dim: int, layout: str = FUSED_DEFAULTS["cuda"][2]):
        self.capacity, self.frames_per_block, self.block_dim = capacity, frames_per_block, block_dim
        if layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
        self.layout = FUSED_DEFAULTS["cpu"][2] if capacity == "cpu" else layout
        self.kernel = FK.retarget_kernel(capacity, frames_per_block, self.layout)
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
        default = self.capacity == "cpu" or self.layout == FUSED_DEFAULTS["cuda"][2]
        layout = "" if default else f", layout={self.layout}"
        return (f"fused(capacity={self.capacity}, frames_per_block={self.frames_per_block}, "
                f"block_dim={self.block_dim}{layout})")


def choose_fused(device, vn: int, kernel: str, frames_per_block, block_dim, layout: str | None = None
                 ) -> FusedChoice | None:
    """The fused kernel where a frame block fits the device's shared memory per block, else None (the
    multi-launch kernels). ``auto``: on cpu always (a scratch row, no size limit); on CUDA the smallest
    tile capacity >= ``vn`` with the most frames per block, up to the default, that fit, where
    :func:`cuda_auto` says ``"fused"``. ``layout``: the CUDA form (:data:`LAYOUTS`; default the
    measured one of :data:`FUSED_DEFAULTS`).
    ``kernel="fused"`` raises ValueError where it does not fit; ``"multi"`` and ``"coarse"`` (the
    pipeline's own form, :mod:`.coarse`) return None."""
    if kernel in ("multi", "coarse"):
        return None
    if FK is None:
        if kernel == "fused":
            raise ValueError(f"the fused kernel needs a newer warp-lang (tile API), got {wp.__version__}")
        return None
    fpb_default, bd_default, layout_default = FUSED_DEFAULTS["cpu" if device.is_cpu else "cuda"]
    layout = layout_default if layout is None else layout
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
    if frames_per_block is not None and frames_per_block not in FK.FRAMES_PER_BLOCK:
        raise ValueError(f"frames_per_block must be one of {FK.FRAMES_PER_BLOCK}, got {frames_per_block!r}")
    bd = bd_default if block_dim is None else block_dim
    bd = check_int("block_dim", bd, 1, 1024)
    if device.is_cpu:
        return FusedChoice("cpu", frames_per_block or fpb_default, 1)
    if kernel == "auto" and cuda_auto() == "multi":
        return None
    limit = int(device.max_shared_memory_per_block)
    if frames_per_block is not None and bd > FK.MAX_BLOCK_DIM[frames_per_block]:
        raise ValueError(f"block_dim must be at most {FK.MAX_BLOCK_DIM[frames_per_block]} with "
                         f"frames_per_block={frames_per_block} on CUDA, got {bd}")
    caps = [c for c in FK.CAPACITIES if c >= vn]
    tries = [frames_per_block] if frames_per_block is not None else list(range(fpb_default, 0, -1))
    for fpb in tries:
        if caps and FK.tile_bytes(caps[0], fpb) <= limit:
            return FusedChoice(caps[0], fpb, int(min(bd, FK.MAX_BLOCK_DIM[fpb])), layout)
    if kernel == "fused":
        fpb = tries[-1]
        raise ValueError(f"the fused kernel does not fit: {vn} vertices x {fpb} frames x 12 B of shared memory "
                         f"per block (tiles hold at most {FK.CAPACITIES[-1]} vertices; {device} allows {limit} B "
                         f"per block); use kernel='auto' or 'multi'")
    return None


def enqueue_fused(fz: FusedChoice, tables, src, dst, device, record: list | None = None):
    """One launch of the fused kernel ``fz`` on frames ``src`` (F, V_n) -> ``dst`` (F, V_n), one block per
    ``frames_per_block`` frames; ``record``: a list that gets the recorded command instead."""
    f = src.shape[0]
    if f == 0:
        return
    blocks = -(-f // fz.frames_per_block)
    if device.is_cpu:
        vn = dst.shape[1]
        cmd = wp.launch(fz.kernel, dim=blocks, inputs=kernel_inputs(fz.kernel, src=src, dst=dst, tb=tables,
                                                                    scratch=fz.scratch(vn, device), slot=0),
                        device=device, record_cmd=record is not None)
    else:
        cmd = wp.launch_tiled(fz.kernel, dim=[blocks], inputs=kernel_inputs(fz.kernel, src=src, dst=dst, tb=tables),
                              block_dim=fz.block_dim, device=device, record_cmd=record is not None)
    if record is not None:
        record.append(cmd)
