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
from warpwave.warp_bridge.fused import cuda_auto
from warpwave.warp_backend import WarpRetargetPipeline, _choose_fused, resolve_device

from cpu_lanes import run_with_lanes
from test_warp_backend import _oracle_case, _pipeline_case, assert_close, oracle_retarget, tables, tol  # noqa: F401

_CUDA = wp.get_cuda_device_count() > 0


def _variants(dev: str):
    """(frames_per_block, block_dim, CUDA form): on cuda, block sizes smaller and larger than the level
    sizes, both table layouts, a partial warp."""
    if dev == "cpu":
        return [(1, None, None), (8, None, None)]          # 9 frames: 8 + a partial block of 1
    return [(1, 32, "slice"), (1, 256, "slice"), (2, 64, "slice"), (3, 128, "slice"), (4, 512, "slice"),
            (3, 45, "slice"), (3, 128, "csr"), (3, 45, "native"), (1, 256, "native"), (2, 64, "native"),
            (2, 512, "native"), (2, 45, "packed"), (3, 128, "packed"), (1, 256, "packed"), (2, 512, "packed")]


@pytest.mark.parametrize("local", [False, True], ids=["global", "local"])
def test_fused_kernel_equals_oracle(tables, device, local):  # noqa: F811 (tables: the imported fixture)
    N, A, s = tables
    S, S0, T0, maps, k, ref, bound = _oracle_case(N, A, s, 21, local, 9)
    multi = WarpRetargetPipeline(N, A, maps, S0, T0, device=device, details_identity_from=k, kernel="multi")
    assert multi.fused is None
    ref_multi = multi.retarget(S)
    assert_close(ref_multi, ref, bound, "retarget multi-launch")
    for fpb, bd, layout in _variants(str(resolve_device(device))):
        p = WarpRetargetPipeline(N, A, maps, S0, T0, device=device, details_identity_from=k, kernel="fused",
                                 frames_per_block=fpb, block_dim=None if layout else bd)
        if layout:                               # the form asked for (the pipeline takes the default one)
            p.fused = _choose_fused(p.device, s[-1], "fused", fpb, bd, layout)
            assert p.fused.layout == layout and p.fused.block_dim == bd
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
    with pytest.raises(ValueError, match="layout must be one of"):
        _choose_fused(cpu, 100, "auto", None, None, "ell")
    with pytest.raises(ValueError, match="block_dim must be (an integer )?in 1..1024"):
        _choose_fused(cpu, 100, "auto", None, 0)
    with pytest.raises(ValueError, match="kernel must be one of"):
        WarpRetargetPipeline([np.ones((1, 2)) / 2], None, np.eye(3)[None].repeat(3, 0), np.zeros((3, 3)),
                             np.zeros((3, 3)), device="cpu", kernel="fast")


@pytest.mark.skipif(not _CUDA, reason="no CUDA device")
def test_auto_choice_on_cuda():
    dev = resolve_device("cuda:0")
    limit = dev.max_shared_memory_per_block
    auto = _choose_fused(dev, 5214, "auto", None, None)              # auto on CUDA: as measured (cuda_auto)
    assert (auto is None) == (cuda_auto() == "multi")
    c = _choose_fused(dev, 5214, "fused", None, None)                 # paper scale fits when asked
    assert c is not None and c.capacity >= 5214 and FK.tile_bytes(c.capacity, c.frames_per_block) <= limit
    big = FK.CAPACITIES[-1] + 1
    assert _choose_fused(dev, big, "auto", None, None) is None        # production scale: multi-launch
    with pytest.raises(ValueError, match="does not fit"):
        _choose_fused(dev, big, "fused", None, None)
    with pytest.raises(ValueError, match="block_dim must be at most 512"):   # registers capped for 512
        _choose_fused(dev, 100, "fused", 2, 1024, "slice")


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


_LANES_SCRIPT = r"""
from warpwave.kernels import fused as FK
from warpwave.warp_backend import _fused_tables
maps = wp.array(d["maps"].astype(np.float32), dtype=wp.mat33, device="cpu")
# the tables as the CUDA fused kernel gets them (entries ordered for 32 banks) and in CSR order
tables = {banks: _fused_tables(N, A, sizes, maps, 1, vec(d["S0"]), vec(d["T0"]), "cpu", banks) for banks in (32, 0)}
src = wp.array(d["S"].astype(np.float32), dtype=wp.vec3, device="cpu")
out = {}
# (table layout, entry order, frames per block, threads): both layouts, whole warps and a partial one
for form, banks, fpb, bd in (("slice", 32, 2, 32), ("slice", 0, 2, 32), ("csr", 0, 2, 32), ("slice", 32, 3, 45),
                             ("slice", 32, 1, 64), ("native", 32, 3, 45), ("native", 0, 2, 32),
                             ("native", 32, 2, 45), ("packed", 32, 2, 45)):
    dst = wp.zeros_like(src)
    kernel = FK.retarget_kernel(1024, fpb, form)
    wp.launch_tiled(kernel, dim=[-(-src.shape[0] // fpb)], inputs=[src, dst, tables[banks]], block_dim=bd,
                    device="cpu")
    out[f"{form} banks {banks} {fpb}x{bd}"] = dst.numpy()
np.savez(sys.argv[2], **out)
"""


def test_tiled_kernel_with_real_lanes_on_cpu(tables, tmp_path):  # noqa: F811
    """The CUDA form (shared tile, a barrier per stage, rounds of writes and a partial last
    frame block; every table layout and gather) on Warp's cpu device with ``enable_cpu_blocks`` (real lanes and
    barriers), in a subprocess so that the setting does not change this process's kernels (tests/cpu_lanes.py)."""
    N, A, s = tables
    if s[-1] > 1024:
        pytest.skip("tile capacity")
    S, S0, T0, maps, k = _pipeline_case(N, A, s, np.random.default_rng(23), True, frames=5)
    got = run_with_lanes(_LANES_SCRIPT, tmp_path, N, A, s, maps=maps, S0=S0, T0=T0, S=S)
    ref = oracle_retarget(S.astype(np.float32).astype(np.float64), N, A, maps, S0, T0)
    assert len(got.files) == 9
    for name in got.files:
        assert_close(got[name], ref, tol(S - S0, S0, T0), f"retarget fused {name}, cpu lanes")
    # sliced ELL in CSR order is the same operation order as CSR: bit for bit; ordered for the banks,
    # the same sums in another order: not bit for bit (checked above against the oracle)
    assert np.array_equal(got["slice banks 0 2x32"], got["csr banks 0 2x32"])
    # the C++ gather adds the same products in the same order as Warp's
    assert np.array_equal(got["native banks 32 3x45"], got["slice banks 32 3x45"])
    assert np.array_equal(got["native banks 0 2x32"], got["slice banks 0 2x32"])
    assert np.array_equal(got["packed banks 32 2x45"], got["native banks 32 2x45"])


@pytest.mark.parametrize("local", [False, True], ids=["global", "local"])
def test_cpu_gathers_agree_bit_for_bit(tables, monkeypatch, local):  # noqa: F811
    """The cpu form's C++ gather (the default) adds the same products in the same order as Warp's."""
    from warpwave.warp_bridge import fused as bridge_fused

    N, A, s = tables
    S, S0, T0, maps, k = _pipeline_case(N, A, s, np.random.default_rng(25), local, frames=11)
    out = {}
    for layout in FK.CPU_LAYOUTS:
        monkeypatch.setitem(bridge_fused.FUSED_DEFAULTS, "cpu", (8, 1, layout))
        p = WarpRetargetPipeline(N, A, maps, S0, T0, device="cpu", details_identity_from=k, kernel="fused")
        assert p.fused.layout == layout
        out[layout] = p.retarget(S)
    assert np.array_equal(out["csr"], out["native"])
    with pytest.raises(ValueError, match="cpu form's layout"):
        FK.retarget_kernel("cpu", 8, "slice")


def test_concurrent_calls_from_threads_on_cpu(tables):  # noqa: F811
    """Callers' own threads may launch the cpu form at once (warpwave.pipeline_warp does): each thread
    has its own scratch row, so the results equal the serial ones."""
    from concurrent.futures import ThreadPoolExecutor

    N, A, s = tables
    S, S0, T0, maps, k = _pipeline_case(N, A, s, np.random.default_rng(24), True, frames=2000)
    p = WarpRetargetPipeline(N, A, maps, S0, T0, device="cpu", details_identity_from=k, cpu_threads=1)
    parts = [wp.array(S[i::4].astype(np.float32), dtype=wp.vec3, device="cpu") for i in range(4)]
    serial = [p.retarget(x).numpy() for x in parts]
    with ThreadPoolExecutor(4) as pool:
        for _ in range(5):
            got = list(pool.map(lambda x: p.retarget(x).numpy(), parts))
            assert all(np.array_equal(g, r) for g, r in zip(got, serial))
