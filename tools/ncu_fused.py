"""Launch the fused retarget kernel a few times on CUDA for a profiler (Nsight Compute) to capture.

    ncu --set full -k regex:retarget_fused --launch-skip 2 --launch-count 1 \
        python3 tools/ncu_fused.py PLANS/plan-paper.npz [frames_per_block block_dim layout frames banks]

Builds the plan's pipeline with the fused kernel of the given shape and form (default the pipeline's
CUDA default, warp_bridge/fused.py FUSED_DEFAULTS) and runs ``frames`` (default 10,000)
device-resident frames four times. ``banks``: the tables' entry order
(:func:`warpwave.warp_bridge.fused.fused_tables`: 32 ordered for the banks, the pipeline's CUDA
default; 0 CSR order).
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import warp as wp  # noqa: E402

from bench.fused import Plan, fused_pipeline  # noqa: E402


def main(argv):
    plan = Plan(Path(argv[0]))
    fpb, bd = (int(argv[1]), int(argv[2])) if len(argv) > 2 else (None, None)
    layout = argv[3] if len(argv) > 3 else None
    frames = int(argv[4]) if len(argv) > 4 else 10000
    wp.init()
    p = fused_pipeline(plan, "cuda:0", layout, frames_per_block=fpb, block_dim=bd)
    if len(argv) > 5:
        p._fused_tables = p._level_tables(int(argv[5]))
    x = wp.array(plan.frames(frames), dtype=wp.vec3, device="cuda:0")
    y = wp.empty_like(x)
    for _ in range(4):
        p._enqueue(x, y, None)
    wp.synchronize()
    print("ran", p.fused, "frames", frames)


if __name__ == "__main__":
    main(sys.argv[1:])
