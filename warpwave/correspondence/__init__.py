"""Correspondence between faces of different topology (docs/design.md §11, issue 13).

``transfer(source, vertices, faces, landmarks)`` puts the source remesh's finest semi-regular vertices on
the target surface and returns a :class:`~warpwave.remesher.Remesh` of the target that shares the
source's ``hierarchy``:

1. landmarks are checked and the target's skin component is picked (the piece holding the landmarks;
   other parts such as eyes or teeth keep their neutral);
2. the source fine mesh is aligned to the target landmarks by a similarity, then fitted by
   landmark-guided non-rigid ICP (:mod:`.fit`): a decreasing stiffness, one
   sparse factorisation per stiffness step, libigl AABB closest points with normal compatibility (so
   lips and lids do not land on an inward-folding mouth bag or eye pocket) and rim rejection (so
   source parts beyond the target's rim, such as ICT's ears and neck on a face mask, are carried by
   their neighbours instead of being crushed onto the rim);
3. each fine vertex is projected onto the target surface (``S``: barycentric in a target triangle) and
   the few faces projection folds are mended (:mod:`.project`); fine vertices that find no valid target
   point (beyond the target's rim, or in an excluded region) keep their fitted position;
4. each target vertex is located on the fitted fine mesh (``T``) and on the source's own surface
   (``source_map``), a vertex whose point is cut off from its whole ring's on the fine mesh moved to
   the ring's sheet (:mod:`.consistency`), a vertex on one of the target's own rims matched rim to rim
   and the ring inside it shifted with it (:mod:`.rims`); both rows are scaled by the vertex's *reach* weight: 1
   within ``blend_start`` of the fine mesh (1% of the target diagonal), a cosine fall to 0 over ``blend_width`` (5% of the
   diagonal) beyond it, so target parts the source does not cover keep their neutral, blended smoothly.
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from ..data import LID_CONTOURS, LIP_CONTOURS
from ..mesh import validate_vertices
from .closest import SurfaceQuery, barycentric, shared_query, vertex_normals
from .consistency import repair_cut_off
from .contours import contour_points, rim_points
from .fit import FitOptions, nicp, similarity
from .holes import harmonic_fill, inside_source_holes
from .landmarks import MIN_LANDMARKS, LandmarkPairs, resolve_pairs
from .maps import bary_rows, reach_weight
from .project import project_fine
from .quality import CorrespondenceQuality
from .rims import RIM_BAND_RINGS, carry_rim_shift, rim_points_on_fine
from .target import TargetMesh, check_target

__all__ = ["transfer", "FitOptions", "CorrespondenceQuality", "LandmarkPairs", "MIN_LANDMARKS", "BLEND_START",
           "BLEND_WIDTH"]

BLEND_START = 0.01     # fraction of the target diagonal: full reach up to this distance from the fine mesh
BLEND_WIDTH = 0.05     # fraction of the target diagonal: reach falls from 1 to 0 over this distance
MIN_ANGLE_DEG = 1.0    # a fine face with a smaller angle counts as degenerate


def transfer(source, vertices, faces, landmarks=None, *, source_landmarks=None, source_faces=None,
             regions=None, exclude=(), options: FitOptions | None = None, blend_start: float = BLEND_START,
             blend_width: float = BLEND_WIDTH, rim_band_rings: int = RIM_BAND_RINGS, progress=None):
    """Put ``source``'s semi-regular connectivity on the target face (vertices, faces).

    Parameters
    ----------
    source : Remesh of the source face (its ``neutral`` is the source's original mesh).
    vertices : (V_t, 3) real, faces : (F_t, 3) int: the target, any topology, open or closed, possibly
        with extra parts (the piece holding the landmarks is used).
    landmarks : (K, 2) int array of (source original vertex, target vertex) pairs, or a dict
        name -> target vertex index or (triangle, barycentric) / {"triangle": t, "barycentric": [a, b, c]}
        matched by name against ``source_landmarks``; at least ``MIN_LANDMARKS``.
    source_landmarks : dict name -> source landmark (same forms). Default for the bundled ICT crop
        (9409 vertices): :func:`warpwave.data.ict_landmarks`.
    source_faces : (F_s, 3) the source's original faces (for triangle landmarks and ``source_map``);
        default ``source.faces``, else for the ICT crop its faces; without them ``source_map`` rows are
        the fine point's ``S`` combination (up to 9 source vertices).
    regions : dict name -> (V_s,) bool mask of source original vertices (default for the ICT crop:
        :func:`warpwave.data.ict_regions`); exclude : names of regions the target lacks (no data term,
        stiffer, e.g. ``("ears", "neck")``); parts beyond the target's rim are rejected without it.
    options : FitOptions of the non-rigid fit. blend_start, blend_width : the reach blend, fractions of
        the target diagonal. rim_band_rings : how many edge rings inside the target's own rims follow the
        rim-to-rim match's shift (:func:`.rims.carry_rim_shift`; 0: none). progress : callable(step,
        iteration, change) or None.

    Returns a Remesh with hierarchy (the source's), vertices (Vn, 3) (covered ones on the target surface,
    ``S @ neutral`` there; the rest keep their fitted position: use ``vertices``, not ``S @ neutral``, as
    the target's fine neutral), S (Vn, V_t), T (V_t, Vn), neutral (V_t, 3), faces (F_t, 3) int32,
    face_under (Ff,) int64 (target face, -1 where the fine face is off the target),
    quality (CorrespondenceQuality), and extra attributes source_map (V_t, V_s) CSR, source_faces,
    reach (V_t,), covered (Vn,) bool, hole_filled (V_t,) bool (target vertices over a source hole on a
    closed target, whose rows are harmonic combinations of the rows around: correspondence/holes.py),
    landmarks (LandmarkPairs). ValueError on bad input, before the fit.
    """
    from ..remesher import Remesh

    t0 = time.perf_counter()
    opts = options or FitOptions()
    src_v = np.asarray(source.neutral, dtype=np.float64)
    if source_faces is None:
        source_faces = getattr(source, "faces", None)
    src_f, src_lm, src_regions = _source_defaults(src_v, source_faces, source_landmarks, regions)
    exclude = tuple(exclude)
    unknown = [r for r in exclude if src_regions is None or r not in src_regions]
    if unknown:
        raise ValueError(f"exclude names unknown source regions {unknown}; known: "
                         f"{sorted(src_regions) if src_regions else 'none (pass regions=)'}")
    tf = np.asarray(faces)
    if tf.ndim != 2 or tf.shape[1] != 3 or not np.issubdtype(tf.dtype, np.integer):
        raise ValueError(f"target faces must be an (F, 3) integer array, got shape {tf.shape} dtype {tf.dtype}")
    if np.ndim(vertices) != 2 or np.shape(vertices)[1] != 3:
        raise ValueError(f"target vertices must have shape (V, 3), got {np.shape(vertices)}")
    vertices = validate_vertices(vertices, np.shape(vertices)[0], name="target vertices", batch=False)
    pairs = resolve_pairs(landmarks, src_lm, len(src_v), src_f, len(vertices), tf.astype(np.int64))
    target = check_target(vertices, tf, np.unique(pairs.target.indices))
    lm_t = pairs.target @ target.vertices
    _check_spread(lm_t, target.diagonal)

    h = source.hierarchy
    ff = np.asarray(h.faces(h.levels), dtype=np.int64)
    fine_topo = h.topology(h.levels)          # cached on the hierarchy, its adjacency too
    edges = np.asarray(fine_topo.edges, dtype=np.int64)
    x_src = np.asarray(source.vertices, dtype=np.float64)
    # Each source landmark at its closest fine-mesh point. (Through the source's own map, pairs.source
    # @ source.T, measured worse on the re-triangulated identity: largest landmark residual 0.34 cm
    # against 0.23 cm, at the inner lip corners, and 17 flipped fine faces against 10.)
    fine_q = SurfaceQuery(x_src, ff)
    lm_rows = _rows_on_fine(pairs.source @ src_v, fine_q, len(x_src))

    # Normalised frame: target landmark centroid at 0, target diagonal 1.
    centre, scale = lm_t.mean(axis=0), 1.0 / target.diagonal
    tv = (target.vertices - centre) * scale
    lt = (lm_t - centre) * scale
    s, r, t = similarity(lm_rows @ x_src, lt)
    x0 = s * x_src @ r.T + t
    tq = SurfaceQuery(tv, target.skin)
    data_mask, edge_w = _region_weights(source, src_regions, exclude, edges, opts.excluded_stiffness)
    # The fit takes no match on the target's rim (Amberg) except for the source's own rim vertices within
    # a median edge (a hole both faces have; measured on the re-triangulated identity: fine-vertex error
    # mean 0.313 -> 0.297 ICT median edges); the projection accepts such a match for every vertex.
    rim_tol = target.median_edge * scale
    fit_rim_tol = np.where(fine_topo.vertex_boundary, rim_tol, 0.0)
    # The fit's landmarks: the given ones, the lip contours densified and the lid rims both faces have
    # (contours.py); the quality reports the given ones alone.
    fit_rows, fit_points, used = _fit_landmarks(pairs, lm_rows, lt, opts, fine_q, tq, src_v, tv,
                                                fine_topo.boundary_loops, target)
    x_fit, info = nicp(x0, ff, edges, fit_rows, fit_points, tq, fit_rim_tol, data_mask, edge_w, opts, progress)
    info.update(used)

    # Project onto the target; fine vertices without a valid target point keep the fitted position.
    x_new, face, covered, info["untangle_rounds"] = project_fine(
        x_fit, ff, fine_topo.adjacency, tq, opts.max_distance[1], opts.min_normal_cos, rim_tol, data_mask)
    bary = np.zeros((len(x_new), 3))
    on = face >= 0
    fv = target.skin[face[on]]
    bary[on] = barycentric(x_new[on], tv[fv[:, 0]], tv[fv[:, 1]], tv[fv[:, 2]])
    off = np.flatnonzero(~covered | ~on)
    if off.size:                         # S still needs a target point there: the plain closest one
        face[off], _, bary[off], _ = tq.closest(x_new[off])
    vertices_out = x_new / scale + centre
    S = bary_rows(face, bary, target.skin, len(target.vertices))

    # Target vertices on the fitted fine mesh (T) and on the source's own surface (source_map).
    fq = SurfaceQuery(vertices_out, ff)
    skin_ids = target.skin_index
    p_skin = target.vertices[skin_ids]
    tface, _, tbary, tdist = fq.closest(p_skin)
    # Beside a hole the target has too (its own lips, its own lids), the two sides are separate sheets
    # that can lie closer to the other side's fine faces where the source's lips press into each other
    # (re-triangulated 2x identity000, jaw open: a lower-lip vertex by the mouth corner followed the upper
    # lip, 0.50 of the largest displacement off); there the closest fine face that agrees with the
    # vertex normal (within 90 degrees) is taken when it is at most a target median edge farther. Not
    # on a closed target's surface, where the seam's normals say nothing of the side (measured on the
    # Lee Perry-Smith scan: its lips then part 2.4x at jaw open instead of 7.9x).
    near = _near_inner_holes(target.topology, HOLE_SIDE_RINGS)
    if near.any():
        nface, _, nbary, ndist = fq.closest(p_skin[near], vertex_normals(target.vertices, target.skin)[skin_ids][near],
                                            min_cos=0.0)
        take = (nface >= 0) & (nface != tface[near]) & (ndist <= tdist[near] + target.median_edge)
        ids = np.flatnonzero(near)[take]
        tface[ids], tbary[ids], tdist[ids] = nface[take], nbary[take], ndist[take]
    # A vertex cut off from its whole ring on the fine mesh (the other lip on a closed mouth) is moved to
    # its ring's sheet (consistency.py).
    ids, rface, rbary, rdist = repair_cut_off(p_skin, np.asarray(target.topology.edges), tface, vertices_out, ff,
                                              fine_topo.adjacency,
                                              np.asarray(target.topology.vertex_boundary, dtype=bool))
    tface[ids], tbary[ids], tdist[ids] = rface, rbary, rdist
    info["cut_off_repaired"] = int(ids.size)
    # A vertex on one of the target's own inner rims (mouth, eyes) goes to the fine rim point at the same
    # normalised arc length between the rim's corners, measured in source space (rims.py).
    ids, rface, rbary = rim_points_on_fine(pairs, target.topology, p_skin, lm_t, fine_topo, x_src,
                                           lm_rows @ x_src, ff)
    # The band inside those rims follows the rims' shift from their closest points (rims.py, carry_rim_shift).
    band = carry_rim_shift(ids, rface, rbary, tface, tbary, fine_q, target.topology.adjacency, rim_band_rings)
    info["rim_band_shifted"] = int(band.size)
    tface[ids], tbary[ids] = rface, rbary
    moved = np.concatenate([band, ids])
    tdist[moved] = np.linalg.norm(np.einsum("nk,nkd->nd", tbary[moved], vertices_out[ff[tface[moved]]])
                                  - p_skin[moved], axis=1)
    info["rim_matched"] = int(ids.size)
    rim_ids = ids
    d0, width = blend_start * target.diagonal, blend_width * target.diagonal
    reach_skin = reach_weight(tdist, d0, width)
    # A rim matched rim to rim is reached by construction, however far the fitted fine rim lies from it
    # (re-triangulated identity003 as it is, factor 1: its mouth corners' rim vertices 1-2 mm from their
    # fine rim points, reach 0.973-0.98, so 2-3% of the jaw's 2 cm lost there).
    reach_skin[rim_ids] = 1.0
    reach = np.zeros(len(target.vertices))
    reach[skin_ids] = reach_skin
    T = bary_rows(tface, tbary, ff, len(x_src), reach_skin, rows=skin_ids, nrows=len(target.vertices))
    on_src_fine = np.einsum("nk,nkd->nd", tbary, x_src[ff[tface]])
    source_map = _source_rows(on_src_fine, tface, tbary, ff, source, src_v, src_f, reach_skin, skin_ids,
                              len(target.vertices), fine_q.normals)

    # Target surface over the source's holes (a closed eye or mouth) follows the hole's rim harmonically.
    inner = _inner_rim_vertices(h)
    # More than a target median edge off the fine mesh, and not on a hole of the target's own (an open
    # target with the source's holes then keeps its barycentric rows: at most 3 entries each).
    over_hole = inside_source_holes(tface, tdist, ff, inner, target.median_edge) & \
        ~np.asarray(target.topology.vertex_boundary, dtype=bool)
    hole_filled = np.zeros(len(target.vertices), dtype=bool)
    if over_hole.any():
        (t_skin, c_skin), filled = harmonic_fill(over_hole, np.asarray(target.topology.faces),
                                                 [T.tocsr()[skin_ids], source_map.tocsr()[skin_ids]])
        hole_filled[skin_ids] = np.diff(t_skin.indptr) > 3
        if filled:
            put = sp.csr_matrix((np.ones(len(skin_ids)), (skin_ids, np.arange(len(skin_ids)))),
                                shape=(len(target.vertices), len(skin_ids)))
            T, source_map = put @ t_skin, (put @ c_skin).tocsr()
            reach[skin_ids] = np.minimum(np.asarray(t_skin.sum(axis=1)).ravel(), 1.0)
        info["hole_filled_vertices"] = filled
    face_under = np.where(covered[ff].all(axis=1), target.skin_faces[_face_under(vertices_out, ff, face, target)], -1)
    quality = _measure(vertices_out, ff, covered, target, face_under, lm_rows, lm_t, reach, exclude, d0, width,
                       info, time.perf_counter() - t0)
    rm = Remesh(h, vertices_out, None, S.tocsr(), T.tocsr(), target.vertices, None, face_under, quality,
                faces=target.faces)
    rm.source_map = source_map
    rm.source_faces = src_f
    rm.reach = reach
    rm.covered = covered
    rm.hole_filled = hole_filled
    rm.landmarks = pairs
    return rm


# Target vertices within this many edges of one of the target's own inner holes match by normal too.
HOLE_SIDE_RINGS = 3


def _near_inner_holes(topo, rings: int) -> np.ndarray:
    """(n,) bool: vertices within ``rings`` edges of an inner boundary loop of ``topo`` (not the largest
    loop, the outer rim)."""
    from scipy.sparse.csgraph import dijkstra

    n = topo.num_vertices
    if not topo.inner_loops:
        return np.zeros(n, dtype=bool)
    inner = np.concatenate(topo.inner_loops)
    hops = dijkstra(topo.adjacency, indices=inner, min_only=True, unweighted=True, limit=rings + 0.5)
    return np.isfinite(hops)


def _inner_rim_vertices(h) -> np.ndarray:
    """(Vn,) bool: finest-level vertices on an inner boundary loop (a hole: eyes, mouth), not the rim."""
    topo = h.topology(h.levels)
    out = np.zeros(topo.num_vertices, dtype=bool)
    for lp in topo.inner_loops:
        out[lp] = True
    return out


def _source_defaults(src_v, source_faces, source_landmarks, regions):
    """Faces, landmarks and regions of the source: as given, or the bundled ICT crop's."""
    from .. import data

    ict = src_v.shape[0] == data.ICT_VERTEX_COUNT
    f = None
    if source_faces is not None:
        f = np.asarray(source_faces, dtype=np.int64)
        if f.ndim != 2 or f.shape[1] != 3 or f.min() < 0 or f.max() >= len(src_v):
            raise ValueError(f"source_faces must be (F, 3) indices into the {len(src_v)} source vertices")
        ict = ict and f.shape == data.ict_face()[1].shape and np.array_equal(f, data.ict_face()[1])
    elif ict:
        f = data.ict_face()[1].astype(np.int64)
    lm = source_landmarks if source_landmarks is not None else (data.ict_landmarks() if ict else None)
    reg = regions if regions is not None else (data.ict_regions() if ict else None)
    if reg is not None:
        reg = {k: np.asarray(m, dtype=bool) for k, m in reg.items()}
        bad = [k for k, m in reg.items() if m.shape != (len(src_v),)]
        if bad:
            raise ValueError(f"regions {bad} must be ({len(src_v)},) bool masks of the source vertices")
    return f, lm, reg


def _check_spread(points: np.ndarray, diagonal: float) -> None:
    """The similarity needs 3 landmarks that are not (nearly) on one line."""
    sv = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    if sv.size < 2 or sv[1] < 1e-3 * diagonal:
        raise ValueError("the target landmarks lie (nearly) on one line; the alignment needs 3 that do not")


def _rows_on_fine(points: np.ndarray, fine_q: SurfaceQuery, n: int) -> sp.csr_matrix:
    """(K, n) barycentric rows of the closest fine-mesh point of each point (K, 3)."""
    face, _, bary, _ = fine_q.closest(points)
    return bary_rows(face, bary, fine_q.f, n)


def _fit_landmarks(pairs, lm_rows, lm_points, opts: FitOptions, fine_q: SurfaceQuery, target_q: SurfaceQuery,
                   src_v, target_v, fine_loops, target: TargetMesh):
    """The fit's landmark rows on the fine mesh (K', n) and their target points (K', 3): the given
    landmarks, then the lip contours' points (:func:`.contours.contour_points`), then the lid rims'
    fine vertices (:func:`.contours.rim_points`; rows and points times ``opts.rim_weight``, which
    weights them in the fit's squared landmark term). Also the names of the contours and rims used."""
    n = fine_q.v.shape[0]
    cs, ct, contours = contour_points(pairs, LIP_CONTOURS, opts.contour_samples, fine_q, target_q, src_v, target_v)
    rim_ids, rim_t, rims = np.zeros(0, dtype=np.int64), np.zeros((0, 3)), []
    if opts.rim_weight > 0:
        target_loops = [target.skin_index[np.asarray(lp)] for lp in target.topology.boundary_loops]
        rim_ids, rim_t, rims = rim_points(pairs, LID_CONTOURS, fine_loops, fine_q.v, src_v, target_loops, target_v)
    rim_rows = sp.csr_matrix((np.full(len(rim_ids), opts.rim_weight), (np.arange(len(rim_ids)), rim_ids)),
                             shape=(len(rim_ids), n))
    rows = sp.vstack([lm_rows, _rows_on_fine(cs, fine_q, n), rim_rows]).tocsr()
    return rows, np.vstack([lm_points, ct, opts.rim_weight * rim_t]), {"contours": contours, "rims": rims}


def _region_weights(source, regions, exclude, edges, stiff):
    """Data mask (Vn,) and edge stiffness (E,) from the excluded source regions (mask via S > 0.5)."""
    n = source.S.shape[0]
    mask = np.ones(n, dtype=bool)
    for name in exclude:
        mask &= ~((source.S @ regions[name].astype(np.float64)) > 0.5)
    w = np.where(~mask[edges[:, 0]] & ~mask[edges[:, 1]], stiff, 1.0)
    return mask, w


def _source_rows(points, tface, tbary, ff, source, src_v, src_f, reach, rows, nrows, fine_normals):
    """(V_t, V_s) barycentric point on the source's original surface per target vertex, times reach.

    points (n, 3) each target vertex's fine point in source space, on fine face tface (n,) of the fine
    mesh ``ff``, whose unit face normals in source space are ``fine_normals`` (Ff, 3). Its closest point on the source's surface, unless that one
    faces against the fine face (the other lip where the source's lips nearly touch: 0.2-0.6 mm apart by
    ICT's mouth corners): then the closest among the faces within 90 degrees of the fine face's normal.
    Measured (bench/RESULTS.md, 2026-12-25): 0-4 target vertices change per re-triangulated ICT identity,
    283 of the Lee Perry-Smith scan's 8,838; identity002 as it is, jaw open, worst vertex 6.76x -> 0.91x
    the same-topology result's."""
    if src_f is not None:
        q = shared_query(src_v, src_f)       # the source's own surface: built once per source
        face, _, bary, _ = q.closest(points)
        nf, _, nb, _ = q.closest(points, fine_normals[tface], min_cos=0.0)
        take = (nf >= 0) & (nf != face)
        face[take], bary[take] = nf[take], nb[take]
        return bary_rows(face, bary, src_f, len(src_v), reach, rows=rows, nrows=nrows)
    # Without the source faces: the fine point's S combination (<= 9 source vertices, rows sum to 1).
    fine_rows = bary_rows(tface, tbary, ff, source.S.shape[0], reach, rows=rows, nrows=nrows)
    return (fine_rows @ source.S).tocsr()


def _face_under(x, ff, vface, target: TargetMesh) -> np.ndarray:
    """(Ff,) skin face under each fine face's centroid, among the target faces its three vertices lie in
    (through the map: a closest-point search would jump to the other lip where the target
    self-intersects at the mouth corners, docs/design.md §9)."""
    cen = x[ff].mean(axis=1)
    best = np.full(len(ff), np.inf)
    out = vface[ff[:, 0]].copy()
    tv, skin = target.vertices, target.skin
    for k in range(3):
        cand = vface[ff[:, k]]
        tri = skin[cand]
        b = barycentric(cen, tv[tri[:, 0]], tv[tri[:, 1]], tv[tri[:, 2]])
        d = np.linalg.norm(np.einsum("nk,nkd->nd", b, tv[tri]) - cen, axis=1)
        better = d < best
        best[better] = d[better]
        out[better] = cand[better]
    return out


def _measure(x, ff, covered, target: TargetMesh, face_under, lm_rows, lm_t, reach, exclude, d0, width, info,
             seconds) -> CorrespondenceQuality:
    from ..remeshing.quality import face_min_angles, surface_distances

    d = surface_distances(x[covered], target.vertices, target.skin)
    on = face_under >= 0
    nf = np.cross(x[ff[:, 1]] - x[ff[:, 0]], x[ff[:, 2]] - x[ff[:, 0]])
    flipped = int(np.count_nonzero(np.einsum("ij,ij->i", nf[on], target.face_normals[face_under[on]]) < 0))
    ang = face_min_angles(x, ff)
    area = 0.5 * np.linalg.norm(nf, axis=1)
    degenerate = int(np.count_nonzero((ang < MIN_ANGLE_DEG) | (area <= 1e-12 * target.diagonal ** 2)))
    res = np.linalg.norm(lm_rows @ x - lm_t, axis=1)
    rs = reach[target.skin_index]
    return CorrespondenceQuality(
        fine_vertices=len(x), fine_faces=len(ff), covered=int(covered.sum()),
        distance_mean=float(d.mean()) if d.size else 0.0, distance_p99=float(np.percentile(d, 99)) if d.size else 0.0,
        distance_max=float(d.max()) if d.size else 0.0, median_edge=target.median_edge, diagonal=target.diagonal,
        flipped_faces=flipped, degenerate_faces=degenerate, min_angle_deg=float(ang.min()), landmarks=len(lm_t),
        landmark_mean=float(res.mean()), landmark_max=float(res.max()), reached=float(np.mean(rs >= 0.99)),
        reach_mean=float(rs.mean()), components=target.components, dropped_vertices=target.dropped_vertices,
        excluded=tuple(exclude), blend_start=d0, blend_width=width, seconds=seconds,
        cut_off_repaired=info.get("cut_off_repaired", 0), rim_matched=info.get("rim_matched", 0),
        rim_band_shifted=info.get("rim_band_shifted", 0), steps=info["steps"])
