"""Target vertices on the target's own inner rims (mouth, eye holes) matched rim to rim.

The closest point on the fitted fine mesh lets a target rim vertex slide along the fine rim (measured on
the re-triangulated 2x identity003, open variant, jaw open: a mouth-rim vertex 2 mm from the corner
put one fine rim vertex along, 0.49 cm off against the same-topology result's 0.011). Each rim both
faces have (found by its corner landmarks) is split at its two corners into the upper and the lower arc
(the arc whose inner neighbours lie higher, towards :data:`SIDE_LANDMARKS`); a target rim
vertex goes to the source fine rim point at the same normalised arc length on the same arc, the source
side measured in source space, the arc-length fraction between corners mapped piecewise linearly
through the other landmarks of the contour projected on their arc (those out of order are ignored)::

    target rim   A +---+---+---+---+ B      s = arc length from A / arc length A..B (upper arc)
    source rim   A o-o-o-o-o-o-o-o-o B      the point at the same s (fine vertices o, in source space)

A corner is the rim point farthest along the line through the two corner landmarks (the landmarks lie
0.15-0.3 cm off a pressed mouth's slit, where a projection lands up to 0.3 cm along the rim).
"""
from __future__ import annotations

import numpy as np

from .contours import _arc, _segments

__all__ = ["RIM_BAND_RINGS", "RIM_GROUPS", "SIDE_LANDMARKS", "band_shift", "carry_rim_shift", "rim_points_on_fine"]

# name: (corner A, corner B, upper arc's landmarks A -> B, lower arc's landmarks A -> B)
RIM_GROUPS = {
    "mouth": ("mp68_60", "mp68_64",
              ("mp68_60_61", "mp68_61", "mp68_61_62", "mp68_62", "mp68_62_63", "mp68_63", "mp68_63_64"),
              ("mp68_67_60", "mp68_67", "mp68_66_67", "mp68_66", "mp68_65_66", "mp68_65", "mp68_64_65")),
    "eye_right": ("mp68_36", "mp68_39", ("mp68_36_37", "mp68_37", "mp68_37_38", "mp68_38", "mp68_38_39"),
                  ("mp68_41_36", "mp68_41", "mp68_40_41", "mp68_40", "mp68_39_40")),
    "eye_left": ("mp68_42", "mp68_45", ("mp68_42_43", "mp68_43", "mp68_43_44", "mp68_44", "mp68_44_45"),
                 ("mp68_47_42", "mp68_47", "mp68_46_47", "mp68_46", "mp68_45_46")),
}
# Landmarks that tell a rim's two arcs apart: the upper arc is the one whose inner neighbours lie
# higher on average, "up" from the second set's centroid to the first's; the split is taken where the
# two arcs' mean heights differ by more than RIM_SIDE_MARGIN of the two centroids' distance (else the
# rim is left to the closest point). For the mouth the outer lip's middle: its inner contour's two middle
# landmarks lie 0.8 mm apart on ICT's neutral. A group not listed, or a target without these landmarks,
# uses its contours' middle landmarks. Measured on the re-triangulated identities 000 and 003 (2x and as
# they are) and the ICT remesh: the arcs' heights differ by 0.24-0.71 cm, 15-62% of that distance, and
# give the split of the earlier rule (the arc whose inner neighbours lie nearer the upper middle
# landmark) wherever that one was decided; on identity002 and 003 as they are (factor 1) the earlier
# rule left the mouth undecided, so its rim went to the closest point and the corner vertices came
# 4.2-4.3 mm off.
RIM_SIDE_MARGIN = 0.05
SIDE_LANDMARKS = {"mouth": (("mp68_50", "mp68_51", "mp68_52"), ("mp68_56", "mp68_57", "mp68_58"))}
# A loop is a group's rim when both corner landmarks lie within this fraction of their distance of it.
RIM_REACH = 0.5


def _nearest_loop(corners, loops, x):
    reach = RIM_REACH * np.linalg.norm(corners[0] - corners[1])
    d = [_segments(corners, x[lp])[1].min(axis=1).max() for lp in loops]
    k = int(np.argmin(d)) if d else -1
    return loops[k] if k >= 0 and d[k] <= reach else None


class _Rim:
    """A loop split at its corners: normalised parameter s in [0, 1] from corner A to B on each arc."""

    def __init__(self, loop, x, a, b, upper, lower, nbrs):
        """loop (n,) vertex ids of x (V, 3); a, b (3,): the corner landmarks; upper, lower (K, 3): the
        landmarks that tell the arcs apart (:data:`SIDE_LANDMARKS`); nbrs: (V, V) CSR edge adjacency."""
        self.loop, self.x = loop, x[loop]
        self.arc = _arc(self.x)
        L = self.arc[-1]
        ax = b - a
        along = (self.x - a) @ ax
        self.ua, ub = self.arc[np.argmin(along)], self.arc[np.argmax(along)]
        self.fw = np.mod(ub - self.ua, L)
        # each rim vertex's neighbours off the rim (itself where it has none): which side of the mouth
        # or eye the arc's surface lies on
        ring = nbrs[loop].tocoo()
        off = ~np.isin(ring.col, loop)
        count = np.bincount(ring.row[off], minlength=len(loop))[:, None]
        total = np.zeros((len(loop), 3))
        np.add.at(total, ring.row[off], x[ring.col[off]])
        inside = np.where(count > 0, total / np.maximum(count, 1), self.x)
        # the upper arc is the one whose inner neighbours lie higher, towards the upper landmarks (the
        # two arcs compared, not each against the rim: a rim that rolls into the mouth or the socket,
        # as ICT's do, lies above its own inner neighbours on the upper arc)
        up = upper.mean(axis=0) - lower.mean(axis=0)
        sep = float(np.linalg.norm(up))
        height = inside @ (up / max(sep, 1e-300))
        fwd = np.mod(self.arc[:-1] - self.ua, L) < self.fw
        diff = height[fwd].mean() - height[~fwd].mean() if fwd.any() and (~fwd).any() else 0.0
        self.ok = bool(abs(diff) > RIM_SIDE_MARGIN * sep)
        self.upper_forward = bool(self.ok and diff > 0)

    def params(self, u):
        """arc parameters u -> (side (+1 upper, -1 lower), s)."""
        L = self.arc[-1]
        r = np.mod(u - self.ua, L)
        fwd = r < self.fw
        s = np.where(fwd, r / self.fw, np.mod(self.ua - u, L) / (L - self.fw))
        return np.where(fwd == self.upper_forward, 1, -1), s

    def s_on(self, p, side):
        """s of points p (K, 3) projected onto the arc of ``side``."""
        t, d = _segments(p, self.x)
        d[:, self.params(0.5 * (self.arc[:-1] + self.arc[1:]))[0] != side] = np.inf
        seg = d.argmin(axis=1)
        t = t[np.arange(len(p)), seg]
        return self.params(self.arc[seg] + t * (self.arc[seg + 1] - self.arc[seg]))[1]

    def at(self, side, s):
        """(segment index, t) of the points at (side, s)."""
        u = np.mod(np.where((side == 1) == self.upper_forward, self.ua + s * self.fw,
                            self.ua - s * (self.arc[-1] - self.fw)), self.arc[-1])
        seg = np.clip(np.searchsorted(self.arc, u, side="right") - 1, 0, len(self.loop) - 1)
        return seg, (u - self.arc[seg]) / np.maximum(self.arc[seg + 1] - self.arc[seg], 1e-300)


def _edge_faces(ff: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(M,) a face of ``ff`` (Ff, 3) holding each edge (a_m, b_m) (every edge asked for is one)."""
    ff = np.asarray(ff, dtype=np.int64)
    n = int(ff.max()) + 1
    e0, e1 = ff, np.roll(ff, -1, axis=1)
    keys = (np.minimum(e0, e1) * n + np.maximum(e0, e1)).ravel()       # face f's edges at 3 f .. 3 f + 2
    order = np.argsort(keys, kind="stable")
    want = np.minimum(a, b).astype(np.int64) * n + np.maximum(a, b)
    return order[np.searchsorted(keys[order], want)] // 3


def _side_rows(pairs, group: str, up, lo):
    """(upper rows, lower rows) of the landmarks that tell the group's arcs apart: its
    :data:`SIDE_LANDMARKS` where all are given, else its contours' middle landmarks; None without."""
    middle = ((up[len(up) // 2],), (lo[len(lo) // 2],))
    choices = ([SIDE_LANDMARKS[group]] if group in SIDE_LANDMARKS else []) + [middle]
    for upper, lower in choices:
        found = pairs.rows(upper), pairs.rows(lower)
        if found[0] is not None and found[1] is not None:
            return found
    return None


def rim_points_on_fine(pairs, target_topo, target_x, lm_target, fine_topo, fine_x, lm_fine, ff):
    """Fine-mesh points of the target vertices on the target's own inner rims.

    pairs: LandmarkPairs (names); target_topo / target_x (V, 3): the target skin (compact ids);
    lm_target (K, 3): the landmarks on the target; fine_topo / fine_x (Vn, 3): the fine mesh in source
    space (its arc lengths are the source side's); lm_fine (K, 3): the landmarks on it; ff (Ff, 3).
    Returns (target vertex ids (M,), fine face (M,), barycentric (M, 3)) with the point on a fine rim edge
    (0 on the face's third vertex); empty on a target with no inner rim (a closed one).
    """
    empty = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros((0, 3))
    t_loops, f_loops = target_topo.inner_loops, fine_topo.inner_loops
    if not t_loops or not f_loops:
        return empty
    t_nb, f_nb = target_topo.adjacency, fine_topo.adjacency
    ids, faces, bary = [], [], []
    for group, (ca, cb, up, lo) in RIM_GROUPS.items():
        rows, side_rows = pairs.rows((ca, cb)), _side_rows(pairs, group, up, lo)
        if rows is None or side_rows is None:
            continue
        tl = _nearest_loop(lm_target[rows], t_loops, target_x)
        fl = _nearest_loop(lm_fine[rows], f_loops, fine_x)
        if tl is None or fl is None:
            continue
        rims = [_Rim(lp, x, lm[rows[0]], lm[rows[1]], lm[side_rows[0]], lm[side_rows[1]], nb)
                for lp, x, lm, nb in ((tl, target_x, lm_target, t_nb), (fl, fine_x, lm_fine, f_nb))]
        if not all(r.ok for r in rims):
            continue
        side, s = rims[0].params(rims[0].arc[:-1])
        s = s.copy()
        for sd, names in ((1, up), (-1, lo)):
            r = pairs.rows(names)
            if r is None:
                continue
            kt, kf = (np.r_[0.0, rim.s_on(lm[r], sd), 1.0] for rim, lm in zip(rims, (lm_target, lm_fine)))
            if (np.diff(kt) > 0).all() and (np.diff(kf) > 0).all():
                s[side == sd] = np.interp(s[side == sd], kt, kf)
        seg, t = rims[1].at(side, s)
        a, b = fl[seg], fl[(seg + 1) % len(fl)]
        fi = _edge_faces(ff, a, b)
        w = np.zeros((len(tl), 3))
        tri = np.asarray(ff)[fi]
        w[tri == a[:, None]] += 1 - t
        w[tri == b[:, None]] += t
        ids.append(tl)
        faces.append(fi)
        bary.append(w)
    if not ids:
        return empty
    return np.concatenate(ids).astype(np.int64), np.concatenate(faces).astype(np.int64), np.vstack(bary)


# Edge rings inside the target's own rims that follow the rim match's shift (carry_rim_shift). Measured
# with bench/any_topology.py (results/any-topology-2026-12-24-rim-band-*.json): on identity003 as it is
# (factor 1), open, a vertex one ring inside the mouth rim by a corner kept its closest fine point, 2.49 mm
# from its truth's, while its rim neighbours moved to theirs (0.03-0.3 mm): 5, 4 and 3 faces between them
# flipped at jaw open, jaw open + pucker and surprise (the reference none); with 1 ring none, the vertex
# 1.27 mm off. 1 and 2 rings gave the same counts; factor 2 and 0.35 cm edges: no flip added either way.
RIM_BAND_RINGS = 1


def band_shift(rim_ids: np.ndarray, shift: np.ndarray, adjacency, rings: int):
    """The rims' shift interpolated into the band of ``rings`` edge rings inside them.

    rim_ids (R,) target vertices (skin-local) matched rim to rim, shift (R, 3) how far the match moved
    each one's point; adjacency (n, n) CSR the target's vertex adjacency (``MeshTopology.adjacency``).
    Returns (band (B,) the vertices 1..``rings`` edges from a matched rim vertex, field (B, 3)): the shift
    interpolated harmonically (graph Laplacian, unit weights) between the rim (the given shifts) and ring
    ``rings + 1`` (zero)::

        rim      o----o----o----o        shift d (matched point - closest point)
        ring 1     +----+----+           harmonic between d and 0
        ring 2   .----.----.----.        0 (and beyond: unchanged)
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra
    from scipy.sparse.linalg import spsolve

    if rim_ids.size == 0 or rings <= 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
    adj, n = adjacency, adjacency.shape[0]
    hops = dijkstra(adj, indices=rim_ids, min_only=True, unweighted=True, limit=rings + 0.5)
    band = np.flatnonzero((hops >= 0.5) & (hops <= rings + 0.5))
    if band.size == 0:
        return band, np.zeros((0, 3))
    known = np.zeros((n, 3))
    known[rim_ids] = shift
    deg = np.asarray(adj.sum(axis=1)).ravel()
    a_bb = (sp.diags(deg[band]) - adj[band][:, band]).tocsc()
    rhs = adj[band] @ known                 # ring rings + 1 and beyond contribute zero
    return band, np.column_stack([spsolve(a_bb, rhs[:, k]) for k in range(3)])


def carry_rim_shift(rim_ids, rim_face, rim_bary, face, bary, fine_query, adjacency, rings: int) -> np.ndarray:
    """Move the points of the band inside the target's own rims with the rim-to-rim match, in place.

    rim_ids (R,) the matched rim vertices (skin-local) and (rim_face, rim_bary) their matched fine points;
    face (n,), bary (n, 3) every target vertex's fine point so far (the rims' still the closest ones),
    updated in place for the band; fine_query: the :class:`~.closest.SurfaceQuery` of the fine mesh in
    source space; adjacency (n, n) CSR the target's vertex adjacency. The shift (matched minus closest
    point, source space) is interpolated into the band (:func:`band_shift`); each band vertex's point plus
    its shift is put back on the fine mesh by the closest point facing within 60 degrees of its old face
    (so it stays on its own lip or lid). Returns the band's vertex ids (those moved)."""
    if rim_ids.size == 0 or rings <= 0:
        return np.zeros(0, dtype=np.int64)
    on = lambda f, b: np.einsum("nk,nkd->nd", b, fine_query.v[fine_query.f[f]])  # noqa: E731
    band, field = band_shift(rim_ids, on(rim_face, rim_bary) - on(face[rim_ids], bary[rim_ids]), adjacency, rings)
    if band.size == 0:
        return band
    nf, _, nb, _ = fine_query.closest(on(face[band], bary[band]) + field, fine_query.normals[face[band]], min_cos=0.5)
    band = band[nf >= 0]
    face[band], bary[band] = nf[nf >= 0], nb[nf >= 0]
    return band
