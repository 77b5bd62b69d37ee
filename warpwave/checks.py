"""Argument and array checks shared by every module, with one message format.

- :func:`check_int`: an integer argument within bounds. Not an integer (a bool, a float, a string):
  ``"{name} must be an integer >= 1, got 2.5"``; out of bounds: ``"{name} must be >= 1, got 0"`` or
  ``"{name} must be in 0..3, got 4"``.
- :func:`first_bad_row`: the first (frame, vertex) or vertex whose row holds a bad value (NaN or inf by
  default), searched in blocks of about 1M values, so the temporary mask stays small for any batch.
- :func:`location`: that index in words, ``"frame 3, vertex 17"`` (frames counted from ``first_frame``,
  for a chunk of a longer batch) or ``"vertex 17"``; every error about a value says where with it.
- :func:`check_finite`: ValueError ``"{name} holds a non-finite value (nan) at frame 3, vertex 17"``.

File readers and writers raise their own error type (:class:`warpwave.io.AnimationFileError`, which
names the file) with the same :func:`location` words. NumPy only; imports nothing of warpwave.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

__all__ = ["check_int", "first_bad_row", "first_nonfinite", "first_bad_value", "location", "check_finite"]

# Values per block of the row search: the boolean mask of one block is at most 1 MiB.
_BLOCK_VALUES = 1 << 20


def check_int(name: str, value, lo: int | None = None, hi: int | None = None, *,
              none_ok: bool = False) -> int | None:
    """``value`` as a Python int, after checking it is an integer (Python or NumPy, not a bool) with
    ``lo <= value <= hi`` (either bound may be None); None passes through when ``none_ok``.
    Raises ValueError naming ``name``, the bounds and the value given."""
    if none_ok and value is None:
        return None
    if lo is not None and hi is not None:
        bounds = f"in {lo}..{hi}"
    elif lo is not None:
        bounds = f">= {lo}"
    elif hi is not None:
        bounds = f"<= {hi}"
    else:
        bounds = ""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        kind = ("None or an integer" if none_ok else "an integer") + (f" {bounds}" if bounds else "")
        raise ValueError(f"{name} must be {kind}, got {value!r}")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ValueError(f"{name} must be {bounds}, got {value!r}")
    return int(value)


def _not_finite(values: np.ndarray) -> np.ndarray:
    return ~np.isfinite(values)


def first_bad_row(x: np.ndarray, bad: Callable[[np.ndarray], np.ndarray] = _not_finite) -> tuple[int, ...] | None:
    """Index of the first row of ``x`` (all axes but the last; for a 1-D array, each element) holding
    a value where ``bad(values)`` (an elementwise bool mask) is True, in C order, or None.

    x: (n,), (V, C) or (F, V, C) array. Returns ``(i,)``, ``(vertex,)`` or ``(frame, vertex)``.
    """
    a = np.asarray(x)
    if a.ndim <= 1:
        hits = np.flatnonzero(bad(a.reshape(-1)))
        return (int(hits[0]),) if hits.size else None
    step = max(1, _BLOCK_VALUES // max(1, a.size // max(1, a.shape[0])))
    for s in range(0, a.shape[0], step):
        mask = bad(a[s:s + step])
        if mask.any():
            idx = np.argwhere(mask.any(axis=-1))[0]
            return (s + int(idx[0]),) + tuple(int(i) for i in idx[1:])
    return None


def first_nonfinite(x: np.ndarray) -> tuple[int, ...] | None:
    """:func:`first_bad_row` for NaN and infinity."""
    return first_bad_row(x)


def location(index: tuple[int, ...], first_frame: int = 0) -> str:
    """``(frame, vertex)`` -> ``"frame F, vertex V"`` (F counted from ``first_frame``); ``(vertex,)`` ->
    ``"vertex V"``."""
    if len(index) == 1:
        return f"vertex {index[0]}"
    return f"frame {first_frame + index[0]}, vertex {index[1]}"


def first_bad_value(x: np.ndarray, index: tuple[int, ...], bad: Callable = _not_finite):
    """The first value of row ``x[index]`` for which ``bad`` holds (the one an error message quotes)."""
    row = np.asarray(x)[index]
    return np.atleast_1d(row)[np.atleast_1d(bad(row))][0]


def check_finite(x: np.ndarray, name: str, first_frame: int = 0) -> None:
    """ValueError ``"{name} holds a non-finite value ({value}) at {location}"`` for the first row of
    ``x`` ((V, 3) or (F, V, 3)) with a NaN or infinity; nothing otherwise."""
    index = first_nonfinite(x)
    if index is not None:
        raise ValueError(f"{name} holds a non-finite value ({first_bad_value(x, index)}) at "
                         f"{location(index, first_frame)}")
