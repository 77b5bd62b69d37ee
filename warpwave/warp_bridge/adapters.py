"""One adapter per array kind, picked per call: NumPy / host data (:class:`~.host.NumpyCpu` on the
``cpu`` device, :class:`~.pinned.NumpyCuda` on CUDA), warp arrays and DLPack producers
(:class:`~.device.WarpArrays`), torch tensors (:class:`~.device.TorchTensors`)."""
from __future__ import annotations

from .arrays import array_kind
from .device import TorchTensors, WarpArrays
from .host import NumpyCpu
from .pinned import NumpyCuda


class Adapters:
    """The adapters of one runner (each keeps its own buffers and threads between calls)."""

    def __init__(self, device, cpu_threads: int, max_chunk_bytes: int, device_chunk_frames: int | None):
        self.device = device
        self.host = (NumpyCpu if device.is_cpu else NumpyCuda)(device, cpu_threads, max_chunk_bytes)
        self.warp = WarpArrays(device, device_chunk_frames)
        self.torch = TorchTensors(device, device_chunk_frames)

    def apply(self, x, v_in: int, v_out: int, name: str, enqueue, out=None):
        """Run ``enqueue(src (c, v_in), dst (c, v_out), record[, slot])`` over all frames of ``x`` in its
        own kind; the result goes into ``out`` where one is given (host data: NumPy or a warp cpu array)."""
        kind = array_kind(x)
        if kind == "warp" and x.device.is_cpu and (self.device.is_cuda or out is not None):
            kind = "numpy"                       # host data (for a GPU pipeline: pinned is read by DMA)
        if out is not None and kind != "numpy":
            raise ValueError("out= takes host arrays (NumPy, or a warp cpu array) for host inputs; "
                             f"got a {kind} input")
        if kind == "numpy":
            return self.host.apply(x, v_in, v_out, name, enqueue, out)
        if kind == "torch":
            return self.torch.apply(x, v_in, v_out, name, enqueue)
        return self.warp.apply(x, v_in, v_out, name, enqueue, dlpack=(kind == "dlpack"))
