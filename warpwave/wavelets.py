"""Lounsbery subdivision wavelets by lifting: filters A, B, P, Q and multi-level analysis / synthesis.

Reference (SciPy sparse, float64) implementation of docs/design.md §3 and the paper's eq. (1), (2).

Notation, level ``j`` (0..n-1) of a :class:`~warpwave.hierarchy.Hierarchy` ``h``::

    V_j = h.num_vertices(j)        coarse vertices ("old"), indices 0..V_j-1 at every finer level
    n_j = h.num_new(j)             vertices appended by refinement j -> j+1 ("new"), V_{j+1} = V_j + n_j
    N^j   (n_j, V_j)               Butterfly prediction of the new vertices from the old ones
    alpha^j (V_j, n_j)             lifting update (zero for the lazy wavelet)

    analysis   d = new - N old              (wavelet coefficients v^j = B^j V^{j+1})
               old' = old + alpha d         (coarse positions     V^j = A^j V^{j+1})
    synthesis  old = old' - alpha d,  new = N old + d        (V^{j+1} = P^j V^j + Q^j v^j)

    P^j = [I; N]             (V_{j+1}, V_j)        Q^j = [-alpha; I - N alpha]   (V_{j+1}, n_j)
    A^j = [I - alpha N, alpha]  (V_j, V_{j+1})     B^j = [-N, I]                 (n_j, V_{j+1})

so ``[A; B] [P Q] = I`` exactly (paper eq. 1). The level-j wavelet of new vertex m is
``psi_m = phi^{j+1}_{V_j+m} - sum_i alpha^j[i, m] phi^j_i`` where ``phi^j = phi^{j+1} P^j`` are the
scaling functions (Butterfly limit functions).

Lounsbery update (``lifting="lounsbery"``). ``alpha^j[:, m]`` is supported on the k-disk ``D_m`` of
new vertex m in the level-j mesh (0-disk: its two parents; k-disk: the (k-1)-disk plus all level-j
neighbours of its vertices) and makes ``psi_m`` orthogonal to every ``phi^j_l``, ``l in D_m``::

    G^j[D_m, D_m] alpha^j[D_m, m] = (G^{j+1} P^j)[V_j + m, D_m]

with ``G^j`` the Gram matrix of the level-j scaling functions. The inner product is Lounsbery's
"standard" one: every base triangle has area 1, so every level-L triangle has area 4**-L and the
filters depend on connectivity only (identical for source and target faces). Gram matrices follow
from the refinement relation ``G^j = P^jT G^{j+1} P^j``, started from the piecewise-linear mass
matrix at level ``n + extra_levels``, i.e. the Butterfly limit functions are approximated by their
piecewise-linear interpolant after ``extra_levels`` more subdivisions (:data:`DEFAULT_EXTRA_LEVELS`,
see there for the measured effect of one more level).

Solving the local systems. A principal block of a Gram matrix of linearly independent functions is
symmetric positive definite, so in exact arithmetic a plain solve suffices. The blocks are solved in
batches grouped by disk size, by LU. A block whose smallest eigenvalue is below ``RCOND`` times its
largest (numerically singular) gets the pseudo-inverse with those eigenvalues dropped instead, i.e.
the minimum-norm least-squares solution, and orthogonality then holds in the least-squares sense
only. No block needed that so far: interior and boundary blocks have condition numbers of 10-25 on
the test meshes, the remeshed ICT face (disks 0-3) and a 52k-vertex face-sized mesh.
:meth:`WaveletTransform.solve_report` tells how many blocks were truncated and the worst condition
number seen.
"""
from __future__ import annotations

import weakref

import numpy as np
import scipy.sparse as sp

from .butterfly import butterfly_matrix, prediction_matrix
from .checks import check_int
from .hierarchy import Hierarchy
from .mesh import validate_vertices

__all__ = ["WaveletTransform", "DEFAULT_EXTRA_LEVELS", "EXTRA_LEVEL_TOLERANCE", "RCOND", "clear_cache"]

#: Extra subdivision levels below the finest at which the piecewise-linear mass matrix starts the Gram
#: recursion. The PL interpolant of the Butterfly limit functions converges to them as the start level
#: goes down; measured with the modified Butterfly on open test meshes (max-abs change of alpha over
#: max-abs alpha, all levels, 1-disk; the largest changes are at boundary vertices, interior ones are
#: ~10x smaller): 1 -> 2 extra levels 8.5e-2 .. 1.2e-1, 2 -> 3: 2.1e-2 .. 3.5e-2, 3 -> 4: 5.3e-3, i.e.
#: about 4x less per level (Frobenius-relative changes are half the max ones). Cost grows 4x per level:
#: for a 3-level mesh of 52k vertices, 2 extra levels means refining to 840k vertices; all filters
#: then take about 4.4 s of CPU (0.3 s at 2.6k vertices, 3.3 s for the ICT crop refined once to 37k;
#: ``python -m bench.compression --timing``), and 3 extra levels would take ~4x that. About a third of
#: it is the connectivity of the deepest level, built only for its faces. Two is the default.
DEFAULT_EXTRA_LEVELS = 2

#: Bound asserted by the tests on the max-abs change of alpha (relative to max-abs alpha) when going
#: from DEFAULT_EXTRA_LEVELS to one more extra level.
EXTRA_LEVEL_TOLERANCE = 5e-2


#: Relative eigenvalue cutoff of the pseudo-inverse used for the local Gram blocks.
RCOND = 1e-12

_LIFTINGS = ("lounsbery", "lazy")
_BACKENDS = ("scipy", "warp")

# Per-hierarchy cache of expensive operators, dropped with the hierarchy:
# h -> {"gram": {extra: [G^0..G^n]}, "alpha": {(disk, extra): ([alpha^j], report)}}. The prediction
# blocks N^j live in warpwave.butterfly's cache (already CSR float64, sorted, read-only).
_CACHE: "weakref.WeakKeyDictionary[Hierarchy, dict]" = weakref.WeakKeyDictionary()


def clear_cache() -> None:
    """Forget every cached Gram and update matrix (all hierarchies)."""
    _CACHE.clear()


def _entry(h: Hierarchy) -> dict:
    d = _CACHE.get(h)
    if d is None:
        d = {"gram": {}, "alpha": {}}
        _CACHE[h] = d
    return d


# ----------------------------------------------------------------------------------------------------
# sparse helpers


def _csr64(M) -> sp.csr_matrix:
    """M as CSR float64 with sorted indices (the Butterfly module's cached, read-only matrices are used
    as they are when they already qualify, else copied)."""
    M = sp.csr_matrix(M)
    if M.dtype != np.float64 or not M.has_sorted_indices:
        M = M.astype(np.float64, copy=True)
        M.sort_indices()
    return M


def _freeze(M: sp.csr_matrix) -> sp.csr_matrix:
    """Make a cached matrix read-only: it is shared by every transform (and the Warp table builder)."""
    for arr in (M.data, M.indices, M.indptr):
        arr.flags.writeable = False
    return M


def _mass_matrix(topo, area: float) -> sp.csr_matrix:
    """Piecewise-linear mass matrix of a mesh whose triangles all have area ``area``: (V, V) CSR float64.

    Per triangle the hat-function integrals are area/6 on the diagonal and area/12 off it, so entry
    (a, b) of an edge is area/12 times the number of faces on the edge (1 on the boundary, else 2) and
    the diagonal is area/6 times the number of faces at the vertex (assembled from the edge list,
    about half the entries of a per-face assembly).
    """
    e = topo.edges.astype(np.int64)
    nv = topo.num_vertices
    on_edge = (topo.edge_faces >= 0).sum(axis=1) * (area / 12.0)
    at_vertex = np.bincount(topo.faces.ravel(), minlength=nv) * (area / 6.0)
    r = np.concatenate([e[:, 0], e[:, 1], np.arange(nv)])
    c = np.concatenate([e[:, 1], e[:, 0], np.arange(nv)])
    M = sp.csr_matrix((np.concatenate([on_edge, on_edge, at_vertex]), (r, c)), shape=(nv, nv))
    M.sum_duplicates()
    return M


class _Lookup:
    """Elementwise lookup ``M[rows, cols]`` in a CSR matrix (0 where M has no entry), vectorised.

    Uses that the (row, col) keys of a CSR matrix with sorted indices are globally sorted, so one
    searchsorted answers any number of queries; the keys are built once per matrix.
    """

    def __init__(self, M: sp.csr_matrix):
        M = _csr64(M)
        self._ncol = np.int64(M.shape[1])
        self._keys = np.repeat(np.arange(M.shape[0], dtype=np.int64), np.diff(M.indptr)) * self._ncol \
            + M.indices
        self._data = M.data

    def __call__(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        q = (rows.astype(np.int64) * self._ncol + cols.astype(np.int64)).ravel()
        out = np.zeros(q.size)
        if self._keys.size:
            pos = np.minimum(np.searchsorted(self._keys, q), self._keys.size - 1)
            hit = self._keys[pos] == q
            out[hit] = self._data[pos[hit]]
        return out.reshape(rows.shape)


# ----------------------------------------------------------------------------------------------------
# Gram matrices and the Lounsbery update


def _gram_matrices(h: Hierarchy, extra_levels: int) -> list[sp.csr_matrix]:
    """Gram matrices ``[G^0, ..., G^n]`` of the scaling functions, (V_j, V_j) CSR float64.

    Levels n..n+extra_levels only need the finest faces: they are built as a hierarchy over
    ``h.faces(n)`` (whose level i is level n+i of the deeper hierarchy, same vertex numbering), so the
    coarse levels are not rebuilt. The Butterfly stencils depend on each level's connectivity only.
    """
    cache = _entry(h)["gram"]
    if extra_levels in cache:
        return cache[extra_levels]
    n = h.levels
    finest = n + extra_levels
    if extra_levels > 0:
        sub = Hierarchy.from_base(h.faces(n), extra_levels)
        G = _mass_matrix(sub.topology(extra_levels), 4.0 ** -finest)
        for i in range(extra_levels - 1, -1, -1):
            P = _csr64(butterfly_matrix(sub, i))
            G = (P.T @ (G @ P)).tocsr()
    else:
        G = _mass_matrix(h.topology(n), 4.0 ** -n)
    grams = [None] * (n + 1)
    grams[n] = G
    for j in range(n - 1, -1, -1):
        P = _csr64(butterfly_matrix(h, j))
        grams[j] = (P.T @ (grams[j + 1] @ P)).tocsr()
    for G in grams:
        G.sort_indices()
        _freeze(G)
    cache[extra_levels] = grams
    return grams


def _adjacency(h: Hierarchy, j: int) -> sp.csr_matrix:
    """(V_j, V_j) boolean-valued CSR: level-j edges plus the identity."""
    e = h.topology(j).edges.astype(np.int64)
    nv = h.num_vertices(j)
    r = np.concatenate([e[:, 0], e[:, 1], np.arange(nv)])
    c = np.concatenate([e[:, 1], e[:, 0], np.arange(nv)])
    return sp.csr_matrix((np.ones(r.size), (r, c)), shape=(nv, nv))


def _disks(h: Hierarchy, j: int, disk: int) -> sp.csr_matrix:
    """(n_j, V_j) CSR pattern (sorted indices) of the k-disk of each level-j new vertex."""
    par = h.parents(j).astype(np.int64)
    nn = par.shape[0]
    D = sp.csr_matrix((np.ones(2 * nn), (np.repeat(np.arange(nn), 2), par.ravel())),
                      shape=(nn, h.num_vertices(j)))
    if disk > 0:
        adj = _adjacency(h, j)
        for _ in range(disk):
            D = D @ adj
            D.data[:] = 1.0
    D = D.tocsr()
    D.sort_indices()
    return D


def _solve_blocks(Gblk: np.ndarray, rhs: np.ndarray) -> tuple[np.ndarray, int, float]:
    """Batched symmetric solves ``Gblk[k] x[k] = rhs[k]``; Gblk (k, s, s), rhs (k, s).

    Returns (x (k, s), number of numerically singular blocks, largest condition number among the
    others). Blocks whose smallest eigenvalue is above ``RCOND`` times the largest are solved by LU;
    the rest get the pseudo-inverse (eigenvalues below the cutoff dropped), i.e. the minimum-norm
    least-squares solution.
    """
    Gblk = 0.5 * (Gblk + np.swapaxes(Gblk, 1, 2))    # exact symmetry for the eigenvalue routines
    x = np.zeros(rhs.shape)
    if not rhs.size:
        return x, 0, 1.0
    w = np.linalg.eigvalsh(Gblk)                     # ascending
    wmax = np.abs(w).max(axis=1)
    good = w[:, 0] > RCOND * wmax
    if good.any():
        x[good] = np.linalg.solve(Gblk[good], rhs[good][..., None])[..., 0]
    bad = np.flatnonzero(~good)
    if bad.size:
        wb, U = np.linalg.eigh(Gblk[bad])
        keep = wb > RCOND * np.abs(wb).max(axis=1, keepdims=True)
        inv = np.where(keep, 1.0 / np.where(keep, wb, 1.0), 0.0)
        x[bad] = np.einsum("kij,kj->ki", U, inv * np.einsum("kji,kj->ki", U, rhs[bad]))
    cond = float((wmax[good] / w[good, 0]).max()) if good.any() else 1.0
    return x, int(bad.size), cond


def _lounsbery_update(h: Hierarchy, j: int, disk: int, grams: list) -> tuple[sp.csr_matrix, int, float]:
    """alpha^j (V_j, n_j) CSR from the k-disk orthogonality conditions (module docstring)."""
    D = _disks(h, j, disk)
    Vj, nn = h.num_vertices(j), h.num_new(j)
    P = _csr64(butterfly_matrix(h, j))
    R = _Lookup(grams[j + 1][Vj:] @ P)               # (n_j, V_j): <phi^{j+1}_{new m}, phi^j_l>
    G = _Lookup(grams[j])
    sizes = np.diff(D.indptr)
    rows_out, cols_out, vals_out = [], [], []
    truncated, cond = 0, 1.0
    for s in np.unique(sizes):
        ms = np.flatnonzero(sizes == s)
        idx = D.indices[D.indptr[ms][:, None] + np.arange(s)]      # (k, s) disk vertices
        blk = idx.shape + (s,)
        Gblk = G(np.broadcast_to(idx[:, :, None], blk), np.broadcast_to(idx[:, None, :], blk))  # (k, s, s)
        rhs = R(np.broadcast_to(ms[:, None], idx.shape), idx)
        x, t, c = _solve_blocks(Gblk, rhs)
        truncated += t
        cond = max(cond, c)
        rows_out.append(idx.ravel())
        cols_out.append(np.repeat(ms, s))
        vals_out.append(x.ravel())
    alpha = sp.csr_matrix((np.concatenate(vals_out), (np.concatenate(rows_out), np.concatenate(cols_out))),
                          shape=(Vj, nn))
    alpha.sort_indices()
    return _freeze(alpha), truncated, cond


# ----------------------------------------------------------------------------------------------------


class WaveletTransform:
    """Multi-level subdivision-wavelet transform of positions on a semi-regular mesh (paper eq. 1, 2).

    Parameters
    ----------
    h : Hierarchy
        Connectivity, levels 0..n (n >= 1).
    lifting : "lounsbery" (default) or "lazy" (alpha = 0: plain Butterfly prediction residuals).
    disk : int >= 0
        Radius k of the k-disk over which each wavelet is made orthogonal to the coarse scaling
        functions (0: the two parents only). Default 1.
    extra_levels : int >= 0
        Levels below the finest at which the piecewise-linear mass matrix starts the Gram recursion
        (default :data:`DEFAULT_EXTRA_LEVELS`).
    backend : "scipy" (reference, float64) or "warp" (float32 Warp kernels,
        :class:`warpwave.warp_backend.WarpWavelets`: NumPy in -> NumPy float32 out, warp arrays and
        torch tensors stay on their device; built on first use, tables uploaded once).
    device : Warp device for backend="warp" ("cpu", "cuda", "cuda:N", None = the GPU when present);
        must be None for "scipy".

    Operators are built on first use and cached per hierarchy (module level, held weakly), so several
    transforms on the same hierarchy share prediction, Gram and update matrices.
    """

    def __init__(self, h: Hierarchy, lifting: str = "lounsbery", disk: int = 1,
                 extra_levels: int = DEFAULT_EXTRA_LEVELS, backend: str = "scipy", device=None):
        if not isinstance(h, Hierarchy):
            raise ValueError(f"h must be a warpwave.Hierarchy, got {type(h).__name__}")
        if lifting not in _LIFTINGS:
            raise ValueError(f"lifting must be one of {_LIFTINGS}, got {lifting!r}")
        if backend not in _BACKENDS:
            raise ValueError(f"backend must be one of {_BACKENDS}, got {backend!r}")
        if backend == "scipy" and device is not None:
            raise ValueError(f"the SciPy backend runs on the host; device must be None, got {device!r}")
        self._warp = None
        self.hierarchy = h
        self.lifting = lifting
        self.disk = check_int("disk", disk, 0)
        self.extra_levels = check_int("extra_levels", extra_levels, 0)
        self.backend = backend
        self.device = device

    def __repr__(self) -> str:
        return (f"WaveletTransform(levels={self.levels}, lifting={self.lifting!r}, disk={self.disk}, "
                f"extra_levels={self.extra_levels}, backend={self.backend!r})")

    @property
    def levels(self) -> int:
        """Number of wavelet levels n (details[0..n-1])."""
        return self.hierarchy.levels

    def _level(self, j) -> int:
        return check_int("level", j, 0, self.levels - 1)

    # -- operators ---------------------------------------------------------------------------------

    def prediction(self, j: int) -> sp.csr_matrix:
        """N^j, (n_j, V_j) CSR float64 with sorted indices: Butterfly weights of each new vertex (row m
        predicts vertex V_j + m). Cached and read-only (shared with :mod:`warpwave.butterfly`)."""
        return prediction_matrix(self.hierarchy, self._level(j))

    def gram(self, j: int) -> sp.csr_matrix:
        """G^j, (V_j, V_j) CSR float64: Gram matrix of the level-j scaling functions (j = 0..n) in the
        standard inner product (base triangles of area 1), as approximated with ``extra_levels``."""
        j = check_int("level", j, 0, self.levels)
        return _gram_matrices(self.hierarchy, self.extra_levels)[j]

    def _updates(self) -> tuple[list, dict]:
        h = self.hierarchy
        key = (self.disk, self.extra_levels)
        cache = _entry(h)["alpha"]
        if key not in cache:
            grams = _gram_matrices(h, self.extra_levels)
            alphas, truncated, cond = [], 0, 1.0
            for j in range(self.levels):
                a, t, c = _lounsbery_update(h, j, self.disk, grams)
                alphas.append(a)
                truncated += t
                cond = max(cond, c)
            cache[key] = (alphas, {"truncated_blocks": truncated, "max_condition": cond})
        return cache[key]

    def update(self, j: int) -> sp.csr_matrix:
        """alpha^j, (V_j, n_j) CSR float64 with sorted indices; column m holds the update weights of
        new vertex m on its k-disk (an all-zero matrix for lifting="lazy"). Cached and read-only."""
        j = self._level(j)
        if self.lifting == "lazy":
            h = self.hierarchy
            cache = _entry(h)["alpha"]
            if ("lazy", j) not in cache:
                cache[("lazy", j)] = _freeze(sp.csr_matrix((h.num_vertices(j), h.num_new(j)), dtype=np.float64))
            return cache[("lazy", j)]
        return self._updates()[0][j]

    def solve_report(self) -> dict:
        """{"truncated_blocks": int, "max_condition": float} of the local Gram solves (Lounsbery)."""
        if self.lifting == "lazy":
            return {"truncated_blocks": 0, "max_condition": 1.0}
        return dict(self._updates()[1])

    def filters(self, j: int):
        """(A, B, P, Q) of level j as CSR float64 (paper eq. 1):

        A (V_j, V_{j+1}) = [I - alpha N, alpha],   B (n_j, V_{j+1}) = [-N, I],
        P (V_{j+1}, V_j) = [I; N],                 Q (V_{j+1}, n_j) = [-alpha; I - N alpha].
        """
        N = self.prediction(j)
        al = self.update(j)
        Iv = sp.identity(N.shape[1], format="csr")
        In = sp.identity(N.shape[0], format="csr")
        A = sp.hstack([Iv - al @ N, al], format="csr")
        B = sp.hstack([-N, In], format="csr")
        P = sp.vstack([Iv, N], format="csr")
        Q = sp.vstack([-al, In - N @ al], format="csr")
        return A, B, P, Q

    # -- transform ---------------------------------------------------------------------------------

    def analyze(self, X):
        """Decompose positions into base positions and wavelet coefficients (paper eq. 2, inverted).

        X : (V_n, 3) or a batch (F, V_n, 3), float (float32 is upcast to float64).
        Returns ``(coarse, details)``: coarse (V_0, 3) / (F, V_0, 3) float64; details a list of n
        arrays, ``details[j]`` (n_j, 3) / (F, n_j, 3) float64, row m belonging to vertex V_j + m.
        """
        if self.backend == "warp":
            return self._warp_runner().analyze(X)
        h = self.hierarchy
        X = validate_vertices(X, h.num_vertices(self.levels), name="X")
        batch = X.ndim == 3
        C = self.analyze_columns(_to_columns(X))
        bounds = [h.num_vertices(j) for j in range(self.levels + 1)]
        return (_from_columns(C[:bounds[0]], batch),
                [_from_columns(C[bounds[j]:bounds[j + 1]], batch) for j in range(self.levels)])

    def analyze_columns(self, Y: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """:meth:`analyze` in column layout, without checks: Y (V_n, 3F) float64, frame f in columns
        3f..3f+2 -> coefficients (V_n, 3F) in vertex order (rows :V_0 coarse, rows V_j:V_{j+1} the
        details of level j). ``out`` (may be Y itself, for in place) receives the result; otherwise Y
        is not modified. This is the layout of the sparse products: callers that chain transforms (the
        retargeter) switch layouts once per batch instead of once per call."""
        C = self._column_output(Y, out, "analyze")
        h = self.hierarchy
        for j in range(self.levels - 1, -1, -1):
            Vj, Vj1 = h.num_vertices(j), h.num_vertices(j + 1)
            C[Vj:Vj1] -= self.prediction(j) @ C[:Vj]
            if self.lifting != "lazy":
                C[:Vj] += self.update(j) @ C[Vj:Vj1]
        return C

    def _column_output(self, src: np.ndarray, out: np.ndarray | None, what: str) -> np.ndarray:
        """The array the column-layout transform works in: ``out`` holding ``src``, or a float64 copy."""
        if self.backend == "warp":
            raise ValueError(f"{what}_columns is the SciPy path; use {what}() with backend='warp'")
        if out is None:
            return np.array(src, dtype=np.float64, order="C")
        if out is not src:
            out[...] = src
        return out

    def synthesize(self, coarse, details):
        """Inverse of :meth:`analyze`: (coarse (V_0, 3) / (F, V_0, 3), details as returned) -> X
        (V_n, 3) / (F, V_n, 3) float64. Every array must be single or every array batched, with one F."""
        if self.backend == "warp":
            return self._warp_runner().synthesize(coarse, details)
        h = self.hierarchy
        coarse = validate_vertices(coarse, h.num_vertices(0), name="coarse")
        if not isinstance(details, (list, tuple)) or len(details) != self.levels:
            got = len(details) if isinstance(details, (list, tuple)) else type(details).__name__
            raise ValueError(f"details must be a list of {self.levels} arrays (one per level), got {got}")
        batch = coarse.ndim == 3
        parts = [_to_columns(coarse)]
        for j in range(self.levels):
            d = validate_vertices(details[j], h.num_new(j), name=f"details[{j}]")
            if (d.ndim == 3) != batch or (batch and d.shape[0] != coarse.shape[0]):
                raise ValueError(f"details[{j}] has shape {d.shape} but coarse has shape {coarse.shape}: "
                                 f"all arrays must be single (V, 3) or batched with the same F")
            parts.append(_to_columns(d))
        Y = np.concatenate(parts, axis=0)
        self.synthesize_columns(Y, out=Y)
        return _from_columns(Y, batch)

    def synthesize_columns(self, C: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """:meth:`synthesize` in column layout, without checks: coefficients (V_n, 3F) float64 in
        vertex order (as :meth:`analyze_columns` returns them) -> positions (V_n, 3F). ``out`` (may be
        C itself, for in place) receives the result; otherwise C is not modified."""
        out = self._column_output(C, out, "synthesize")
        h = self.hierarchy
        for j in range(self.levels):
            Vj, Vj1 = h.num_vertices(j), h.num_vertices(j + 1)
            if self.lifting != "lazy":
                out[:Vj] -= self.update(j) @ out[Vj:Vj1]
            out[Vj:Vj1] += self.prediction(j) @ out[:Vj]
        return out


    def _warp_runner(self):
        """The Warp kernels for this transform's operators (built once per transform)."""
        if self._warp is None:
            from .warp_backend import WarpWavelets
            self._warp = WarpWavelets([self.prediction(j) for j in range(self.levels)],
                                      None if self.lifting == "lazy" else
                                      [self.update(j) for j in range(self.levels)], device=self.device)
        return self._warp


def _to_columns(X: np.ndarray) -> np.ndarray:
    """(V, 3) -> (V, 3); (F, V, 3) -> (V, 3F), frame f in columns 3f..3f+2 (frames as extra columns)."""
    if X.ndim == 2:
        return X
    return np.ascontiguousarray(X.transpose(1, 0, 2).reshape(X.shape[1], -1))


def _from_columns(Y: np.ndarray, batch: bool) -> np.ndarray:
    if not batch:
        return np.ascontiguousarray(Y)
    return np.ascontiguousarray(Y.reshape(Y.shape[0], -1, 3).transpose(1, 0, 2))
