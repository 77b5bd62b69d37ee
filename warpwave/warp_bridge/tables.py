"""Host tables (checked float64 CSR operators) and their device form, uploaded once per object.

Device form (:mod:`warpwave.kernels.lifting`): one :class:`~warpwave.kernels.lifting.Level` struct
per level (prediction and update rows, sliced ELL by default, V_j) and one
:class:`~warpwave.kernels.lifting.RetargetTables` (neutrals, coefficient maps, target residual; the
plain transform gets one-element stand-ins that no launch reads). The fused kernel's tables are in
:mod:`.fused`.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import warp as wp

from ..kernels import lifting as K


def csr(mat, shape: tuple[int, int], name: str) -> sp.csr_matrix:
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


def level_sizes(prediction) -> list[int]:
    """[V_0, ..., V_n] from the shapes of the prediction blocks N^j (n_j, V_j)."""
    if not isinstance(prediction, (list, tuple)) or len(prediction) == 0:
        raise ValueError("prediction must be a non-empty list of (n_j, V_j) matrices, one per level")
    sizes = [int(prediction[0].shape[1])]
    for j, N in enumerate(prediction):
        if len(N.shape) != 2 or N.shape[1] != sizes[-1]:
            raise ValueError(f"prediction[{j}] must have shape (n_{j}, {sizes[-1]}), got {tuple(N.shape)}")
        sizes.append(sizes[-1] + int(N.shape[0]))
    return sizes


def operators(prediction, update) -> tuple[list[int], list[sp.csr_matrix], list[sp.csr_matrix]]:
    """(sizes [V_0..V_n], canonical N^j (n_j, V_j), canonical alpha^j (V_j, n_j)) from the caller's
    lists; ``update`` None: all lazy. ValueError naming the first bad block."""
    sizes = level_sizes(prediction)
    n = len(sizes) - 1
    if update is None:
        update = [None] * n
    if not isinstance(update, (list, tuple)) or len(update) != n:
        got = len(update) if isinstance(update, (list, tuple)) else type(update).__name__
        raise ValueError(f"update must be a list of {n} matrices (one per level), got {got}")
    pred = [csr(N, (sizes[j + 1] - sizes[j], sizes[j]), f"prediction[{j}]") for j, N in enumerate(prediction)]
    upd = [csr(a, (sizes[j], sizes[j + 1] - sizes[j]), f"update[{j}]") for j, a in enumerate(update)]
    return sizes, pred, upd


def upload_csr(m: sp.csr_matrix, device) -> tuple:
    """(indptr int32, indices int32, weights float32) on ``device``; empty index arrays padded to one
    element so that every array has storage."""
    idx = m.indices.astype(np.int32) if m.nnz else np.zeros(1, np.int32)
    w = m.data.astype(np.float32) if m.nnz else np.zeros(1, np.float32)
    return (wp.array(m.indptr.astype(np.int32), dtype=wp.int32, device=device),
            wp.array(idx, dtype=wp.int32, device=device),
            wp.array(w, dtype=wp.float32, device=device))


def sliced_ell(mats: list[sp.csr_matrix], col_offsets, slice_rows: int = 32) -> tuple[np.ndarray, ...]:
    """The CSR matrices ``mats`` (one per level) in sliced ELL: each level's rows in slices of
    ``slice_rows``; slice ``s`` holds ``width_s`` (its longest row) entries per row, entry ``e`` of its
    row ``r`` at ``off[s] + e * slice_rows + r``, so the rows of one warp read entry ``e`` from one line.
    A row shorter than its slice is padded with its last index and weight 0 (an exact zero added to a
    value the row reads anyway; an empty row pads with index 0)::

        slice s, rows r0..r0+31 ->  off[s]: [row r0 e0, row r0+1 e0, ..., row r0+31 e0,
                                             row r0 e1, ...                          ] (width_s x 32)

    Returns ``lvl`` (levels,) int32 (level j's first slice), ``off`` (slices + 1,) int32, ``idx`` int32
    column indices plus ``col_offsets[j]`` (global vertices), ``w`` float32."""
    lvl, offs, idx, w = [], [0], [], []
    for m, c0 in zip(mats, col_offsets):
        lvl.append(len(offs) - 1)
        n = m.shape[0]
        lens = np.diff(m.indptr)
        for r0 in range(0, n, slice_rows):
            rows = np.arange(r0, min(r0 + slice_rows, n))
            width = int(lens[rows].max())
            e = np.arange(width)[:, None]                               # (width, 1)
            real = e < lens[rows][None, :]                             # (width, rows)
            src = m.indptr[rows][None, :] + np.minimum(e, np.maximum(lens[rows] - 1, 0)[None, :])
            block_i = np.zeros((width, slice_rows), np.int64)
            block_w = np.zeros((width, slice_rows), np.float64)
            if m.nnz:
                block_i[:, :len(rows)] = np.where(lens[rows][None, :] > 0, m.indices[np.minimum(src, m.nnz - 1)] + c0, 0)
                block_w[:, :len(rows)] = np.where(real, m.data[np.minimum(src, m.nnz - 1)], 0.0)
            idx.append(block_i.ravel())
            w.append(block_w.ravel())
            offs.append(offs[-1] + width * slice_rows)
    cat = lambda parts, dt: np.concatenate(parts).astype(dt) if parts and sum(map(len, parts)) else np.zeros(1, dt)  # noqa: E731
    return (np.asarray(lvl, np.int32), np.asarray(offs, np.int32), cat(idx, np.int32), cat(w, np.float32))


# Rows per slice of the multi-launch kernels' tables (:class:`~warpwave.kernels.lifting.Csr`) per device
# kind. CUDA: 32, a warp's consecutive rows, so that a warp reads one entry of its 32 rows from one
# line. cpu: 0, plain CSR (one thread walks its row; sliced ELL measured 1.4x slower there, 15.7 against
# 11.2 ms for 64 paper-scale frames, bit-identical results). Setting "cuda" to 0 restores the CSR
# tables of before 2026-12-21 (bench/fused.py times both on one card).
ROW_SLICE = {"cpu": 0, "cuda": 32}


def csr_struct(m: sp.csr_matrix, device, slice_rows: int | None = None) -> K.Csr:
    """``m`` as a :class:`~warpwave.kernels.lifting.Csr` struct: sliced ELL of ``slice_rows`` rows
    (default :data:`ROW_SLICE` for the device's kind) or, with 0, plain CSR (:func:`upload_csr`)."""
    if slice_rows is None:
        slice_rows = ROW_SLICE["cpu" if wp.get_device(device).is_cpu else "cuda"]
    slice_rows = int(slice_rows)
    t = K.Csr()
    t.slice = slice_rows
    if slice_rows == 0:
        t.ptr, t.idx, t.w = upload_csr(m, device)
    else:
        _, off, idx, w = sliced_ell([m], [0], slice_rows)
        t.ptr = wp.array(off, dtype=wp.int32, device=device)
        t.idx = wp.array(idx, dtype=wp.int32, device=device)
        t.w = wp.array(w, dtype=wp.float32, device=device)
    return t


class LevelTables:
    """Device tables of one level j: ``table`` (a :class:`~warpwave.kernels.lifting.Level`: prediction
    rows per new vertex, update rows per old vertex, V_j), its ``p`` and ``u`` CSR structs, ``v_old``
    = V_j, ``n_new`` = n_j and ``lazy`` (no update weights)."""

    def __init__(self, N: sp.csr_matrix, alpha: sp.csr_matrix, v_old: int, device):
        self.v_old = v_old
        self.n_new = N.shape[0]
        self.lazy = alpha.nnz == 0
        self.p = csr_struct(N, device)
        self.u = csr_struct(alpha, device)
        self.table = K.Level()
        self.table.p, self.table.u, self.table.v_old = self.p, self.u, int(v_old)


def vec3_table(x, n: int, name: str, device) -> wp.array:
    """(n, 3) finite float positions as an (n,) vec3 float32 array; ValueError naming shape or vertex."""
    x = np.asarray(x, dtype=np.float64)
    if x.shape != (n, 3):
        raise ValueError(f"{name} must have shape ({n}, 3), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} has non-finite values (vertex {int(np.argwhere(~np.isfinite(x))[0, 0])})")
    return wp.array(x.astype(np.float32), dtype=wp.vec3, device=device)


def retarget_tables(device, source_neutral: wp.array | None = None, maps: wp.array | None = None,
                    map_details: int = 0, target_neutral: wp.array | None = None,
                    target_residual: wp.array | None = None) -> K.RetargetTables:
    """A :class:`~warpwave.kernels.lifting.RetargetTables`; arrays left out are one-element zero
    stand-ins (a struct needs every field; the launches that get them have their flags off)."""
    no_vec3 = wp.zeros(1, dtype=wp.vec3, device=device)
    t = K.RetargetTables()
    t.source_neutral = no_vec3 if source_neutral is None else source_neutral
    t.maps = wp.zeros(1, dtype=wp.mat33, device=device) if maps is None else maps
    t.map_details = int(map_details)
    t.target_neutral = no_vec3 if target_neutral is None else target_neutral
    t.target_residual = no_vec3 if target_residual is None else target_residual
    return t
