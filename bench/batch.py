"""Batch throughput: N shots x 2 targets with `warpwave batch` on 1 and 2 workers against a plain loop.

    python -m bench.batch [--shots 8] [--frames 300] [--levels 3] [--workers 1,2] [--out bench/out]

The data: the bundled ICT face (9,409 vertices) as the source (OBJ), ICT identities 000 and 001 as
the two targets, ``--shots`` PC2 shots of ``--frames`` frames made of ICT expressions. Rows:

- ``loop``: what a shell loop of ``warpwave retarget`` does, one call per (shot, target) in this
  process (``warpwave.cli.main``, so interpreter start-up is not counted): each call reads the meshes,
  remeshes the source, builds the plan, retargets and writes its PC2;
- ``batch N``: ``warpwave.batch.run`` on a fresh local cluster of N worker processes (the default
  kind; start-up timed apart), with the plan cache off, so its remesh and its two plans are in the
  time: once per batch instead of once per job;
- ``batch N, cached``: the same again with the disk cache warm (a rerun after shots changed).

Each batch row also says where the worker time went, from Dask's task stream (compute time of the
remesh, plan, retarget-range and writer tasks) and from the report (read / retarget / write inside the
shot tasks). Prints a table, writes ``batch.json`` to ``--out`` (the machine and its load average
included: on a shared machine the rows are only comparable within one run).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def make_project(root: Path, shots: int, frames: int, levels: int) -> Path:
    """Meshes, shots and a manifest (cache off, one task per shot unless longer than 1000 frames)."""
    import numpy as np
    from warpwave.data import ict_face
    from warpwave.io import write_animation, write_mesh

    v, f = ict_face()
    write_mesh(root / "actor.obj", v, f, overwrite=True)
    write_mesh(root / "hero.obj", ict_face("identity000")[0], f, overwrite=True)
    write_mesh(root / "villain.obj", ict_face("identity001")[0], f, overwrite=True)
    names = ["mouthSmile_L", "jawOpen", "eyeBlink_L", "browInnerUp_R", "mouthFrown_R", "eyeBlink_R"]
    deltas = [ict_face(n)[0] - v for n in names]
    (root / "shots").mkdir(exist_ok=True)
    t = np.linspace(0, 1, frames)[:, None, None]
    for i in range(shots):
        a, b = deltas[i % len(deltas)], deltas[(i + 1) % len(deltas)]
        x = v[None] + (0.5 - 0.5 * np.cos(2 * np.pi * t)) * a[None] + (0.5 - 0.5 * np.cos(4 * np.pi * t)) * b[None]
        write_animation(root / "shots" / f"shot{i:03d}.pc2", x, overwrite=True)
    (root / "batch.toml").write_text(f'''
[source]
neutral = "actor.obj"
levels = {levels}
[[targets]]
name = "hero"
neutral = "hero.obj"
[[targets]]
name = "villain"
neutral = "villain.obj"
[[shots]]
files = "shots/*.pc2"
[output]
pattern = "out/{{target}}/{{shot}}.pc2"
[options]
cache = false
''')
    return root / "batch.toml"


def time_loop(root: Path, levels: int) -> dict:
    from warpwave.cli import main as cli

    out = root / "loop"
    out.mkdir(exist_ok=True)
    shots = sorted((root / "shots").glob("*.pc2"))
    t = time.perf_counter()
    for s in shots:
        for target in ("hero", "villain"):
            rc = cli(["retarget", "--source-neutral", str(root / "actor.obj"), "--source-anim", str(s),
                      "--target-neutral", str(root / f"{target}.obj"), "--out", str(out / f"{target}-{s.stem}.pc2"),
                      "--levels", str(levels), "--quiet", "--force"])
            if rc != 0:
                raise SystemExit(f"warpwave retarget failed on {s}")
    return {"seconds": time.perf_counter() - t, "jobs": 2 * len(shots)}


def _task_kind(key) -> str:
    k = key if isinstance(key, str) else str(key[0] if isinstance(key, tuple) else key)
    if k.startswith("warpwave-remesh"):
        return "remesh"
    if k.startswith("warpwave-plan"):
        return "plan"
    if k.endswith("-assemble"):
        return "assemble"
    if "-plan-" in k:
        return "plan summary"
    return "shot range"


def time_batch(manifest: Path, workers: int, cache: bool) -> dict:
    from distributed import Client, get_task_stream

    from warpwave import batch

    if cache:
        manifest.write_text(manifest.read_text().replace("cache = false", 'cache = ".warpwave-cache"'))
    else:
        manifest.write_text(manifest.read_text().replace('cache = ".warpwave-cache"', "cache = false"))
    t0 = time.perf_counter()
    with batch.local_cluster(workers) as cluster, Client(cluster, set_as_default=False) as c:
        c.run(lambda: __import__("warpwave.batch.tasks"))          # workers up and importable
        t1 = time.perf_counter()
        with get_task_stream(c) as ts:
            report = batch.run(manifest, client=c, force=True)
        t2 = time.perf_counter()
        compute = defaultdict(float)
        for task in ts.data:
            for ss in task["startstops"]:
                if ss["action"] == "compute":
                    compute[_task_kind(task["key"])] += ss["stop"] - ss["start"]
    if not report.ok:
        raise SystemExit(f"batch failed: {[j.reason for j in report.failed]}")
    inside = defaultdict(float)
    for j in report.jobs:
        for k, v in j.times.items():
            inside[k] += v
    return {"seconds": t2 - t1, "cluster_start_seconds": t1 - t0, "jobs": len(report.jobs),
            "task_compute_seconds": dict(compute), "shot_task_seconds": dict(inside), "workers": workers,
            "cache": cache}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--shots", type=int, default=8)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--levels", type=int, default=3)
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--skip-loop", action="store_true")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "out"))
    a = ap.parse_args(argv)
    from bench.suite import _cpu_name, _git_commit, _versions

    frames_per_job = a.frames
    root = Path(tempfile.mkdtemp(prefix="warpwave-bench-batch-"))
    rows = []
    try:
        manifest = make_project(root, a.shots, a.frames, a.levels)
        load0 = os.getloadavg()
        if not a.skip_loop:
            rows.append(dict(name="loop (warpwave retarget per job)", **time_loop(root, a.levels)))
        for n in (int(x) for x in a.workers.split(",")):
            rows.append(dict(name=f"batch {n} worker{'s' if n > 1 else ''}", **time_batch(manifest, n, False)))
        n = max(int(x) for x in a.workers.split(","))
        rows.append(dict(name=f"batch {n} workers, plans cached", **time_batch(manifest, n, True)))
        rows.append(dict(name=f"batch {n} workers, plans cached", **time_batch(manifest, n, True)))
        rows.pop(-2)                                     # the first cached run only filled the cache
        load1 = os.getloadavg()
    finally:
        shutil.rmtree(root, ignore_errors=True)

    ref = rows[0]["seconds"]
    print(f"{a.shots} shots x 2 targets x {a.frames} frames, ICT face (9,409 vertices), {a.levels} levels; "
          f"load average {load0[0]:.1f} -> {load1[0]:.1f} on {os.cpu_count()} cores")
    print(f"{'run':<34} {'seconds':>8} {'shots/s':>8} {'frames/s':>9} {'vs first':>8}   where the worker time went (s)")
    for r in rows:
        r["shots_per_second"] = r["jobs"] / r["seconds"]
        r["frames_per_second"] = r["jobs"] * frames_per_job / r["seconds"]
        r["speedup_vs_first_row"] = ref / r["seconds"]
        where = ", ".join(f"{k} {v:.1f}" for k, v in sorted(r.get("task_compute_seconds", {}).items()))
        inside = ", ".join(f"{k} {v:.1f}" for k, v in r.get("shot_task_seconds", {}).items())
        extra = f"{where}; in shot tasks: {inside}" if where else "remesh + plan + retarget + write per job"
        print(f"{r['name']:<34} {r['seconds']:>8.1f} {r['shots_per_second']:>8.3f} {r['frames_per_second']:>9.0f} "
              f"{r['speedup_vs_first_row']:>7.2f}x   {extra}")
    os.makedirs(a.out, exist_ok=True)
    path = Path(a.out) / "batch.json"
    path.write_text(json.dumps({"shots": a.shots, "frames": a.frames, "targets": 2, "levels": a.levels,
                                "vertices": 9409, "cpu": _cpu_name(), "cpu_count": os.cpu_count(),
                                "load_average_before": load0, "load_average_after": load1,
                                "git_commit": _git_commit(), "versions": _versions(), "rows": rows}, indent=1))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
