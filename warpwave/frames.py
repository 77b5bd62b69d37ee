"""Vertex normals, principal curvatures (Taubin 1995) and consistent local frames (paper eq. 4, 5).

Conventions
-----------
- Faces are counter-clockwise seen from the front (see :mod:`warpwave.mesh`); normals point to the front.
- Curvature sign: **positive where the surface bends away from its normal**, so a sphere with outward
  normals has ``k1 = k2 = +1/r`` and a cylinder ``+1/r`` across its axis and ``0`` along it. (Taubin's
  paper writes the directional curvature with the opposite sign; we flip it so the common convention holds.)
- ``k1 >= k2``; ``dir1`` is the direction of ``k1``, ``dir2 = normal x dir1`` (so ``(normal, dir1, dir2)``
  is right-handed); both are unit tangent vectors. Their sign is arbitrary (a principal direction is an
  axis); :func:`consistent_frames` fixes sign and order.
- A local frame is a (3, 3) matrix whose columns are ``(N, J, K)``; a displacement with local coordinates
  ``(alpha, beta, gamma)`` is ``frames[i] @ (alpha, beta, gamma)`` (paper eq. 4) and the coordinates are
  ``frames[i].T @ d``.

Everything is float64 NumPy and vectorised over vertices (edges as arrays, ``np.bincount`` sums).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .mesh import validate_faces, validate_vertices

__all__ = ["vertex_normals", "principal_frames", "consistent_frames", "paired_frames",
           "PrincipalFrames", "LocalFrames",
           "UMBILIC_TOL", "FLAT_TOL", "AXIS_TOL", "SPAN_TOL", "TANGENT_TOL", "DEFAULT_MAX_TWIST",
           "REASON_PRINCIPAL", "REASON_DEGENERATE", "REASON_FLAT", "REASON_UMBILIC", "REASON_AMBIGUOUS",
           "REASON_FORCED", "REASON_EDGE_MODE"]

# --- thresholds (all dimensionless, so every decision is invariant to the mesh's scale) ---------------
#: Relative curvature gap ``|k1 - k2| / max(|k1|, |k2|)`` below which a vertex counts as umbilic: its
#: principal axes are too weakly defined for two faces to agree on them. Taubin's uniform-ring formulas
#: see a spurious gap wherever the ring's directions are uneven; measured on geodesic spheres: 0.17
#: (162 vertices), 0.34 (642), 0.39 (2562) -- it does not shrink with refinement; ``method="lsq"``:
#: 0.015. On the ICT face the 5th percentile of the gap is 0.43, so 0.25 drops 1.4% of its vertices
#: as umbilic while keeping clearly anisotropic ones.
UMBILIC_TOL = 0.25
#: Curvature per edge length: ``k * h`` (``h`` the mean incident edge length) is the angle the normal
#: turns over one edge. A vertex with ``max(|k1|, |k2|) * h < FLAT_TOL`` is flat; one with
#: ``|k1 - k2| * h < FLAT_TOL`` has an anisotropy the sampling does not resolve (umbilic). 1e-3 rad per
#: edge is far above the rounding of float32 data (~1e-6) and far below the bending of a face (median
#: ``max|k| h`` = 0.17 on the ICT face); being dimensionless it catches flat regions at any scale.
FLAT_TOL = 1e-3
#: Ambiguity of the axis choice: fall back when ``| |t . dir1| - |t . dir2| | < AXIS_TOL``, i.e. when the
#: reference tangent ``t`` is within ~asin(AXIS_TOL / sqrt 2) = 5.7 degrees of the bisector of the two
#: axes, where a small difference between source and target would pick different axes (a 90 degree turn).
AXIS_TOL = 0.14
#: Conditioning of the directional samples: Taubin's tensor has three unknowns, so the tangents of the
#: one-ring must cover at least three distinct directions (mod pi). We use the smallest / largest
#: eigenvalue of the weighted Gram matrix of ``(t1^2, sqrt2 t1 t2, t2^2)``; a full uniform ring gives 0.5,
#: a single-triangle corner (two directions) or collinear neighbours give 0. Below 1e-2 the tensor is
#: flagged degenerate.
SPAN_TOL = 1e-2
#: A reference neighbour whose tangent projection is shorter than this fraction of the edge (the edge
#: is within ~3 degrees of the normal) gives no usable direction; the next neighbour is tried.
TANGENT_TOL = 0.05
#: Degrees; :func:`paired_frames` with ``max_twist``: where the principal axes picked on source and target
#: turn by more than this relative to the shared reference tangent, both use the edge frame. Measured on
#: the ICT face (157 base vertices) against 2.5x identity modes 0 and 1: without the test a few
#: mouth-corner vertices twisted by 35-75 degrees and rotated the smile there by as much (max error 105%
#: of the largest displacement against ICT's linear transfer); with 30 or 15 degrees 39% / 32% remained
#: on mode 1; with 10 the max was 15% for smile, frown and jaw open.
DEFAULT_MAX_TWIST = 10.0

# --- fallback reason codes (int8), see LocalFrames.reason ---------------------------------------------
REASON_PRINCIPAL = 0   # principal frame used
REASON_DEGENERATE = 1  # curvature tensor degenerate (zero weight, too few directions, zero normal)
REASON_FLAT = 2        # both curvatures below flat_tol per edge length
REASON_UMBILIC = 3     # curvature gap below umbilic_tol (relative) or below flat_tol per edge length
REASON_AMBIGUOUS = 4   # reference tangent nearly bisects the principal axes
REASON_FORCED = 5      # caller asked for the edge frame (force_edge)
REASON_EDGE_MODE = 6   # mode="edge": every vertex uses the edge frame

_TINY = 1e-300


def _faces_and_vertices(vertices, faces):
    shape = np.shape(vertices)
    if len(shape) != 2 or shape[1] != 3:
        raise ValueError(f"vertices must have shape (V, 3), got {shape}")
    f = validate_faces(faces, shape[0])
    v = validate_vertices(vertices, shape[0], batch=False)
    return v, f


def _normalize_rows(x):
    n = np.linalg.norm(x, axis=-1, keepdims=True)
    return np.where(n > _TINY, x / np.maximum(n, _TINY), 0.0), n[..., 0]


def _face_geometry(v, f):
    """Per face: cross product of its edges (2 area * unit normal), (F, 3), and corner angles (F, 3)."""
    p0, p1, p2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    cross = np.cross(p1 - p0, p2 - p0)
    cn = np.linalg.norm(cross, axis=1)
    angles = np.empty(f.shape, dtype=np.float64)
    for k, (a, b, c) in enumerate(((p0, p1, p2), (p1, p2, p0), (p2, p0, p1))):
        e1, e2 = b - a, c - a
        # atan2(|e1 x e2|, e1 . e2) is accurate for all angles, unlike arccos of a normalised dot.
        angles[:, k] = np.arctan2(cn, np.einsum("ij,ij->i", e1, e2))
    return cross, angles


def _sum_to_vertices(f, values, nv):
    """Sum per-corner values (F, 3, C) into vertices: (V, C)."""
    idx = f.reshape(-1)
    vals = values.reshape(idx.size, -1)
    return np.stack([np.bincount(idx, weights=vals[:, c], minlength=nv) for c in range(vals.shape[1])], axis=1)


def _normals(v, f, weighting):
    cross, angles = _face_geometry(v, f)
    unit, _ = _normalize_rows(cross)
    if weighting == "angle":
        w = angles[:, :, None] * unit[:, None, :]          # Thuermer & Wuethrich: tessellation-independent
    elif weighting == "area":
        w = np.broadcast_to(cross[:, None, :], (f.shape[0], 3, 3))  # |cross| = 2 * area
    else:
        raise ValueError(f"weighting must be 'angle' or 'area', got {weighting!r}")
    n = _sum_to_vertices(f, w, v.shape[0])
    n, length = _normalize_rows(n)
    bad = length <= 1e-12 * np.maximum(np.abs(v).max(), 1.0) ** 2
    if bad.any():
        # All incident faces have zero area or cancel: use the mesh's overall orientation (deterministic).
        g, gl = _normalize_rows(cross.sum(axis=0))
        n[bad] = g if gl > _TINY else np.array([0.0, 0.0, 1.0])
    return n, bad, cross


def vertex_normals(vertices, faces, weighting: str = "angle") -> np.ndarray:
    """Unit vertex normals, (V, 3) float64.

    ``weighting="angle"`` (default) sums the unit face normals weighted by the corner angle at the vertex
    (Thuermer & Wuethrich 1998): the result does not change when a face is split, so it depends on the
    surface rather than on the triangulation. ``"area"`` weights by face area (the plain sum of face
    cross products; Taubin 1995 uses this one). A vertex whose incident faces all have zero area gets the
    mesh's overall area-weighted normal (or +z), never NaN.

    vertices: (V, 3) float; faces: (F, 3) int, counter-clockwise seen from the front.
    """
    v, f = _faces_and_vertices(vertices, faces)
    return _normals(v, f, weighting)[0]


@dataclass(frozen=True)
class PrincipalFrames:
    """Result of :func:`principal_frames`; all arrays float64 except ``degenerate`` (bool).

    normals (V, 3), dir1 (V, 3), dir2 (V, 3): unit, ``dir1 . normal = dir2 . normal = 0``,
        ``dir2 = normal x dir1``; dir1 belongs to k1.
    k1 (V,), k2 (V,): principal curvatures, ``k1 >= k2``, positive where the surface bends away from the
        normal (sphere with outward normals: +1/r).
    edge_length (V,): mean length of the incident edges (the sampling scale ``h``).
    span (V,): conditioning of the one-ring directions in [0, 1] (see :data:`SPAN_TOL`).
    degenerate (V,): the tensor is not determined (zero total weight, fewer than three distinct tangent
        directions, or a zero normal); its k1, k2, dir1, dir2 are finite but meaningless.
    """

    normals: np.ndarray
    dir1: np.ndarray
    dir2: np.ndarray
    k1: np.ndarray
    k2: np.ndarray
    edge_length: np.ndarray
    span: np.ndarray
    degenerate: np.ndarray


def _edges_with_area(f, face_area, nv):
    """Unique undirected edges (E, 2) with a < b, and the summed area of the faces incident to each."""
    a = f.reshape(-1).astype(np.int64)
    b = f[:, [1, 2, 0]].reshape(-1).astype(np.int64)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    keys, inv = np.unique(lo * nv + hi, return_inverse=True)
    edges = np.stack([keys // nv, keys % nv], axis=1)
    area = np.bincount(inv.reshape(-1), weights=np.repeat(face_area, 3), minlength=keys.size)
    return edges, area


def _householder_basis(n):
    """Two unit tangent vectors (V, 3) each, the last two columns of Taubin's Householder matrix
    ``Q = I - 2 W W^T / |W|^2`` with ``W = E1 -+ N`` (the sign giving the longer W, for stability)."""
    e1 = np.zeros_like(n)
    e1[:, 0] = 1.0
    wm, wp = e1 - n, e1 + n
    use_m = (np.einsum("ij,ij->i", wm, wm) > np.einsum("ij,ij->i", wp, wp))[:, None]
    w = np.where(use_m, wm, wp)
    w2 = np.maximum(np.einsum("ij,ij->i", w, w), _TINY)[:, None]
    # Columns 1 and 2 of Q: e_k - 2 w w_k / |w|^2.
    t1 = -2.0 * w * w[:, 1:2] / w2
    t1[:, 1] += 1.0
    t2 = -2.0 * w * w[:, 2:3] / w2
    t2[:, 2] += 1.0
    return t1, t2


def _eig2(a, b, c):
    """Closed-form eigen-decomposition of the symmetric 2x2 ``[[a, b], [b, c]]`` per row.

    Returns (larger eigenvalue, smaller eigenvalue, angle of the larger one's eigenvector)."""
    mean = 0.5 * (a + c)
    rad = np.hypot(0.5 * (a - c), b)
    theta = 0.5 * np.arctan2(2.0 * b, a - c)   # atan2(0, 0) = 0: no NaN at exact umbilics
    return mean + rad, mean - rad, theta


def principal_frames(vertices, faces, weighting: str = "angle", method: str = "taubin") -> PrincipalFrames:
    """Normals, principal directions and curvatures per vertex by Taubin (1995).

    Per vertex ``i`` with unit normal ``N`` (:func:`vertex_normals` with ``weighting``) and each one-ring
    neighbour ``j``:

    - directional curvature ``kappa_ij = 2 N . (v_i - v_j) / |v_j - v_i|^2`` (Taubin's formula with the
      sign flipped to our convention; exact on a sphere);
    - ``T_ij`` the unit tangent projection of ``v_i - v_j``;
    - ``w_ij`` the area of the (one or two) faces sharing edge ij, normalised to sum 1 over j;
    - ``M = sum_j w_ij kappa_ij T_ij T_ij^T``, reduced to the tangent plane with Taubin's Householder
      basis (we project each ``T_ij`` onto that basis and accumulate the 2x2 minor directly, which is the
      same matrix), then ``m11 >= m22`` with eigenvectors ``dir1, dir2`` and
      ``k1 = 3 m11 - m22, k2 = 3 m22 - m11`` (``method="taubin"``, the default and the paper's [9]).

    Taubin's linear formulas are the least-squares fit of ``kappa_ij = T^T K T`` under the assumption that
    the ring's directions are spread uniformly; on rings that are not (anisotropic triangles, split
    quads, a sphere's geodesic grid near its valence-5 vertices) they bias K. ``method="lsq"`` solves that
    weighted least-squares fit with the ring's actual direction moments (a 3x3 solve per vertex; same
    tensor on uniform rings, exact on a sphere for any sampling).

    Boundary vertices use the neighbours they have. Never NaN: a vertex whose tensor is not determined
    (see :class:`PrincipalFrames`) gets finite values and ``degenerate = True``.

    vertices: (V, 3) float; faces: (F, 3) int; weighting: normals, see :func:`vertex_normals`;
    method: "taubin" or "lsq". Returns :class:`PrincipalFrames`.
    """
    v, f = _faces_and_vertices(vertices, faces)
    if method not in ("taubin", "lsq"):
        raise ValueError(f"method must be 'taubin' or 'lsq', got {method!r}")
    nv = v.shape[0]
    normals, bad_normal, cross = _normals(v, f, weighting)
    face_area = 0.5 * np.linalg.norm(cross, axis=1)
    edges, earea = _edges_with_area(f, face_area, nv)
    # Directed pairs (i, j): both orientations of every edge, since kappa_ij uses N_i.
    i = np.concatenate([edges[:, 0], edges[:, 1]])
    j = np.concatenate([edges[:, 1], edges[:, 0]])
    w = np.concatenate([earea, earea])
    d = v[i] - v[j]
    n_i = normals[i]
    dn = np.einsum("ij,ij->i", d, n_i)
    d2 = np.einsum("ij,ij->i", d, d)
    elen = np.sqrt(d2)
    tan = d - dn[:, None] * n_i
    tlen = np.linalg.norm(tan, axis=1)
    usable = (tlen > TANGENT_TOL * elen) & (w > 0)   # an edge along the normal has no tangent direction
    w = np.where(usable, w, 0.0)
    kappa = np.where(usable, 2.0 * dn / np.maximum(d2, _TINY), 0.0)
    wsum = np.bincount(i, weights=w, minlength=nv)
    wn = w / np.maximum(wsum[i], _TINY)
    b1, b2 = _householder_basis(normals)
    tan = tan / np.maximum(tlen, _TINY)[:, None]
    t1 = np.einsum("ij,ij->i", tan, b1[i])
    t2 = np.einsum("ij,ij->i", tan, b2[i])
    wk = wn * kappa
    m11 = np.bincount(i, weights=wk * t1 * t1, minlength=nv)
    m12 = np.bincount(i, weights=wk * t1 * t2, minlength=nv)
    m22 = np.bincount(i, weights=wk * t2 * t2, minlength=nv)
    gram = _gram(i, wn, t1, t2, nv)
    span = _span(gram)
    degenerate = bad_normal | (wsum <= 0) | (span < SPAN_TOL)
    if method == "lsq":
        # Fit kappa_ij = T^T K T in the least-squares sense with the actual moments of the ring's
        # directions; Taubin's K = 4 M - tr(M) I is this fit with the moments of a uniform ring.
        rhs = np.stack([m11, np.sqrt(2.0) * m12, m22], axis=1)
        ok = ~degenerate
        x = np.zeros_like(rhs)
        x[ok] = np.linalg.solve(gram[ok], rhs[ok][:, :, None])[:, :, 0]
        x[~ok] = np.stack([3 * m11 - m22, 4 * np.sqrt(2.0) * m12, 3 * m22 - m11], axis=1)[~ok]
        k1, k2, theta = _eig2(x[:, 0], x[:, 1] / np.sqrt(2.0), x[:, 2])
    else:
        ev1, ev2, theta = _eig2(m11, m12, m22)
        k1 = 3.0 * ev1 - ev2
        k2 = 3.0 * ev2 - ev1
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    dir1 = c * b1 + s * b2
    dir2 = np.cross(normals, dir1)
    edge_length = np.bincount(i, weights=elen, minlength=nv) / np.maximum(np.bincount(i, minlength=nv), 1)
    return PrincipalFrames(normals=normals, dir1=dir1, dir2=dir2, k1=k1, k2=k2, edge_length=edge_length,
                           span=span, degenerate=degenerate)


def _gram(i, wn, t1, t2, nv):
    """Weighted Gram matrix (V, 3, 3) of the ring's direction features ``(t1^2, sqrt2 t1 t2, t2^2)``."""
    phi = np.stack([t1 * t1, np.sqrt(2.0) * t1 * t2, t2 * t2], axis=1)
    g = np.empty((nv, 3, 3))
    for r in range(3):
        for c in range(r, 3):
            g[:, r, c] = g[:, c, r] = np.bincount(i, weights=wn * phi[:, r] * phi[:, c], minlength=nv)
    return g


def _span(gram):
    """Smallest / largest eigenvalue of the Gram matrix, (V,), 0 where it vanishes."""
    ev = np.linalg.eigvalsh(gram)
    return np.where(ev[:, 2] > _TINY, np.maximum(ev[:, 0], 0.0) / np.maximum(ev[:, 2], _TINY), 0.0)


class LocalFrames(NamedTuple):
    """Result of :func:`consistent_frames`; unpacks as ``frames, fallback, reason``.

    frames (n, 3, 3) float64: orthonormal, right-handed, columns ``(N, J, K)``.
    fallback (n,) bool: the vertex uses the edge-tangent frame ``J = t`` (all True in ``mode="edge"``).
    reason (n,) int8: why, one of the ``REASON_*`` codes of this module (0 = principal frame used).
    """

    frames: np.ndarray
    fallback: np.ndarray
    reason: np.ndarray


def _neighbour_csr(f, nv):
    """Sorted neighbour lists as CSR (ptr (V+1,), nbr) from the faces; deterministic, connectivity only."""
    a = f.reshape(-1).astype(np.int64)
    b = f[:, [1, 2, 0]].reshape(-1).astype(np.int64)
    keys = np.unique(np.concatenate([a * nv + b, b * nv + a]))
    src, nbr = keys // nv, keys % nv
    ptr = np.zeros(nv + 1, dtype=np.int64)
    np.cumsum(np.bincount(src, minlength=nv), out=ptr[1:])
    return ptr, nbr


def _reference_tangents(v, normals, ids, reference, ptr, nbr):
    """Unit tangent ``t`` towards the reference vertex per evaluated vertex, (n, 3), and a flag for
    vertices where no neighbour gave one (they get a Householder tangent).

    If ``v_ref - v_i`` is within ~3 degrees of the normal (:data:`TANGENT_TOL`), the vertex's neighbours
    are tried in ascending index order, starting after the reference: a choice made from connectivity
    only, so it is the same on two meshes that share it."""
    n_i = normals[ids]

    def tangent(other, rows):
        d = v[other] - v[ids[rows]]
        nn = n_i[rows]
        t = d - np.einsum("ij,ij->i", d, nn)[:, None] * nn
        tl = np.linalg.norm(t, axis=1)
        ok = tl > TANGENT_TOL * np.linalg.norm(d, axis=1)
        return t / np.maximum(tl, _TINY)[:, None], ok

    t, ok = tangent(reference, np.arange(ids.size))
    for r in np.flatnonzero(~ok):
        vi = ids[r]
        cand = nbr[ptr[vi]:ptr[vi + 1]]
        cand = np.concatenate([cand[cand > reference[r]], cand[cand < reference[r]]])
        if cand.size:
            tc, okc = tangent(cand, np.full(cand.size, r))
            if okc.any():
                t[r], ok[r] = tc[np.argmax(okc)], True
    if not ok.all():
        t[~ok] = _householder_basis(n_i[~ok])[0]
    return t, ~ok


def _assemble(normals, j):
    """Frames (n, 3, 3) with columns (N, J, N x J); J must be a unit tangent."""
    return np.stack([normals, j, np.cross(normals, j)], axis=2)


def _orient(normals, dir1, dir2, t, candidate, axis_tol):
    """Principal J per vertex: the axis (dir1 or dir2) with the larger |cos| to ``t``, signed towards t.

    ``candidate`` (n,) bool: vertices allowed to use the principal frame. Returns (J (n, 3), ambiguous
    (n,) bool). Invariant to the sign of dir1 / dir2 and to swapping them."""
    c1 = np.einsum("ij,ij->i", dir1, t)
    c2 = np.einsum("ij,ij->i", dir2, t)
    pick1 = np.abs(c1) >= np.abs(c2)
    axis = np.where(pick1[:, None], dir1, dir2)
    cos = np.where(pick1, c1, c2)
    j = np.where((cos < 0)[:, None], -axis, axis)
    ambiguous = candidate & (np.abs(np.abs(c1) - np.abs(c2)) < axis_tol)
    return j, ambiguous


def _check_reference(reference, ids, nv):
    ref = np.asarray(reference)
    if ref.shape != ids.shape:
        raise ValueError(f"reference must have shape {ids.shape} (one neighbour per evaluated vertex), got {ref.shape}")
    if not np.issubdtype(ref.dtype, np.integer):
        raise ValueError(f"reference must hold integer vertex indices, got dtype {ref.dtype}")
    ref = ref.astype(np.int64)
    bad = (ref < 0) | (ref >= nv) | (ref == ids)
    if bad.any():
        r = int(np.flatnonzero(bad)[0])
        raise ValueError(f"reference[{r}] = {int(ref[r])} is not another vertex of vertex {int(ids[r])} "
                         f"(must be in [0, {nv}) and differ from it)")
    return ref


def _check_ids(vertex_ids, nv):
    if vertex_ids is None:
        return np.arange(nv, dtype=np.int64)
    ids = np.asarray(vertex_ids)
    if ids.ndim != 1 or not np.issubdtype(ids.dtype, np.integer):
        raise ValueError(f"vertex_ids must be a 1-D integer array, got shape {ids.shape} dtype {ids.dtype}")
    ids = ids.astype(np.int64)
    bad = (ids < 0) | (ids >= nv)
    if bad.any():
        r = int(np.flatnonzero(bad)[0])
        raise ValueError(f"vertex_ids[{r}] = {int(ids[r])} is out of range [0, {nv})")
    return ids


def _check_mask(force_edge, n):
    if force_edge is None:
        return np.zeros(n, dtype=bool)
    m = np.asarray(force_edge)
    if m.shape != (n,) or m.dtype != bool:
        raise ValueError(f"force_edge must be a bool array of shape ({n},), got shape {m.shape} dtype {m.dtype}")
    return m


def _fallback_reasons(pf, ids, umbilic_tol, flat_tol):
    """Reason codes (n,) int8 from the curvature tests alone (before the axis-ambiguity test)."""
    k1, k2 = pf.k1[ids], pf.k2[ids]
    gap = k1 - k2                                  # >= 0 by construction
    kmax = np.maximum(np.maximum(np.abs(k1), np.abs(k2)), _TINY)
    h = pf.edge_length[ids]
    reason = np.zeros(ids.size, dtype=np.int8)
    # Anisotropy below the relative gap, or below what the edge length resolves: (near-)umbilic.
    reason[(gap < umbilic_tol * kmax) | (gap * h < flat_tol)] = REASON_UMBILIC
    reason[kmax * h < flat_tol] = REASON_FLAT
    reason[pf.degenerate[ids]] = REASON_DEGENERATE
    return reason


def consistent_frames(vertices, faces, reference, mode: str = "principal", umbilic_tol: float = UMBILIC_TOL,
                      *, flat_tol: float = FLAT_TOL, axis_tol: float = AXIS_TOL, force_edge=None,
                      vertex_ids=None, weighting: str = "angle", method: str = "taubin") -> LocalFrames:
    """Local frames ``(N, J, K)`` made consistent between meshes that share connectivity (docs/design.md §4).

    For each evaluated vertex ``i`` with unit normal ``N`` (:func:`vertex_normals`, ``weighting``):
    ``t`` is the unit tangent projection of ``v[reference[i]] - v[i]`` (if that edge is within ~3 degrees
    of the normal, the next neighbour in ascending index order after the reference is used instead —
    chosen from connectivity only). Then

    - ``mode="edge"``: ``J = t``;
    - ``mode="principal"`` (default): ``J`` is the principal axis (Taubin, :func:`principal_frames`) that
      makes the larger ``|cos|`` with ``t``, signed so ``J . t > 0``; so neither the sign nor the order of
      the principal directions matters, only which axis lies closer to the reference neighbour.

    ``K = N x J`` closes the frame right-handed. In principal mode a vertex falls back to the edge frame
    ``J = t`` (``reason``) when its tensor is degenerate (:data:`SPAN_TOL`), when
    ``max(|k1|, |k2|) * h < flat_tol`` (flat at the mean incident edge length ``h``), when
    ``|k1 - k2| < umbilic_tol * max(|k1|, |k2|)`` or ``|k1 - k2| * h < flat_tol`` (near-umbilic: the
    anisotropy is small relative to the curvature or unresolved at ``h``), when the axis choice is ambiguous
    (``| |t.dir1| - |t.dir2| | < axis_tol``), or when ``force_edge[i]``. Every test is dimensionless, so
    scaling the mesh changes no decision. The defaults and their reasons are documented at
    :data:`UMBILIC_TOL`, :data:`FLAT_TOL`, :data:`AXIS_TOL`.

    Because each mesh decides its fallback alone, two faces may disagree at a vertex near a threshold;
    :func:`paired_frames` takes the union of both meshes' fallback sets so they never do.

    vertices (V, 3) float; faces (F, 3) int; reference (n,) int, a vertex index per evaluated vertex
    (normally a one-ring neighbour; use the same indices for source and target); vertex_ids (n,) int or
    None (= all V vertices, n = V): the vertices to evaluate the frames at (e.g. the base vertices, which
    are the first V0 of a fine semi-regular mesh); force_edge (n,) bool or None; weighting and method
    are passed to :func:`principal_frames`.

    Returns :class:`LocalFrames` ``(frames (n, 3, 3) float64, fallback (n,) bool, reason (n,) int8)``.
    """
    return _consistent(vertices, faces, reference, mode, umbilic_tol, flat_tol, axis_tol, force_edge,
                       vertex_ids, weighting, method)[0]


def _consistent(vertices, faces, reference, mode, umbilic_tol, flat_tol, axis_tol, force_edge, vertex_ids,
                weighting, method):
    """:func:`consistent_frames` plus the reference tangents ``t`` (n, 3) it used."""
    v, f = _faces_and_vertices(vertices, faces)
    nv = v.shape[0]
    if mode not in ("principal", "edge"):
        raise ValueError(f"mode must be 'principal' or 'edge', got {mode!r}")
    for name, val in (("umbilic_tol", umbilic_tol), ("flat_tol", flat_tol), ("axis_tol", axis_tol)):
        if not (np.isfinite(val) and val >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {val!r}")
    ids = _check_ids(vertex_ids, nv)
    ref = _check_reference(reference, ids, nv)
    forced = _check_mask(force_edge, ids.size)
    ptr, nbr = _neighbour_csr(f, nv)
    if mode == "edge":
        normals = _normals(v, f, weighting)[0]
        t, _ = _reference_tangents(v, normals, ids, ref, ptr, nbr)
        reason = np.full(ids.size, REASON_EDGE_MODE, dtype=np.int8)
        return LocalFrames(_assemble(normals[ids], t), np.ones(ids.size, dtype=bool), reason), t
    pf = principal_frames(v, f, weighting, method)
    t, no_tangent = _reference_tangents(v, pf.normals, ids, ref, ptr, nbr)
    reason = _fallback_reasons(pf, ids, umbilic_tol, flat_tol)
    reason[no_tangent & (reason == 0)] = REASON_DEGENERATE
    j, ambiguous = _orient(pf.normals[ids], pf.dir1[ids], pf.dir2[ids], t, reason == 0, axis_tol)
    reason[ambiguous] = REASON_AMBIGUOUS
    reason[forced] = REASON_FORCED
    fallback = reason != REASON_PRINCIPAL
    j[fallback] = t[fallback]
    return LocalFrames(_assemble(pf.normals[ids], j), fallback, reason), t


def paired_frames(source_vertices, target_vertices, faces, reference, mode: str = "principal",
                  umbilic_tol: float = UMBILIC_TOL, *, max_twist: float | None = None,
                  **kwargs) -> tuple[LocalFrames, LocalFrames]:
    """:func:`consistent_frames` of a source and a target mesh with shared ``faces``, with the edge
    fallback taken wherever **either** mesh needs it, so the two never use different kinds of frame at
    the same vertex. Keyword arguments are passed on (``flat_tol``, ``axis_tol``, ``force_edge``,
    ``vertex_ids``, ``weighting``, ``method``). Returns ``(source LocalFrames, target LocalFrames)``; both have the
    same ``fallback``; ``reason`` is each mesh's own (or ``REASON_FORCED`` where only the other needed it).

    ``max_twist`` (degrees in [0, 180], or None for no such test; principal mode only): a vertex also
    takes the edge frame on both meshes (``REASON_FORCED``) where the principal axes picked on source
    and target sit at angles to the reference tangent that differ by more than ``max_twist``: the axes
    then follow different features of the two faces (see :data:`DEFAULT_MAX_TWIST`). The edge frames
    come from the same pass (same normals and reference tangents), so the test costs no second
    principal-curvature pass.
    """
    opts = _paired_options(kwargs, "paired_frames")
    if max_twist is not None and not (np.isfinite(max_twist) and 0 <= max_twist <= 180):
        raise ValueError(f"max_twist must be an angle in degrees within [0, 180], got {max_twist!r}")
    src, tgt, t_src, t_tgt = _paired(source_vertices, target_vertices, faces, reference, mode, umbilic_tol,
                                     opts)
    if max_twist is None or mode == "edge":
        return src, tgt
    twist = _twist(src.frames, t_src) - _twist(tgt.frames, t_tgt)
    disagree = np.abs(np.angle(np.exp(1j * twist))) > np.radians(max_twist)
    if not disagree.any():
        return src, tgt
    return _force(src, t_src, disagree), _force(tgt, t_tgt, disagree)


def _twist(frames: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Signed angle (radians) about the normal from the reference tangent ``t`` (n, 3) to the frame's J
    (frames (n, 3, 3), columns (N, J, K)), (n,)."""
    n, j = frames[:, :, 0], frames[:, :, 1]
    return np.arctan2(np.einsum("ij,ij->i", np.cross(t, j), n), np.einsum("ij,ij->i", t, j))


def _paired_options(kwargs: dict, who: str) -> dict:
    opts = dict(flat_tol=FLAT_TOL, axis_tol=AXIS_TOL, force_edge=None, vertex_ids=None, weighting="angle",
                method="taubin")
    unknown = set(kwargs) - set(opts)
    if unknown:
        raise TypeError(f"{who} got unexpected keyword arguments {sorted(unknown)}")
    return {**opts, **kwargs}


def _paired(source_vertices, target_vertices, faces, reference, mode, umbilic_tol, opts):
    """Both meshes' consistent frames with the union fallback, and their reference tangents."""
    args = (mode, umbilic_tol, opts["flat_tol"], opts["axis_tol"], opts["force_edge"], opts["vertex_ids"],
            opts["weighting"], opts["method"])
    src, t_src = _consistent(source_vertices, faces, reference, *args)
    tgt, t_tgt = _consistent(target_vertices, faces, reference, *args)
    union = src.fallback | tgt.fallback
    return _force(src, t_src, union), _force(tgt, t_tgt, union), t_src, t_tgt


def _force(lf, t, edge):
    """LocalFrames with the edge frame J = t also at ``edge`` vertices (reason REASON_FORCED there)."""
    extra = edge & ~lf.fallback
    if not extra.any():
        return lf
    frames = lf.frames.copy()
    frames[extra] = _assemble(frames[extra, :, 0], t[extra])
    reason = lf.reason.copy()
    reason[extra] = REASON_FORCED
    return LocalFrames(frames, lf.fallback | edge, reason)
