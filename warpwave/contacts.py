"""Measures of contact on a face: lid and lip gaps at its holes, and self-intersecting faces.

Where a face has holes (eyes, mouth), the two sides of each hole between its corners are the lid or lip
contours: a blink brings the upper lid's contour onto the lower one, a lip press the upper lip's onto
the lower. :func:`hole_sides` splits a hole's boundary loop at its two farthest-apart vertices (the
corners) and :func:`contour_gap` measures how far apart the two sides are: the median, over the inner
vertices of each side, of the distance to the other side's polyline (both directions pooled). The
median, not the minimum, because lids touch first in the middle; the corner vertices themselves are
left out (they belong to both sides).

:func:`self_intersecting_faces` counts faces that cross another face of the same mesh (not a neighbour
sharing a vertex): candidate pairs from a k-d tree on face centroids within the sum of their
circumradii, a vectorised plane-side rejection (Moller 1997, the first test), and libigl's exact
``tri_tri_intersection_test_3d`` on the pairs that remain.
"""
from __future__ import annotations

import numpy as np

from .mesh import MeshTopology, edge_adjacency

__all__ = ["hole_sides", "face_holes", "contour_gap", "self_intersecting_faces"]


def hole_sides(vertices: np.ndarray, loop: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two sides of a hole's boundary loop between its corners (its two farthest-apart vertices).

    vertices : (V, 3) float; loop : (n,) int vertex indices in loop order. Returns two int arrays of
    vertex indices, each running from one corner to the other (both include the corners)."""
    p = np.asarray(vertices, dtype=np.float64)[loop]
    d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
    i, j = sorted(np.unravel_index(int(np.argmax(d)), d.shape))
    rolled = np.roll(loop, -i)
    j -= i
    return rolled[:j + 1].copy(), np.r_[rolled[j:], rolled[:1]][::-1].copy()


def _ring_sides(v, topo, side_a, side_b, ring: int):
    """The vertices ``ring`` edges out from a hole's boundary, split by the nearer side and ordered
    along the corner-to-corner axis."""
    adj = edge_adjacency(topo.edges, v.shape[0])
    seen = set(np.r_[side_a, side_b].tolist())
    front = sorted(seen)
    for _ in range(ring):
        nxt = sorted(set(adj[front].indices.tolist()) - seen)
        seen.update(nxt)
        front = nxt
    idx = np.asarray(front, dtype=np.int64)
    near_a = _point_polyline(v[idx], v[side_a]) <= _point_polyline(v[idx], v[side_b])
    axis = v[side_a[-1]] - v[side_a[0]]
    out = []
    for sel in (idx[near_a], idx[~near_a]):
        out.append(sel[np.argsort((v[sel] - v[side_a[0]]) @ axis)])
    return out[0], out[1]


def face_holes(vertices: np.ndarray, faces: np.ndarray, ring: int = 0) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Named hole sides of a face mesh: ``{"mouth": (a, b), "eye_left": ..., "eye_right": ...}``.

    The outer rim is the longest boundary loop and is skipped; the mouth is the longest of the others
    and the eyes the next two, "left" the one at larger x (the subject's left for a face looking
    toward +z with +y up, ICT's convention). Holes beyond three are named ``hole3``, ... .

    ``ring`` > 0: the two sides of the vertex ring that many edges out from each hole's boundary
    instead (ordered along the corner axis; used as the lid and lip margins where the boundary itself is
    the inner side of the lid: on the ICT face the eye holes' boundary closes only to 69% of its
    neutral gap in a full blink, the ring 2 edges out to 12%)."""
    v = np.asarray(vertices, dtype=np.float64)
    topo = MeshTopology.from_faces(faces, v.shape[0])
    if ring:
        return {k: _ring_sides(v, topo, a, b, int(ring)) for k, (a, b) in face_holes(v, faces).items()}
    loops = topo.boundary_loops
    length = [float(np.linalg.norm(v[lp] - v[np.roll(lp, -1)], axis=1).sum()) for lp in loops]
    order = [int(k) for k in np.argsort(length)[::-1]][1:]     # longest first, rim dropped
    out = {}
    if order:
        out["mouth"] = hole_sides(v, loops[order[0]])
    eyes = sorted(order[1:3], key=lambda k: -v[loops[k], 0].mean())
    for name, k in zip(("eye_left", "eye_right"), eyes):
        out[name] = hole_sides(v, loops[k])
    for n, k in enumerate(order[3:], start=3):
        out[f"hole{n}"] = hole_sides(v, loops[k])
    return out


def _point_polyline(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """(P,) distance from each point (P, 3) to the polyline through ``line`` (L, 3)."""
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.einsum("pld,ld->pl", points[:, None, :] - a[None], ab) / np.maximum(np.einsum("ld,ld->l", ab, ab), 1e-300)
    t = np.clip(t, 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - closest, axis=-1).min(axis=1)


def contour_gap(frames: np.ndarray, side_a: np.ndarray, side_b: np.ndarray) -> np.ndarray:
    """Median gap between the two sides of a hole, per frame.

    frames : (V, 3) or (F, V, 3) float; side_a, side_b : vertex indices from :func:`hole_sides`.
    Returns a float (one frame) or (F,) float64, in the frames' length unit."""
    x = np.asarray(frames, dtype=np.float64)
    single = x.ndim == 2
    x = x[None] if single else x
    out = np.empty(x.shape[0])
    for f in range(x.shape[0]):
        pa, pb = x[f, side_a], x[f, side_b]
        d = np.concatenate([_point_polyline(pa[1:-1], pb), _point_polyline(pb[1:-1], pa)])
        out[f] = np.median(d)
    return float(out[0]) if single else out


def self_intersecting_faces(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Indices (sorted, int64) of faces that intersect another face not sharing a vertex with it.

    vertices (V, 3) float, faces (F, 3) int. Needs libigl (the ``remesh`` extra)."""
    import igl
    from scipy.spatial import cKDTree

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    tri = v[f]                                                  # (F, 3, 3)
    c = tri.mean(axis=1)
    radius = np.linalg.norm(tri - c[:, None], axis=-1).max(axis=1)
    pairs = cKDTree(c).query_pairs(2 * float(radius.max()), output_type="ndarray")
    if pairs.size == 0:
        return np.zeros(0, dtype=np.int64)
    i, j = pairs[:, 0], pairs[:, 1]
    near = np.linalg.norm(c[i] - c[j], axis=1) <= radius[i] + radius[j]
    share = (f[i][:, :, None] == f[j][:, None, :]).any(axis=(1, 2))
    i, j = i[near & ~share], j[near & ~share]

    def separated(p, q):
        """True where triangle q lies strictly on one side of the plane of triangle p."""
        n = np.cross(tri[p, 1] - tri[p, 0], tri[p, 2] - tri[p, 0])
        s = np.einsum("pkd,pd->pk", tri[q] - tri[p, :1], n)
        tol = (1e-12 * np.einsum("pd,pd->p", n, n) ** 0.5 * radius[p])[:, None]
        return (s > tol).all(axis=1) | (s < -tol).all(axis=1)

    keep = ~(separated(i, j) | separated(j, i))
    hit = set()
    for a, b in zip(i[keep].tolist(), j[keep].tolist()):
        t1, t2 = tri[a], tri[b]
        if igl.tri_tri_intersection_test_3d(t1[:1], t1[1:2], t1[2:], t2[:1], t2[1:2], t2[2:])[0]:
            hit.update((a, b))
    return np.array(sorted(hit), dtype=np.int64)
