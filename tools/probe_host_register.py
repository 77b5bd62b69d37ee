"""Probe (issue 14): can the caller's own NumPy arrays be page-locked in place (cuMemHostRegister) so the
host path copies them by DMA with no staging copy, and what does registering cost?

Prints one JSON line: registration seconds per GiB, and H2D + D2H GB/s from pageable, registered and
Warp-pinned host memory, each the median of 5 rounds. Usage: python tools/probe_host_register.py [GiB]
"""
import json
import sys
import time

import numpy as np
import warp as wp

from warpwave.warp_bridge import register as R


def main(gib: float = 1.0) -> int:
    wp.init()
    dev = wp.get_device("cuda:0")
    n = int(gib * (1 << 30)) // 12
    host_in = np.random.default_rng(0).random((n, 3), dtype=np.float32)
    host_out = np.empty_like(host_in)
    d = wp.empty(n, dtype=wp.vec3, device=dev)

    def rate(src_np, dst_np, rounds=5):
        s = wp.array(src_np, dtype=wp.vec3, device="cpu", copy=False) if isinstance(src_np, np.ndarray) else src_np
        o = wp.array(dst_np, dtype=wp.vec3, device="cpu", copy=False) if isinstance(dst_np, np.ndarray) else dst_np
        ts = []
        for _ in range(rounds):
            wp.synchronize_device(dev)
            t = time.perf_counter()
            wp.copy(d, s)
            wp.copy(o, d)
            wp.synchronize_device(dev)
            ts.append(time.perf_counter() - t)
        return 2 * host_in.nbytes / float(np.median(ts)) / 1e9

    res = dict(gib=gib, pageable_gbps=rate(host_in, host_out))
    t = time.perf_counter()
    ok = [R.register(host_in, dev), R.register(host_out, dev)]      # warpwave's own registration
    res["registered"] = ok
    res["register_s_per_gib"] = (time.perf_counter() - t) / (2 * gib)
    if all(ok):
        res["registered_gbps"] = rate(host_in, host_out)
        t = time.perf_counter()
        for a in (host_in, host_out):
            R.unregister(a)
        res["unregister_s_per_gib"] = (time.perf_counter() - t) / (2 * gib)
    p_in = wp.array(host_in, dtype=wp.vec3, device="cpu", pinned=True)
    p_out = wp.empty(n, dtype=wp.vec3, device="cpu", pinned=True)
    res["pinned_gbps"] = rate(p_in, p_out)
    t = time.perf_counter()
    np.copyto(host_out, host_in)
    res["host_memcpy_gbps_1thread"] = host_in.nbytes / (time.perf_counter() - t) / 1e9
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main(float(sys.argv[1]) if len(sys.argv) > 1 else 1.0))
