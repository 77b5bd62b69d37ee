"""Retarget quality (not speed) on ICT identities: warpwave against deformation transfer.

    python -m bench.quality [--identities 0,1,2,3] [--factors 1,2] [--levels 3] [--no-intersections]

For each target ``neutral + k (identity_i - neutral)`` (k in ``--factors``) and each of the key poses
in :data:`POSES` (those the bundled ICT shapes can build), the source pose on the generic neutral is
retargeted by

- ``warpwave``: ``Remesh.retargeter`` with its defaults (residual level and contact band on, region frames, global
  details, ``scale="length"``),
- ``warpwave-nores``: the same with ``residual=False`` (the paper's map alone),
- ``DT``: :class:`warpwave.baselines.DeformationTransfer` (Sumner & Popovic, uniform weights),

and compared with ICT's own linear model, ``target + delta`` (ICT's expression deltas are identity
independent, so that is the model's transfer; it is a reference, not a capture). Per pose: mean and
max relative error (mean|e| / mean|d|, max|e| / max|d|), the lid and lip gaps (median distance between
the two sides of each hole, :mod:`warpwave.contacts`) against the reference's, at the holes' boundaries
and at the lid margin (:data:`MARGIN_RING`), and self-intersecting faces against the reference's own
count.

Prints a table and writes ``bench/out/quality.json``.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from warpwave.data import ict_face  # noqa: E402

OUT = Path(__file__).resolve().parent / "out"

# The issue's 12 key poses, where the bundled ICT shapes can build them (weights on ICT shapes).
# Missing upstream shapes here: mouthPress, mouthFunnel, mouthRoll, eyeSquint, mouthDimple,
# mouthStretch, jaw/mouth sideways; their places are taken by the nearest bundled poses.
POSES = {
    "blink": {"eyeBlink_L": 1, "eyeBlink_R": 1},
    "blink_L": {"eyeBlink_L": 1},
    "jaw_open": {"jawOpen": 1},
    "jaw_open+pucker": {"jawOpen": 0.6, "mouthPucker": 1},
    "pucker": {"mouthPucker": 1},
    "smile": {"mouthSmile_L": 1, "mouthSmile_R": 1},
    "smile_L": {"mouthSmile_L": 1},
    "frown": {"mouthFrown_L": 1, "mouthFrown_R": 1},
    "crying": {"mouthFrown_L": 1, "mouthFrown_R": 1, "browInnerUp_L": 1, "browInnerUp_R": 1},
    "brow_down": {"browDown_L": 1, "browDown_R": 1},
    "surprise": {"browInnerUp_L": 1, "browInnerUp_R": 1, "jawOpen": 0.5},
    "cheek_puff": {"cheekPuff_L": 1, "cheekPuff_R": 1},
}
METHODS = ("warpwave", "warpwave-nores", "DT")
# The lid margin: ICT's lid landmarks (mp68_36-47) lie this many edge rings out from its eye holes, whose
# boundary rolls into the eye socket. A blink closes the lids there to 10-14% of their opening on the
# reference (to 62-74% at the hole boundary), so the margin gap relative to the reference's is a ratio of
# two small numbers; the summary also gives the difference as a fraction of the neutral opening.
MARGIN_RING = 2


def pose_frames(neutral: np.ndarray) -> tuple[list[str], np.ndarray]:
    """(names, (P, V, 3) source poses on ``neutral``)."""
    names = list(POSES)
    frames = np.stack([neutral + sum(w * (ict_face(s)[0] - neutral) for s, w in POSES[n].items()) for n in names])
    return names, frames


def errors(out: np.ndarray, ref: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(P,) mean|e| / mean|d| and max|e| / max|d| per pose."""
    e = np.linalg.norm(out - ref, axis=-1)
    d = np.linalg.norm(ref - target[None], axis=-1)
    return e.mean(axis=1) / d.mean(axis=1), e.max(axis=1) / d.max(axis=1)


def study(remesh, identities=(0, 1, 2, 3), factors=(1.0, 2.0), intersections=True, progress=None) -> list[dict]:
    """One row per (target, pose, method); see the module docstring."""
    from warpwave.baselines import DeformationTransfer
    from warpwave.contacts import contour_gap, face_holes, self_intersecting_faces

    v, f = ict_face()
    names, frames = pose_frames(v)
    delta = frames - v[None]
    holes = face_holes(v, f)
    margins = {h: s for h, s in face_holes(v, f, ring=MARGIN_RING).items() if h != "mouth"}
    rows = []
    for i in identities:
        ident = ict_face(f"identity{i:03d}")[0]
        for k in factors:
            target = v + k * (ident - v)
            ref = target[None] + delta
            t0 = time.perf_counter()
            outs = {"warpwave": remesh.retargeter(target).retarget(frames),
                    "warpwave-nores": remesh.retargeter(target, residual=False).retarget(frames),
                    "DT": DeformationTransfer(v, target, f).transfer(frames)}
            seconds = time.perf_counter() - t0
            ref_int = [self_intersecting_faces(x, f).size for x in ref] if intersections else [None] * len(names)
            gaps_ref = {h: contour_gap(ref, *s) for h, s in holes.items()}
            gaps_neutral = {h: contour_gap(target, *s) for h, s in holes.items()}
            margin_ref = {h: contour_gap(ref, *s) for h, s in margins.items()}
            margin_neutral = {h: contour_gap(target, *s) for h, s in margins.items()}
            for m, out in outs.items():
                mean, mx = errors(out, ref, target)
                gaps = {h: contour_gap(out, *s) for h, s in holes.items()}
                margin = {h: contour_gap(out, *s) for h, s in margins.items()}
                for p, name in enumerate(names):
                    rows.append({
                        "identity": i, "factor": k, "pose": name, "method": m,
                        "rel_mean": float(mean[p]), "rel_max": float(mx[p]),
                        "gaps": {h: float(g[p]) for h, g in gaps.items()},
                        "gaps_ref": {h: float(g[p]) for h, g in gaps_ref.items()},
                        "gaps_neutral": {h: float(g) for h, g in gaps_neutral.items()},
                        "margin_gaps": {h: float(g[p]) for h, g in margin.items()},
                        "margin_gaps_ref": {h: float(g[p]) for h, g in margin_ref.items()},
                        "margin_gaps_neutral": {h: float(g) for h, g in margin_neutral.items()},
                        "self_intersecting": self_intersecting_faces(out[p], f).size if intersections else None,
                        "self_intersecting_ref": ref_int[p], "seconds_all_poses": seconds})
            if progress:
                progress(i, k)
    return rows


def lid_excess(row: dict) -> float:
    """Blink lid gap relative to the reference's: (median gap - reference gap) / reference gap, the
    worse eye."""
    return max((row["gaps"][e] - row["gaps_ref"][e]) / row["gaps_ref"][e] for e in ("eye_left", "eye_right"))


def margin_excess(row: dict) -> tuple[float, float]:
    """Blink gap at the lid margin against the reference's, the worse eye: (relative to the reference's
    gap, as a fraction of the neutral opening)."""
    eyes = ("eye_left", "eye_right")
    rel = [(row["margin_gaps"][e] - row["margin_gaps_ref"][e]) / row["margin_gaps_ref"][e] for e in eyes]
    opening = [(row["margin_gaps"][e] - row["margin_gaps_ref"][e]) / row["margin_gaps_neutral"][e] for e in eyes]
    k = int(np.argmax(np.abs(rel)))
    return rel[k], opening[k]


def summary(rows: list[dict]) -> list[dict]:
    """Per (target, method): mean over poses of rel_mean, max over poses of rel_max, blink lid excess,
    worst self-intersection excess over the reference."""
    out = []
    keys = sorted({(r["identity"], r["factor"], r["method"]) for r in rows}, key=lambda t: (t[0], t[1], METHODS.index(t[2])))
    for i, k, m in keys:
        sel = [r for r in rows if (r["identity"], r["factor"], r["method"]) == (i, k, m)]
        blink = next(r for r in sel if r["pose"] == "blink")
        si = [(r["self_intersecting"], r["self_intersecting_ref"]) for r in sel if r["self_intersecting"] is not None]
        out.append({"identity": i, "factor": k, "method": m,
                     "mean_rel_mean": float(np.mean([r["rel_mean"] for r in sel])),
                     "max_rel_max": float(np.max([r["rel_max"] for r in sel])),
                     "worst_pose": max(sel, key=lambda r: r["rel_max"])["pose"],
                     "blink_lid_excess": lid_excess(blink),
                     "blink_margin_excess": margin_excess(blink)[0],
                     "blink_margin_excess_of_opening": margin_excess(blink)[1],
                     "self_intersections_worst": max((a - b for a, b in si), default=None),
                     # The issue's bound: at most 10% over the reference's own count on every pose.
                     "self_intersections_worst_ratio": max(((a - b) / b if b else (0.0 if a == 0 else float("inf"))
                                                            for a, b in si), default=None),
                     "self_intersections_ref_max": max((b for _, b in si), default=None)})
    return out


def print_table(summ: list[dict]) -> None:
    print(f"{'identity':>8} {'k':>4} {'method':<15} {'mean err':>9} {'max err':>8} {'worst pose':<16} "
          f"{'lid gap vs ref':>14} {'margin vs ref':>13} {'(of opening)':>12} {'self-int - ref':>14} {'(worst %)':>9}")
    for s in summ:
        si = "-" if s["self_intersections_worst"] is None else f"{s['self_intersections_worst']:+d}"
        r = s.get("self_intersections_worst_ratio")
        ratio = "-" if r is None else f"{100 * r:+.0f}%"
        print(f"{s['identity']:>8d} {s['factor']:>4g} {s['method']:<15} {s['mean_rel_mean']:>9.4f} "
              f"{s['max_rel_max']:>8.4f} {s['worst_pose']:<16} {100 * s['blink_lid_excess']:>13.1f}% "
              f"{100 * s['blink_margin_excess']:>12.1f}% {100 * s['blink_margin_excess_of_opening']:>11.1f}% "
              f"{si:>14} {ratio:>9}")


def main(argv=None) -> int:
    import warpwave as ww

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--identities", default="0,1,2,3")
    ap.add_argument("--factors", default="1,2")
    ap.add_argument("--levels", type=int, default=3)
    ap.add_argument("--no-intersections", action="store_true")
    args = ap.parse_args(argv)
    v, f = ict_face()
    t = time.perf_counter()
    rm = ww.remesh(v, f, levels=args.levels)
    print(f"remesh: {rm.hierarchy.faces(0).shape[0]} base faces, {rm.num_fine} fine vertices "
          f"({time.perf_counter() - t:.1f} s)")
    rows = study(rm, [int(x) for x in args.identities.split(",")], [float(x) for x in args.factors.split(",")],
                 intersections=not args.no_intersections,
                 progress=lambda i, k: print(f"  identity{i:03d} x{k:g} done", flush=True))
    summ = summary(rows)
    print_table(summ)
    OUT.mkdir(exist_ok=True)
    path = OUT / "quality.json"
    path.write_text(json.dumps({"levels": args.levels, "fine_vertices": rm.num_fine, "summary": summ, "rows": rows},
                               indent=1))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
