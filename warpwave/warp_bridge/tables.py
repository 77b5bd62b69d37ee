"""Host tables (checked float64 CSR operators) and their device form, uploaded once per object.

Device form (:mod:`warpwave.kernels.lifting`): one :class:`~warpwave.kernels.lifting.Level` struct
per level (prediction and update CSR, V_j) and one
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


def csr_struct(m: sp.csr_matrix, device) -> K.Csr:
    """:func:`upload_csr` as a :class:`~warpwave.kernels.lifting.Csr` struct."""
    t = K.Csr()
    t.ptr, t.idx, t.w = upload_csr(m, device)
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
