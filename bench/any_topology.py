"""Retarget quality onto faces of another topology (issue 13's ground truth) on several ICT identities.

    python -m bench.any_topology [--identities 0,1,2,3] [--factor 2] [--variants open,closed] [--edge 0.5]

For each identity ``i`` and variant, the target is ``neutral + factor (identity_i - neutral)``
re-triangulated by gpytoolbox's isotropic remesher to ``--edge`` cm edges (``closed``: the mouth and eye
holes filled first), as ``tests/conftest_correspond.py`` builds it for the suite (which uses identity000
alone). The bundled ICT landmarks are put on it, the generic neutral's remesh is corresponded to it
(``Remesh.transfer``) and the poses of :data:`bench.quality.POSES` are retargeted onto it. The reference
is ICT's linear model at the target's vertices (their barycentric points on the identity); the baseline
is the same-topology retarget onto the identity, sampled at the same points. Per pose: mean and max
relative error (mean|e| / mean|d|, max|e| / max|d|) of both, their ratios (the issue's bound: 1.5x),
faces flipped against the reference's own count, on the faces of ICT surface (a closed variant's
hole fills have no reference; the faces flipped there are reported apart), and the roughness of the
displacements against the reference's (:func:`roughness`, the largest difference between a vertex's
displacement and its ring's mean: where a worst vertex is far off but the roughness is the
reference's, the error is a smooth shift, not a spike). The correspondence's floor (``floor_*``): the
same two ratios for ICT's exact expression deltas sampled at the corresponded points (the target
neutral plus ``source_map @ delta``), so a retarget that reproduced ICT's model perfectly still has the
error of where the correspondence put each target vertex; where the floor is over the bound, the
correspondence alone is.

Prints a table and writes ``bench/out/any_topology.json``. Needs the ``test`` extra (gpytoolbox).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if __package__ in (None, ""):
    sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))          # the ground truth builder (conftest_correspond)

from bench.quality import errors, pose_frames  # noqa: E402
from bench.timing import command_line  # noqa: E402
from warpwave.data import ict_face  # noqa: E402

OUT = Path(__file__).resolve().parent / "out"
BOUND = 1.5              # the issue's bound on both ratios


def flipped(x0: np.ndarray, x: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(P,) faces of ``x`` (P, V, 3) turned against the same face of ``x0`` (V, 3)."""
    def normals(p):
        a, b, c = (p[..., faces[:, k], :] for k in range(3))
        return np.cross(b - a, c - a)
    return ((normals(x0)[None] * normals(x)).sum(axis=-1) < 0).sum(axis=-1)


def roughness(x0: np.ndarray, x: np.ndarray, faces: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(P,) largest |d - mean of d over the 1-ring| of the displacements d = x (P, V, 3) - x0 (V, 3), over
    the vertices ``mask`` (V,) bool whose ring lies in ``mask`` too: a spike or a tear shows here."""
    from warpwave.mesh import MeshTopology, edge_adjacency

    adj = edge_adjacency(MeshTopology.from_faces(faces, len(x0)).edges, len(x0))
    deg = np.maximum(np.asarray(adj.sum(axis=1)).ravel(), 1)
    inside = mask & (adj @ (~mask).astype(np.float64) == 0)
    out = []
    for xp in x:
        d = xp - x0
        out.append(np.linalg.norm(d - (adj @ d) / deg[:, None], axis=1)[inside].max())
    return np.asarray(out)


def study(remesh, identities=(0, 1, 2, 3), factor=2.0, variants=("open", "closed"), edge=0.5, progress=None,
          options=None):
    """One row per (identity, variant, pose); see the module docstring. options: the fit's
    :class:`~warpwave.correspondence.FitOptions` (None: the defaults)."""
    from conftest_correspond import gt_points, retriangulated_identity
    from warpwave.pipeline import FaceRetargeter

    v, f = ict_face()
    names, frames = pose_frames(v)
    delta = frames - v[None]
    rows = []
    for i in identities:
        name = f"identity{i:03d}"
        shapes = {"neutral": v, "faces": f, name: ict_face(name)[0]}
        same = None
        for variant in variants:
            t0 = time.perf_counter()
            truth = retriangulated_identity(shapes, closed=variant == "closed", identity=name, factor=factor,
                                            edge=edge)
            t1 = time.perf_counter()
            target = remesh.transfer(truth["vertices"], truth["faces"], truth["landmarks"], options=options)
            t2 = time.perf_counter()
            out = FaceRetargeter(remesh, target).retarget(frames)
            ident = truth["identity"]
            if same is None:
                same = remesh.retargeter(ident).retarget(frames)
            ref = np.stack([gt_points(truth, f, ident + d) for d in delta])
            base = np.stack([gt_points(truth, f, s) for s in same])
            ok, tv, tf = truth["gt_valid"], truth["vertices"], truth["faces"]
            mean, mx = errors(out[:, ok], ref[:, ok], tv[ok])
            bmean, bmx = errors(base[:, ok], ref[:, ok], tv[ok])
            # The reference exists on faces of ICT surface only (not on a closed variant's hole fills).
            real = ok[tf].all(axis=1)
            flips, ref_flips = flipped(tv, out, tf[real]), flipped(tv, ref, tf[real])
            flips_fill = flipped(tv, out, tf[~real])
            rough, rough_ref = roughness(tv, out, tf, ok), roughness(tv, ref, tf, ok)
            floor = np.stack([tv + target.source_map @ d for d in delta])
            fmean, fmx = errors(floor[:, ok], ref[:, ok], tv[ok])
            q = target.quality
            for p, pose in enumerate(names):
                rows.append({
                    "identity": i, "factor": factor, "variant": variant, "edge_cm": edge, "pose": pose,
                    "target_vertices": int(len(tv)), "rel_mean": float(mean[p]), "rel_max": float(mx[p]),
                    "same_rel_mean": float(bmean[p]), "same_rel_max": float(bmx[p]),
                    "mean_ratio": float(mean[p] / bmean[p]), "max_ratio": float(mx[p] / bmx[p]),
                    "flipped": int(flips[p]), "flipped_ref": int(ref_flips[p]), "flipped_on_fills": int(flips_fill[p]),
                    "roughness": float(rough[p]), "roughness_ref": float(rough_ref[p]),
                    "floor_mean_ratio": float(fmean[p] / bmean[p]), "floor_max_ratio": float(fmx[p] / bmx[p]),
                    "landmark_max_rel": float(q.landmark_max_rel), "correspondence_s": t2 - t1,
                    "build_target_s": t1 - t0})
            if progress:
                progress(i, variant)
    return rows


def fit_options(overrides):
    """FitOptions from ``FIELD=VALUE`` strings over the defaults (a tuple field takes comma-separated
    numbers). ValueError naming an unknown field."""
    from warpwave.correspondence import FitOptions

    base = FitOptions()
    fields = {f.name: getattr(base, f.name) for f in dataclasses.fields(FitOptions)}
    changes = {}
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or key not in fields:
            raise ValueError(f"--fit {item!r}: expected FIELD=VALUE with FIELD one of {sorted(fields)}")
        old = fields[key]
        if isinstance(old, tuple):
            changes[key] = tuple(float(x) for x in value.split(","))
        elif isinstance(old, str):
            changes[key] = value
        else:
            changes[key] = type(old)(value)
    return dataclasses.replace(base, **changes)


def print_table(rows: list[dict]) -> None:
    print(f"{'target':<22} {'pose':<16} {'mean':>7} {'same':>7} {'ratio':>6} {'max':>7} {'same':>7} {'ratio':>6} "
          f"{'flip':>5} {'ref':>4} {'fill':>4} {'rough':>6} {'floor':>11}")
    for r in rows:
        tag = f"id{r['identity']:03d} x{r['factor']:g} {r['variant']} ({r['target_vertices']})"
        mark = lambda x: "*" if x > BOUND else " "   # noqa: E731
        print(f"{tag:<22} {r['pose']:<16} {r['rel_mean']:>7.4f} {r['same_rel_mean']:>7.4f} {r['mean_ratio']:>5.2f}"
              f"{mark(r['mean_ratio'])} {r['rel_max']:>7.4f} {r['same_rel_max']:>7.4f} {r['max_ratio']:>5.2f}"
              f"{mark(r['max_ratio'])} {r['flipped']:>5d} {r['flipped_ref']:>4d} {r['flipped_on_fills']:>4d} "
              f"{r['roughness'] / r['roughness_ref']:>5.2f}x {r['floor_mean_ratio']:>5.2f}/{r['floor_max_ratio']:<5.2f}")
    within = sum(r["mean_ratio"] <= BOUND and r["max_ratio"] <= BOUND and r["flipped"] <= r["flipped_ref"]
                 for r in rows)
    print(f"* over the issue's {BOUND}x. Within the bound (mean, max and flips): {within} of {len(rows)} "
          "target-pose pairs.")
    over = [r for r in rows if r["mean_ratio"] > BOUND or r["max_ratio"] > BOUND]
    floor = sum(r["floor_mean_ratio"] > BOUND or r["floor_max_ratio"] > BOUND for r in over)
    print(f"floor: mean/max ratio of ICT's own deltas at the corresponded points. Of the {len(over)} pairs over "
          f"the bound, {floor} are over it on the floor too (the correspondence alone).")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--identities", default="0,1,2,3")
    ap.add_argument("--factor", type=float, default=2.0)
    ap.add_argument("--variants", default="open,closed")
    ap.add_argument("--edge", type=float, default=0.5)
    ap.add_argument("--levels", type=int, default=3)
    ap.add_argument("--fit", nargs="*", default=[], metavar="FIELD=VALUE",
                    help="FitOptions overrides, e.g. stiffness=100,50,20,10,5 iterations=4 (tuples comma-separated)")
    ap.add_argument("--out", default=str(OUT / "any_topology.json"))
    a = ap.parse_args(argv)
    from warpwave import remesh

    options = fit_options(a.fit)

    v, f = ict_face()
    rm = remesh(v, f, levels=a.levels)
    rows = study(rm, [int(x) for x in a.identities.split(",")], a.factor, tuple(a.variants.split(",")), a.edge,
                 progress=lambda i, var: print(f"identity{i:03d} {var} done", file=sys.stderr, flush=True),
                 options=options)
    print_table(rows)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"date": time.strftime("%Y-%m-%d"), "levels": a.levels, "fit": dataclasses.asdict(options),
            "command": command_line("python -m bench.any_topology", argv)}
    out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
