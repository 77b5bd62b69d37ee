"""warpwave.checks: the shared integer-argument check and the first-bad-row search, and their messages."""
import numpy as np
import pytest

from warpwave.checks import check_finite, check_int, first_bad_row, first_nonfinite, location


@pytest.mark.parametrize("value, kwargs, message", [
    (2.5, dict(lo=1), r"^n must be an integer >= 1, got 2\.5$"),
    (True, dict(lo=0), r"^n must be an integer >= 0, got True$"),
    (np.bool_(True), dict(lo=0), r"^n must be an integer >= 0, got "),
    ("3", dict(), r"^n must be an integer, got '3'$"),
    (0, dict(lo=1), r"^n must be >= 1, got 0$"),
    (4, dict(lo=0, hi=3), r"^n must be in 0\.\.3, got 4$"),
    (-1, dict(lo=0, hi=3), r"^n must be in 0\.\.3, got -1$"),
    (9, dict(hi=3), r"^n must be <= 3, got 9$"),
    (1.0, dict(lo=1, none_ok=True), r"^n must be None or an integer >= 1, got 1\.0$"),
])
def test_check_int_names_the_argument_the_bounds_and_the_value(value, kwargs, message):
    with pytest.raises(ValueError, match=message):
        check_int("n", value, **kwargs)


def test_check_int_returns_python_ints():
    for value in (3, np.int64(3), np.uint8(3)):
        got = check_int("n", value, 0, 3)
        assert got == 3 and type(got) is int
    assert check_int("n", None, 1, none_ok=True) is None


def test_first_bad_row_across_blocks():
    """A batch of 1.2M values spans two search blocks (1M values each): the index counts from the
    batch start, and the first bad row in C order wins over a later one."""
    x = np.zeros((200, 2000, 3), dtype=np.float32)
    assert first_nonfinite(x) is None
    x[190, 5, 2] = np.inf
    x[180, 1999, 0] = np.nan
    assert first_nonfinite(x) == (180, 1999)
    assert first_nonfinite(x[0]) is None and first_nonfinite(x[180]) == (1999,)
    assert first_bad_row(np.array([0.0, 1.0, np.nan, np.inf])) == (2,)
    assert first_bad_row(np.zeros((0, 4, 3))) is None and first_bad_row(np.zeros((3, 0, 3))) is None
    assert first_bad_row(x, lambda v: v == 5) is None
    x[7, 3, 1] = 5.0
    assert first_bad_row(x, lambda v: v == 5) == (7, 3)


def test_location_and_check_finite_message():
    assert location((3, 17)) == "frame 3, vertex 17" and location((3, 17), first_frame=10) == "frame 13, vertex 17"
    assert location((17,)) == "vertex 17"
    x = np.zeros((4, 20, 3))
    x[3, 17, 1] = -np.inf
    with pytest.raises(ValueError, match=r"^frames holds a non-finite value \(-inf\) at frame 5, vertex 17$"):
        check_finite(x, "frames", first_frame=2)
    check_finite(x[:3], "frames")
