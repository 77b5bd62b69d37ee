"""The base mesh: a quality constrained triangulation of the parameter domain (Shewchuk's Triangle).

Boundary loops are sampled by 3D arc length (hole corners always kept), joined by chords, and
triangulated with holes; triangles are then refined until none covers more than the target 3D area
(density = 3D area of original faces per unit of parameter area), so base faces are about even on the
surface, not in the plane. Points Triangle inserts on a chord are given the arc position their chord
fraction says, so every base boundary vertex has a place ``(loop, s)`` on the original boundary.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .arcs import LoopArcs
from .flatten import signed_areas
from .locate import locate

__all__ = ["BaseMesh", "BaseBuilder", "sample_boundary", "canonical_faces"]

MIN_ANGLE = 30.0          # Triangle's quality bound in degrees (its guarantee holds up to ~33.8)
SNAP = 2.0 ** -11         # grid of Triangle's input points, a fraction of the parameter domain's extent


@dataclass
class BaseMesh:
    """2D base triangulation.

    uv: (V0, 2) float64; faces: (F0, 3) int32 counter-clockwise; loop: (V0,) int64 boundary loop of
    each vertex (-1 inside); s: (V0,) arc position on that loop (NaN inside); tri: Triangle's dict,
    kept for refinement; chords: (C, 3) float64 rows (loop, s_start, s_end) of the input segments.
    """

    uv: np.ndarray
    faces: np.ndarray
    loop: np.ndarray
    s: np.ndarray
    tri: dict = field(repr=False)
    chords: np.ndarray = field(repr=False)


def sample_boundary(arcs: LoopArcs, anchors: list[np.ndarray], spacing, min_pieces: list[int]):
    """Arc positions sampling each loop: every anchor (sorted arc positions) kept, each stretch between
    anchors cut into ``max(min_pieces, round(len / spacing))`` equal pieces. ``spacing``: one length or
    one per loop. Returns a list of arrays."""
    out = []
    spacing = np.broadcast_to(np.asarray(spacing, dtype=np.float64), (len(anchors),))
    for l, anc in enumerate(anchors):
        length = arcs.length(l)
        anc = np.sort(np.asarray(anc, dtype=np.float64))
        nxt = np.r_[anc[1:], anc[0] + length]
        pts = []
        for a, b in zip(anc, nxt):
            m = max(int(min_pieces[l]), int(round((b - a) / spacing[l])))
            pts.append(a + (b - a) * np.arange(m) / m)
        out.append(wrap_arc(np.concatenate(pts), length))
    return out


def wrap_arc(s: np.ndarray, length: float) -> np.ndarray:
    """Arc positions taken modulo the perimeter, with those within 1e-6 of the perimeter put at 0:
    a sample on the loop's start is otherwise 0 or ``length - 1e-16`` by its last bits, and comes
    first or last when the samples are sorted (which renumbers the base vertices)."""
    s = np.mod(np.asarray(s, dtype=np.float64), length)
    return np.where(s > length * (1 - 1e-6), 0.0, s)


def snap_to_grid(p: np.ndarray) -> np.ndarray:
    """(N, 2) points rounded to a power-of-two grid of about ``SNAP`` of the domain's extent (but no more
    than an eighth of the closest pair), so that Triangle, whose output is a deterministic function of
    its input bits, gets the same input when the parameterisation moves by float noise (Triangle's
    quality refinement places off-centres at exactly the angle bound, so its later tests tie and a
    change of 1e-7 in a point added or removed a base vertex). A point changes only where noise carries
    a coordinate across a grid line: about 2 * noise / grid per coordinate."""
    from scipy.spatial import cKDTree

    extent = float(np.ptp(p, axis=0).max())
    closest = float(cKDTree(p).query(p, k=2)[0][:, 1].min())
    grid = 2.0 ** np.floor(np.log2(min(SNAP * extent, closest / 8)))
    return np.round(p / grid) * grid


def _chords_cross(p: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Indices of segments (seg (S, 2) into p (N, 2)) that properly cross a non-adjacent segment."""
    a, b = p[seg[:, 0]], p[seg[:, 1]]

    def orient(x, y, z):
        return np.sign((y[..., 0] - x[..., 0]) * (z[..., 1] - x[..., 1])
                       - (y[..., 1] - x[..., 1]) * (z[..., 0] - x[..., 0]))

    A, B = a[:, None], b[:, None]
    C, D = a[None, :], b[None, :]
    cross = (orient(A, B, C) * orient(A, B, D) < 0) & (orient(C, D, A) * orient(C, D, B) < 0)
    share = (seg[:, None, 0] == seg[None, :, 0]) | (seg[:, None, 0] == seg[None, :, 1]) | \
            (seg[:, None, 1] == seg[None, :, 0]) | (seg[:, None, 1] == seg[None, :, 1])
    cross &= ~share
    return np.flatnonzero(cross.any(axis=1))


def _polygons(arcs: LoopArcs, uv: np.ndarray, samples: list[np.ndarray]):
    """Vertices, segments and chord table of the sampled loops; chords that cross another are split
    at their arc midpoint until the loops are simple and disjoint (a thin mouth slit needs this)."""
    samples = [np.sort(s) for s in samples]
    for _ in range(30):
        pts, seg, chords, loop_of, s_of = [], [], [], [], []
        off = 0
        for l, s in enumerate(samples):
            n = len(s)
            pts.append(arcs.point(l, s, uv))
            idx = off + np.arange(n)
            seg.append(np.stack([idx, np.roll(idx, -1)], axis=1))
            chords.append(np.stack([np.full(n, l), s, np.roll(s, -1)], axis=1))
            loop_of.append(np.full(n, l))
            s_of.append(s)
            off += n
        p, sg = np.vstack(pts), np.vstack(seg)
        bad = _chords_cross(p, sg)
        if bad.size == 0:
            return p, sg, np.vstack(chords), np.concatenate(loop_of), np.concatenate(s_of)
        ch = np.vstack(chords)[bad]
        for l in range(len(samples)):
            sel = ch[ch[:, 0] == l]
            mids = wrap_arc(LoopArcs.midpoint(sel[:, 1], sel[:, 2], arcs.length(l)), arcs.length(l))
            samples[l] = np.unique(np.r_[samples[l], mids])
    raise ValueError("could not sample the boundary loops into simple, disjoint polygons")


def _hole_points(uv: np.ndarray, fills: list[np.ndarray], p: np.ndarray, seg: np.ndarray, loop_of: np.ndarray,
                 hole_loops: list[int]) -> np.ndarray:
    """One point strictly inside each sampled hole polygon: a fill-triangle centroid (largest first)."""
    out = []
    for l, fl in zip(hole_loops, fills):
        sg = seg[loop_of[seg[:, 0]] == l]
        cen = uv[fl].mean(axis=1)
        order = np.argsort(-signed_areas(uv, fl), kind="stable")
        inside = _inside_polygon(cen[order], p[sg[:, 0]], p[sg[:, 1]])
        if not inside.any():
            raise ValueError(f"boundary loop {l}: no point found inside its sampled hole polygon")
        out.append(cen[order][np.flatnonzero(inside)[0]])
    return np.asarray(out).reshape(-1, 2)


def _inside_polygon(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Even-odd test of points q (N, 2) against the closed polygon with edges a -> b (S, 2)."""
    qy = q[:, None, 1]
    up = (a[None, :, 1] <= qy) != (b[None, :, 1] <= qy)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = a[None, :, 0] + (qy - a[None, :, 1]) * (b[None, :, 0] - a[None, :, 0]) / (b[None, :, 1] - a[None, :, 1])
    return (up & (x > q[:, None, 0])).sum(axis=1) % 2 == 1


class BaseBuilder:
    """Builds and refines the base triangulation of one parameterised mesh.

    uv: (V, 2) parameter points of the original vertices; faces: (F, 3) original (unfilled) faces;
    area3: (F,) the share of each face in the size budget (e.g. its 3D area); arcs: boundary loops;
    samples: arc positions per loop;
    fills: per hole loop, its (k, 3) fill triangles (for a point inside the hole); hole_loops: their
    loop ids.
    """

    def __init__(self, uv, faces, area3, arcs: LoopArcs, samples, fills, hole_loops):
        self.uv, self.faces, self.area3, self.arcs = uv, faces, area3, arcs
        p, self.seg, self.chords, self.loop_in, self.s_in = _polygons(arcs, uv, samples)
        self.p = snap_to_grid(p)
        if _chords_cross(self.p, self.seg).size:
            self.p = p                              # snapping made two chords cross: keep the exact points
        self.holes = _hole_points(uv, fills, self.p, self.seg, self.loop_in, hole_loops)
        self.face_centroids = uv[faces].mean(axis=1)

    def triangulate(self, area_target: float, max_rounds: int = 8) -> BaseMesh:
        """Quality triangulation whose faces each cover at most about ``area_target`` of the budget
        ``area3`` (summed over the original faces whose centroids they hold)."""
        tri_in = dict(vertices=self.p, segments=self.seg, segment_markers=2 + np.arange(len(self.seg)),
                      vertex_markers=np.ones(len(self.p), dtype=np.int32))
        if len(self.holes):
            tri_in["holes"] = self.holes
        out = _run_triangle(tri_in, f"pq{MIN_ANGLE:g}")
        for _ in range(max_rounds):
            dens = self.density(out)
            area2 = 0.5 * signed_areas(np.asarray(out["vertices"]), np.asarray(out["triangles"]))
            too_big = area2 * dens > area_target
            if not too_big.any():
                break
            out = self._refine(out, np.where(too_big, area_target / dens, -1.0))
        return self._mesh(out)

    def refine(self, base: BaseMesh, faces: np.ndarray, factor: float = 0.65) -> BaseMesh:
        """Split the base faces ``faces`` (ids): each gets at most ``factor`` of its current 2D area."""
        area2 = 0.5 * signed_areas(base.uv, base.faces)
        limit = np.full(len(base.faces), -1.0)
        limit[faces] = factor * area2[faces]
        return self._mesh(self._refine(base.tri, limit))

    def density(self, out: dict) -> np.ndarray:
        """(T,) budget (``area3``) per unit parameter area under each triangle of a Triangle result."""
        uv = np.asarray(out["vertices"], dtype=np.float64)
        tris = np.asarray(out["triangles"], dtype=np.int64)
        t, _, _ = locate(uv, tris, self.face_centroids)
        a3 = np.bincount(t, weights=self.area3, minlength=len(tris))
        a2 = np.bincount(t, weights=0.5 * signed_areas(self.uv, self.faces), minlength=len(tris))
        # A triangle holding no original centroid takes the density of the face under its centroid.
        empty = a2 <= 0
        if empty.any():
            f, _, _ = locate(self.uv, self.faces, uv[tris[empty]].mean(axis=1))
            a3[empty] = self.area3[f]
            a2[empty] = 0.5 * signed_areas(self.uv, self.faces[f])
        return a3 / a2

    @staticmethod
    def _refine(out: dict, max_area: np.ndarray) -> dict:
        tri_in = {k: out[k] for k in ("vertices", "vertex_markers", "triangles", "segments", "segment_markers")}
        tri_in["triangle_max_area"] = np.asarray(max_area, dtype=np.float64).reshape(-1, 1)
        return _run_triangle(tri_in, f"rpq{MIN_ANGLE:g}a")

    def _mesh(self, out: dict) -> BaseMesh:
        uv = np.asarray(out["vertices"], dtype=np.float64)
        marker = np.asarray(out["vertex_markers"]).ravel()
        n, n_in = uv.shape[0], len(self.p)
        loop = np.full(n, -1, dtype=np.int64)
        s = np.full(n, np.nan)
        loop[:n_in] = self.loop_in
        s[:n_in] = self.s_in
        # A point Triangle put on chord c carries the chord's segment marker c + 2; its arc position is
        # the chord's start plus its chord fraction of the chord's arc.
        new = np.flatnonzero((np.arange(n) >= n_in) & (marker >= 2))
        if new.size:
            c = marker[new] - 2
            a, b = self.seg[c, 0], self.seg[c, 1]
            ab = self.p[b] - self.p[a]
            t = np.clip(np.einsum("nd,nd->n", uv[new] - self.p[a], ab) / np.einsum("nd,nd->n", ab, ab), 0, 1)
            l = self.chords[c, 0].astype(np.int64)
            lengths = np.array([self.arcs.length(int(li)) for li in range(len(self.arcs.loops))])[l]
            sa, sb = self.chords[c, 1], self.chords[c, 2]
            loop[new] = l
            s[new] = np.mod(sa + t * np.mod(sb - sa, lengths), lengths)
        faces = np.asarray(out["triangles"], dtype=np.int32)
        return BaseMesh(uv=uv, faces=faces, loop=loop, s=s, tri=out, chords=self.chords)


def canonical_faces(faces: np.ndarray) -> np.ndarray:
    """(F, 3) the same triangles in an order that depends on the vertex ids only: each rotated (its
    orientation kept) to start at its smallest id, rows sorted. Triangle lists the same triangulation
    in an order that follows its floating-point history, so a change at the noise level reorders it."""
    f = np.asarray(faces)
    r = np.argmin(f, axis=1)
    f = np.stack([f[np.arange(len(f)), (r + k) % 3] for k in range(3)], axis=1)
    return f[np.lexsort((f[:, 2], f[:, 1], f[:, 0]))]


def _run_triangle(tri_in: dict, opts: str) -> dict:
    import triangle

    out = triangle.triangulate(tri_in, "Q" + opts)
    if "triangles" not in out or len(out["triangles"]) == 0:
        raise ValueError("Triangle produced no base triangles")
    # Per-triangle refinement limits are given in this order, and Triangle's refinement follows it.
    out["triangles"] = canonical_faces(out["triangles"]).astype(np.int32)
    return out
