"""Largest float32-vs-float64 error seen per (stage, device) during a test run.

The Warp tests compare each kernel stage against the float64 reference and call :func:`check`, which
asserts ``error <= bound`` and remembers the worst case; ``conftest.py`` prints the table at the end of
the run (and writes it as JSON to ``$WARPWAVE_STAGE_ERRORS`` when that is set), so one run of the suite
on a GPU records the per-stage errors alongside the pass/fail counts.
"""
import numpy as np

# (stage, device) -> [max abs error, its bound, max error / bound, number of checks]
WORST: dict = {}
# the device of the running test (set by conftest.pytest_runtest_setup from its ``device`` parameter)
current_device = "cpu"


def check(got, ref, bound, stage, device=None):
    """Assert ``max |got - ref| <= bound`` (arrays broadcast; ``got`` may be float32) and record it
    under ``device`` (default: the running test's device)."""
    device = current_device if device is None else device
    err = float(np.abs(np.asarray(got, dtype=np.float64) - np.asarray(ref, dtype=np.float64)).max())
    row = WORST.setdefault((stage, str(device)), [0.0, bound, 0.0, 0])
    ratio = err / bound if bound > 0 else (0.0 if err == 0 else np.inf)
    if ratio >= row[2]:
        row[0], row[1], row[2] = err, bound, ratio
    row[3] += 1
    assert err <= bound, f"{stage} on {device}: max abs error {err:.3g} > {bound:.3g}"
    return err


def rows():
    """Sorted [(stage, device, max error, bound, ratio, checks)]."""
    return [(s, d, *v) for (s, d), v in sorted(WORST.items())]
