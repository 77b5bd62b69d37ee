"""The coarse form's side of the bridge (:mod:`warpwave.kernels.coarse`): with global details the retarget
is ``T = T0 + E + B (M - I) R E``; here ``R`` and ``B`` are built from the lifting operators (float64,
exact products of the sparse stages), uploaded once, and the two kernels launched per chunk."""
from __future__ import annotations

import os
import threading

import numpy as np
import scipy.sparse as sp
import warp as wp

from ..kernels import coarse as CK
from .tables import upload_csr

# Where the coarse form may run: it needs global details (maps the identity past the base) and a base
# that a correction block's shared rows hold.
MAX_BASE_VERTICES = CK.CORRECT_CAPACITIES[-1]

# When kernel="auto" takes the coarse form on CUDA where it may run (global details): "unfit", where no
# fused tile holds a frame block (the production scale: measured on an H200, 2026-12-25, 20,000 frames of
# 81,534 vertices in 87.9 ms against 162.8 ms for the multi-launch kernels, tools/probe_coarse.py), "on"
# (everywhere) or "off".
COARSE_AUTO = "unfit"
COARSE_AUTO_CHOICES = ("off", "unfit", "on")


def coarse_auto() -> str:
    """When ``kernel="auto"`` runs the coarse form on CUDA with global details: :data:`COARSE_AUTO`, or the
    environment variable ``WARPWAVE_COARSE_AUTO`` (one of :data:`COARSE_AUTO_CHOICES`), so that one card
    can run the suite with each."""
    value = os.environ.get("WARPWAVE_COARSE_AUTO", COARSE_AUTO)
    if value not in COARSE_AUTO_CHOICES:
        raise ValueError(f"WARPWAVE_COARSE_AUTO must be one of {COARSE_AUTO_CHOICES}, got {value!r}")
    return value


def auto_takes_coarse(is_cuda: bool, map_details: bool, v0: int, fused_fits: bool, mode: str | None = None) -> bool:
    """Whether ``kernel="auto"`` runs the coarse form: on CUDA, global details, a base of at most
    :data:`MAX_BASE_VERTICES`, and ``mode`` (default :func:`coarse_auto`) "on", or "unfit" where no fused
    tile fits (``fused_fits`` False)."""
    if not is_cuda or map_details or v0 > MAX_BASE_VERTICES:
        return False
    mode = coarse_auto() if mode is None else mode
    return mode == "on" or (mode == "unfit" and not fused_fits)


def coarse_operators(prediction, update, sizes) -> tuple[np.ndarray, sp.csr_matrix]:
    """(R (V_0, V_n) float64 dense, B (V_n, V_0) float64 CSR) of the lifting operators N^j (n_j, V_j)
    and alpha^j (V_j, n_j) (``update`` None or a level's empty matrix: lazy), so that for any E (V_n, 3)
    ``analyze(E)[:V_0] = R E`` and ``synthesize`` of base coefficients ``c`` with zero details is ``B c``.

    R is built from the left: the analysis is ``A = U_0 P_0 U_1 P_1 .. U_{n-1} P_{n-1}`` (level j's
    prediction ``P_j`` then its update ``U_j``, finest level first), so ``R = [I 0] A`` is V_0 dense rows
    multiplied by one sparse stage at a time, coarsest first (V_0 x nnz work; the rows reach the columns of
    level j + 1 at stage j). B is the predictions alone applied to the base identity (zero details:
    every update adds zero)."""
    n = len(prediction)
    v0, vn = sizes[0], sizes[-1]
    R = np.zeros((v0, vn))
    R[:, :v0] = np.eye(v0)
    for j in range(n):
        vj, vj1 = sizes[j], sizes[j + 1]
        if update is not None and update[j] is not None and update[j].nnz:
            R[:, vj:vj1] += (sp.csr_matrix(update[j]).T @ R[:, :vj].T).T       # R U_j: odd += top U
        R[:, :vj] -= (sp.csr_matrix(prediction[j]).T @ R[:, vj:vj1].T).T       # R P_j: top -= odd P
    B = sp.identity(sizes[0], format="csr", dtype=np.float64)
    for j in range(n):
        B = sp.vstack([B, sp.csr_matrix(prediction[j]) @ B], format="csr")
    B.eliminate_zeros()
    B.sort_indices()
    return R, B


def slice_unions(B: sp.csr_matrix, rows: int = CK.SLICE, group: int = 4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``B`` (V, V_0) by slices of ``rows`` rows, each a dense block over the union of its rows' columns::

        slice s (rows r0 .. r0 + 31), union U_s = [u_0 < u_1 < ...]:
            entries off[s] .. off[s + 1]:  u[e] = u_i,  uw[32 e + r] = B[r0 + r, u_i]  (0 if not stored)

    Each slice's entries are padded to a multiple of ``group`` (the kernel's loads in flight) with its
    last column and zero weights (exact zeros added). Returns ``off`` (slices + 1,) int32, ``u``
    (entries,) int32, ``uw`` (rows x entries,) float32; rows past the last are zeros."""
    B = sp.csr_matrix(B)
    n = B.shape[0]
    off, us, ws = [0], [], []
    for r0 in range(0, n, rows):
        blk = B[r0:r0 + rows]
        cols = np.unique(blk.indices).astype(np.int64)
        if len(cols) == 0:
            cols = np.zeros(1, np.int64)
        dense = np.zeros((rows, len(cols)), np.float32)
        coo = blk.tocoo()
        dense[coo.row, np.searchsorted(cols, coo.col)] = coo.data
        pad = -len(cols) % group
        cols = np.concatenate([cols, np.full(pad, cols[-1])])
        dense = np.concatenate([dense, np.zeros((rows, pad), np.float32)], axis=1)
        us.append(cols)
        ws.append(dense.T.ravel())                      # entry-major: the warp's 32 weights of one entry together
        off.append(off[-1] + len(cols))
    if not us:                                          # no rows: one-element arrays, never read
        return np.zeros(1, np.int32), np.zeros(1, np.int32), np.zeros(rows, np.float32)
    return np.asarray(off, np.int32), np.concatenate(us).astype(np.int32), np.concatenate(ws).astype(np.float32)


def coarse_tables(prediction, update, sizes, base_maps: np.ndarray, s0: wp.array, t0: wp.array, device,
                  tiled: bool | None = None) -> "CK.CoarseTables":
    """A :class:`~warpwave.kernels.coarse.CoarseTables`: ``base_maps`` (V_0, 3, 3) float64 the base
    coefficients' maps ``M_i``; ``s0``, ``t0`` the neutrals on ``device``. ``tiled``: the tables of the
    tiled kernels only (True: B's slice unions), of the plain ones only (False: B in CSR), or both (None);
    the other form's fields are one-element stand-ins that no launch reads."""
    v0, vn = sizes[0], sizes[-1]
    R, B = coarse_operators(prediction, update, sizes)
    width = -(-v0 // CK.PROJECT_ROWS) * CK.PROJECT_ROWS
    rt = np.zeros((vn, width), np.float32)
    rt[:, :v0] = R.T
    t = CK.CoarseTables()
    t.rt = wp.array(rt, dtype=wp.float32, device=device)
    t.dmaps = wp.array((np.asarray(base_maps, np.float64) - np.eye(3)).astype(np.float32), dtype=wp.mat33,
                       device=device)
    unused = sp.csr_matrix((1, 1))
    t.b_ptr, t.b_idx, t.b_w = upload_csr(unused if tiled else B, device)
    off, u, uw = slice_unions(unused if tiled is False else B, CK.SLICE)
    t.b_off = wp.array(off, dtype=wp.int32, device=device)
    t.b_u = wp.array(u, dtype=wp.int32, device=device)
    t.b_uw = wp.array(uw, dtype=wp.float32, device=device)
    t.s0, t.t0 = s0, t0
    return t


# Fine vertices per split of the projection (CoarseForm.launch_shape): one split at paper scale (5,214
# vertices), ten at production (81,534), where 2,000 frames make only 32 blocks of 64 frames for an H200's
# 132 SMs. The first forms chose splits per batch (two SMs' worth of blocks; on an H200, 16-vertex
# chunks: 2,000 production frames in 6.95 ms with 9 splits, 20,000 in 59.5 ms with 1); per mesh, a
# frame's bits do not depend on its batch.
SPLIT_VERTICES = 8192


class CoarseForm:
    """The coarse form a pipeline runs: its tables, ``tiled`` (the tiled kernels: the CUDA default) and a
    scratch (frames, V_0) vec3 array of the projections per calling thread, grown as chunks need."""

    def __init__(self, tables: "CK.CoarseTables", v0: int, device, tiled: bool | None = None,
                 chunk: int = CK.PROJECT_CHUNK):
        if v0 > MAX_BASE_VERTICES:
            raise ValueError(f"the coarse form holds at most {MAX_BASE_VERTICES} base vertices, got {v0}")
        self.tables, self.v0, self.device, self.chunk = tables, v0, device, chunk
        self.tiled = device.is_cuda if tiled is None else bool(tiled)
        self._scratch = {}
        self._lock = threading.Lock()
        if self.tiled:
            self.project = CK.project_kernel(chunk)
            self.correct = CK.correct_kernel(v0)
        else:
            self.project, self.correct = CK.project_plain, CK.correct_plain
        for k in {self.project.module, self.correct.module}:    # compiled now, not inside a graph capture
            wp.load_module(k, device=device)

    def scratch(self, rows: int) -> wp.array:
        """The calling thread's (rows, V_0) vec3 scratch (the projections), made or grown on first need."""
        key = threading.get_ident()
        with self._lock:
            a = self._scratch.get(key)
            if a is None or a.shape[0] < rows:
                a = self._scratch[key] = wp.empty((rows, self.v0), dtype=wp.vec3, device=self.device)
        return a[:rows]

    def launch_shape(self, frames: int, vn: int) -> tuple[int, int]:
        """(splits, parts) of the tiled kernels for ``frames`` frames of ``vn`` vertices. ``splits``: the
        projection's fine vertices in consecutive ranges of about :data:`SPLIT_VERTICES`, each summed by
        its own blocks, so that a small batch of a large mesh still fills the device; it depends on the
        mesh alone, so a frame's sums run in the same order in any batch (a frame retargets to the same
        bits alone or with others). ``parts``: the correction's slices between blocks of the same frames
        where its frame blocks alone would leave SMs idle (no effect on the values)."""
        chunks = -(-vn // self.chunk)
        splits = max(1, min(chunks, -(-vn // SPLIT_VERTICES)))
        sms = max(1, int(getattr(self.device, "sm_count", 0) or 1))
        blocks = -(-frames // CK.CORRECT_FRAMES)
        parts = max(1, min(-(-vn // CK.SLICE) // 8, -(-4 * sms // blocks)))
        return splits, parts

    def launch_project(self, src: wp.array, c: wp.array, splits: int, record: bool = False, kernel=None):
        """The projection of frames ``src`` (F, V_n) into ``c``: tiled, (splits x F, V_0) unmapped partial
        sums; plain (``splits`` 1), (F, V_0) mapped. ``kernel``: another tiled projection (a probe's chunk
        size). Returns the recorded launch where ``record``."""
        f = src.shape[0]
        if not self.tiled:
            return wp.launch(self.project, dim=(f, self.v0), inputs=[src, self.tables, c], device=self.device,
                             record_cmd=record)
        dim = [-(-f // CK.PROJECT_FRAMES), -(-self.v0 // CK.PROJECT_ROWS), splits]
        return wp.launch_tiled(kernel or self.project, dim=dim, inputs=[src, self.tables, c, splits],
                               block_dim=CK.PROJECT_THREADS, device=self.device, record_cmd=record)

    def launch_correct(self, src: wp.array, c: wp.array, dst: wp.array, splits: int, parts: int,
                       record: bool = False):
        """The correction ``dst = T0 + (src - S0) + B C`` from the projection ``c``."""
        f, vn = src.shape
        if not self.tiled:
            return wp.launch(self.correct, dim=(f, vn), inputs=[src, c, self.tables, dst], device=self.device,
                             record_cmd=record)
        return wp.launch_tiled(self.correct, dim=[-(-f // CK.CORRECT_FRAMES), parts],
                               inputs=[src, c, self.tables, dst, splits, parts], block_dim=CK.CORRECT_THREADS,
                               device=self.device, record_cmd=record)

    def enqueue(self, src: wp.array, dst: wp.array, record: list | None = None):
        """The two launches on frames ``src`` (F, V_n) -> ``dst`` (F, V_n) (may be ``src``)."""
        f, vn = src.shape
        if f == 0:
            return
        rec = record is not None
        splits, parts = self.launch_shape(f, vn) if self.tiled else (1, 1)
        c = self.scratch(splits * f)
        cmds = [self.launch_project(src, c, splits, rec), self.launch_correct(src, c, dst, splits, parts, rec)]
        if rec:
            record.extend(cmds)
