"""The coarse form (``kernel="coarse"``: ``T = T0 + E + B (M - I) R E``) against the default batch path,
device-resident, alternating in one process, and its two kernels timed alone.

Prints one JSON line per row and writes them all to ``--out`` (a JSON file): per plan and frame count the
median ms of each path per round (bench.timing.measure), the fraction of the copy floor (24 B per
vertex-frame at the measured device copy bandwidth), the worst error of each path against the float64
reference on 16 frames, and the coarse form's two launches alone.
Usage: python tools/probe_coarse.py PLANS_DIR [--device cuda] [--rounds 3] [--out FILE]
"""
import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import warp as wp  # noqa: E402

from bench.fused import Plan, copy_bandwidth  # noqa: E402
from bench.timing import measure  # noqa: E402
from warpwave.kernels import coarse as CK  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plans", type=Path)
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--only", nargs="*", default=["paper", "production"])
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    dev = wp.get_device(args.device)
    sync = (lambda: wp.synchronize_device(dev))
    bw = copy_bandwidth(dev) if dev.is_cuda else None
    rows = []

    def emit(r):
        rows.append(r)
        print(json.dumps(r), flush=True)

    emit(dict(kind="meta", device=str(dev), gpu=dev.name if dev.is_cuda else None, warp=wp.__version__,
              copy_bandwidth_Bps=bw))
    counts = {"paper": (100000, 10000), "production": (20000, 2000)}
    for name in args.only:
        plan = Plan(args.plans / f"plan-{name}.npz")
        few = plan.frames(16)
        ref = plan.reference(few)
        bound = 1e-5 * float(np.abs(few - plan.source_neutral).max()) + 4 * float(np.finfo(np.float32).eps) * (
            float(np.abs(plan.source_neutral).max()) + float(np.abs(plan.target_neutral).max()))
        pipes = {"auto": plan.pipeline(dev), "coarse": plan.pipeline(dev, kernel="coarse")}
        for label, p in pipes.items():
            got = p.retarget(few)
            emit(dict(kind="agreement", workload=name, path=label, fused=repr(p.fused),
                      max_err=float(np.abs(got - ref).max()), bound=bound))
        nb = counts[name][0] if dev.is_cuda else 64
        base = plan.frames(min(nb, 5000 if plan.vertices < 20000 else 1000))
        xd = wp.empty((nb, plan.vertices), dtype=wp.vec3, device=dev)
        for a in range(0, nb, len(base)):
            b = min(nb, a + len(base))
            wp.copy(xd[a:b], wp.array(base[:b - a], dtype=wp.vec3, device=dev))
        outs = {k: wp.empty_like(xd) for k in pipes}
        for F in ([nb, counts[name][1]] if dev.is_cuda else [nb]):
            for rnd in range(args.rounds):
                for label, p in pipes.items():
                    src, dst = xd[:F], outs[label][:F]
                    m = measure(lambda: p._enqueue(src, dst, None), sync=sync, budget_s=0.5, min_repeats=3,
                                max_repeats=20)
                    r = dict(kind="batch", workload=name, frames=F, path=label, round=rnd,
                             ms=1e3 * m["median_s"], min_ms=1e3 * m["min_s"], repeats=m["repeats"])
                    if bw:
                        r["fraction_of_floor"] = F * plan.vertices * 24 / bw / m["median_s"]
                    emit(r)
            a, c = outs["auto"][:F].numpy()[:64], outs["coarse"][:F].numpy()[:64]
            emit(dict(kind="batch_agreement", workload=name, frames=F, max_coarse_vs_auto=float(np.abs(a - c).max()),
                      bound=bound))
            # the coarse form's two launches alone
            form = pipes["coarse"].coarse
            if form.tiled:
                splits, parts = form.launch_shape(F, plan.vertices)
                scr = form.scratch(splits * F)
                src, dst = xd[:F], outs["coarse"][:F]
                chunk = [CK.PROJECT_CHUNK]

                def project():
                    form.launch_project(src, scr, splits, kernel=CK.project_kernel(chunk[0]))

                def correct():
                    form.launch_correct(src, scr, dst, splits, parts)

                for label, fn, size in (("project", project, CK.PROJECT_CHUNK), ("correct", correct, None),
                                        ("project", project, 16), ("project", project, 8)):
                    if size is not None:
                        chunk[0] = size
                    m = measure(fn, sync=sync, budget_s=0.5, min_repeats=3, max_repeats=20)
                    flops = 2.0 * F * plan.vertices * form.v0 * 3 if label == "project" else None
                    emit(dict(kind="kernel", workload=name, frames=F, kernel=label, chunk=size, splits=splits,
                              parts=parts, ms=1e3 * m["median_s"],
                              tflops=None if flops is None else flops / m["median_s"] / 1e12))
        del xd, outs
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
