"""Device choice and launches with the kernel's arguments given by name.

``wp.launch`` (warp-lang 1.20) takes ``inputs`` only as a sequence in the kernel's argument order.
:func:`kernel_inputs` builds that sequence from names, reading the order from the kernel's own
signature, so every launch names each argument and no positional list has to be kept in step
between the kernel module and the bridge: renaming or reordering a kernel argument makes a launch
fail with the name, before anything runs, instead of passing a table in the wrong slot.
"""
from __future__ import annotations

import inspect
import os

import warp as wp

from ..kernels import lifting as K

# Warp's launch bound: threads of one launch.
MAX_THREADS_PER_LAUNCH = 2**31 - 1

_ARG_NAMES: dict = {}        # kernel -> its argument names in order (read once per kernel)


def available_cores() -> int:
    """Cores this process may run on (its affinity mask where the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def resolve_device(device=None) -> wp.context.Device:
    """``"cpu"``, ``"cuda"``, ``"cuda:N"``, a ``warp`` Device, or None (the GPU when present, else cpu)."""
    wp.init()
    if device is None:
        device = "cuda" if wp.is_cuda_available() else "cpu"
    try:
        return wp.get_device(device)
    except (RuntimeError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"unknown or unavailable Warp device {device!r}: {exc}") from None


def kernel_inputs(kernel: wp.Kernel, **named) -> list:
    """``kernel``'s positional ``inputs`` from its arguments by name; TypeError naming what is missing
    or unknown."""
    names = _ARG_NAMES.get(kernel)
    if names is None:
        names = _ARG_NAMES[kernel] = tuple(inspect.signature(kernel.func).parameters)
    if len(named) != len(names) or not all(n in named for n in names):
        missing = [n for n in names if n not in named]
        unknown = [n for n in named if n not in names]
        raise TypeError(f"kernel {kernel.key}: missing arguments {missing}, unknown arguments {unknown}")
    return [named[n] for n in names]


def launch_frames(kernel: wp.Kernel, frames: int, count: int, device, record: list | None = None, **named):
    """One 2-D launch of a multi-launch kernel over (frame blocks of ``K.FRAMES_PER_THREAD``, ``count``
    vertices), arguments by name. Nothing runs for zero frames or vertices. ``record``: a list that
    gets the recorded command (``Launch``, replayed by the caller) instead of launching now."""
    if count == 0 or frames == 0:
        return
    blocks = -(-frames // K.FRAMES_PER_THREAD)
    cmd = wp.launch(kernel, dim=(blocks, count), inputs=kernel_inputs(kernel, **named), device=device,
                    record_cmd=record is not None)
    if record is not None:
        record.append(cmd)


def launch_split_update(count: int, device, record: list | None = None, **named):
    """One launch of :func:`warpwave.kernels.split.update_split` over ``count`` rows (frame 0), arguments
    by name; ``record`` as :func:`launch_frames`."""
    from ..kernels import split as KS

    if count == 0:
        return
    kernel = KS.update_split
    cmd = wp.launch_tiled(kernel, dim=[-(-count // KS.ROWS)], inputs=kernel_inputs(kernel, **named),
                          block_dim=KS.ROWS * KS.LANES, device=device, record_cmd=record is not None)
    if record is not None:
        record.append(cmd)
