"""The fused kernel's device-resident batch at a few block shapes (an A/B of two builds of the kernel:
run it on each build in turn, alternating).

Prints one JSON line per shape: median ms (bench.timing.measure), fraction of the copy floor (24 B per
vertex-frame at the measured device copy bandwidth) and the worst error against the float64 reference.
``--banks auto 0``: the fused tables' entries ordered for the shape's shared-memory banks (the
pipeline's CUDA default, :func:`warpwave.warp_bridge.tables.bank_period`) and in CSR order, timed in
turn for each shape (``--rounds`` times, alternating).
``--layouts slice native``: the CUDA forms (Warp's gather, the C++ gather) in turn, on the same tables.
Usage: python tools/probe_fused_batch.py PLANS_DIR [--frames 100000] [--shapes 3x512 2x512] [--banks auto 0]
       [--layouts slice native] [--rounds 2]
"""
import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import warp as wp  # noqa: E402

from bench.fused import Plan, copy_bandwidth, fused_pipeline  # noqa: E402
from bench.timing import measure  # noqa: E402
from warpwave.warp_bridge.tables import bank_period, gather_rounds  # noqa: E402


def rounds(tb, sizes, period: int) -> dict:
    """The modelled bank rounds per warp read of the fused tables' prediction and update rows, for
    vertices whose indices agree mod ``period`` sharing banks."""
    n = len(sizes) - 1
    p_rows = [sizes[j + 1] - sizes[j] for j in range(n)]
    return {name: round(gather_rounds(getattr(tb, f"{name}e_lvl").numpy(), getattr(tb, f"{name}e_off").numpy(),
                                      getattr(tb, f"{name}e_idx").numpy(), r, banks=period), 3)
            for name, r in (("p", p_rows), ("u", sizes[:-1]))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plans", type=Path)
    ap.add_argument("--frames", type=int, default=100000)
    ap.add_argument("--shapes", nargs="+", default=["3x512", "2x512", "1x512"])
    ap.add_argument("--label", default="", help="names the build in the output (an A/B of two builds)")
    ap.add_argument("--banks", nargs="+", default=["auto"],
                    help="table entry orders to time in turn: fused_tables' banks (0: CSR order) or auto, "
                         "the pipeline's (bank_period of the shape's frames per block)")
    ap.add_argument("--layouts", nargs="+", default=["slice"],
                    help="CUDA forms of the fused kernel to time in turn (kernels/fused.py LAYOUTS but csr)")
    ap.add_argument("--max-block-dim", default=None, metavar="FPB:N",
                    help="rebuild the kernels of FPB frames per block for up to N threads (registers capped "
                         "at 65536 / N), e.g. 3:1024; in this process only")
    ap.add_argument("--rounds", type=int, default=1, help="alternating rounds over --layouts x --banks")
    ap.add_argument("--device", default="cuda:0", help="cpu: a dry run of the script (the cpu form reads CSR)")
    a = ap.parse_args(argv)
    wp.init()
    if a.max_block_dim:
        from warpwave.kernels import fused as FK

        fpb, n = (int(v) for v in a.max_block_dim.split(":"))
        FK.MAX_BLOCK_DIM[fpb] = n
        FK._KERNELS[fpb] = FK._make(fpb, FK.CAPACITIES)
    dev = wp.get_device(a.device)
    modelled = {}
    plan = Plan(a.plans / "plan-paper.npz")
    bw = copy_bandwidth(dev)
    base = plan.frames(10000)
    x = wp.empty((a.frames, plan.vertices), dtype=wp.vec3, device=dev)
    for s in range(0, a.frames, len(base)):
        e = min(a.frames, s + len(base))
        wp.copy(x[s:e], wp.array(base[:e - s], dtype=wp.vec3, device=dev))
    y = wp.empty_like(x)
    floor_s = a.frames * plan.vertices * 24 / bw
    few = plan.frames(16)
    ref = plan.reference(few)
    for shape in a.shapes:
        fpb, bd = (int(v) for v in shape.split("x"))
        pipes = {layout: fused_pipeline(plan, dev, layout, fpb, bd) for layout in a.layouts}
        orders = [bank_period(fpb) if b == "auto" else int(b) for b in a.banks]
        tables = {banks: pipes[a.layouts[0]]._level_tables(banks) for banks in orders}
        for _ in range(a.rounds):
            for layout in a.layouts:
                p = pipes[layout]
                for banks in orders:
                    p._fused_tables = tables[banks]
                    if (banks, fpb) not in modelled:
                        modelled[banks, fpb] = rounds(p._fused_tables, p.sizes, bank_period(fpb))
                    err = float(abs(p.retarget(few) - ref).max())
                    m = measure(lambda: p._enqueue(x, y, None), sync=lambda: wp.synchronize_device(dev),
                                budget_s=1.0, min_repeats=5, max_repeats=30)
                    print(json.dumps(dict(build=a.label, shape=shape, layout=layout, banks=banks, frames=a.frames,
                                          rounds_per_read=modelled[banks, fpb],
                                          ms=1e3 * m["median_s"], min_ms=1e3 * m["min_s"],
                                          fraction_of_floor=floor_s / m["median_s"],
                                          max_err=err, gpu=dev.name, copy_bandwidth_Bps=bw)), flush=True)


if __name__ == "__main__":
    main()
