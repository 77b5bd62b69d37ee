"""The one-frame preview of a device-resident frame (CUDA, the grid form): the form's one launch
relaunched with the frame's and the result's addresses (``PreviewGraphs.device_direct``; prepared on
2026-12-24, off by default until a card has timed it) against the copy into a captured buffer, graph
replay and copy out (the default), alternating; the host (NumPy in / out) preview timed beside them.
Prints one JSON line per timing (median / p90 us, equal bit for bit to the host preview).
Usage: python tools/probe_device_preview.py PLANS_DIR [--rounds 3] [--workload paper]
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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plans", type=Path)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--workload", default="paper")
    ap.add_argument("--device", default="cuda:0")
    a = ap.parse_args(argv)
    dev = wp.get_device(a.device)
    plan = Plan(a.plans / f"plan-{a.workload}.npz")
    p = plan.pipeline(dev)
    one = plan.frames(1)[0]
    host = p.preview(one)
    od = wp.array(one, dtype=wp.vec3, device=dev)

    def sync():
        wp.synchronize_device(dev)

    cases = [("host numpy in/out", None, lambda: p.preview(one), None),
             ("device in/out, one relaunched launch", True, lambda: p.preview(od), sync),
             ("device in/out, copies and graph", False, lambda: p.preview(od), sync)]
    for rnd in range(a.rounds):
        for label, direct, fn, s in cases:
            if direct is not None:
                p._preview.device_direct = direct
            m = measure(fn, sync=s, budget_s=0.5, min_repeats=200, max_repeats=3000, warmup=5)
            got = fn()
            got = got if isinstance(got, np.ndarray) else got.numpy()
            print(json.dumps(dict(round=rnd, path=label, workload=plan.name, vertices=plan.vertices,
                                  preview_form=p.preview_form, median_us=1e6 * m["median_s"],
                                  p90_us=1e6 * m["p90_s"], equal_to_host=bool(np.array_equal(got, host)),
                                  gpu=dev.name)), flush=True)


if __name__ == "__main__":
    main()
