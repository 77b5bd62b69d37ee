"""Time the correspondence (warpwave.correspondence.transfer) of the ICT remesh onto targets of other
topology, and print a table; JSON goes to bench/out/correspondence.json.

Targets: the ICT identity ``neutral + 2 (identity000 - neutral)`` re-triangulated by gpytoolbox's
isotropic remesher to ~5k and ~50k vertices (landmarks from the ground truth), and the bundled
Lee Perry-Smith scan (8,838 vertices, its shipped landmarks). The default fit ("displacement") is timed
on each; the Amberg affine model on the ~5k target once, as the reference the default replaced.
Each row: the median wall time over ``--repeats`` runs, the CPU time of the last run, and its quality.

Run: python -m bench.correspondence [--repeats 2] [--no-affine]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _targets(ict: dict) -> list[tuple[str, np.ndarray, np.ndarray, dict]]:
    sys.path.insert(0, str(ROOT / "tests"))
    import conftest_correspond as cc
    from warpwave.data import lee_perry_smith

    out = []
    for label, edge in (("identity ~5k", 0.42), ("identity ~50k", 0.132)):
        t = cc.retriangulated_identity(ict, edge=edge)
        out.append((label, t["vertices"], t["faces"], t["landmarks"]))
    v, f, lm = lee_perry_smith()
    out.append(("Lee Perry-Smith scan", v, f, lm))
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--no-affine", action="store_true", help="skip the affine (Amberg) reference run")
    args = ap.parse_args(argv)

    from warpwave import remesh
    from warpwave.correspondence import FitOptions, transfer
    from warpwave.data import ict_face

    v, f = ict_face()
    ict = {"neutral": v, "faces": f, "identity000": ict_face("identity000")[0]}
    source = remesh(v, f, levels=3)
    rows = []
    runs = [(label, tv, tf, lm, "displacement") for label, tv, tf, lm in _targets(ict)]
    if not args.no_affine:
        runs.append(runs[0][:4] + ("affine",))
    for label, tv, tf, lm, model in runs:
        times = []
        for _ in range(args.repeats if model == "displacement" else 1):
            c0, t0 = time.process_time(), time.perf_counter()
            rm = transfer(source, tv, tf, lm, options=FitOptions(model=model))
            times.append(time.perf_counter() - t0)
            cpu = time.process_time() - c0
        q = rm.quality
        rows.append(dict(target=label, model=model, target_vertices=int(len(tv)), target_faces=int(len(tf)),
                         fine_vertices=q.fine_vertices, median_s=statistics.median(times), runs_s=times, cpu_s=cpu,
                         covered=q.covered_fraction, flipped=q.flipped_faces, landmark_max_rel=q.landmark_max_rel,
                         reached=q.reached, ok=q.ok))
    print(f"{'target':<22} {'model':<12} {'V_t':>7} {'fine':>6} {'median s':>9} {'cpu s':>7} {'covered':>8} "
          f"{'flipped':>7} {'lm max %':>8} {'reached':>7}")
    for r in rows:
        print(f"{r['target']:<22} {r['model']:<12} {r['target_vertices']:>7} {r['fine_vertices']:>6} "
              f"{r['median_s']:>9.2f} {r['cpu_s']:>7.2f} {100 * r['covered']:>7.1f}% {r['flipped']:>7} "
              f"{100 * r['landmark_max_rel']:>8.3f} {100 * r['reached']:>6.1f}%")
    out = ROOT / "bench" / "out"
    out.mkdir(parents=True, exist_ok=True)
    meta = dict(machine=platform.machine(), processor=platform.processor(), cpus=os.cpu_count(),
                python=platform.python_version(), time=time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()))
    (out / "correspondence.json").write_text(json.dumps(dict(meta=meta, rows=rows), indent=1))


if __name__ == "__main__":
    main()
