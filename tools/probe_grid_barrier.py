"""Cost of one grid barrier of the grid preview (warpwave/kernels/preview.py::grid_sync) on a CUDA card.

A kernel that only meets ``k`` barriers is timed for k = 0 and k = 200 at several launch shapes; the
difference over 200 is the cost of one barrier. Prints JSON lines (blocks, block_dim, us per barrier,
us per launch with none). Usage: python tools/probe_grid_barrier.py
"""
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import warp as wp  # noqa: E402

from warpwave.kernels.preview import grid_sync  # noqa: E402


@wp.kernel(enable_backward=False)
def barriers(counter: wp.array(dtype=wp.uint64), k: int):
    for _ in range(k):
        grid_sync(counter)


def main():
    wp.init()
    dev = wp.get_device("cuda:0")
    for bd in (64, 128, 256, 512):
        for blocks in (21, 42, 84, 112, dev.sm_count):
            # a counter per launch shape: a barrier's target assumes the count is a multiple of the blocks
            counter = wp.zeros(1, dtype=wp.uint64, device=dev)
            times = {}
            for k in (0, 200):
                for _ in range(3):
                    wp.launch(barriers, dim=blocks * bd, block_dim=bd, inputs=[counter, k], device=dev)
                wp.synchronize_device(dev)
                t = time.perf_counter()
                for _ in range(50):
                    wp.launch(barriers, dim=blocks * bd, block_dim=bd, inputs=[counter, k], device=dev)
                wp.synchronize_device(dev)
                times[k] = (time.perf_counter() - t) / 50
            print(json.dumps(dict(blocks=blocks, block_dim=bd, us_per_barrier=1e6 * (times[200] - times[0]) / 200,
                                  us_per_launch_without=1e6 * times[0], gpu=dev.name)))


if __name__ == "__main__":
    main()
