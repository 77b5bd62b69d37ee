"""The CUDA preview form "grid" (warpwave.kernels.preview: every stage of one frame in one launch over
many blocks, a grid barrier between stages).

The oracle, tables and tolerance are those of tests/test_warp_backend.py (float32 against float64:
``1e-5 * max|displacement| + 4 * eps32 * (max|S0| + max|T0|)``). On CUDA each case runs with the
default launch and with one block of 32 threads (every stage in many rounds, every barrier met by one
block) and with several blocks of 64 (rows of one stage spread over blocks, each barrier met by all);
the barrier counter only grows, so previews after the first check that it needs no reset. On cpu the
form runs the multi-launch kernels (a grid barrier cannot be met by Warp's cpu threads, which run one
after another), bit for bit as their batch.
"""
import numpy as np
import pytest
import warp as wp

from warpwave.warp_backend import WarpRetargetPipeline
from warpwave.warp_bridge.grid import GridPreview

from test_warp_backend import (_oracle_case, _pipeline_case, assert_close, ict_tables, oracle_retarget,  # noqa: F401
                               tables, tol)


@pytest.mark.parametrize("local", [False, True], ids=["global", "local"])
def test_grid_preview_equals_oracle(tables, device, local):  # noqa: F811 (tables: the imported fixture)
    N, A, s = tables
    S, S0, T0, maps, k, ref, bound = _oracle_case(N, A, s, 31, local, 4)
    p = WarpRetargetPipeline(N, A, maps, S0, T0, device=device, details_identity_from=k)
    p.preview_form = "grid"
    if p.device.is_cpu:
        multi = WarpRetargetPipeline(N, A, maps, S0, T0, device=device, details_identity_from=k, kernel="multi")
        assert np.array_equal(p.preview(S[1]), multi.retarget(S[1]))
        return
    launches = [None, (32, 1), (64, min(3, p.device.sm_count))]
    for launch in launches:
        if launch is not None:
            tb = p._grid_preview().tables
            p.preview_form = "grid"              # drops the captured graphs (they hold the old launch)
            p._grid = GridPreview(tb, p.sizes, p.device, *launch)
            assert (p._grid.block_dim, p._grid.blocks) == launch
        for f in (1, 3, 1):
            assert_close(p.preview(S[f]), ref[f], bound, "preview grid")
        d = wp.array(S[2].astype(np.float32), dtype=wp.vec3, device=p.device)
        assert_close(p.preview(d).numpy(), ref[2], bound, "preview grid")
    assert int(p._grid.counter.numpy()[0]) > 0


def test_grid_preview_one_level(ict_tables, device):  # noqa: F811
    """The real ICT operators (one level, 9,409 -> 37,280 vertices): the level-0 step reads the source
    itself and the last stage is the first synthesis prediction."""
    wt, v, N, A = ict_tables
    rng = np.random.default_rng(32)
    vn = N[0].shape[0] + N[0].shape[1]
    S0 = 10.0 * rng.normal(size=(vn, 3))
    T0 = S0 + rng.normal(size=(vn, 3))
    maps = 1.1 * np.broadcast_to(np.eye(3), (vn, 3, 3))
    S = S0 + 0.2 * rng.normal(size=(2, vn, 3))
    ref = oracle_retarget(S.astype(np.float32).astype(np.float64), N, A, maps, S0, T0)
    p = WarpRetargetPipeline(N, A, maps, S0, T0, device=device, details_identity_from=vn)
    p.preview_form = "grid"
    assert_close(p.preview(S[1]), ref[1], tol(S - S0, S0, T0), "preview grid")


def test_grid_preview_arguments(tables, device):  # noqa: F811
    N, A, s = tables
    S, S0, T0, maps, k = _pipeline_case(N, A, s, np.random.default_rng(33), False, frames=1)
    p = WarpRetargetPipeline(N, A, maps, S0, T0, device=device, details_identity_from=k)
    if p.device.is_cpu:
        with pytest.raises(ValueError, match="CUDA only"):
            GridPreview(None, p.sizes, p.device)
        return
    tb = p._grid_preview().tables
    with pytest.raises(ValueError, match="multiple of 32"):
        GridPreview(tb, p.sizes, p.device, 48)
    with pytest.raises(ValueError, match="blocks"):
        GridPreview(tb, p.sizes, p.device, 32, p.device.sm_count + 1)


def test_host_frames_zero_copy(tables, device, monkeypatch):  # noqa: F811
    """A host frame's preview is the same bit for bit whether the grid kernel reads and writes the
    pinned buffers in place (PreviewGraphs.zero_copy, CUDA) or the graph copies them; a new array every
    call."""
    from warpwave.warp_bridge.graphs import PreviewGraphs

    N, A, s = tables
    S, S0, T0, maps, k = _pipeline_case(N, A, s, np.random.default_rng(34), True, frames=3)
    got = {}
    for zero_copy in (True, False):
        monkeypatch.setattr(PreviewGraphs, "zero_copy", zero_copy)
        p = WarpRetargetPipeline(N, A, maps, S0, T0, device=device, details_identity_from=k)
        p.preview_form = "grid"
        runs = [p.preview(S[f]) for f in (0, 2, 0)]
        assert runs[0] is not runs[2] and np.array_equal(runs[0], runs[2])
        assert p._preview.host().get("zero_copy", False) == (zero_copy and p.device.is_cuda)
        got[zero_copy] = runs
    first = got[True]
    for runs in got.values():
        assert all(np.array_equal(a, b) for a, b in zip(runs, first))


def test_result_leases_lend_and_take_back():
    """The pool of lent preview results (its logic, on plain host buffers): at most ``limit`` out; a
    buffer comes back only when the last view of its result is freed, and is then lent again."""
    import gc

    from warpwave.warp_bridge.graphs import ResultLeases

    pool = ResultLeases(5, 2, pinned=False)
    a, b = pool.take(), pool.take()
    assert pool.take() is None and pool.out() == 2
    assert a[1].shape == (5, 3) and a[1].dtype == np.float32 and a[1].flags.writeable
    assert a[1].ctypes.data == a[0].ptr and a[1].ctypes.data != b[1].ctypes.data
    ptr, view = a[0].ptr, a[1][2:]
    del a
    gc.collect()
    assert pool.out() == 2 and pool.take() is None          # a view of the result still holds it
    del view
    gc.collect()
    assert pool.out() == 1
    c = pool.take()
    assert c is not None and c[0].ptr == ptr and pool.out() == 2


def test_preview_lends_new_results(tables, device, monkeypatch):  # noqa: F811
    """A new preview result that is a lent buffer (``PreviewGraphs.LEASE_MIN_BYTES`` 0 here: every size;
    CUDA, the grid form) equals the copied one bit for bit, keeps its values while later previews run,
    and once ``LEASES`` results are held the next ones are copies again; on cpu nothing is lent."""
    from warpwave.warp_bridge.graphs import PreviewGraphs

    N, A, s = tables
    S, S0, T0, maps, k = _pipeline_case(N, A, s, np.random.default_rng(37), True, frames=4)
    p = WarpRetargetPipeline(N, A, maps, S0, T0, device=device, details_identity_from=k)
    p.preview_form = "grid"
    monkeypatch.setattr(PreviewGraphs, "LEASE_MIN_BYTES", None)
    ref = [p.preview(S[f]) for f in range(4)]
    monkeypatch.setattr(PreviewGraphs, "LEASE_MIN_BYTES", 0)
    monkeypatch.setattr(PreviewGraphs, "LEASES", 3)
    p.preview_form = "grid"                          # a new preview state: its pool of LEASES buffers
    held = [p.preview(S[f % 4]) for f in range(5)]
    lent = 3 if p.device.is_cuda else 0
    assert p._preview._leases.out() == lent
    for f, r in enumerate(held):                     # each keeps its own frame's values
        assert np.array_equal(r, ref[f % 4]), f
    assert len({r.ctypes.data for r in held}) == 5
    del held, r                                  # r: the loop variable holds the last one
    assert p._preview._leases.out() == 0
    for f in (2, 1, 2):                              # dropped at once: one buffer back and forth
        assert np.array_equal(p.preview(S[f]), ref[f])
    assert p._preview._leases._made == lent


def test_preview_into_out(tables, device):  # noqa: F811
    """``preview(frame, out=...)``: a NumPy out, a pinned host frame into a pinned out (CUDA: no host copy,
    a graph per buffer pair; more pairs than PINNED_GRAPHS, a pair reused with new contents, the same
    pair twice in a row): each equal bit for bit to ``preview(frame)``; a wrong out, or any out for a
    device frame, is a ValueError."""
    from warpwave.warp_bridge.graphs import PreviewGraphs

    N, A, s = tables
    S, S0, T0, maps, k = _pipeline_case(N, A, s, np.random.default_rng(35), True, frames=7)
    p = WarpRetargetPipeline(N, A, maps, S0, T0, device=device, details_identity_from=k)
    v = s[-1]
    ref = [p.preview(S[f]) for f in range(7)]
    out = np.empty((v, 3), np.float32)
    assert p.preview(S[3], out=out) is out and np.array_equal(out, ref[3])
    frames = p.pinned_frames(PreviewGraphs.PINNED_GRAPHS + 2)
    outs = p.pinned_frames(PreviewGraphs.PINNED_GRAPHS + 2)
    for rnd in range(2):                             # the second round: the pairs' graphs again, new frames
        for i in range(frames.shape[0]):
            f = (i + rnd) % 7
            frames.numpy()[i] = S[f].astype(np.float32)
            fr, o = frames[i], outs[i]
            got = p.preview(fr, out=o)
            assert got is o and np.array_equal(o.numpy(), ref[f]), (rnd, i)
            fr.numpy()[:] = S[(f + 1) % 7].astype(np.float32)      # the same pair again, new contents
            assert p.preview(fr, out=o) is o and np.array_equal(o.numpy(), ref[(f + 1) % 7]), (rnd, i)
    if p.device.is_cuda:
        assert len(p._preview._cache["pinned"]) == PreviewGraphs.PINNED_GRAPHS
        d = wp.array(S[5].astype(np.float32), dtype=wp.vec3, device=device)
        with pytest.raises(ValueError, match="out= takes host arrays"):
            p.preview(d, out=wp.empty(v, dtype=wp.vec3, device=device))
    with pytest.raises(ValueError, match="out must be"):
        p.preview(S[0], out=np.empty((v, 3), np.float64))
    with pytest.raises(ValueError, match="out must be"):
        p.preview(S[0], out=np.empty((v + 1, 3), np.float32))


def test_registered_numpy_preview(tables, device):  # noqa: F811
    """``register_host``: a float32 NumPy frame into a NumPy out, each page-locked and mapped in place on
    first use, previewed with no host copy (CUDA, grid form: ``PreviewGraphs.run_direct``, one recorded
    launch relaunched with the pair's addresses, no graph): equal bit for bit to the staged preview, over
    the frames of one registered animation (a new address every frame), a frame changed in place and a
    frame that is not float32 (staged); each owner registered once and released when freed. cpu:
    ``register_host`` stays False and the staged path runs."""
    import gc

    from warpwave.warp_bridge import register as R

    N, A, s = tables
    S, S0, T0, maps, k = _pipeline_case(N, A, s, np.random.default_rng(36), True, frames=5)
    p = WarpRetargetPipeline(N, A, maps, S0, T0, device=device, details_identity_from=k)
    v = s[-1]
    anim = S.astype(np.float32)
    ref = [p.preview(anim[f]) for f in range(5)]          # staged: register_host off by default
    assert R.device_pointer(anim) is None
    p.register_host = True
    one = np.empty((v, 3), np.float32)
    if p.device.is_cpu:
        assert not p.register_host
        assert p.preview(anim[1], out=one) is one and np.array_equal(one, ref[1])
        return
    assert p.register_host and p.preview_form == "grid"
    before = R.registered_count()
    outs = np.empty((5, v, 3), np.float32)
    for f in (0, 3, 4, 3):
        o = outs[f]
        assert p.preview(anim[f], out=o) is o and np.array_equal(o, ref[f]), f
    assert "direct" in p._preview._cache and "pinned" not in p._preview._cache
    assert R.registered_count() == before + 2 and R.device_pointer(anim[1]) == R.device_pointer(anim) + anim[0].nbytes
    anim[0] = anim[2]                                      # the same buffers, new contents
    assert np.array_equal(p.preview(anim[0], out=outs[0]), ref[2])
    assert p.preview(S[1], out=one) is one and np.array_equal(one, ref[1])     # float64: staged
    del anim, outs, o                                       # (o: a view of outs)
    gc.collect()
    assert R.registered_count() == before                  # (``one`` went staged: never registered)


def test_device_frames_preview_in_place(tables, device):  # noqa: F811
    """Device-resident preview frames (CUDA, grid form), with ``PreviewGraphs.device_direct`` on (the
    form's one launch relaunched with each frame's and result's addresses, no copy, no graph) and off
    (the default: copy into a captured buffer, replay, copy out): equal bit for bit to the host preview
    of the same frame, for the rows of one device batch (a new address every frame), a (V, 3) float32
    array, results left on the device's stream until read, a torch tensor where torch is installed.
    cpu: device frames run the batch kernels, bit for bit as ``retarget``."""
    N, A, s = tables
    S, S0, T0, maps, k = _pipeline_case(N, A, s, np.random.default_rng(37), True, frames=5)
    p = WarpRetargetPipeline(N, A, maps, S0, T0, device=device, details_identity_from=k)
    anim = S.astype(np.float32)
    ref = [p.preview(anim[f]) for f in range(5)]
    batch = wp.array(anim, dtype=wp.vec3, device=p.device)
    if p.device.is_cpu:
        assert np.array_equal(p.preview(batch[2]).numpy(), p.retarget(anim[2]))
        return
    from warpwave.warp_bridge.graphs import PreviewGraphs

    assert p.preview_form == "grid" and p._preview.device_direct is PreviewGraphs.device_direct
    p._preview.device_direct = True
    outs = [p.preview(batch[f]) for f in (0, 3, 4, 3, 1)]       # launched, not waited for
    for f, o in zip((0, 3, 4, 3, 1), outs):
        assert o.device == p.device and o.shape == (anim.shape[1],) and np.array_equal(o.numpy(), ref[f]), f
    assert "direct" in p._preview._cache and "device" not in p._preview._cache     # no copy, no graph
    flat = wp.array(anim[2], dtype=wp.float32, device=p.device)
    got = p.preview(flat)
    assert got.shape == (anim.shape[1], 3) and np.array_equal(got.numpy(), ref[2])
    p._preview.device_direct = False                             # copy in, graph, copy out
    assert np.array_equal(p.preview(batch[3]).numpy(), ref[3]) and "device" in p._preview._cache
    assert np.array_equal(p.preview(flat).numpy(), ref[2])
    try:
        import torch
    except ImportError:
        torch = None
    if torch is not None:
        t = torch.from_numpy(anim[4]).to(wp.device_to_torch(p.device))
        assert np.array_equal(p.preview(t).cpu().numpy(), ref[4])


@pytest.mark.parametrize("sizes", [[10, 20], [97, 354, 1342, 5214], [97, 354, 1342, 5214, 20542, 81534]])
@pytest.mark.parametrize("sms", [1, 16, 132])
def test_default_launch_covers_the_widest_stage(sizes, sms):
    """The default launch: at most one block per SM, a multiple of 32 threads per block in [64, 512],
    a thread for every row of the widest stage where the SMs allow it, and no fewer threads per block
    than that needs."""
    from warpwave.kernels.preview import MAX_BLOCK_DIM
    from warpwave.warp_bridge.grid import MIN_BLOCK_DIM, default_launch, widest_stage

    bd, blocks = default_launch(sizes, sms)
    widest = widest_stage(sizes)
    assert bd % 32 == 0 and MIN_BLOCK_DIM <= bd <= MAX_BLOCK_DIM and 1 <= blocks <= sms
    assert blocks * bd >= min(widest, sms * MAX_BLOCK_DIM)
    if bd > MIN_BLOCK_DIM:
        assert (bd - 32) * sms < widest
