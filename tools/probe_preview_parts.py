"""Where a one-frame preview's time goes on a CUDA card: the parts of ``WarpRetargetPipeline.preview``.

For each plan and preview form (``--forms``), median microseconds (bench.timing.measure) of
- ``preview``: ``p.preview(frame)``, host in / host out (what bench/fused.py reports);
- ``graph+sync``: replaying its captured graph (copy in, kernels, copy out) and waiting, no host copies;
- ``kernels graph+sync``: a graph of the kernels alone between device buffers, replayed and waited;
- ``copies graph+sync``: a graph of the two copies alone (pinned host <-> device);
- ``kernels x100``: 100 replays of the kernels' graph back to back, one wait, per replay (the kernels'
  own time plus the gap between graphs).
Usage: python tools/probe_preview_parts.py PLANS_DIR [--forms grid split] [--out OUT.json]
"""
import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import warp as wp  # noqa: E402

from bench.fused import Plan  # noqa: E402
from bench.timing import measure  # noqa: E402


def graph_of(device, fn):
    with wp.ScopedDevice(device), wp.ScopedCapture(device=device) as cap:
        fn()
    return cap.graph


def parts(plan: Plan, form: str, device) -> dict:
    p = plan.pipeline(device, kernel="multi")
    p.preview_form = form
    one = plan.frames(1, start=7)[0]
    p.preview(one)
    h = p._preview.host()
    stream = wp.get_stream(device)
    sync = lambda: wp.synchronize_stream(stream)  # noqa: E731
    v = p.num_vertices()
    d_in = wp.zeros((1, v), dtype=wp.vec3, device=device)
    d_out = wp.zeros((1, v), dtype=wp.vec3, device=device)
    d_in.assign(h["d_in"])
    kernels = graph_of(device, lambda: p._enqueue_preview(d_in, d_out, None))
    copies = graph_of(device, lambda: (wp.copy(h["d_in"], h["h_in_wp"]), wp.copy(h["h_out_wp"], h["d_out"])))

    def hundred():
        for _ in range(100):
            wp.capture_launch(kernels)
        sync()

    kw = dict(budget_s=0.5, min_repeats=200, max_repeats=3000, warmup=5)
    out = {"preview": measure(lambda: p.preview(one), **kw),
           "graph+sync": measure(lambda: (wp.capture_launch(h["graph"]), sync()), **kw),
           "kernels graph+sync": measure(lambda: (wp.capture_launch(kernels), sync()), **kw),
           "copies graph+sync": measure(lambda: (wp.capture_launch(copies), sync()), **kw),
           "kernels x100": measure(hundred, budget_s=0.5, min_repeats=5, max_repeats=50, warmup=1)}
    row = {k: 1e6 * m["median_s"] for k, m in out.items()}
    row["kernels x100"] /= 100
    assert np.abs(d_out.numpy()[0] - p.preview(one)).max() < 1e-3
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plans", type=Path)
    ap.add_argument("--forms", nargs="+", default=["grid", "split", "multi"])
    ap.add_argument("--only", nargs="+", default=["paper", "production"])
    ap.add_argument("--out", type=Path)
    a = ap.parse_args(argv)
    wp.init()
    device = wp.get_device("cuda:0")
    rows = []
    for name in a.only:
        plan = Plan(a.plans / f"plan-{name}.npz")
        for form in a.forms:
            r = dict(workload=name, form=form, gpu=device.name, **parts(plan, form, device))
            rows.append(r)
            print(" | ".join(f"{k} {v:.1f}" if isinstance(v, float) else f"{k} {v}" for k, v in r.items()))
    if a.out:
        a.out.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
