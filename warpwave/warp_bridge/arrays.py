"""Array kinds and the shape and dtype checks every adapter shares (positions: (V, 3) or (F, V, 3))."""
from __future__ import annotations

import sys

import numpy as np
import warp as wp


def torch_module():
    """torch if the caller has imported it, else None (torch is optional and never imported here)."""
    return sys.modules.get("torch")


def array_kind(x) -> str:
    """"warp", "torch", "numpy" (NumPy, or anything ``np.asarray`` takes) or "dlpack" (another
    ``__dlpack__`` producer)."""
    if isinstance(x, wp.array):
        return "warp"
    t = torch_module()
    if t is not None and isinstance(x, t.Tensor):
        return "torch"
    if isinstance(x, np.ndarray) or not hasattr(x, "__dlpack__"):
        return "numpy"
    return "dlpack"


def shape_error(name: str, v: int, shape) -> ValueError:
    return ValueError(f"{name} must have shape (F, {v}, 3) or ({v}, 3), got {tuple(shape)}")


def real_array(x, name: str) -> np.ndarray:
    """``np.asarray(x)``; ValueError unless it holds real numbers (float or integer; a complex or bool
    array would otherwise be cast silently on the way to float32)."""
    x = np.asarray(x)
    if not (np.issubdtype(x.dtype, np.floating) or np.issubdtype(x.dtype, np.integer)):
        raise ValueError(f"{name} must be a float array, got dtype {x.dtype}")
    return x


def frames_shape(shape, v: int, name: str) -> tuple[int, bool]:
    """(F, single) of a (V, 3) or (F, V, 3) shape; ValueError naming expected and actual shape."""
    shape = tuple(int(s) for s in shape)
    if len(shape) == 2 and shape == (v, 3):
        return 1, True
    if len(shape) == 3 and shape[1:] == (v, 3):
        return shape[0], False
    raise shape_error(name, v, shape)


def host_view(a: wp.array, v: int, name: str) -> tuple[np.ndarray, wp.array | None]:
    """(NumPy (F, v, 3) or (v, 3) view, the (F, v) vec3 warp array if pinned else None) of a warp cpu
    array of vec3 (F, v) / (v,) or float32 (F, v, 3) / (v, 3)."""
    if a.dtype in (wp.vec3, wp.float32, wp.vec3d, wp.float64) and a.is_contiguous:
        view = a.numpy()                              # vec3 arrays come back with a trailing axis of 3
        frames, _ = frames_shape(view.shape, v, name)
        if a.dtype in (wp.vec3d, wp.float64) or not a.pinned:
            return view, None
        flat = a if a.dtype == wp.vec3 else a.view(wp.vec3)
        return view, flat.reshape((frames, v))
    raise ValueError(f"{name} must be a contiguous warp cpu array of vec3 or float (..., 3), got dtype {a.dtype}")


def host_out(out, frames: int, single: bool, v: int) -> tuple[np.ndarray, wp.array | None]:
    """(F, v, 3) float32 NumPy view of the result buffer and, if it is pinned host memory, the warp
    array for DMA: ``out`` (checked) or a new array."""
    if out is None:
        return np.empty((frames, v, 3), dtype=np.float32), None
    want = (v, 3) if single else (frames, v, 3)
    pinned = None
    if isinstance(out, wp.array):
        if not out.device.is_cpu:
            raise ValueError(f"out must be a host array (NumPy or a warp cpu array), got one on {out.device}")
        arr, pinned = host_view(out, v, "out")
    else:
        arr = out
    if not isinstance(arr, np.ndarray) or arr.dtype != np.float32 or not arr.flags.c_contiguous \
            or not arr.flags.writeable or tuple(arr.shape) != want:
        got = f"{arr.dtype} {tuple(arr.shape)}" if isinstance(arr, np.ndarray) else type(arr).__name__
        raise ValueError(f"out must be a writeable C-contiguous float32 array of shape {want}, got {got}")
    return arr.reshape(frames, v, 3), pinned
