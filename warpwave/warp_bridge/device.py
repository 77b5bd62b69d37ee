"""Device-resident data: warp arrays on the runner's device, other DLPack producers, torch tensors.

Nothing is copied: the launches read the input and write a new array of the same style (vec3 (F, V) /
(V,), or float (F, V, 3) / (V, 3)) on the same device, asynchronously on the device's current stream
(torch's current stream for tensors on CUDA). float64 warp arrays are cast to float32 on the device;
torch casts float64 tensors itself.
"""
from __future__ import annotations

import warp as wp

from ..kernels import lifting as K
from .arrays import frames_shape, torch_module
from .launch import MAX_THREADS_PER_LAUNCH, launch_frames


def warp_view(a: wp.array, v: int, name: str, device) -> tuple[wp.array, int, bool, bool]:
    """(vec3 float32 (F, v) array on ``device``, F, single, vec_style) of a warp array of vec3 / vec3d
    (F, v) / (v,) or float32 / float64 (F, v, 3) / (v, 3); float64 is cast into a new array."""
    if a.device != device:
        raise ValueError(f"{name} is on device {a.device}, this backend runs on {device}")
    if a.dtype in (wp.vec3, wp.vec3d):
        if a.ndim == 1 and a.shape[0] == v:
            a, frames, single = a.reshape((1, v)), 1, True
        elif a.ndim == 2 and a.shape[1] == v:
            frames, single = a.shape[0], False
        else:
            raise ValueError(f"{name} must have shape (F, {v}) or ({v},) of vec3, got {a.shape}")
        vec_style = True
    elif a.dtype in (wp.float32, wp.float64):
        frames, single = frames_shape(a.shape, v, name)
        a = a.reshape((frames, v, 3)) if single else a
        if not a.is_contiguous:
            raise ValueError(f"{name}: float arrays of shape (F, V, 3) must be contiguous")
        a = a.view(wp.vec3 if a.dtype == wp.float32 else wp.vec3d)
        vec_style = False
    else:
        raise ValueError(f"{name} must be a warp array of vec3 or float (..., 3), got dtype {a.dtype}")
    if a.dtype == wp.vec3d:
        b = wp.empty((frames, v), dtype=wp.vec3, device=device)
        launch_frames(K.cast_vec3d, frames, v, device, src=a, dst=b)
        a = b
    return a, frames, single, vec_style


class _DeviceArrays:
    def __init__(self, device, device_chunk_frames: int | None):
        self.device, self.device_chunk_frames = device, device_chunk_frames

    def enqueue_chunks(self, src, dst, frames, v, enqueue):
        """The whole launch sequence per chunk of ``device_chunk_frames`` frames (default: as many as
        one launch takes)."""
        step = min(self.device_chunk_frames or frames, MAX_THREADS_PER_LAUNCH // v)
        for a in range(0, frames, max(1, step)):
            b = min(a + step, frames)
            enqueue(src[a:b], dst[a:b], None)


class WarpArrays(_DeviceArrays):
    """Warp arrays on the runner's device, and other DLPack producers (through ``wp.from_dlpack``; the
    result is a warp array, which itself exports ``__dlpack__``)."""

    def apply(self, x, v_in: int, v_out: int, name: str, enqueue, dlpack: bool = False):
        a = wp.from_dlpack(x) if dlpack else x
        src, frames, single, vec_style = warp_view(a, v_in, name, self.device)
        dst = wp.empty((frames, v_out), dtype=wp.vec3, device=self.device)
        self.enqueue_chunks(src, dst, frames, max(v_in, v_out), enqueue)
        if vec_style:
            return dst[0] if single else dst
        out = dst.view(wp.float32)
        return out.reshape((v_out, 3)) if single else out


class TorchTensors(_DeviceArrays):
    """torch tensors, zero-copy through ``wp.from_torch`` on the runner's device; the result comes back
    on the tensor's own device."""

    def apply(self, x, v_in: int, v_out: int, name: str, enqueue):
        torch = torch_module()
        frames, single = frames_shape(x.shape, v_in, name)
        home = x.device
        here = torch.device(wp.device_to_torch(self.device))
        t = x.detach().to(device=here, dtype=torch.float32).contiguous().reshape(frames, v_in, 3)
        out = torch.empty((frames, v_out, 3), dtype=torch.float32, device=here)
        src, dst = wp.from_torch(t, dtype=wp.vec3), wp.from_torch(out, dtype=wp.vec3)
        if self.device.is_cuda:
            with wp.ScopedStream(wp.stream_from_torch(here)):
                self.enqueue_chunks(src, dst, frames, max(v_in, v_out), enqueue)
        else:
            self.enqueue_chunks(src, dst, frames, max(v_in, v_out), enqueue)
        out = out[0] if single else out
        return out if home == here else out.to(home)
