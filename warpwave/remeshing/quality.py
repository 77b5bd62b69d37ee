"""Quality report of a remesh: the figures the requirements are stated in (docs/design.md §9, issue 6)."""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ..mesh import MeshTopology
from .locate import locate

__all__ = ["RemeshQuality", "face_min_angles", "surface_distances", "boundary_offsets"]

MIN_ANGLE_DEG = 2.0       # the smallest fine-face angle the issue accepts


@dataclass(frozen=True)
class RemeshQuality:
    """Measured quality of one remesh (lengths in the mesh's units; ``*_rel`` divided by the bbox diagonal).

    loops_original / loops_fine: boundary loop counts; loops_kept: the fine loops correspond one to one
    to the original loops. faces_in_holes: fine faces whose parameter centroid lies in a filled hole
    (a face spanning the mouth or an eye). boundary_offset: largest 3D distance of a fine boundary
    vertex from the original boundary polyline. flipped_param: fine faces with non-positive signed area
    in the parameter domain (the map fine face -> original triangle reverses orientation).
    flipped_normals: fine faces whose 3D normal points away (dot < 0) from the original triangle under
    their centroid. min_angle_deg: smallest 3D angle of any fine face; faces_below_2deg: faces with an
    angle under 2 degrees. hausdorff_fine_to_orig / hausdorff_orig_to_fine: one-sided distances
    (fine vertices, face centroids and edge midpoints to the original surface; original vertices to
    the fine surface). neutral_round_trip: max |to_original(sample(neutral)) - neutral|, exactly 0
    by construction (displacements are mapped, anchored at the neutral): a check of that anchoring, not
    a measure of fit; fit_p99 is the measure of fit. fit_p99: 99th
    percentile of the plain position round trip |T S x - x| over original vertices, in median edges
    (what mapping positions instead of displacements would cost, docs/design.md §9).
    median_edge: median original edge length (the unit of round-trip errors). seconds / cpu_seconds:
    wall and process CPU time of the whole remesh. refinement_rounds: base rebuilds after the first.
    hausdorff_target: the fraction of the diagonal asked for. refinement_stop: why refinement ended
    ("met": no base face failed a must criterion, or only the fit criterion at its face cap;
    "max_refinements", "max_base_faces" or "max_fine_vertices": that bound, whose value is
    refinement_limit); base_faces_failing: base faces still failing a must criterion then.
    hole_fills: per inner loop, the virtual fill used for the flattening ("zipper", or "fan" where the
    zipper folded it). ``ok`` / ``reasons`` / ``notes``: the verdict (properties).
    """

    levels: int
    base_vertices: int
    base_faces: int
    fine_vertices: int
    fine_faces: int
    loops_original: int
    loops_fine: int
    loops_kept: bool
    faces_in_holes: int
    boundary_offset: float
    flipped_param: int
    flipped_normals: int
    min_angle_deg: float
    faces_below_2deg: int
    diagonal: float
    hausdorff_fine_to_orig: float
    hausdorff_orig_to_fine: float
    neutral_round_trip: float
    fit_p99: float
    median_edge: float
    refinement_rounds: int
    seconds: float
    cpu_seconds: float
    hausdorff_target: float = 0.004
    refinement_stop: str = "met"
    refinement_limit: int = 0
    base_faces_failing: int = 0
    hole_fills: tuple = ()

    @property
    def reasons(self) -> list[str]:
        """Why the remesh is not ok (empty when it is): every requirement the remesher refines for that
        the result still breaks, each as one sentence with its figure."""
        out = []
        if self.flipped_param:
            out.append(f"{self.flipped_param} fine faces are flipped through the map (parameter domain)")
        if self.flipped_normals:
            out.append(f"{self.flipped_normals} fine faces are flipped against the original triangle under them")
        if self.faces_in_holes:
            out.append(f"{self.faces_in_holes} fine faces span a hole")
        if self.faces_below_2deg or self.min_angle_deg < MIN_ANGLE_DEG:
            out.append(f"min angle {self.min_angle_deg:.2f} deg is under the {MIN_ANGLE_DEG:g} deg bound "
                       f"({self.faces_below_2deg} faces)")
        if self.hausdorff_rel > self.hausdorff_target:
            out.append(f"Hausdorff distance {100 * self.hausdorff_rel:.3f}% of the diagonal is over the target "
                       f"{100 * self.hausdorff_target:.3f}%")
        if not self.loops_kept or self.loops_fine != self.loops_original:
            out.append(f"boundary loops lost: {self.loops_original} original, {self.loops_fine} fine, "
                       f"one to one: {self.loops_kept}")
        if self.refinement_stop != "met" and self.base_faces_failing:
            out.append(f"refinement stopped at {self.refinement_stop}={self.refinement_limit} with "
                       f"{self.base_faces_failing} base faces still failing the criteria")
        return out

    @property
    def ok(self) -> bool:
        """True when no requirement is broken (see :attr:`reasons`)."""
        return not self.reasons

    @property
    def notes(self) -> list[str]:
        """What the remesher did differently from its usual method (not failures)."""
        out = []
        for k, kind in enumerate(self.hole_fills):
            if kind != "zipper":
                out.append(f"inner loop {k}: the zipper fill repeats a mesh edge or folds the flattening; a {kind} "
                           "fill was used for it")
        return out

    @property
    def hausdorff_rel(self) -> float:
        """Two-sided Hausdorff distance divided by the bounding-box diagonal."""
        return max(self.hausdorff_fine_to_orig, self.hausdorff_orig_to_fine) / self.diagonal

    def as_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["hausdorff_rel"] = self.hausdorff_rel
        d["ok"], d["reasons"], d["notes"] = self.ok, self.reasons, self.notes
        return d

    def summary(self) -> str:
        """A few human-readable lines with every figure."""
        d = self.diagonal
        return "\n".join([
            f"remesh: {self.levels} levels, base {self.base_faces} faces / {self.base_vertices} vertices, "
            f"fine {self.fine_faces} faces / {self.fine_vertices} vertices, {self.seconds:.2f} s "
            f"(CPU {self.cpu_seconds:.2f} s) "
            f"after {self.refinement_rounds} base refinement rounds",
            f"  boundary loops: {self.loops_original} original, {self.loops_fine} fine, kept={self.loops_kept}; "
            f"faces spanning a hole: {self.faces_in_holes}; fine boundary off the original boundary: "
            f"{self.boundary_offset:.2e}",
            f"  flipped faces: {self.flipped_param} (through the map), {self.flipped_normals} (normal vs "
            f"original triangle); min angle {self.min_angle_deg:.2f} deg, {self.faces_below_2deg} faces under 2 deg",
            f"  Hausdorff fine->orig {self.hausdorff_fine_to_orig:.4f} ({100 * self.hausdorff_fine_to_orig / d:.3f}% "
            f"of diagonal {d:.2f}), orig->fine {self.hausdorff_orig_to_fine:.4f} "
            f"({100 * self.hausdorff_orig_to_fine / d:.3f}%)",
            f"  neutral round trip max error {self.neutral_round_trip:.2e}; position round trip p99 "
            f"{100 * self.fit_p99:.1f}% of the median edge {self.median_edge:.4f}",
            "  ok" if self.ok else "  NOT OK: " + "; ".join(self.reasons),
        ] + [f"  note: {n}" for n in self.notes])


def face_min_angles(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """(F,) smallest interior angle of each 3D triangle, in degrees."""
    out = np.full(len(f), np.inf)
    for k in range(3):
        a = v[f[:, (k + 1) % 3]] - v[f[:, k]]
        b = v[f[:, (k + 2) % 3]] - v[f[:, k]]
        cos = np.einsum("ij,ij->i", a, b) / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-300)
        out = np.minimum(out, np.degrees(np.arccos(np.clip(cos, -1, 1))))
    return out


def surface_distances(p: np.ndarray, v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """(N,) distance of each point p (N, 3) to the triangle mesh (v, f) (libigl AABB)."""
    import igl

    d2, _, _ = igl.point_mesh_squared_distance(np.ascontiguousarray(p), np.ascontiguousarray(v),
                                               np.ascontiguousarray(f, dtype=np.int64))
    return np.sqrt(np.maximum(d2, 0))


def boundary_offsets(p: np.ndarray, v: np.ndarray, loops: list[np.ndarray]) -> np.ndarray:
    """(N,) distance of each 3D point to the nearest original boundary edge."""
    a = np.vstack([v[lp] for lp in loops])
    b = np.vstack([v[np.roll(lp, -1)] for lp in loops])
    ab = b - a
    t = np.clip(np.einsum("nkd,kd->nk", p[:, None, :] - a[None], ab) / np.einsum("kd,kd->k", ab, ab), 0, 1)
    q = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(p[:, None, :] - q, axis=-1).min(axis=1)


def loops_correspond(fine_topo: MeshTopology, loop_of: np.ndarray, n_orig: int) -> tuple[int, bool]:
    """Number of fine boundary loops and whether each lies on one original loop, all loops distinct."""
    fl = fine_topo.boundary_loops
    ids = []
    for lp in fl:
        u = np.unique(loop_of[lp])
        if len(u) != 1 or u[0] < 0:
            return len(fl), False
        ids.append(int(u[0]))
    return len(fl), len(fl) == n_orig and sorted(ids) == list(range(n_orig))


def centroid_faces(p: np.ndarray, fine_faces: np.ndarray, uv: np.ndarray, filled: np.ndarray) -> tuple:
    """Face of the hole-filled original mesh under each fine face's parameter centroid, and whether the
    centroid lies inside it: ``(tri (Ff,), inside (Ff,))``."""
    tri, _, inside = locate(uv, filled, p[fine_faces].mean(axis=1))
    return tri, inside


def flipped_normal_faces(x: np.ndarray, fine_faces: np.ndarray, v: np.ndarray, faces: np.ndarray,
                         tri: np.ndarray) -> np.ndarray:
    """Ids of fine faces whose 3D normal has a negative dot product with the normal of the original
    triangle ``tri`` (per fine face) their parameter centroid lies in: orientation through the map
    (docs/design.md §9: a closest-point test reports false flips where the ICT neutral self-intersects).
    Centroids in a hole fill (``tri >= len(faces)``) are not tested here (see ``faces_in_holes``)."""
    real = np.flatnonzero(tri < len(faces))
    t = tri[real]
    fr = fine_faces[real]
    nf = np.cross(x[fr[:, 1]] - x[fr[:, 0]], x[fr[:, 2]] - x[fr[:, 0]])
    no = np.cross(v[faces[t, 1]] - v[faces[t, 0]], v[faces[t, 2]] - v[faces[t, 0]])
    return real[np.einsum("ij,ij->i", nf, no) < 0]
