"""Global parameterisation of a disk-with-holes mesh into the plane.

1. The outer loop (longest in 3D) becomes the rim; every inner loop is filled *virtually* for the
   flattening by a strip that zips its two sides together between its two farthest-apart vertices
   (docs/design.md §9: a fan from the centroid squeezed the mouth corners shut, the zipper kept them open).
2. Tutte embedding with mean-value weights (always positive; cotangent weights go negative on split
   quads and fold the map), rim on a circle by arc length, area-matched radius.
3. A few SLIM iterations (libigl, symmetric Dirichlet) with the rim held on the circle undo the
   squeeze of ears and nose that Tutte alone leaves.
The fill faces only shape the flattening; they are never part of the remeshed surface.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..mesh import face_areas

__all__ = ["hole_corners", "zipper_fill", "fan_fill", "flatten", "parameterize", "signed_areas"]

# Decisions on lengths are made with a tolerance well above float noise, so that the same mesh written
# with 6 decimals and read back (a change of ~1e-8 of the diagonal) takes the same decisions. A
# symmetric mesh gives exact ties (ICT's lips: vertices at the same arc fraction on both sides, which
# 1e-16 of rounding turned into either order); 1e-5 is ~100x the arc-fraction change of a 1e-7-diagonal
# perturbation of a small hole and well under the spacing of real vertex arc fractions.
TIE = 1e-5


def loop_lengths(v: np.ndarray, loops: list[np.ndarray]) -> np.ndarray:
    """(L,) float64 3D perimeter of each loop."""
    return np.array([np.linalg.norm(np.roll(v[lp], -1, axis=0) - v[lp], axis=1).sum() for lp in loops])


def hole_corners(v: np.ndarray, loop: np.ndarray) -> tuple[int, int]:
    """Positions ``i < j`` in ``loop`` of its two farthest-apart vertices (the mouth or eye corners).

    Pairs within ``TIE`` (relative) of the largest distance count as tied; the first in loop order wins."""
    p = v[loop]
    d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
    d = np.triu(d, 1)
    i, j = np.argwhere(d >= d.max() * (1 - TIE))[0]        # row-major: the smallest (i, j)
    return int(i), int(j)


def zipper_fill(v: np.ndarray, loop: np.ndarray) -> np.ndarray:
    """(n - 2, 3) int32 triangles closing the hole ``loop`` (vertex indices, surface on the loop's left).

    The two sides of the loop between its corners are walked together by normalised 3D arc length,
    each step advancing the side whose next vertex comes first; the triangles are oriented so that the
    filled mesh is consistently oriented (each loop edge is used in the opposite direction).
    """
    i, j = hole_corners(v, loop)
    lr = np.roll(loop, -i)
    j -= i
    a = lr[:j + 1]                                   # corner 0 -> corner 1 along the loop
    b = np.r_[lr[j:], lr[:1]][::-1]                  # corner 0 -> corner 1 the other way
    sa = _unit_arc(v[a])
    sb = _unit_arc(v[b])
    tris = []
    ia = ib = 0
    while ia < len(a) - 1 or ib < len(b) - 1:
        # Ties (within TIE of the normalised arc) advance side a: the order of equal arc fractions
        # must not depend on their last bits.
        if ib == len(b) - 1 or (ia < len(a) - 1 and sa[ia + 1] <= sb[ib + 1] + TIE):
            tri = (a[ia + 1], a[ia], b[ib])
            ia += 1
        else:
            tri = (a[ia], b[ib], b[ib + 1])
            ib += 1
        if len(set(tri)) == 3:                       # the first and last step touch a shared corner
            tris.append(tri)
    return np.asarray(tris, dtype=np.int32).reshape(-1, 3)


def fan_fill(loop: np.ndarray, centre: int) -> np.ndarray:
    """(n, 3) int32 triangles closing the hole ``loop`` by a fan around a virtual ``centre`` vertex (an
    index past the mesh's vertices). It never repeats an edge of the mesh (every new edge ends at the
    centre), so the filled mesh stays a triangulated disk and the Tutte embedding cannot fold; it is the
    fallback where the zipper folds (it squeezes sharp hole corners, docs/design.md §9)."""
    lp = np.asarray(loop, dtype=np.int64)
    return np.stack([np.roll(lp, -1), lp, np.full(len(lp), centre)], axis=1).astype(np.int32)


def _edge_keys(t: np.ndarray) -> np.ndarray:
    e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]).astype(np.int64), axis=1)
    return e[:, 0] * (1 << 32) + e[:, 1]


def _repeats_an_edge(fill: np.ndarray, loop: np.ndarray, faces: np.ndarray) -> bool:
    """Whether a fill of ``loop`` is no proper triangulation of it: a diagonal the mesh already has
    (the filled mesh is then no simplicial disk and the flattening folds there), or an edge used
    more often than a triangulated polygon uses it (loop edges once, diagonals twice)."""
    lp = np.asarray(loop, dtype=np.int64)
    ring = np.sort(np.stack([lp, np.roll(lp, -1)], axis=1), axis=1)
    ring = ring[:, 0] * (1 << 32) + ring[:, 1]
    keys, counts = np.unique(_edge_keys(fill), return_counts=True)
    on_ring = np.isin(keys, ring)
    return bool((counts[on_ring] != 1).any() or (counts[~on_ring] != 2).any()
                or np.isin(keys[~on_ring], _edge_keys(faces)).any())


def flatten(v: np.ndarray, faces: np.ndarray, loops: list[np.ndarray], outer: int, slim_iterations: int = 5):
    """Fill every inner loop virtually and flatten the filled disk (see :func:`parameterize`).

    Each hole gets a zipper fill, or a fan around a virtual centre vertex (its 3D point the loop's
    mean) where the zipper repeats a mesh edge or folds the Tutte map (a valid disk whose flattening
    folds only because of the remesher's own fill). Returns ``(uv (V + C, 2) float64, fills (list of
    (k, 3) int32), kinds (list of "zipper" / "fan"))``, C the number of fans. Raises ValueError when the
    map still folds with fans, which a disk with holes cannot do.
    """
    holes = [l for l in range(len(loops)) if l != outer]
    kinds = ["fan" if _repeats_an_edge(zipper_fill(v, loops[l]), loops[l], faces) else "zipper" for l in holes]
    for _ in range(3):
        fills, centres = [], []
        for l, kind in zip(holes, kinds):
            if kind == "zipper":
                fills.append(zipper_fill(v, loops[l]))
            else:
                fills.append(fan_fill(loops[l], v.shape[0] + len(centres)))
                centres.append(v[loops[l]].mean(axis=0))
        vf = np.vstack([v] + [c[None] for c in centres])
        filled = np.vstack([faces] + fills).astype(np.int32)
        tutte = parameterize(vf, filled, loops[outer], slim_iterations=0, check=False)
        bad = signed_areas(tutte, filled) <= 0
        if not bad.any():
            return parameterize(vf, filled, loops[outer], slim_iterations), fills, kinds
        touched = np.unique(filled[bad])
        involved = [k for k, l in enumerate(holes) if kinds[k] == "zipper" and np.isin(loops[l], touched).any()]
        if not involved:
            involved = [k for k in range(len(holes)) if kinds[k] == "zipper"]
        if not involved:
            break
        for k in involved:
            kinds[k] = "fan"
    i = int(np.flatnonzero(bad)[0])
    where = "a real face" if i < len(faces) else "a fan fill"
    raise ValueError(f"the parameterisation folded ({int(bad.sum())} triangles, first face {i}, {where}) even "
                     "with fan fills in every hole; the mesh may not be a disk with holes")


def _unit_arc(p: np.ndarray) -> np.ndarray:
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))]
    return s / s[-1]


def signed_areas(uv: np.ndarray, f: np.ndarray) -> np.ndarray:
    """(F,) twice the signed area of each 2D triangle (positive = counter-clockwise)."""
    a = uv[f[:, 1]] - uv[f[:, 0]]
    b = uv[f[:, 2]] - uv[f[:, 0]]
    return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]


def mean_value_laplacian(v: np.ndarray, f: np.ndarray) -> sp.csr_matrix:
    """(V, V) Laplacian ``D - W`` with Floater's mean-value weights ``w_ij = (tan(a/2) + tan(b/2)) / |v_j - v_i|``
    (a, b: the angles at i beside edge ij). Not symmetric; every off-diagonal weight is positive."""
    rows, cols, vals = [], [], []
    for k in range(3):
        i, j, l = f[:, k], f[:, (k + 1) % 3], f[:, (k + 2) % 3]
        eij, eil = v[j] - v[i], v[l] - v[i]
        nij, nil = np.linalg.norm(eij, axis=1), np.linalg.norm(eil, axis=1)
        cos = np.clip(np.einsum("ij,ij->i", eij, eil) / (nij * nil), -1.0, 1.0)
        # Fill strips can hold near-flat triangles; cap the half-angle tangent so no weight is infinite.
        th = np.tan(np.minimum(np.arccos(cos), np.pi * (1 - 1e-6)) / 2)
        rows += [i, i]
        cols += [j, l]
        vals += [th / nij, th / nil]
    n = v.shape[0]
    w = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    return (sp.diags(np.asarray(w.sum(axis=1)).ravel()) - w).tocsr()


def parameterize(v: np.ndarray, f_filled: np.ndarray, rim: np.ndarray, slim_iterations: int = 5,
                 check: bool = True) -> np.ndarray:
    """(V, 2) float64 parameter point of every vertex of the hole-filled mesh ``f_filled``.

    ``rim``: the outer loop (vertex indices, surface on its left); it goes onto a circle by 3D arc
    length with radius ``sqrt(area / pi)`` so that SLIM's isometric energy sees no global scale.
    Raises ValueError if the result has a flipped or degenerate triangle (``check``).
    """
    import igl

    n = v.shape[0]
    lap = mean_value_laplacian(v, f_filled)
    area = face_areas(v, f_filled).sum()
    rim = np.ascontiguousarray(rim, dtype=np.int32)
    circle = igl.map_vertices_to_circle(v, rim) * np.sqrt(area / np.pi)
    inner = np.setdiff1d(np.arange(n), rim)
    uv = np.zeros((n, 2))
    uv[rim] = circle
    rhs = -(lap[inner][:, rim] @ circle)
    uv[inner] = spla.splu(lap[inner][:, inner].tocsc()).solve(rhs)
    if slim_iterations > 0:
        data = igl.slim_precompute(v, np.asfortranarray(f_filled, dtype=np.int32), np.asfortranarray(uv),
                                   igl.SYMMETRIC_DIRICHLET, rim, np.asfortranarray(circle), 1e5)
        uv = np.ascontiguousarray(igl.slim_solve(data, slim_iterations))[:, :2]
    sa = signed_areas(uv, f_filled)
    if check and (sa <= 0).any():
        i = int(np.flatnonzero(sa <= 0)[0])
        raise ValueError(f"the parameterisation folded ({int((sa <= 0).sum())} triangles, first face {i}); "
                         "the mesh may not be a disk with holes")
    return uv
