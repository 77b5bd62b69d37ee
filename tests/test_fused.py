"""The fused retarget kernel (warpwave.kernels.fused), the bridge's choice between it and the
multi-launch kernels, and host arrays with ``out=`` (pinned or not).

The oracle, tables and tolerance are those of tests/test_warp_backend.py (float32 against float64:
``1e-5 * max|displacement| + 4 * eps32 * (max|S0| + max|T0|)``; see its docstring). On the cpu device
a block is one lane; on CUDA the block has ``block_dim`` threads and the barriers between stages are
exercised, so each variant is run with several block sizes there.
"""
import numpy as np
import pytest
import warp as wp

from warpwave.kernels import fused as FK
from warpwave.warp_backend import WarpRetargetPipeline, _choose_fused, resolve_device

from test_warp_backend import (_pipeline_case, assert_close, device, oracle_retarget, tables,  # noqa: F401
                               tol)

_CUDA = wp.get_cuda_device_count() > 0


def _variants(dev: str):
    """(frames_per_block, block_dim) pairs: on cuda, block sizes smaller and larger than the level sizes."""
    if dev == "cpu":
        return [(1, None), (3, None), (4, None), (8, None)]
    return [(1, 32), (1, 256), (2, 64), (3, 128), (4, 512)]


@pytest.mark.parametrize("local", [False, True], ids=["global", "local"])
def test_fused_kernel_equals_oracle(tables, device, local):  # noqa: F811
    N, A, s = tables
    S, S0, T0, maps, k = _pipeline_case(N, A, s, np.random.default_rng(21), local, frames=9)
    ref = oracle_retarget(S.astype(np.float32).astype(np.float64), N, A, maps, S0, T0)
    bound = tol(S - S0, S0, T0)
    multi = WarpRetargetPipeline(N, A, maps, S0, T0, device=device, details_identity_from=k, kernel="multi")
    assert multi.fused is None
    ref_multi = multi.retarget(S)
    assert_close(ref_multi, ref, bound, "retarget multi-launch")
    for fpb, bd in _variants(str(resolve_device(device))):
        p = WarpRetargetPipeline(N, A, maps, S0, T0, device=device, details_identity_from=k, kernel="fused",
                                 frames_per_block=fpb, block_dim=bd)
        assert p.fused is not None and p.fused.frames_per_block == fpb
        out = p.retarget(S)                      # 9 frames: a partial last block for fpb = 2, 4
        assert out.shape == S.shape and out.dtype == np.float32
        assert_close(out, ref, bound, "retarget fused")
        # one frame alone and in place on the device agree with the batch bit for bit; the preview
        # (on CUDA one frame per block and its own block size: another compiled kernel) to rounding
        assert np.array_equal(p.retarget(S[5]), out[5])
        assert_close(p.preview(S[5]), ref[5], bound, "preview fused")
        x = wp.array(S.astype(np.float32), dtype=wp.vec3, device=device)
        p._enqueue(x, x, None)                   # src and dst may be the same array
        assert np.array_equal(x.numpy(), out)
    # the fused and the multi-launch paths agree to float32 rounding (not bit for bit)
    assert np.abs(out - ref_multi).max() <= bound


def test_auto_choice_follows_shared_memory():
    cpu = resolve_device("cpu")
    assert _choose_fused(cpu, 10**6, "auto", None, None).capacity == "cpu"      # no size limit on cpu
    assert _choose_fused(cpu, 100, "multi", None, None) is None
    with pytest.raises(ValueError, match="frames_per_block must be one of"):
        _choose_fused(cpu, 100, "auto", 5, None)
    with pytest.raises(ValueError, match="block_dim must be an integer"):
        _choose_fused(cpu, 100, "auto", None, 0)
    with pytest.raises(ValueError, match="kernel must be one of"):
        WarpRetargetPipeline([np.ones((1, 2)) / 2], None, np.eye(3)[None].repeat(3, 0), np.zeros((3, 3)),
                             np.zeros((3, 3)), device="cpu", kernel="fast")


@pytest.mark.skipif(not _CUDA, reason="no CUDA device")
def test_auto_choice_on_cuda():
    dev = resolve_device("cuda:0")
    limit = dev.max_shared_memory_per_block
    c = _choose_fused(dev, 5214, "auto", None, None)                  # paper scale fits
    assert c is not None and c.capacity >= 5214 and FK.tile_bytes(c.capacity, c.frames_per_block) <= limit
    big = FK.CAPACITIES[-1] + 1
    assert _choose_fused(dev, big, "auto", None, None) is None        # production scale: multi-launch
    with pytest.raises(ValueError, match="does not fit"):
        _choose_fused(dev, big, "fused", None, None)


def test_out_and_host_warp_arrays(tables, device):  # noqa: F811
    N, A, s = tables
    vn = s[-1]
    S, S0, T0, maps, k = _pipeline_case(N, A, s, np.random.default_rng(22), True, frames=6)
    p = WarpRetargetPipeline(N, A, maps, S0, T0, device=device, details_identity_from=k,
                             max_chunk_bytes=2 * 12 * vn)              # chunks of 2 frames: both buffer sets
    ref = p.retarget(S)
    out = np.full(S.shape, np.nan, np.float32)
    assert p.retarget(S, out=out) is out and np.array_equal(out, ref)
    one = np.empty((vn, 3), np.float32)
    assert p.retarget(S[3], out=one) is one and np.array_equal(one, ref[3])
    # warp host arrays, pinned on CUDA (read and written by DMA), in and out
    pin_in, pin_out = p.pinned_frames(6), p.pinned_frames(6)
    assert pin_in.pinned == p.device.is_cuda and pin_in.shape == (6, vn)
    pin_in.numpy()[...] = S.astype(np.float32)
    assert p.retarget(pin_in, out=pin_out) is pin_out and np.array_equal(pin_out.numpy(), ref)
    flat = wp.zeros((6, vn, 3), dtype=wp.float32, device="cpu", pinned=p.device.is_cuda)
    assert np.array_equal(p.retarget(pin_in, out=flat).numpy(), ref)
    assert np.array_equal(p.retarget(S.astype(np.float32), out=pin_out).numpy(), ref)   # NumPy in, pinned out
    # out in place over the input
    x = S.astype(np.float32)
    assert np.array_equal(p.retarget(x, out=x), ref)
    # bad out: one clear ValueError before any work
    for bad in (np.empty(S.shape, np.float64), np.empty((6, vn + 1, 3), np.float32),
                np.empty((3, 6, vn), np.float32).transpose(1, 2, 0)):           # dtype, shape, layout
        with pytest.raises(ValueError, match="out must be a writeable C-contiguous float32 array"):
            p.retarget(S, out=bad)
    if p.device.is_cuda:                         # device input: the result stays on the device
        with pytest.raises(ValueError, match="out= takes host arrays"):
            p.retarget(wp.array(S.astype(np.float32), dtype=wp.vec3, device=device), out=out)
