"""The caller's own host arrays page-locked in place (``cuMemHostRegister``), so a CUDA pipeline copies
them by DMA with no staging copy (issue 14).

An array is registered once, on first use, and stays registered until the array that owns its memory
is freed (a :func:`weakref.finalize` unregisters it first). Registration pins every page, which
costs time per GiB (``tools/probe_host_register.py`` measures it), so it pays where the same arrays
are passed again (a caller's ``out=``, a reused frame buffer). Arrays whose memory NumPy does not own
(a view of a ``bytes`` object, a memory map), or a driver that refuses, are not registered: the caller
then keeps the staging path. The memory is also mapped into the device's address space where the
driver allows it (:func:`device_pointer`), so a kernel can read and write it in place over the bus (the
preview's grid form: ``WarpRetargetPipeline.preview``).
"""
from __future__ import annotations

import ctypes
import threading
import weakref

import numpy as np
import warp as wp

__all__ = ["register", "unregister", "registered_count", "device_pointer"]

_CU_MEMHOSTREGISTER_PORTABLE = 0x01
_CU_MEMHOSTREGISTER_DEVICEMAP = 0x02
_lock = threading.Lock()
# owner's data pointer -> (bytes registered, its device address or None where it is not mapped)
_registered: dict[int, tuple[int, int | None]] = {}
_by_owner: dict[int, int] = {}           # id(owner) -> its data pointer, while it is registered
_driver = None


def _cuda():
    """libcuda's two entry points, or None where the driver library cannot be loaded."""
    global _driver
    if _driver is None:
        try:
            lib = ctypes.CDLL("libcuda.so.1")
            lib.cuMemHostRegister_v2.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_uint]
            lib.cuMemHostUnregister.argtypes = [ctypes.c_void_p]
            lib.cuMemHostGetDevicePointer_v2.argtypes = [ctypes.POINTER(ctypes.c_uint64), ctypes.c_void_p,
                                                         ctypes.c_uint]
            _driver = lib
        except (OSError, AttributeError):
            _driver = False
    return _driver or None


def _owner(a: np.ndarray) -> np.ndarray | None:
    """The ndarray that owns ``a``'s memory (walking views), or None if NumPy does not own it."""
    while isinstance(a.base, np.ndarray):
        a = a.base
    return a if a.base is None and a.flags.owndata else None


def _unregister(lib, ptr: int, key: int) -> None:
    with _lock:
        _by_owner.pop(key, None)
        if _registered.pop(ptr, None) is not None:
            lib.cuMemHostUnregister(ctypes.c_void_p(ptr))


def _known(owner: np.ndarray) -> int | None:
    """The registered data pointer of ``owner`` without asking NumPy for it (``ndarray.ctypes`` costs
    microseconds per call, a preview frame's budget), or None."""
    ptr = _by_owner.get(id(owner))
    entry = None if ptr is None else _registered.get(ptr)
    return ptr if entry is not None and entry[0] == owner.nbytes else None


def register(a: np.ndarray, device) -> bool:
    """Page-lock the memory of ``a`` (any view into an array NumPy owns) for ``device``'s context; True
    when it is (now or already) registered, False where it cannot be (the caller stages instead)."""
    lib = _cuda()
    owner = _owner(a)
    if lib is None or owner is None or owner.nbytes == 0:
        return False
    if _known(owner) is not None:
        return True
    ptr, size = int(owner.ctypes.data), int(owner.nbytes)
    with _lock:
        if ptr in _registered:
            return _registered[ptr][0] >= size
        with wp.ScopedDevice(device):       # its context current on this thread
            dptr = None
            rc = lib.cuMemHostRegister_v2(ctypes.c_void_p(ptr), ctypes.c_size_t(size),
                                          _CU_MEMHOSTREGISTER_PORTABLE | _CU_MEMHOSTREGISTER_DEVICEMAP)
            if rc == 0:
                out = ctypes.c_uint64(0)
                if lib.cuMemHostGetDevicePointer_v2(ctypes.byref(out), ctypes.c_void_p(ptr), 0) == 0 and out.value:
                    dptr = int(out.value)
            else:                           # a driver that will not map it: page-locked for DMA alone
                rc = lib.cuMemHostRegister_v2(ctypes.c_void_p(ptr), ctypes.c_size_t(size),
                                              _CU_MEMHOSTREGISTER_PORTABLE)
        if rc != 0:
            return False
        _registered[ptr] = (size, dptr)
        _by_owner[id(owner)] = ptr
    weakref.finalize(owner, _unregister, lib, ptr, id(owner))
    return True


def device_pointer(a: np.ndarray, device=None) -> int | None:
    """The device address of ``a``'s first element where its owner is registered and mapped (the same
    memory, reached over the bus), else None; with ``device``, ``a`` is registered first where it is not."""
    owner = _owner(a)
    if owner is None:
        return None
    ptr = _known(owner)
    if ptr is None and device is not None and register(a, device):
        ptr = _known(owner)
    entry = None if ptr is None else _registered.get(ptr)
    if entry is None or entry[1] is None:
        return None
    return entry[1] if a is owner else entry[1] + (int(a.ctypes.data) - ptr)


def unregister(a: np.ndarray) -> bool:
    """Unlock the memory of ``a``'s owner now instead of when it is freed; True if it was registered."""
    lib, owner = _cuda(), _owner(a)
    if lib is None or owner is None:
        return False
    ptr = int(owner.ctypes.data)
    with _lock:
        was = ptr in _registered
    _unregister(lib, ptr, id(owner))
    return was


def registered_count() -> int:
    """Arrays registered now (for tests and benchmarks)."""
    return len(_registered)
