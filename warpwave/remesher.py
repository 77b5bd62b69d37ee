"""Remeshing an arbitrary open face mesh to subdivision connectivity, with a map back.

``remesh(vertices, faces, levels=3, base_faces=None)`` returns a :class:`Remesh`: a semi-regular
:class:`~warpwave.hierarchy.Hierarchy` whose finest vertices lie on the original surface, plus two
sparse linear maps between the original topology (V_orig vertices) and the fine one (Vn vertices):

- ``sample(frames)``: fine = S @ frames, S (Vn, V_orig), barycentric embedding of each fine vertex in
  the original triangle (or boundary edge) it lies on;
- ``to_original(frames, neutral)``: ``neutral + T @ (frames - S @ neutral)``, T (V_orig, Vn) the
  barycentric location of each original vertex in the fine mesh, so displacements from the neutral
  are mapped and the neutral itself comes back exactly.

Method (docs/design.md §9): inner holes filled virtually by a zipper strip, the disk flattened by
mean-value Tutte and SLIM with the rim on a circle, a quality constrained base triangulation of the
parameter domain (Triangle) sized to even 3D area, subdivided in the parameter domain (boundary
midpoints by arc length, the shift spread inward), and every parameter point mapped to the surface.
Base faces that break the Hausdorff target, or hold a fine face flipped against the original
triangle under it, spanning a hole or with an angle under 2 degrees, are refined and the base
rebuilt (a few rounds); so are, while the base stays under a face cap, base faces holding an
original vertex whose position round trip ``|T S x - x|`` exceeds half a median edge (the lip
corners, where expressions move most). Refinement is bounded: the base never grows past
``max_base_faces`` (4 x the target) and a fine level over ``max_fine_vertices`` is refused with a
ValueError before it is built. Given example frames (``examples=``), the inner loops where their
displacements vary fastest (lids, lips) are sampled up to 4x denser, which puts more of the fine mesh
there (:mod:`warpwave.remeshing.motion`; measured on ICT, 3 levels: blink round trip mean 0.058 ->
0.018 and max 0.130 -> 0.062 of the largest displacement, where 680 base faces without examples
leave 0.057 / 0.130).

Deterministic, and not at the mercy of float noise: the same input gives the same base mesh and maps,
and so does the same face written with 6 decimals and read back, or moved by a random 1e-7 of its
diagonal (tests/test_remesh_robust.py). Ties in the hole fill are taken within a tolerance (a
symmetric face has exact ties), Triangle's input points are snapped to a grid of 2^-11 of the domain
and its faces put in a canonical order. A base decision changes only where noise carries one of those
values across a grid line or tolerance, with a probability of about noise / grid per value.

Honest: ``Remesh.quality.ok`` says whether the result meets every requirement (no flipped fine face,
none spanning a hole, no angle under 2 degrees, Hausdorff under the target, every boundary loop kept,
refinement not stopped by a bound with criteria failing), ``quality.reasons`` says which fail, and
``remesh`` warns (:class:`RemeshQualityWarning`) when it is not ok. Where the zipper fill of a hole
would fold the flattening (it repeats a mesh edge), a fan around a virtual centre is used for that hole
and ``quality.notes`` says so; the "may not be a disk with holes" error is left for a map that folds
with fans everywhere.

Needs the ``remesh`` extra: libigl (SLIM, distance queries) and ``triangle``.

Supported input: one connected, manifold, oriented, open triangle mesh of genus 0 (a disk with any
number of holes), no zero-area faces. Closed meshes, several pieces, non-manifold elements, handles
and degenerate faces raise ValueError.
"""
from __future__ import annotations

import time
import warnings

import numpy as np
import scipy.sparse as sp

from .checks import check_int
from .hierarchy import Hierarchy
from .mesh import face_areas, validate_vertices
from .remeshing import quality as q
from .remeshing.arcs import LoopArcs
from .remeshing.base import BaseBuilder, BaseMesh, sample_boundary
from .remeshing.checks import check_mesh
from .remeshing.fine import fine_parameter_points, inverse_map, surface_map
from .remeshing.flatten import flatten, hole_corners, loop_lengths, signed_areas
from .remeshing.locate import locate
from .remeshing.motion import loop_refinement

__all__ = ["remesh", "Remesh", "RemeshQuality", "RemeshQualityWarning", "semi_regular_remesh", "fine_vertex_count"]

RemeshQuality = q.RemeshQuality

FIT_TARGET = 0.5                  # median edges, see _bad_base_faces
FACE_CAP = 1.5                    # the fit criterion stops refining at FACE_CAP * base_faces
# The ICT face meets Hausdorff 0.5% with 150-300 base faces (docs/design.md §9); start low in that range so
# that refinement rounds have room to add faces and the result stays in it.
DEFAULT_BASE_FACES = 180
DEFAULT_FACE_CAP = 300
BASE_FACE_BOUND = 4               # refinement never grows the base past 4 * base_faces (max_base_faces)
# ~2 kB of peak memory per fine face were measured (ICT crop, 5 levels: 191,488 faces, 540 MB RSS), so
# 500k fine vertices (~1M faces) is about 2 GB; ICT at 6 levels (~390k vertices) stays under it.
DEFAULT_MAX_FINE_VERTICES = 500_000


class RemeshQualityWarning(UserWarning):
    """A remesh was returned whose quality is not ok (``Remesh.quality.reasons`` says why)."""


class Remesh:
    """A semi-regular remesh of an open mesh, with sparse maps to and from the original topology.

    Attributes
    ----------
    hierarchy : Hierarchy, levels 0..n (base = level 0).
    vertices : (Vn, 3) float64 finest-level positions, on the original surface.
    params : (Vn, 2) float64 parameter point of each fine vertex.
    S : (Vn, V_orig) CSR float64, rows sum to 1 (``sample``).
    T : (V_orig, Vn) CSR float64, rows sum to 1 (``to_original``).
    neutral : (V_orig, 3) float64, the mesh the remesh was built from.
    base : the 2D base triangulation (parameter points ``base.uv``, faces ``base.faces``).
    face_under : (Ff,) int64 original face under each finest face's parameter centroid (the triangle
        it maps into; an index >= the original face count means a hole fill).
    quality : RemeshQuality.
    faces : (F_orig, 3) int32 faces of the original topology (None if not known).
    """

    def __init__(self, hierarchy, vertices, params, S, T, neutral, base, face_under, quality, faces=None):
        self.hierarchy = hierarchy
        self.vertices = vertices
        self.params = params
        self.S = S
        self.T = T
        self.neutral = neutral
        self.base = base
        self.face_under = face_under
        self.quality = quality
        self.faces = None if faces is None else np.asarray(faces, dtype=np.int32)

    @property
    def num_original(self) -> int:
        return int(self.S.shape[1])

    @property
    def num_fine(self) -> int:
        return int(self.S.shape[0])

    def sample(self, frames) -> np.ndarray:
        """Frames of the original topology, (V_orig, 3) or (F, V_orig, 3) -> (Vn, 3) / (F, Vn, 3)
        float64 (the rank of the input is kept)."""
        x = validate_vertices(frames, self.num_original, name="frames")
        out = _apply(self.S, x)
        return out[0] if x.ndim == 2 else out

    def to_original(self, frames, neutral=None) -> np.ndarray:
        """Fine frames (Vn, 3) or (F, Vn, 3) -> (V_orig, 3) / (F, V_orig, 3) (rank kept):
        ``neutral + T @ (frames - S @ neutral)``.

        neutral: (V_orig, 3) of the original topology; defaults to the mesh the remesh was built from.
        """
        x = validate_vertices(frames, self.num_fine, name="frames")
        n = self.neutral if neutral is None else validate_vertices(neutral, self.num_original, name="neutral",
                                                                   batch=False)
        d = (x.reshape(-1, self.num_fine, 3) if x.ndim == 2 else x) - (self.S @ n)[None]
        out = n[None] + _apply(self.T, d)
        return out[0] if x.ndim == 2 else out

    def round_trip_errors(self, frames, neutral=None) -> np.ndarray:
        """(F, V_orig) per-vertex distance ``|to_original(sample(x)) - x|`` of original-topology frames."""
        x = validate_vertices(frames, self.num_original, name="frames")
        x = x.reshape(-1, self.num_original, 3) if x.ndim == 2 else x
        return np.linalg.norm(self.to_original(self.sample(x), neutral) - x, axis=-1)

    def round_trip_p99(self, frames, neutral=None) -> np.ndarray:
        """(F,) 99th percentile of the round-trip vertex error divided by the median original edge."""
        return np.percentile(self.round_trip_errors(frames, neutral), 99, axis=1) / self.quality.median_edge

    def frame_checks(self, frame, faces) -> dict:
        """Flip and sliver check of one original-topology frame carried to the fine mesh by ``sample``.

        frame: (V_orig, 3), e.g. an identity or expression sharing the topology; faces: the original
        (F, 3) faces. Returns ``{"flipped_normals": int, "min_angle_deg": float}``, the first counted
        through the map (each fine face against the original triangle under it, in this frame).
        """
        x = validate_vertices(frame, self.num_original, name="frame", batch=False)
        ff = self.hierarchy.faces(self.hierarchy.levels)
        xf = self.sample(x)
        flipped = q.flipped_normal_faces(xf, ff, x, np.asarray(faces), self.face_under)
        return {"flipped_normals": int(flipped.size), "min_angle_deg": float(q.face_min_angles(xf, ff).min())}

    def retargeter(self, target_vertices, target_faces=None, landmarks=None, **options):
        """The public pipeline: frames of this remesh's original topology -> frames of the target's.

        See :class:`warpwave.pipeline.FaceRetargeter` (shapes, options, the residual level)."""
        from .pipeline import FaceRetargeter
        return FaceRetargeter.build(self, target_vertices, target_faces, landmarks, **options)

    def transfer(self, vertices, faces, landmarks=None, **options) -> "Remesh":
        """This remesh's connectivity put on another face of any topology (docs/design.md §11).

        See :func:`warpwave.correspondence.transfer`."""
        from .correspondence import transfer
        return transfer(self, vertices, faces, landmarks, **options)

    def __repr__(self) -> str:
        return (f"Remesh(levels={self.hierarchy.levels}, base_faces={self.hierarchy.faces(0).shape[0]}, "
                f"fine_vertices={self.num_fine}, original_vertices={self.num_original})")


def semi_regular_remesh(hierarchy: Hierarchy, vertices) -> Remesh:
    """A mesh that already has subdivision connectivity in warpwave's vertex order (e.g. recognised by
    :meth:`Hierarchy.from_finest`) as its own :class:`Remesh`: identity maps, so ``sample`` and
    ``to_original`` return the frames as they are and the residual level is zero.

    vertices : (Vn, 3) float, the finest-level positions. No parameterisation, base or quality."""
    v = validate_vertices(vertices, hierarchy.num_vertices(), name="vertices", batch=False)
    eye = sp.identity(v.shape[0], format="csr")
    ff = hierarchy.faces(hierarchy.levels)
    return Remesh(hierarchy, v, None, eye, eye, v, None, np.arange(ff.shape[0], dtype=np.int64), None, faces=ff)


def _apply(m: sp.csr_matrix, x: np.ndarray) -> np.ndarray:
    """m (R, C) applied to every frame of x ((C, 3) or (F, C, 3)) -> (F, R, 3) float64.

    One product per frame, straight on its (C, 3) block: stacking the frames as (C, 3F) columns would
    need two transposed copies of the whole batch, which cost more than the products (measured on the
    ICT face, 64 frames: 28 ms stacked, 10 ms per frame; the sums are the same, bit for bit)."""
    x = x.reshape(-1, x.shape[-2], 3)
    out = np.empty((x.shape[0], m.shape[0], 3))
    for f in range(x.shape[0]):
        out[f] = m @ x[f]
    return out


def remesh(vertices, faces, levels: int = 3, base_faces: int | None = None, *,
           hausdorff_target: float = 0.004, max_refinements: int = 6, max_base_faces: int | None = None,
           max_fine_vertices: int = DEFAULT_MAX_FINE_VERTICES, warn: bool = True, examples=None) -> Remesh:
    """Remesh an open manifold triangle mesh (a disk with holes) to subdivision connectivity.

    Parameters
    ----------
    vertices : (V, 3) float, faces : (F, 3) int, counter-clockwise seen from the front.
    levels : refinements of the base (>= 1).
    base_faces : target number of base faces (default 180, with refinement capped at 300 faces); the
        result is near it, plus the faces added by refinement rounds.
    hausdorff_target : refine base faces until the Hausdorff distance (both ways) is under this
        fraction of the bounding-box diagonal (and no fine face is flipped, spans a hole or has an
        angle under 2 degrees), at most ``max_refinements`` rounds. Base faces where an original
        vertex's position round trip exceeds half a median edge are refined too, while the base
        stays under 1.5 * base_faces (300 by default).
    max_base_faces : refinement never grows the base past this many faces (default
        ``4 * base_faces``, 720 for the default target, or twice the first base if that is larger,
        as ``examples`` can make it); where it would, refinement stops and the quality says so (not
        ok if the criteria still fail).
    max_fine_vertices : bound on the finest level's vertex count (its memory: about 2 kB per fine
        face were measured). A first base that already exceeds it at ``levels`` raises ValueError
        before the fine level is built; refinement stops short of it (as for ``max_base_faces``).
    examples : optional (E, V, 3) or (V, 3) frames of the input's topology (expressions): the inner loops
        (lids, lips) where their displacements vary fastest get up to 4x the boundary samples, so more
        of the semi-regular mesh goes where the motion concentrates (:mod:`warpwave.remeshing.motion`).
    warn : issue a :class:`RemeshQualityWarning` when the result is not ok (a caller that reports
        ``quality.reasons`` itself, such as the CLI, passes False).

    Returns a :class:`Remesh` whose ``quality.ok`` says whether every requirement holds (and
    ``quality.reasons`` why not); when it is not ok, a :class:`RemeshQualityWarning` is issued with the
    reasons. ValueError on unsupported input (see the module docstring) or a bound exceeded.
    """
    t0 = (time.perf_counter(), time.process_time())
    if not (np.isfinite(hausdorff_target) and hausdorff_target > 0):
        raise ValueError(f"hausdorff_target must be a positive fraction of the diagonal, got {hausdorff_target!r}")
    _check_count("max_refinements", max_refinements, 0)
    _check_count("levels", levels, 1)
    n_target = DEFAULT_BASE_FACES if base_faces is None else int(base_faces)
    if n_target < 2:
        raise ValueError(f"base_faces must be >= 2, got {base_faces!r}")
    face_bound = BASE_FACE_BOUND * n_target if max_base_faces is None else max_base_faces
    _check_count("max_base_faces", face_bound, 2)
    _check_count("max_fine_vertices", max_fine_vertices, 3)
    if n_target > face_bound:
        raise ValueError(f"base_faces={n_target} exceeds max_base_faces={face_bound}; raise max_base_faces or "
                         "lower base_faces")
    levels = int(levels)
    v, f, topo = check_mesh(vertices, faces)
    if examples is not None:
        examples = validate_vertices(examples, v.shape[0], name="examples")
        examples = examples.reshape(-1, v.shape[0], 3)
    ctx = _Context.build(v, f, topo)
    factor = None if examples is None else loop_refinement(v, f, topo.boundary_loops, ctx.outer, examples, ctx.area3)
    builder = ctx.builder(ctx.area3.sum() / n_target, factor)
    base = _base_near_count(builder, 1.0 / n_target, n_target)
    if max_base_faces is None:
        # Example-driven loop sampling can make the first base larger than the target; the bound is on
        # what refinement adds.
        face_bound = max(face_bound, 2 * len(base.faces))
    nv = fine_vertex_count(base.faces, levels)
    if nv > max_fine_vertices:
        raise ValueError(f"levels={levels} on a base of {len(base.faces)} faces gives {nv:,} fine vertices "
                         f"({len(base.faces) * 4 ** levels:,} faces), over max_fine_vertices={max_fine_vertices:,}; "
                         "lower levels or base_faces, or raise max_fine_vertices")
    cap = DEFAULT_FACE_CAP if base_faces is None else int(FACE_CAP * n_target)
    rounds = 0
    stop = "met"
    while True:
        fine = _fine(ctx, base, levels)
        checks = _assess(ctx, fine, levels)
        must, fit = _bad_base_faces(ctx, base, checks, levels, hausdorff_target)
        if must.size == 0 and fit.size == 0:
            break
        if rounds >= max_refinements:
            stop = "max_refinements"
            break
        finer = builder.refine(base, np.union1d(must, fit))
        if len(finer.faces) > cap:
            # The fit criterion is a nicety and may not push the base past the cap; the others must hold.
            if must.size == 0:
                break
            finer = builder.refine(base, must)
        if len(finer.faces) > face_bound:
            stop = "max_base_faces"
            break
        if fine_vertex_count(finer.faces, levels) > max_fine_vertices:
            stop = "max_fine_vertices"
            break
        base = finer
        rounds += 1
    limits = dict(max_refinements=max_refinements, max_base_faces=face_bound, max_fine_vertices=max_fine_vertices)
    quality = _measure(ctx, base, fine, checks, levels, rounds, t0, hausdorff_target=hausdorff_target,
                       stop=stop, stop_limit=limits.get(stop, 0), failing=int(must.size))
    if warn and not quality.ok:
        warnings.warn(RemeshQualityWarning("remesh is not ok: " + "; ".join(quality.reasons)), stacklevel=2)
    return Remesh(fine["hierarchy"], fine["x"], fine["p"], fine["S"], fine["T"], v, base, fine["centroid_tri"],
                  quality, faces=f)


def _check_count(name: str, value, lowest: int) -> None:
    check_int(name, value, lowest)


def fine_vertex_count(base_faces: np.ndarray, levels: int) -> int:
    """Vertices of the semi-regular mesh ``levels`` refinements above the base (F0, 3): each level adds
    one vertex per edge (V' = V + E, E' = 2E + 3F, F' = 4F), computed before anything is allocated."""
    f = np.asarray(base_faces)
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    nv, ne, nf = len(np.unique(f)), len(np.unique(e, axis=0)), len(f)
    for _ in range(levels):
        nv, ne, nf = nv + ne, 2 * ne + 3 * nf, 4 * nf
    return int(nv)


class _Context:
    """Everything about the original mesh that does not depend on the base: loops, fills, flattening."""

    @classmethod
    def build(cls, v, f, topo):
        c = cls()
        c.v, c.f, c.topo = v, f, topo
        loops = topo.boundary_loops
        c.outer = int(np.argmax(loop_lengths(v, loops)))
        c.holes = [l for l in range(len(loops)) if l != c.outer]
        c.uv_filled, c.fills, c.fill_kinds = flatten(v, f, loops, c.outer)
        c.filled = np.vstack([f] + c.fills).astype(np.int32)
        c.uv = c.uv_filled[:v.shape[0]]           # the real vertices (fans add virtual centres after them)
        c.arcs = LoopArcs.build(v, loops)
        c.area3 = face_areas(v, f)
        c.orig_loop = np.full(v.shape[0], -1, dtype=np.int64)
        for l, lp in enumerate(loops):
            c.orig_loop[lp] = l
        c.diagonal = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
        c.median_edge = float(np.median(np.linalg.norm(v[topo.edges[:, 0]] - v[topo.edges[:, 1]], axis=1)))
        return c

    def builder(self, area_target: float, loop_factor: np.ndarray | None = None) -> BaseBuilder:
        """Boundary sampled at the edge length of an equilateral triangle of the target area; hole
        corners kept, at least 3 base edges per hole side and 8 on the rim. ``loop_factor`` (L,)
        divides a loop's spacing and multiplies its minimum pieces (see :mod:`.remeshing.motion`)."""
        spacing = np.sqrt(4 * area_target / np.sqrt(3))
        loops = self.arcs.loops
        k = np.ones(len(loops)) if loop_factor is None else np.asarray(loop_factor, dtype=np.float64)
        anchors, pieces = [], []
        for l, lp in enumerate(loops):
            if l == self.outer:
                anchors.append(np.array([0.0]))
                pieces.append(8)
            else:
                i, j = hole_corners(self.v, lp)
                anchors.append(self.arcs.vertex_arc(l)[[i, j]])
                pieces.append(int(round(3 * k[l])))
        samples = sample_boundary(self.arcs, anchors, spacing / k, pieces)
        # Budget: each face's share of the total 3D area, so the base area target is 1 / base_faces.
        return BaseBuilder(self.uv_filled, self.f, self.area3 / self.area3.sum(), self.arcs, samples, self.fills,
                           self.holes)



def _base_near_count(builder: BaseBuilder, area_target: float, n_target: int) -> BaseMesh:
    """Adjust the area target a few times so the base face count lands near ``n_target``."""
    best = None
    a = area_target
    for _ in range(5):
        base = builder.triangulate(a)
        n = len(base.faces)
        if best is None or abs(n - n_target) < abs(len(best.faces) - n_target):
            best = base
        if abs(n - n_target) <= 0.05 * n_target:
            break
        a *= n / n_target
    return best


def _fine(ctx: _Context, base: BaseMesh, levels: int) -> dict:
    h = Hierarchy.from_base(base.faces, levels)
    p, loop, s = fine_parameter_points(h, base, ctx.arcs, ctx.uv)
    S = surface_map(p, loop, s, ctx.uv, ctx.f, ctx.arcs)
    x = S @ ctx.v
    T = inverse_map(p, loop, s, h.faces(levels), ctx.uv, ctx.orig_loop, ctx.arcs)
    tri, inside = q.centroid_faces(p, h.faces(levels), ctx.uv_filled, ctx.filled)
    return dict(hierarchy=h, p=p, loop=loop, s=s, S=S.tocsr(), T=T.tocsr(), x=x,
                centroid_tri=tri, centroid_inside=inside)


def _assess(ctx: _Context, fine: dict, levels: int) -> dict:
    """Per-face and per-vertex checks of one fine mesh (see :class:`RemeshQuality` for their meaning).

    d_orig: (V_orig,) distance of each original vertex to the fine surface; d_face: (Ff,) largest
    distance to the original surface of each fine face's centroid and edge midpoints; angle: (Ff,)
    smallest angle; flip_param, flip_normal, in_hole: (Ff,) bool; fit: (V_orig,) ``|T S x - x|``
    (positions, not displacements, through the round trip).
    """
    topo = fine["hierarchy"].topology(levels)
    ff = topo.faces
    x = fine["x"]
    mids = 0.5 * (x[topo.edges[:, 0]] + x[topo.edges[:, 1]])
    d_mid = q.surface_distances(np.vstack([x[ff].mean(axis=1), mids]), ctx.v, ctx.f)
    d_face = np.maximum(d_mid[:len(ff)], d_mid[len(ff) + topo.face_edges].max(axis=1))
    flip_normal = np.zeros(len(ff), dtype=bool)
    flip_normal[q.flipped_normal_faces(x, ff, ctx.v, ctx.f, fine["centroid_tri"])] = True
    return dict(d_orig=q.surface_distances(ctx.v, x, ff), d_face=d_face, angle=q.face_min_angles(x, ff),
                fit=np.linalg.norm(fine["T"] @ x - ctx.v, axis=1),
                flip_param=signed_areas(fine["p"], ff) <= 0, flip_normal=flip_normal,
                in_hole=fine["centroid_inside"] & (fine["centroid_tri"] >= ctx.f.shape[0]))


def _bad_base_faces(ctx: _Context, base: BaseMesh, checks: dict, levels: int, target: float):
    """Base faces to refine, as ``(must, fit)`` id arrays.

    must: under them either one-sided distance exceeds ``target * diagonal``, or a fine face is
    flipped (through the map or by its normal), spans a hole, or has an angle under 2 degrees. Flips
    and slivers happen where the surface turns fast inside one fine face (the lip roll at the mouth
    corners); smaller faces there cure them.
    fit: they hold an original vertex whose position round trip ``|T S x - x|`` exceeds
    ``FIT_TARGET`` median edges: the dense, tightly curved lip corners, where expressions move most.
    """
    limit = target * ctx.diagonal
    bad_fine = (checks["d_face"] > limit) | (checks["angle"] < q.MIN_ANGLE_DEG) | checks["flip_param"] | \
        checks["flip_normal"] | checks["in_hole"]
    # Children of base face b are fine faces 4**n * b .. 4**n * (b + 1) - 1.
    must = [np.flatnonzero(bad_fine) >> (2 * levels)]
    bad_o = np.flatnonzero(checks["d_orig"] > limit)
    if bad_o.size:
        must.append(locate(base.uv, base.faces, ctx.uv[bad_o])[0])
    bad_fit = np.flatnonzero(checks["fit"] > FIT_TARGET * ctx.median_edge)
    fit = locate(base.uv, base.faces, ctx.uv[bad_fit])[0] if bad_fit.size else np.zeros(0, dtype=np.int64)
    return np.unique(np.concatenate(must)), np.unique(fit)


def _measure(ctx: _Context, base: BaseMesh, fine: dict, checks: dict, levels: int, rounds: int,
             t0: tuple, *, hausdorff_target: float, stop: str, stop_limit: int, failing: int) -> RemeshQuality:
    h = fine["hierarchy"]
    x = fine["x"]
    n_loops, kept = q.loops_correspond(h.topology(levels), fine["loop"], len(ctx.arcs.loops))
    bnd = np.flatnonzero(fine["loop"] >= 0)
    back = fine["T"] @ (fine["S"] @ ctx.v - fine["S"] @ ctx.v) + ctx.v
    return RemeshQuality(
        levels=levels, base_vertices=int(base.uv.shape[0]), base_faces=int(base.faces.shape[0]),
        fine_vertices=int(x.shape[0]), fine_faces=int(h.faces(levels).shape[0]),
        loops_original=len(ctx.arcs.loops), loops_fine=n_loops, loops_kept=bool(kept),
        faces_in_holes=int(checks["in_hole"].sum()),
        boundary_offset=float(q.boundary_offsets(x[bnd], ctx.v, ctx.arcs.loops).max()) if bnd.size else 0.0,
        flipped_param=int(checks["flip_param"].sum()), flipped_normals=int(checks["flip_normal"].sum()),
        min_angle_deg=float(checks["angle"].min()),
        faces_below_2deg=int(np.count_nonzero(checks["angle"] < q.MIN_ANGLE_DEG)),
        diagonal=ctx.diagonal, hausdorff_fine_to_orig=float(checks["d_face"].max()),
        hausdorff_orig_to_fine=float(checks["d_orig"].max()), neutral_round_trip=float(np.abs(back - ctx.v).max()),
        fit_p99=float(np.percentile(checks["fit"], 99) / ctx.median_edge), median_edge=ctx.median_edge,
        refinement_rounds=rounds, seconds=time.perf_counter() - t0[0],
        cpu_seconds=time.process_time() - t0[1], hausdorff_target=hausdorff_target, refinement_stop=stop,
        refinement_limit=stop_limit, base_faces_failing=failing, hole_fills=tuple(ctx.fill_kinds))
