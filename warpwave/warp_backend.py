"""Bridge to the Warp kernels (:mod:`warpwave.kernels.lifting`): upload tables once, launch, convert arrays.

Three objects, each built once from the float64 operators of the reference path and reused for any
number of frames:

- :class:`WarpWavelets` (prediction, update): multi-level analysis and synthesis, the ``backend="warp"``
  of :class:`warpwave.WaveletTransform`.
- :class:`WarpSubdivision` (prediction): Butterfly subdivision (synthesis with zero details).
- :class:`WarpRetargetPipeline` (prediction, update, coefficient maps, neutrals): the whole retarget
  ``T = T0 + synthesize(M . analyze(S - S0))`` of :class:`warpwave.Retargeter`, batched, plus a
  low-latency single-frame :meth:`~WarpRetargetPipeline.preview` (a CUDA graph on GPUs).

Arrays in and out (positions are ``(V, 3)`` single frames or ``(F, V, 3)`` batches):

- NumPy (or anything ``np.asarray`` takes): copied to the device once per chunk of frames, NumPy
  float32 comes back, or goes into ``out=`` (:meth:`WarpRetargetPipeline.retarget`). On the ``cpu``
  device a C-contiguous float32 input is read in place and the kernels write straight into the
  returned array (no copies at all).
- Host ``warp.array`` (``device="cpu"``) given to a CUDA pipeline: host data like NumPy; when it is
  pinned (``pinned=True``, e.g. :meth:`WarpRetargetPipeline.pinned_frames`) it is read, and a pinned
  ``out=`` written, by DMA with no staging copy.
- ``warp.array`` on the pipeline's device: ``vec3`` arrays of shape (F, V) / (V,) or float arrays of
  shape (F, V, 3) / (V, 3); the result is a new warp array of the same style on the same device,
  computed asynchronously on the device's current stream (no host synchronisation).
- PyTorch tensors: zero-copy through ``wp.from_torch``; kernels run on torch's current stream; a
  torch tensor comes back on the tensor's device. (torch is optional: only used if the input is one.)
- Other DLPack producers (``__dlpack__``, e.g. CuPy, JAX): zero-copy through ``wp.from_dlpack``; the
  result is a ``warp.array``, which itself exports ``__dlpack__``.

Precision. Everything on the device is float32: float64 inputs are rounded to float32 on the way in
(on the host for NumPy, on the device for warp float64 arrays, by torch for tensors), tables and maps
are rounded once at construction. Results are float32. The source neutral is subtracted per element
before any weight is applied, so intermediates stay at displacement scale.

Values are not checked for NaN or inf (a full extra pass on the hot path): a non-finite input value
gives non-finite output values in the same frame only (frames never mix).

Memory. Device-resident inputs are processed in place into the output (no work buffer). NumPy inputs
on a GPU go through one pinned host and one device buffer of at most ``max_chunk_bytes`` (default
256 MiB) each way, double-buffered, so the device memory used is bounded for any frame count; the
copy in, the kernels and the copy out run on three streams, so one chunk's copies overlap another's
compute, and the host-side copies into and out of the pinned buffers are split over up to 8 threads.
Launches are also split in chunks of at most ``2**31 - 1`` threads.

CPU threads. Warp runs a ``cpu`` launch on one core, but the launch releases the GIL, so
``cpu_threads=k`` runs k frame ranges of a NumPy input on k Python threads at once (each with its own
launches); the default is one thread per available core. Measured on 2 cores (``bench/RESULTS.md``,
paper scale, 5,214 vertices): 3,725 frames/s with 1 thread, 7,604 with 2; 1.78x with the 1- and
2-thread runs interleaved.

None of these objects is safe to call from several threads at once (they reuse buffers).

The implementation is the package :mod:`warpwave.warp_bridge` (device tables, one level schedule, one
adapter per array kind, the preview graphs); this module is its public face and keeps the names that
other modules import.
"""
from __future__ import annotations

from .warp_bridge.launch import resolve_device
from .warp_bridge.retarget import WarpRetargetPipeline
from .warp_bridge.wavelets import WarpSubdivision, WarpWavelets

# Other names that modules, benches and tests import from here (pipeline_warp: _available_cores, _csr,
# _upload_csr; tests/test_fused.py: _choose_fused, _fused_tables), under their old names.
from .warp_bridge.fused import FUSED_DEFAULTS as _FUSED_DEFAULTS  # noqa: F401
from .warp_bridge.fused import KERNEL_CHOICES  # noqa: F401
from .warp_bridge.fused import PREVIEW_BLOCK_DIM as _PREVIEW_BLOCK_DIM  # noqa: F401
from .warp_bridge.fused import FusedChoice as _FusedChoice  # noqa: F401
from .warp_bridge.fused import choose_fused as _choose_fused  # noqa: F401
from .warp_bridge.fused import fused_tables as _fused_tables  # noqa: F401
from .warp_bridge.launch import available_cores as _available_cores  # noqa: F401
from .warp_bridge.runner import DEFAULT_MAX_CHUNK_BYTES  # noqa: F401
from .warp_bridge.tables import csr as _csr  # noqa: F401
from .warp_bridge.tables import upload_csr as _upload_csr  # noqa: F401

__all__ = ["WarpWavelets", "WarpSubdivision", "WarpRetargetPipeline", "resolve_device"]
