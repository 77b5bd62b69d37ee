"""Contour landmarks densified along their curve, and rims both faces have matched along their length.

A closed contour is a cycle of landmark names (``warpwave.data.LIP_CONTOURS``). Where the user gave all
of a contour's names, a centripetal Catmull-Rom curve (Yuksel et al. 2011: no cusps or self-loops at
the sharp mouth corners) through its landmarks is drawn on each face, and ``per_segment`` points at equal
curve parameters between each two landmarks are projected onto that face's surface and matched,
source to target, as landmarks of the fit. The named landmarks alone leave the fit free to slide
between them, ~1 cm apart along ICT's lips (measured on the re-triangulated 2x identity000, jaw open:
a lower-lip vertex by the mouth corner 1.69x the same-topology result's worst error and one face
flipped; with 3 points per segment 1.00x and none).

::

    landmarks   L0 ----- L1 ----- L2        (named, given by the user on both faces)
    densified   L0 .  .  . L1 .  .  . L2    (per_segment = 3: matched at equal curve parameters)

A lid rim (the boundary of an eye hole) that both faces have is matched vertex by vertex
(:func:`rim_points`): each lid landmark is projected onto the rim polyline of its face, and a source
rim vertex between two projections goes to the target rim point at the same fraction of arc length
between theirs::

    source rim  o--o--o--o--o--o--o--o      (fine vertices)      anchors a0, a1 (projected landmarks)
                a0          a1
    target rim  +-----+-----+-----+         (target vertices)    same fractions a0 -> a1
                a0'         a1'

The fit is otherwise free to slide along the rim between landmarks (measured on the re-triangulated 2x
identity000, open variant: rim vertices corresponded 0.042 cm off on average, 0.017 with the rims
matched; the blink's mean error 1.84x -> 1.67x the same-topology result's, its worst vertex 7.8x -> 6.6x).
"""
from __future__ import annotations

import numpy as np

from .closest import SurfaceQuery
from .landmarks import LandmarkPairs

__all__ = ["catmull_rom_closed", "contour_points", "rim_points", "RIM_REACH"]

# A loop is a contour's rim when every landmark of the contour lies within this fraction of the
# contour's extent (its largest landmark distance) of the loop. ICT's lid landmarks lie on the visible
# margin, up to 0.36 cm from the eye hole of a 2.7 cm wide contour (0.135 of it, measured; 0.117-0.132
# on the re-triangulated 2x identity000).
RIM_REACH = 0.25


def _blend(pa: np.ndarray, pb: np.ndarray, ta: np.ndarray, tb: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(K, n, 3) the blend of pa at knot ta (K,) and pb at knot tb (K,) at parameters t (K, n, 1);
    pa, pb are (K, 3) points or (K, n, 3) blends of the level below."""
    pa, pb = (x if x.ndim == 3 else x[:, None] for x in (pa, pb))
    ta, tb = ta[:, None, None], tb[:, None, None]
    return ((tb - t) * pa + (t - ta) * pb) / (tb - ta)


def catmull_rom_closed(points: np.ndarray, per_segment: int) -> np.ndarray:
    """(K, per_segment, 3) points strictly between landmark k and k + 1 (cyclic) on the closed
    centripetal Catmull-Rom curve through ``points`` (K, 3), K >= 3, at equal steps of its knot parameter
    (Barry and Goldman's pyramid of blends)."""
    p = np.asarray(points, dtype=np.float64)
    p0, p1, p2, p3 = np.roll(p, 1, axis=0), p, np.roll(p, -1, axis=0), np.roll(p, -2, axis=0)

    def step(a, b):           # centripetal knots: sqrt(chord); the floor keeps coincident points finite
        return np.maximum(np.linalg.norm(b - a, axis=1), 1e-12) ** 0.5

    t0 = np.zeros(len(p))
    t1 = t0 + step(p0, p1)
    t2 = t1 + step(p1, p2)
    t3 = t2 + step(p2, p3)
    u = np.arange(1, per_segment + 1) / (per_segment + 1)
    t = (t1[:, None] + u[None] * (t2 - t1)[:, None])[..., None]                     # (K, n, 1)
    a1, a2, a3 = _blend(p0, p1, t0, t1, t), _blend(p1, p2, t1, t2, t), _blend(p2, p3, t2, t3, t)
    b1, b2 = _blend(a1, a2, t0, t2, t), _blend(a2, a3, t1, t3, t)
    return _blend(b1, b2, t1, t2, t)


def contour_points(pairs: LandmarkPairs, contours: dict, per_segment: int, source_query: SurfaceQuery,
                   target_query: SurfaceQuery, source_vertices: np.ndarray, target_vertices: np.ndarray):
    """Matched points along the contours whose landmarks are all among ``pairs``' names.

    pairs: the checked landmark pairs (their rows give the landmarks' points); contours: name -> cycle
    of landmark names; source_query / target_query: the two surfaces the points are projected onto;
    source_vertices (V_s, 3), target_vertices (V_t, 3): the meshes ``pairs``' rows index.
    Returns (source points (M, 3), target points (M, 3), contour names used); M = 0 when none apply.
    """
    src, tgt, used = [], [], []
    for name, cycle in contours.items():
        rows = pairs.rows(cycle)
        if per_segment <= 0 or rows is None:
            continue
        for side, mesh_rows, verts, query in ((src, pairs.source, source_vertices, source_query),
                                              (tgt, pairs.target, target_vertices, target_query)):
            curve = catmull_rom_closed(mesh_rows[rows] @ verts, per_segment).reshape(-1, 3)
            side.append(_on_surface(query, curve))
        used.append(name)
    if not used:
        return np.zeros((0, 3)), np.zeros((0, 3)), []
    return np.vstack(src), np.vstack(tgt), used


def _on_surface(query: SurfaceQuery, points: np.ndarray) -> np.ndarray:
    """(M, 3) closest surface point of each point."""
    return query.closest(points)[1]


def _arc(x: np.ndarray) -> np.ndarray:
    """(n + 1,) arc length at each vertex of the closed polyline x (n, 3), the last entry its length."""
    return np.r_[0.0, np.cumsum(np.linalg.norm(np.roll(x, -1, axis=0) - x, axis=1))]


def _segments(p: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per point p (K, 3) and segment of the closed polyline x (n, 3): the closest point's parameter t
    (K, n) on the segment and its distance (K, n)."""
    ab = np.roll(x, -1, axis=0) - x
    t = np.clip(np.einsum("kmd,md->km", p[:, None] - x[None], ab) / np.maximum((ab * ab).sum(axis=1), 1e-300), 0, 1)
    return t, np.linalg.norm(x[None] + t[..., None] * ab[None] - p[:, None], axis=2)


def _project_on_loop(p: np.ndarray, x: np.ndarray, arc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Arc-length parameter (K,) and distance (K,) of each point p (K, 3) on the closed polyline x."""
    t, d = _segments(p, x)
    seg = d.argmin(axis=1)
    k = np.arange(len(p))
    return arc[seg] + t[k, seg] * (arc[seg + 1] - arc[seg]), d[k, seg]


def _point_at(u: np.ndarray, x: np.ndarray, arc: np.ndarray) -> np.ndarray:
    """(M, 3) points at arc-length parameters u (M,) (taken modulo the length) of the closed polyline x."""
    u = np.mod(u, arc[-1])
    seg = np.clip(np.searchsorted(arc, u, side="right") - 1, 0, len(x) - 1)
    t = (u - arc[seg]) / np.maximum(arc[seg + 1] - arc[seg], 1e-300)
    return x[seg] + t[:, None] * (np.roll(x, -1, axis=0)[seg] - x[seg])


def _forward(u: np.ndarray, length: float) -> np.ndarray | None:
    """Anchor parameters u (K,) unwrapped to increase along the loop, or None when their cyclic order is
    not the contour's (each step forward, one lap in all)."""
    steps = np.mod(np.diff(np.r_[u, u[0]]), length)
    if (steps <= 0).any() or not np.isclose(steps.sum(), length, rtol=1e-6):
        return None
    return u[0] + np.r_[0.0, np.cumsum(steps[:-1])]


def _rim_of(points: np.ndarray, loops: list, x: np.ndarray):
    """The loop all the points (K, 3), a contour in order, lie near, oriented so that their projections
    follow it: (loop vertex ids, arc (n + 1,), anchor parameters (K,) increasing within one lap), or None
    when no loop is near them all or their order along the nearest one is not the contour's either way
    round."""
    extent = np.linalg.norm(points[:, None] - points[None], axis=2).max()
    best, best_d = None, np.inf
    for loop in loops:
        d = _project_on_loop(points, x[loop], _arc(x[loop]))[1].max()
        if d <= RIM_REACH * extent and d < best_d:
            best, best_d = np.asarray(loop), d
    if best is None:
        return None
    for loop in (best, best[::-1]):
        arc = _arc(x[loop])
        u = _forward(_project_on_loop(points, x[loop], arc)[0], arc[-1])
        if u is not None:
            return loop, arc, u
    return None


def rim_points(pairs: LandmarkPairs, contours: dict, source_loops: list, source_fine: np.ndarray,
               source_vertices: np.ndarray, target_loops: list, target_vertices: np.ndarray):
    """Matched points along the rims both faces have (:data:`warpwave.data.LID_CONTOURS`).

    pairs: the checked landmark pairs; contours: name -> cycle of landmark names; source_loops: the
    fine mesh's boundary loops (vertex ids into source_fine (Vn, 3)); source_vertices (V_s, 3): the
    source mesh ``pairs.source`` indexes, in source_fine's frame; target_loops: the target's boundary
    loops (ids into target_vertices (V_t, 3), which ``pairs.target`` indexes).
    Returns (fine vertex ids (M,) int64, their target points (M, 3), names of the rims matched).
    A contour is left out when one of its names is missing, when either face has no loop near all its
    landmarks, or when its landmarks' order along a rim is not the contour's order (either way round).
    """
    ids, pts, used = [], [], []
    for name, cycle in contours.items():
        rows = pairs.rows(cycle)
        if rows is None:
            continue
        src = _rim_of(pairs.source[rows] @ source_vertices, source_loops, source_fine)
        tgt = _rim_of(pairs.target[rows] @ target_vertices, target_loops, target_vertices)
        if src is None or tgt is None:
            continue
        (s_loop, s_arc, s_fw), (t_loop, t_arc, t_fw) = src, tgt
        # Each source rim vertex's arc parameter, in the unwrapped range of the anchors.
        u = s_arc[:-1]
        u = np.where(u < s_fw[0], u + s_arc[-1], u)
        mapped = np.interp(u, np.r_[s_fw, s_fw[0] + s_arc[-1]], np.r_[t_fw, t_fw[0] + t_arc[-1]])
        ids.append(s_loop)
        pts.append(_point_at(mapped, target_vertices[t_loop], t_arc))
        used.append(name)
    if not used:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 3)), []
    return np.concatenate(ids).astype(np.int64), np.vstack(pts), used
