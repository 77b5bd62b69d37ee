"""Timing helpers: warm-up, then the median wall time over repeats, sized to a time budget."""
from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path

_REPO = Path(__file__).resolve().parents[1]


class NotAvailable(Exception):
    """A path that cannot run here (missing package, no device, not implemented); the message says why."""


def measure(fn, *, sync=None, budget_s: float = 1.0, min_repeats: int = 3, max_repeats: int = 50,
            warmup: int = 1) -> dict:
    """Median wall time of ``fn()`` (seconds).

    ``warmup`` untimed calls first (Warp compiles and caches kernels and CUDA graphs on first use),
    then repeats until ``budget_s`` is spent, at least ``min_repeats`` and at most ``max_repeats``.
    ``sync`` (e.g. ``wp.synchronize_device``) is called after each call, inside the timed span, so
    asynchronous device work is counted. Returns {"median_s", "min_s", "max_s", "p90_s", "repeats"}.
    """
    for _ in range(warmup):
        fn()
        if sync:
            sync()
    times = []
    start = time.perf_counter()
    while len(times) < max_repeats and (len(times) < min_repeats or time.perf_counter() - start < budget_s):
        t = time.perf_counter()
        fn()
        if sync:
            sync()
        times.append(time.perf_counter() - t)
    times.sort()
    return {"median_s": statistics.median(times), "min_s": times[0], "max_s": times[-1],
            "p90_s": times[min(len(times) - 1, int(0.9 * len(times)))], "repeats": len(times)}


def cpu_ratio(fn, repeats: int = 3) -> float:
    """Process CPU time over wall time of ``fn()`` (after one warm-up call): ~1 means one busy core,
    ~k means k cores busy (all threads of the process are counted)."""
    fn()
    w0, c0 = time.perf_counter(), time.process_time()
    for _ in range(repeats):
        fn()
    return (time.process_time() - c0) / (time.perf_counter() - w0)


def command_line(prog: str, argv=None) -> str:
    """``prog`` and its arguments (default ``sys.argv[1:]``) as a results file records them, with no
    machine paths: an absolute path inside the repository becomes relative to it, any other becomes
    ``<name>`` after its option (``--out`` with an absolute path outside the repository -> ``--out <out>``;
    ``<path>`` without one)."""
    args = list(sys.argv[1:] if argv is None else argv)
    for i, a in enumerate(args):
        if not os.path.isabs(a):
            continue
        try:
            args[i] = str(Path(a).resolve().relative_to(_REPO))
        except ValueError:
            prev = args[i - 1] if i > 0 else ""
            args[i] = f"<{prev.lstrip('-')}>" if prev.startswith("--") else "<path>"
    return " ".join([prog] + args)
