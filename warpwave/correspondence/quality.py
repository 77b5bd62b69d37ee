"""Quality report of a correspondence (the figures issue 13 states its requirements in)."""
from __future__ import annotations

from dataclasses import dataclass, field, fields

__all__ = ["CorrespondenceQuality", "LIMITS"]

# ok is False (with the reason) when a figure passes its limit:
LIMITS = dict(
    distance_p99_edges=0.25,    # covered fine vertices off the target surface, p99, in target median edges
    flipped_fraction=0.005,     # fine faces turned against the target face under them
    landmark_max_rel=0.02,      # largest landmark residual, fraction of the target diagonal
    covered_fraction=0.5,       # fine vertices that found a valid target point
)


@dataclass(frozen=True)
class CorrespondenceQuality:
    """Measured quality of one correspondence (lengths in the target's units).

    fine_vertices / fine_faces: the shared connectivity; covered: fine vertices put on the target
    surface (the rest lie beyond the target's rim or have no compatible target surface; they keep the
    fitted position); distance_*: distance of the covered fine vertices to the target surface, absolute
    and ``*_edges`` in target median edges, ``*_rel`` in target bbox diagonals; flipped_faces: fine faces
    whose normal points away from the target face under their centroid; degenerate_faces: fine faces
    with an angle under 1 degree or zero area; landmark_mean / landmark_max: distance of each landmark's
    fine-mesh point to its target point (``*_rel``: fraction of the diagonal); reached: fraction of the
    skin component's vertices with reach weight >= 0.99, reach_mean its mean reach; components: target
    pieces, dropped_vertices: target vertices off the skin component (zero rows in T), excluded: source
    regions without a data term; seconds: wall time of the whole transfer; cut_off_repaired: target
    vertices whose closest fine point was cut off from their whole ring's and that were moved to the
    ring's sheet (:mod:`.consistency`); rim_matched: target vertices on the target's own mouth or eye
    rims matched to the source's rim by arc length between the rim's corners (:mod:`.rims`);
    rim_band_shifted: target vertices inside those rims moved with the match (:func:`.rims.carry_rim_shift`).
    """

    fine_vertices: int
    fine_faces: int
    covered: int
    distance_mean: float
    distance_p99: float
    distance_max: float
    median_edge: float
    diagonal: float
    flipped_faces: int
    degenerate_faces: int
    min_angle_deg: float
    landmarks: int
    landmark_mean: float
    landmark_max: float
    reached: float
    reach_mean: float
    components: int
    dropped_vertices: int
    excluded: tuple
    blend_start: float
    blend_width: float
    seconds: float
    cut_off_repaired: int = 0
    rim_matched: int = 0
    rim_band_shifted: int = 0
    steps: list = field(default_factory=list, compare=False)

    @property
    def distance_p99_edges(self) -> float:
        return self.distance_p99 / self.median_edge

    @property
    def distance_max_edges(self) -> float:
        return self.distance_max / self.median_edge

    @property
    def distance_max_rel(self) -> float:
        return self.distance_max / self.diagonal

    @property
    def landmark_max_rel(self) -> float:
        return self.landmark_max / self.diagonal

    @property
    def covered_fraction(self) -> float:
        return self.covered / self.fine_vertices

    @property
    def reasons(self) -> list[str]:
        out = []
        if self.distance_p99_edges > LIMITS["distance_p99_edges"]:
            out.append(f"fine vertices off the target surface: p99 {self.distance_p99_edges:.2f} median edges "
                       f"> {LIMITS['distance_p99_edges']}")
        if self.flipped_faces > LIMITS["flipped_fraction"] * self.fine_faces:
            out.append(f"{self.flipped_faces} fine faces flipped (> {100 * LIMITS['flipped_fraction']:.1f}% of "
                       f"{self.fine_faces})")
        if self.landmark_max_rel > LIMITS["landmark_max_rel"]:
            out.append(f"largest landmark residual {100 * self.landmark_max_rel:.2f}% of the diagonal "
                       f"> {100 * LIMITS['landmark_max_rel']:.0f}%")
        if self.covered_fraction < LIMITS["covered_fraction"]:
            out.append(f"only {100 * self.covered_fraction:.0f}% of the fine vertices found the target surface")
        return out

    @property
    def ok(self) -> bool:
        return not self.reasons

    def as_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "steps"}
        d.update(distance_p99_edges=self.distance_p99_edges, distance_max_rel=self.distance_max_rel,
                 landmark_max_rel=self.landmark_max_rel, covered_fraction=self.covered_fraction, ok=self.ok)
        d["excluded"] = list(self.excluded)
        return d

    def summary(self) -> str:
        e, dg = self.median_edge, self.diagonal
        lines = [
            f"correspondence: {self.fine_vertices} fine vertices / {self.fine_faces} faces, {self.seconds:.2f} s; "
            f"{self.covered} ({100 * self.covered_fraction:.1f}%) on the target surface",
            f"  distance to the target: mean {self.distance_mean / e:.3f}, p99 {self.distance_p99 / e:.3f}, "
            f"max {self.distance_max / e:.3f} median edges ({e:.4g}); max {100 * self.distance_max / dg:.3f}% of "
            f"the diagonal {dg:.4g}",
            f"  fine faces: {self.flipped_faces} flipped against the target, {self.degenerate_faces} degenerate; "
            f"min angle {self.min_angle_deg:.2f} deg",
            f"  {self.landmarks} landmarks: residual mean {self.landmark_mean:.4g}, max {self.landmark_max:.4g} "
            f"({100 * self.landmark_max / dg:.3f}% of the diagonal)",
            f"  target reached: {100 * self.reached:.1f}% of the skin vertices (mean reach {self.reach_mean:.3f}; "
            f"blend from {self.blend_start:.4g} over {self.blend_width:.4g}); skin = 1 of {self.components} "
            f"pieces, {self.dropped_vertices} vertices dropped (they keep the neutral)",
            f"  excluded source regions: {', '.join(self.excluded) or 'none'}; {self.cut_off_repaired} target vertices "
            f"cut off from their ring moved to its sheet, {self.rim_matched} on the target's own rims matched rim to "
            f"rim and {self.rim_band_shifted} inside them shifted with them; ok={self.ok}"
            + ("" if self.ok else " (" + "; ".join(self.reasons) + ")"),
        ]
        return "\n".join(lines)
