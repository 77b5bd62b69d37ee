"""The multi-launch retarget at production scale in frame chunks small enough for the GPU's L2 cache.

The multi-launch kernels run the whole transform in place in the output, 11 launches a chunk, each
reading and writing the chunk's frames: where a chunk of source and output frames (2 x c x V x 12 B)
fits in L2, the launches after the first read L2 instead of DRAM. This probe times the device-resident
batch (F frames, production plan) per chunk size, with the launches issued from Python and replayed from
one captured CUDA graph (no per-launch host cost), and prints one JSON line per row (median ms, fraction
of the copy floor, worst error against the float64 reference).

Usage: python tools/probe_l2_chunks.py PLANS_DIR [--frames 2000] [--chunks 0 64 32 16 8] [--device cuda:0]
(chunk 0: one chunk of all frames, the pipeline's default; PLANS_DIR from
``python -m bench.fused --export PLANS_DIR --only production``)
"""
import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import warp as wp  # noqa: E402

from bench.fused import Plan, copy_bandwidth  # noqa: E402
from bench.timing import measure  # noqa: E402
from warpwave.warp_bridge.device import WarpArrays  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plans", type=Path)
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--chunks", type=int, nargs="+", default=[0, 64, 32, 16, 8])
    ap.add_argument("--plan", default="production")
    ap.add_argument("--device", default="cuda:0")
    a = ap.parse_args(argv)
    wp.init()
    dev = wp.get_device(a.device)
    plan = Plan(a.plans / f"plan-{a.plan}.npz")
    bw = copy_bandwidth(dev)
    x = wp.array(plan.frames(a.frames), dtype=wp.vec3, device=dev)
    y = wp.empty_like(x)
    p = plan.pipeline(dev, kernel="multi")
    few = plan.frames(8)
    ref = plan.reference(few)
    floor_s = a.frames * plan.vertices * 24 / bw
    l2 = getattr(dev, "l2_cache_size", None)

    for chunk in a.chunks:
        # the device-resident adapter's own chunk loop, at this chunk size (None: all frames at once)
        chunks = WarpArrays(dev, chunk or None)
        xs = wp.array(few, dtype=wp.vec3, device=dev)
        ys = wp.empty_like(xs)
        chunks.enqueue_chunks(xs, ys, len(few), plan.vertices, p._enqueue)
        err = float(abs(ys.numpy() - ref).max())

        def run(chunks=chunks):
            chunks.enqueue_chunks(x, y, a.frames, plan.vertices, p._enqueue)

        forms = [("python", run)]
        if dev.is_cuda:
            with wp.ScopedCapture(device=dev) as cap:
                run()
            forms.append(("graph", lambda g=cap.graph: wp.capture_launch(g)))
        for form, fn in forms:
            m = measure(fn, sync=lambda: wp.synchronize_device(dev), budget_s=1.0, min_repeats=5, max_repeats=30)
            print(json.dumps(dict(plan=a.plan, chunk_frames=chunk or a.frames, form=form, frames=a.frames,
                                  chunk_bytes=2 * (chunk or a.frames) * plan.vertices * 12, l2_bytes=l2,
                                  ms=1e3 * m["median_s"], min_ms=1e3 * m["min_s"],
                                  fraction_of_floor=floor_s / m["median_s"], max_err=err, gpu=dev.name,
                                  copy_bandwidth_Bps=bw)), flush=True)


if __name__ == "__main__":
    main()
