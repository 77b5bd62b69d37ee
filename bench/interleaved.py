"""Warp cpu batch vs the SciPy reference, timed back to back, for a ratio that survives a noisy host.

    python -m bench.interleaved [--frames 1000] [--repeats 7] [--threads 2] [--out bench/out]

``bench.run`` times each path in its own block of repeats, so on a shared machine whose speed drifts
between blocks (measured here: the same kernels at 7,604 and 4,431 frames/s two hours apart) the ratio
of two rows moves with the drift. This script alternates one SciPy call and one Warp call on the same
frames (paper scale: 5,214 vertices, 3 levels), so both see the same machine, and reports the median
of the per-pair ratios with its range. Each round times SciPy, then the fused Warp kernel (the default,
``kernel="auto"`` on cpu), the same kernel with Warp's gather instead of the C++ one
(the cpu layout ``"csr"`` in ``warp_bridge.fused.FUSED_DEFAULTS``, the default before 2026-12-24) and
the multi-launch kernels (``kernel="multi"``), so one run gives the three ratios. Prints a table and
writes ``interleaved_cpu.json`` to ``--out``.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--threads", type=int, default=2, help="cpu_threads of the Warp pipeline")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "out"))
    a = ap.parse_args(argv)

    from bench.suite import _cpu_name, _git_commit, _versions
    from bench.workloads import remeshed_workload
    from warpwave import Retargeter
    from warpwave.warp_backend import WarpRetargetPipeline

    w, _ = remeshed_workload("paper", 3, 90)
    ref = Retargeter(w.hierarchy, w.source_neutral, w.target_neutral)
    from warpwave.warp_bridge import fused as bridge_fused

    fast = WarpRetargetPipeline.from_plan(ref.plan, device="cpu", cpu_threads=a.threads)
    multi = WarpRetargetPipeline.from_plan(ref.plan, device="cpu", cpu_threads=a.threads, kernel="multi")
    saved = bridge_fused.FUSED_DEFAULTS["cpu"]
    bridge_fused.FUSED_DEFAULTS["cpu"] = (*saved[:2], "csr")
    try:
        warp_gather = WarpRetargetPipeline.from_plan(ref.plan, device="cpu", cpu_threads=a.threads)
    finally:
        bridge_fused.FUSED_DEFAULTS["cpu"] = saved
    X = w.frames(a.frames)
    for f in (ref, fast, multi, warp_gather):
        f.retarget(X[:8])                                          # warm-up: module load, buffers
    load_start = list(os.getloadavg())
    rounds = []
    for _ in range(a.repeats):
        times = []
        for f in (ref, fast, multi, warp_gather):
            t = time.perf_counter()
            f.retarget(X)
            times.append(time.perf_counter() - t)
        rounds.append(times)
    pairs = [(r, f) for r, f, _, _ in rounds]
    ratios = [r / f for r, f in pairs]
    ratios_multi = [r / m for r, _, m, _ in rounds]
    ratios_gather = [r / g for r, _, _, g in rounds]
    res = {
        "meta": {"command": f"python -m bench.interleaved --frames {a.frames} --repeats {a.repeats} "
                            f"--threads {a.threads}",
                 "date": time.strftime("%Y-%m-%dT%H:%M:%S+00:00", time.gmtime()), "cpu": _cpu_name(),
                 "cpu_count": os.cpu_count(), "git_commit": _git_commit(), "versions": _versions(),
                 "loadavg_start": load_start},
        "workload": {"name": "paper", "vertices": int(w.num_vertices), "frames": a.frames},
        "warp_kernel": repr(fast.fused), "warp_cpu_gather": fast.fused.layout,
        "scipy_frames_per_s": a.frames / statistics.median(r for r, _ in pairs),
        "warp_cpu_frames_per_s": a.frames / statistics.median(f for _, f in pairs),
        "warp_cpu_multi_frames_per_s": a.frames / statistics.median(m for _, _, m, _ in rounds),
        "warp_cpu_warp_gather_frames_per_s": a.frames / statistics.median(g for _, _, _, g in rounds),
        "warp_threads": a.threads,
        "ratio_median": statistics.median(ratios), "ratio_min": min(ratios), "ratio_max": max(ratios),
        "ratio_multi_median": statistics.median(ratios_multi), "ratio_multi_min": min(ratios_multi),
        "ratio_multi_max": max(ratios_multi),
        "ratio_warp_gather_median": statistics.median(ratios_gather), "ratio_warp_gather_min": min(ratios_gather),
        "ratio_warp_gather_max": max(ratios_gather),
        "pairs_s": pairs, "rounds_s": rounds,
    }
    res["meta"]["loadavg_end"] = list(os.getloadavg())
    print(f"paper scale, {w.num_vertices} vertices, F = {a.frames}, {a.repeats} interleaved rounds")
    print(f"{'path':<40} {'median frames/s':>16}")
    print(f"{'scipy reference (f64)':<40} {res['scipy_frames_per_s']:>16,.0f}")
    print(f"{f'warp cpu fused, {a.threads} threads':<40} {res['warp_cpu_frames_per_s']:>16,.0f}")
    print(f"{f'warp cpu multi-launch, {a.threads} threads':<40} {res['warp_cpu_multi_frames_per_s']:>16,.0f}")
    print(f"{f'warp cpu fused, Warp gather, {a.threads} thr.':<40} {res['warp_cpu_warp_gather_frames_per_s']:>16,.0f}")
    print(f"fused / scipy per pair: median {res['ratio_median']:.2f}x (min {res['ratio_min']:.2f}x, "
          f"max {res['ratio_max']:.2f}x)")
    print(f"multi / scipy per pair: median {res['ratio_multi_median']:.2f}x (min {res['ratio_multi_min']:.2f}x, "
          f"max {res['ratio_multi_max']:.2f}x)")
    print(f"fused with Warp's gather / scipy per pair: median {res['ratio_warp_gather_median']:.2f}x "
          f"(min {res['ratio_warp_gather_min']:.2f}x, max {res['ratio_warp_gather_max']:.2f}x)")
    os.makedirs(a.out, exist_ok=True)
    path = os.path.join(a.out, "interleaved_cpu.json")
    with open(path, "w") as fh:
        json.dump(res, fh, indent=1)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
