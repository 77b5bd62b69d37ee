"""Modified Butterfly prediction (Zorin, Schroeder & Sweldens 1996): stencils, ``N^j`` and ``P^j = [I; N^j]``.

Refinement ``j -> j + 1`` keeps the ``V = num_vertices(j)`` old vertices and appends one new vertex per
level-``j`` edge: new vertex ``m`` (global index ``V + m``) lies on edge ``m = (a, b)`` of
``h.topology(j)``. Its position is a fixed linear combination (a *stencil*) of level-``j`` positions;
the stencils are the rows of ``N^j`` (num_new(j) x V) and ``P^j = [I; N^j]`` (docs/design.md §2).
Every stencil's weights sum to 1 (affine invariance) and no stencil uses a reflected or substituted
point. Linear precision (a linear function sampled on the mesh is predicted exactly at the edge
midpoints): R1, R4 and R5 have it on a regular lattice, R2 on Zorin's characteristic configuration
(ring at equal angles), R3 along straight, evenly spaced borders (at a corner of a loop it rounds).
So a planar mesh stays planar, always.

Rules, by edge ``e = (a, b)``; ``c`` / ``d`` are the vertices opposite ``e`` in its two faces, ``k`` is
the valence (number of neighbours, from the topology) of an end, ``ring`` its counter-clockwise
one-ring (:mod:`warpwave.mesh`).

R1 regular (``Rule.REGULAR``): both ends interior with valence 6. The 8-point butterfly::

          w1-------c-------w2            a, b   1/2
           \\     / \\     /             c, d   1/8
            \\   /   \\   /              w1..w4 -1/16
             \\ /     \\ /
              a-------b                  w1 is across edge (a, c), w2 across (b, c),
             / \\     / \\                 w3 across (a, d),       w4 across (b, d).
            /   \\   /   \\
           /     \\ /     \\
          w3-------d-------w4

   Read from the rings: ``c, w1 = ring_a[p + 1], ring_a[p + 2]`` and ``d, w3 = ring_a[p - 1],
   ring_a[p - 2]`` where ``ring_a[p] = b``; ``w2, w4 = ring_b[q - 2], ring_b[q + 2]`` where
   ``ring_b[q] = a``. All eight exist because both ends are interior.

R2 extraordinary (``Rule.EXTRAORDINARY``): both ends interior, at least one of valence ``k != 6``.
   The one-sided stencil of an end ``v`` of valence ``k`` is ``v`` with weight ``3/4`` (computed as
   ``1 - sum(s)`` so the row sums to 1 in floating point) plus ``s_i`` on ``ring_v[(p + i) mod k]``,
   ``i = 0..k-1``, counted from the edge's other end ``ring_v[p]``:
   ``k >= 5: s_i = (1/4 + cos(2 pi i/k) + 1/2 cos(4 pi i/k)) / k``; ``k = 4: 3/8, 0, -1/8, 0``;
   ``k = 3: 5/12, -1/12, -1/12`` (:func:`zorin_weights`). One end extraordinary: its stencil; both
   extraordinary: the mean of the two.

R3 boundary (``Rule.BOUNDARY``): ``e`` is a boundary edge. The 4-point curve rule
   ``-1/16 a' + 9/16 a + 9/16 b - 1/16 b'`` where ``a'`` / ``b'`` are the neighbours of ``a`` / ``b``
   along the same boundary loop (``ring[0]`` / ``ring[-1]``, the one that is not the other end). It
   uses boundary vertices only, so a boundary loop refines as a curve, independent of the interior.
   On a loop of length 3 ``a' = b'`` and the weights add up (``9/16, 9/16, -1/8``).

R4 near boundary (``Rule.NEAR_BOUNDARY``): ``e`` is interior, exactly one end (say ``b``) is on the
   boundary. The butterfly of ``e`` reaches across the boundary (the wing across a boundary edge at
   ``b`` does not exist), but the interior end ``a`` has a complete one-ring, so ``e`` uses the
   one-sided stencil of ``a`` (R2 weights for ``k = valence(a)``, *including* ``k = 6``, where they are
   ``3/4; 7/24, 1/12, -1/12, -1/24, -1/12, 1/12``). On a regular lattice this stencil reproduces
   every quadratic polynomial (the regular 8-point rule reproduces cubics), where the reflected-wing
   substitute used elsewhere reproduces only linear functions; it reads only real vertices.

R5 chord (``Rule.CHORD``): ``e`` is interior but both ends lie on the boundary (a diagonal across a
   corner triangle, a strip). No end has a complete ring; the rule is the midpoint ``1/2 a + 1/2 b``
   (linear precision, no quadratic precision). On the ICT face crop there are none at any level.

R6 fallback (``Rule.MIDPOINT``): an interior edge with an interior end of valence < 3 (only possible
   on degenerate closed meshes, e.g. two triangles glued back to back) whose one-sided stencil is
   undefined: that end contributes the midpoint ``1/2 a + 1/2 b`` instead.

What others do (read, not copied). OpenMesh ``ModifiedButterFlyT``: a boundary end counts as regular;
an interior edge with a boundary end uses the 8-point rule and replaces each missing wing by the
reflection ``a1 + b0 - a0`` (affine, linear precision only). VTK ``vtkButterflySubdivisionFilter``:
puts the other face's opposite vertex in place of a missing wing (affine, not even linear-precise).
vcglib ``MidPointButterfly``: applies the 8-point rule at the border too, where the walk across a
border edge stays in the same face, so a vertex of the edge's own face stands in for the wing. R4
needs neither reflected nor substituted points. Measured on an open icosphere cap refined 5 times,
the largest angle between neighbouring face normals keeps shrinking with R4 (15.2, 11.1, 8.2, 6.3,
4.8 degrees at levels 1..5), while the reflected-wing rule stalls (16.7, 11.0, 7.8, 7.1, 6.9).

Only base vertices (index < num_vertices(0)) can be extraordinary at any level, but the rules read the
valence from the topology of each level, never from that assumption.
"""
from __future__ import annotations

import enum
import weakref
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .checks import check_int
from .hierarchy import Hierarchy
from .mesh import MeshTopology, validate_vertices

__all__ = ["Rule", "Stencils", "zorin_weights", "topology_stencils", "butterfly_stencils",
           "prediction_matrix", "butterfly_matrix", "subdivide"]


class Rule(enum.IntEnum):
    """Which rule (see the module docstring) predicted a new vertex."""
    REGULAR = 0
    EXTRAORDINARY = 1
    BOUNDARY = 2
    NEAR_BOUNDARY = 3
    CHORD = 4
    MIDPOINT = 5


@dataclass(frozen=True)
class Stencils:
    """Prediction stencils of one level as a CSR-like table (the rows of ``N^j``).

    New vertex ``m`` (global index ``num_old + m``) is
    ``sum(weight[t] * x[index[t]] for t in range(ptr[m], ptr[m + 1]))``.

    Attributes
    ----------
    ptr : (num_new + 1,) int64, row offsets.
    index : (nnz,) int32, level-``j`` vertex indices, ascending and unique within a row.
    weight : (nnz,) float64, each row sums to 1.
    rule : (num_new,) int8, the :class:`Rule` used for each new vertex.
    num_old : int, ``num_vertices(j)``.
    """

    ptr: np.ndarray
    index: np.ndarray
    weight: np.ndarray
    rule: np.ndarray
    num_old: int

    @property
    def num_new(self) -> int:
        return int(self.ptr.shape[0] - 1)


def zorin_weights(k: int) -> np.ndarray:
    """Ring weights ``s_0..s_{k-1}`` of the one-sided stencil of a vertex of valence ``k >= 3``.

    ``s_0`` belongs to the edge's other end; the centre weight is ``1 - sum(s)`` (= 3/4).
    Returns (k,) float64.
    """
    k = int(k)
    if k < 3:
        raise ValueError(f"one-sided Butterfly weights need valence >= 3, got {k}")
    return _ring_weights(np.full(k, k), np.arange(k))


def _ring_weights(k: np.ndarray, i: np.ndarray) -> np.ndarray:
    """Zorin's ``s_i`` for arrays of valences ``k >= 3`` and ring offsets ``0 <= i < k`` (float64)."""
    k = k.astype(np.float64)
    t = 2.0 * np.pi * i / k
    s = (0.25 + np.cos(t) + 0.5 * np.cos(2.0 * t)) / k
    s = np.where(k == 4, np.array([3 / 8, 0.0, -1 / 8, 0.0])[np.minimum(i, 3)], s)
    s = np.where(k == 3, np.array([5 / 12, -1 / 12, -1 / 12])[np.minimum(i, 2)], s)
    return s


class _Rings:
    """Vectorised lookups in the one-rings of one level."""

    def __init__(self, topo: MeshTopology):
        self.topo = topo
        self.ptr = topo.ring_ptr.astype(np.int64)
        self.ring = topo.ring.astype(np.int64)
        self.val = topo.valence.astype(np.int64)
        nv = topo.num_vertices
        owner = np.repeat(np.arange(nv, dtype=np.int64), self.val)
        self._keys = owner * nv + self.ring
        self._order = np.argsort(self._keys, kind="stable")
        self._sorted = self._keys[self._order]

    def position(self, v: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Local position ``p`` with ``ring_v[p] = w`` for neighbour pairs (v[i], w[i]) (int64)."""
        q = v * self.topo.num_vertices + w
        t = self._order[np.searchsorted(self._sorted, q)]
        return t - self.ptr[v]

    def at(self, v: np.ndarray, p: np.ndarray) -> np.ndarray:
        """``ring_v[p mod k_v]`` (int64)."""
        return self.ring[self.ptr[v] + np.mod(p, self.val[v])]


def _regular_terms(r: _Rings, rows, a, b):
    """R1: 8 (row, col, weight) triples per edge."""
    p = r.position(a, b)
    q = r.position(b, a)
    cols = np.stack([a, b, r.at(a, p + 1), r.at(a, p - 1),
                     r.at(a, p + 2), r.at(a, p - 2), r.at(b, q - 2), r.at(b, q + 2)], axis=1)
    w = np.array([0.5, 0.5, 0.125, 0.125, -0.0625, -0.0625, -0.0625, -0.0625])
    return np.repeat(rows, 8), cols.ravel(), np.tile(w, rows.size)


def _one_sided_terms(r: _Rings, rows, ctr, oth, fac):
    """R2/R4: the one-sided stencil of each interior end ``ctr`` (valence >= 3) of edge (ctr, oth),
    scaled by ``fac``; (row, col, weight) triples."""
    k = r.val[ctr]
    p0 = r.position(ctr, oth)
    n = ctr.size
    start = np.zeros(n, dtype=np.int64)
    np.cumsum(k[:-1], out=start[1:])
    end_of = np.repeat(np.arange(n), k)
    i = np.arange(int(k.sum()), dtype=np.int64) - start[end_of]
    s = _ring_weights(k[end_of], i)
    ring_cols = r.ring[r.ptr[ctr][end_of] + np.mod(p0[end_of] + i, k[end_of])]
    centre = 1.0 - np.bincount(end_of, weights=s, minlength=n)
    rr = np.concatenate([rows[end_of], rows])
    cc = np.concatenate([ring_cols, ctr])
    ww = np.concatenate([s * fac[end_of], centre * fac])
    return rr, cc, ww


def _midpoint_terms(rows, a, b, fac):
    return np.concatenate([rows, rows]), np.concatenate([a, b]), np.concatenate([0.5 * fac, 0.5 * fac])


def _boundary_terms(r: _Rings, rows, a, b):
    """R3: the 4-point rule along the boundary loop through edge (a, b)."""
    def outer(v, w):
        first = r.ring[r.ptr[v]]
        last = r.ring[r.ptr[v + 1] - 1]
        return np.where(first == w, last, first)

    cols = np.stack([outer(a, b), a, b, outer(b, a)], axis=1)
    w = np.array([-1 / 16, 9 / 16, 9 / 16, -1 / 16])
    return np.repeat(rows, 4), cols.ravel(), np.tile(w, rows.size)


def topology_stencils(topo: MeshTopology) -> Stencils:
    """Stencils for refining one mesh (any :class:`~warpwave.mesh.MeshTopology`): row ``m`` predicts the
    vertex on edge ``topo.edges[m]``. Uncached; :func:`butterfly_stencils` caches it per hierarchy level."""
    r = _Rings(topo)
    nv, ne = topo.num_vertices, topo.num_edges
    a = topo.edges[:, 0].astype(np.int64)
    b = topo.edges[:, 1].astype(np.int64)
    eid = np.arange(ne, dtype=np.int64)
    ia, ib = ~topo.vertex_boundary[a], ~topo.vertex_boundary[b]
    inner = ~topo.edge_boundary
    rule = np.empty(ne, dtype=np.int8)
    parts = []

    bnd = topo.edge_boundary
    rule[bnd] = Rule.BOUNDARY
    parts.append(_boundary_terms(r, eid[bnd], a[bnd], b[bnd]))

    both = inner & ia & ib
    reg = both & (r.val[a] == 6) & (r.val[b] == 6)
    rule[reg] = Rule.REGULAR
    parts.append(_regular_terms(r, eid[reg], a[reg], b[reg]))

    # Ends that contribute a one-sided stencil: extraordinary ends of interior edges (R2) and the
    # interior end of edges with one boundary end (R4).
    xa = both & ~reg & (r.val[a] != 6)
    xb = both & ~reg & (r.val[b] != 6)
    na = inner & ia & ~ib
    nb = inner & ~ia & ib
    rule[both & ~reg] = Rule.EXTRAORDINARY
    rule[na | nb] = Rule.NEAR_BOUNDARY
    use_a, use_b = xa | na, xb | nb
    count = use_a.astype(np.float64) + use_b
    ctr = np.concatenate([a[use_a], b[use_b]])
    oth = np.concatenate([b[use_a], a[use_b]])
    rows = np.concatenate([eid[use_a], eid[use_b]])
    fac = 1.0 / count[rows]
    ok = r.val[ctr] >= 3
    parts.append(_one_sided_terms(r, rows[ok], ctr[ok], oth[ok], fac[ok]))
    # R6: an interior end of valence < 3 has no one-sided stencil; it contributes the midpoint.
    bad = ~ok
    if bad.any():
        rule[rows[bad]] = Rule.MIDPOINT
        parts.append(_midpoint_terms(rows[bad], ctr[bad], oth[bad], fac[bad]))

    chord = inner & ~ia & ~ib
    rule[chord] = Rule.CHORD
    parts.append(_midpoint_terms(eid[chord], a[chord], b[chord], np.ones(int(chord.sum()))))

    rr = np.concatenate([p[0] for p in parts])
    cc = np.concatenate([p[1] for p in parts])
    ww = np.concatenate([p[2] for p in parts])
    n = sp.csr_matrix((ww, (rr, cc)), shape=(ne, nv))   # sums repeated (row, col) pairs
    n.sum_duplicates()
    n.eliminate_zeros()                                   # e.g. the zeros of the valence-4 rule
    n.sort_indices()
    return Stencils(ptr=n.indptr.astype(np.int64), index=n.indices.astype(np.int32),
                    weight=n.data.astype(np.float64), rule=rule, num_old=nv)


def _freeze_stencils(s: Stencils) -> Stencils:
    for arr in (s.ptr, s.index, s.weight, s.rule):
        arr.flags.writeable = False
    return s


# Per hierarchy: {("S" | "N" | "P", j): object}. Weak keys so that a dropped Hierarchy frees its operators.
_CACHE: "weakref.WeakKeyDictionary[Hierarchy, dict]" = weakref.WeakKeyDictionary()


def _cached(h: Hierarchy, key, make):
    store = _CACHE.setdefault(h, {})
    if key not in store:
        store[key] = make()
    return store[key]


def _check_hierarchy(h) -> None:
    if not isinstance(h, Hierarchy):
        raise TypeError(f"expected a warpwave.Hierarchy, got {type(h).__name__}")


def _freeze(m: sp.csr_matrix) -> sp.csr_matrix:
    # Cached matrices are shared by every caller (wavelets, kernels): make accidental in-place edits fail.
    for arr in (m.data, m.indices, m.indptr):
        arr.flags.writeable = False
    return m


def butterfly_stencils(h: Hierarchy, j: int) -> Stencils:
    """Stencils of refinement ``j -> j + 1`` (j = 0..levels-1) as a :class:`Stencils` table, cached per
    ``(h, j)`` (its arrays are read-only). Row ``m`` predicts vertex ``h.num_vertices(j) + m`` on edge
    ``h.parents(j)[m]``."""
    _check_hierarchy(h)
    h.num_new(j)                                          # validates j
    return _cached(h, ("S", int(j)), lambda: _freeze_stencils(topology_stencils(h.topology(j))))


def prediction_matrix(h: Hierarchy, j: int) -> sp.csr_matrix:
    """``N^j``: SciPy CSR float64 of shape (num_new(j), num_vertices(j)); cached, read-only."""
    def make():
        s = butterfly_stencils(h, j)
        return _freeze(sp.csr_matrix((s.weight.copy(), s.index.copy(), s.ptr.copy()),
                                     shape=(s.num_new, s.num_old)))
    _check_hierarchy(h)
    h.num_new(j)
    return _cached(h, ("N", int(j)), make)


def butterfly_matrix(h: Hierarchy, j: int) -> sp.csr_matrix:
    """``P^j = [I; N^j]``: SciPy CSR float64 of shape (num_vertices(j+1), num_vertices(j)); the top
    block is the identity (old vertices are interpolated exactly). Cached per ``(h, j)``, read-only."""
    def make():
        s = butterfly_stencils(h, j)
        v = s.num_old
        ptr = np.concatenate([np.arange(v, dtype=np.int64), s.ptr + v])
        idx = np.concatenate([np.arange(v, dtype=np.int32), s.index])
        val = np.concatenate([np.ones(v), s.weight])
        return _freeze(sp.csr_matrix((val, idx, ptr), shape=(v + s.num_new, v)))
    _check_hierarchy(h)
    h.num_new(j)
    return _cached(h, ("P", int(j)), make)


def subdivide(h: Hierarchy, base_vertices, level: int | None = None, *, backend: str = "scipy",
              device=None) -> np.ndarray:
    """Subdivide base positions to level ``level`` (default: the finest, ``h.levels``).

    base_vertices : (V0, 3) or a batch (F, V0, 3) of real numbers, V0 = ``h.num_vertices(0)``.
    Returns float64 of shape (V_level, 3) or (F, V_level, 3); rows ``0..V0-1`` equal the input.
    All frames go through each sparse matrix at once (as a (V, F*3) block).

    backend : ``"scipy"`` (the float64 reference) or ``"warp"`` (float32 Warp kernels,
        :class:`warpwave.warp_backend.WarpSubdivision`, cached per hierarchy, level and device; NumPy in
        -> NumPy float32 out, warp arrays and torch tensors stay on their device).
    device : for ``"warp"``: "cpu", "cuda", "cuda:N" or None (the GPU when present); must be None
        for the SciPy backend.
    ``level=0`` runs no kernels on either backend: it returns the checked input as NumPy float64.
    Raises ValueError for a wrong shape or vertex count, a non-real dtype (both with the expected
    and actual shape) or a NaN/infinity (naming frame and vertex).
    """
    _check_hierarchy(h)
    if backend not in ("scipy", "warp"):
        raise ValueError(f"backend must be 'scipy' or 'warp', got {backend!r}")
    if backend == "scipy" and device is not None:
        raise ValueError(f"the SciPy backend runs on the host; device must be None, got {device!r}")
    level = h.levels if level is None else level
    level = check_int("level", level, 0, h.levels)
    if backend == "warp" and level > 0:
        from .warp_backend import WarpSubdivision, resolve_device
        dev = resolve_device(device)
        runner = _cached(h, ("warp", int(level), str(dev)),
                         lambda: WarpSubdivision([prediction_matrix(h, j) for j in range(level)], device=dev))
        return runner.subdivide(base_vertices)
    v0 = h.num_vertices(0)
    arr = np.asarray(base_vertices)
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"base_vertices must be a real array of shape ({v0}, 3) or (F, {v0}, 3); "
                         f"got dtype {arr.dtype} with shape {arr.shape}")
    x = validate_vertices(arr, v0, name="base_vertices", batch=True)
    single = x.ndim == 2
    frames = x[None] if single else x
    nf = frames.shape[0]
    block = np.ascontiguousarray(frames.transpose(1, 0, 2)).reshape(v0, nf * 3)
    for j in range(level):
        block = butterfly_matrix(h, j) @ block
    out = block.reshape(block.shape[0], nf, 3).transpose(1, 0, 2)
    return np.ascontiguousarray(out[0] if single else out)
