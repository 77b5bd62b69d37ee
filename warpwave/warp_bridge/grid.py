"""The CUDA preview form ``"grid"``: one frame in one launch over many blocks with grid barriers
(:mod:`warpwave.kernels.preview`). Its state per pipeline: the all-level tables, two work rows and the
barrier counter."""
from __future__ import annotations

import warp as wp

from ..checks import check_int
from .launch import kernel_inputs

# Threads per block of the grid preview: by default the fewest (a multiple of 32, at least
# MIN_BLOCK_DIM) that give its widest stage a thread per row on at most one block per SM, so the rows
# spread over every SM. Measured on an H100 (bench/fused.py in tools/gpu_verify.sh, host in / host
# out, before the synthesis took one stage per level): paper scale 84 x 128 61.0 us, 112 x 96 (the
# default) 62.0-65.9, 42 x 256 63.7, 21 x 512 69.0; production scale 132 x 512 (the default)
# 327.7-345.7 us, 132 x 256 334.9, 132 x 128 367.5-373.3.
MIN_BLOCK_DIM = 64


def widest_stage(sizes) -> int:
    """Threads the widest stage of the grid preview takes: the last (a thread per vertex) or the finest
    update (``LANES`` per row)."""
    from ..kernels import preview as KP

    return max(int(sizes[-1]), int(sizes[-2]) * KP.LANES)


def default_launch(sizes, sm_count: int) -> tuple[int, int]:
    """(block_dim, blocks) of the grid preview for a hierarchy of ``sizes`` on ``sm_count`` SMs."""
    from ..kernels import preview as KP

    widest = widest_stage(sizes)
    sms = max(1, int(sm_count))
    per_block = -(-widest // sms)
    block_dim = min(KP.MAX_BLOCK_DIM, max(MIN_BLOCK_DIM, -(-per_block // 32) * 32))
    return block_dim, max(1, min(sms, -(-widest // block_dim)))


class GridPreview:
    """One-frame launches of :func:`~warpwave.kernels.preview.preview_frame` for one pipeline.

    tables : the pipeline's :class:`~warpwave.kernels.fused.FusedTables` (on ``device``).
    sizes : V_0 .. V_n of the hierarchy. block_dim : threads per block (a multiple of 32, at most
    :data:`~warpwave.kernels.preview.MAX_BLOCK_DIM`; default :func:`default_launch`). blocks : blocks of
    the launch; default enough for the widest stage (a thread per row, ``LANES`` per update row), at
    most the device's SM count, so that every block is resident at once (fewer blocks take several
    rounds per stage)."""

    def __init__(self, tables, sizes, device, block_dim: int | None = None, blocks: int | None = None):
        from ..kernels import preview as KP

        if not device.is_cuda:
            raise ValueError("the grid preview runs on CUDA only")
        most = max(1, int(device.sm_count))
        auto_dim, auto_blocks = default_launch(sizes, most)
        if block_dim is None:
            block_dim = auto_dim
        block_dim = check_int("block_dim", block_dim, 32, KP.MAX_BLOCK_DIM)
        if block_dim % 32:
            raise ValueError(f"block_dim must be a multiple of 32, got {block_dim}")
        if blocks is None:
            blocks = auto_blocks if block_dim == auto_dim else min(most, -(-widest_stage(sizes) // block_dim))
        self.kernel = KP.preview_frame
        self.tables, self.device, self.block_dim = tables, device, block_dim
        vn = int(sizes[-1])
        self.blocks = check_int("blocks", blocks, 1, most)
        self.threads = self.blocks * block_dim
        self.work = wp.zeros((2, vn), dtype=wp.vec3, device=device)      # two rows: see the kernel
        self.counter = wp.zeros(1, dtype=wp.uint64, device=device)
        wp.load_module(self.kernel.module, device=device)

    def enqueue(self, src, dst, record: list | None = None):
        """Frame 0 of ``src`` (1, V_n) vec3 -> frame 0 of ``dst`` (1, V_n) on the device's current stream;
        ``record`` a list: the launch is appended to it as a ``wp.Launch`` instead (not run)."""
        cmd = wp.launch(self.kernel, dim=self.threads, block_dim=self.block_dim, device=self.device,
                        inputs=kernel_inputs(self.kernel, src=src, dst=dst, work=self.work, tb=self.tables,
                                             counter=self.counter, threads=self.threads),
                        record_cmd=record is not None)
        if record is not None:
            record.append(cmd)
