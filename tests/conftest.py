"""Shared fixtures: the bundled ICT face and one remesh of it per test session (remeshing takes seconds),
and the one list of Warp devices that every device test runs on.

Device tests: a test (plain or hypothesis) that takes an argument named ``device`` is run once per
entry of :func:`warp_test_devices` (as Warp's own tests do with ``get_test_devices()``): ``cpu``,
then every ``cuda:N`` present; on a machine without a GPU a single ``cuda`` parameter is reported as
skipped with the reason, so a CPU-only run shows what it did not check.
"""
import functools

import pytest

import stage_errors
from warpwave.data import ict_face


@functools.lru_cache(maxsize=None)
def warp_test_devices() -> tuple:
    """The Warp devices of this machine as pytest parameters: "cpu", "cuda:0", ..., or "cpu" and a
    skipped "cuda" where no CUDA device exists. Computed once (``wp.init()`` is the first call)."""
    import warp as wp

    wp.init()
    count = wp.get_cuda_device_count()
    if count:
        return ("cpu",) + tuple(f"cuda:{i}" for i in range(count))
    return ("cpu", pytest.param("cuda", marks=pytest.mark.skip(reason="no CUDA device on this machine")))


def pytest_generate_tests(metafunc):
    """Parametrize every test that takes ``device`` over :func:`warp_test_devices`."""
    if "device" in metafunc.fixturenames:
        metafunc.parametrize("device", warp_test_devices())


def pytest_runtest_setup(item):
    """Tell the float32 error table (stage_errors.py) which device the test about to run uses."""
    callspec = getattr(item, "callspec", None)
    stage_errors.current_device = str(callspec.params.get("device", "cpu")) if callspec else "cpu"


@pytest.fixture(scope="session")
def ict():
    """Dict of bundled ICT shapes (original topology): 'faces' (18460, 3) and (9409, 3) positions,
    plus the compound expressions 'smile', 'frown', 'blink' (left + right deltas on the neutral)."""
    v, f = ict_face()
    shapes = {"faces": f, "neutral": v}
    for name in ("identity000", "identity001", "jawOpen", "mouthSmile_L", "mouthSmile_R", "mouthFrown_L",
                 "mouthFrown_R", "eyeBlink_L", "eyeBlink_R", "browInnerUp_L", "browInnerUp_R"):
        shapes[name] = ict_face(name)[0]
    for combo, (l, r) in {"smile": ("mouthSmile_L", "mouthSmile_R"), "frown": ("mouthFrown_L", "mouthFrown_R"),
                          "blink": ("eyeBlink_L", "eyeBlink_R")}.items():
        shapes[combo] = shapes[l] + shapes[r] - v
    return shapes


@pytest.fixture(scope="session")
def ict_remesh3(ict):
    """The ICT face crop remeshed to 3 levels with the default base size (shared by all test files)."""
    from warpwave import remesh
    return remesh(ict["neutral"], ict["faces"], levels=3)


def pytest_terminal_summary(terminalreporter):
    """Print (and optionally save) the worst float32 error per kernel stage and device (stage_errors.py)."""
    import json
    import os

    from stage_errors import rows
    table = rows()
    if not table:
        return
    tr = terminalreporter
    tr.section("Warp float32 vs float64 reference: worst error per stage and device")
    tr.write_line(f"{'stage':<38} {'device':<8} {'max abs error':>13} {'bound there':>11} {'err/bound':>9} {'checks':>6}")
    for stage, dev, err, bound, ratio, n in table:
        tr.write_line(f"{stage:<38} {dev:<8} {err:>13.3e} {bound:>11.3e} {ratio:>9.3f} {n:>6d}")
    path = os.environ.get("WARPWAVE_STAGE_ERRORS")
    if path:
        with open(path, "w") as fh:
            json.dump([dict(zip(("stage", "device", "max_abs_error", "bound", "ratio", "checks"), r))
                       for r in table], fh, indent=1)


@pytest.fixture(scope="session")
def retri_identity(ict):
    """An ICT identity re-triangulated into another topology, with ground truth (conftest_correspond)."""
    from conftest_correspond import retriangulated_identity
    return retriangulated_identity(ict)


@pytest.fixture(scope="session")
def retri_identity_closed(ict):
    """The same with the mouth and eye holes closed before re-triangulating."""
    from conftest_correspond import retriangulated_identity
    return retriangulated_identity(ict, closed=True)


@pytest.fixture(scope="session")
def retri_transfer(ict_remesh3, retri_identity):
    """The ICT remesh's correspondence onto ``retri_identity`` (named landmarks, triangle points)."""
    t = retri_identity
    return ict_remesh3.transfer(t["vertices"], t["faces"], t["landmarks"])


@pytest.fixture(scope="session")
def retri_transfer_closed(ict_remesh3, retri_identity_closed):
    t = retri_identity_closed
    return ict_remesh3.transfer(t["vertices"], t["faces"], t["landmarks"])
