"""The pieces of the Warp bridge (warpwave.warp_bridge) on their own: the one level schedule, launches
by argument name, each array adapter's checks and conversions (with a copy in place of the kernels),
and the multi-launch retarget on the remeshed ICT face against the float64 reference.

The end-to-end numbers are checked in tests/test_warp_backend.py, tests/test_fused.py and
tests/test_backend_dispatch.py; this file pins down the structure they run through.
"""
import inspect

import numpy as np
import pytest
import warp as wp

from warpwave.kernels import lifting as K
from warpwave.warp_bridge import schedule
from warpwave.warp_bridge.adapters import Adapters
from warpwave.warp_bridge.launch import kernel_inputs, resolve_device
from warpwave.warp_bridge.schedule import INPUT, WORK, Step

from dlpack_producer import DLPackProducer
from test_warp_backend import assert_close, assert_preview, ict_tables, tables, tol  # noqa: F401

# -------------------------------------------------------------------------------------------------
# the level schedule


def _names(steps):
    return [(s.kernel, s.level) for s in steps]


def test_plain_analysis_goes_finest_to_coarsest_and_synthesis_back():
    a, s = schedule.analysis([False] * 3), schedule.synthesis([False] * 3)
    assert _names(a) == [("analysis_predict", 2), ("analysis_update", 2), ("analysis_predict", 1),
                         ("analysis_update", 1), ("analysis_predict", 0), ("analysis_update", 0)]
    assert _names(s) == [("synthesis_update", 0), ("synthesis_predict", 0), ("synthesis_update", 1),
                         ("synthesis_predict", 1), ("synthesis_update", 2), ("synthesis_predict", 2)]
    # the finest analysis level reads the input, the rest the work buffer; synthesis reads the
    # coefficients from the input and level 0's old vertices from it too
    assert [st.source for st in a] == [INPUT, INPUT] + [WORK] * 4
    assert [st.source for st in s] == [INPUT] + [WORK] * 5
    assert all(st.coefficients == INPUT for st in s)
    assert not any(st.neutral or st.target for st in a + s)


def test_lazy_levels_skip_updates_that_do_nothing():
    a, s = schedule.analysis([True] * 3), schedule.synthesis([True] * 3)
    # the update that reads the input still runs (it moves the old vertices into the work buffer)
    assert _names(a) == [("analysis_predict", 2), ("analysis_update", 2), ("analysis_predict", 1),
                         ("analysis_predict", 0)]
    assert _names(s) == [("synthesis_update", 0), ("synthesis_predict", 0), ("synthesis_predict", 1),
                         ("synthesis_predict", 2)]
    assert _names(schedule.analysis([False, True, False])) == [
        ("analysis_predict", 2), ("analysis_update", 2), ("analysis_predict", 1), ("analysis_predict", 0),
        ("analysis_update", 0)]


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_retarget_is_analysis_level0_step_then_synthesis(n):
    steps = schedule.retarget([False] * n)
    assert len(steps) == 4 * n - 1                      # 2n analysis + 2n - 1 synthesis launches
    k = steps.index(Step("analysis_update_map_synthesis", 0, INPUT if n == 1 else WORK, neutral=n == 1,
                         target=n == 1))
    assert k == 2 * n - 1 and steps[:k + 1] == schedule.analysis([False] * n, retarget=True)
    ana, syn = steps[:k + 1], steps[k + 1:]
    assert [st.level for st in ana] == sorted((st.level for st in ana), reverse=True)
    assert [st.level for st in syn] == sorted(st.level for st in syn)
    assert ("synthesis_update", 0) not in _names(syn)     # folded into the level-0 step
    assert all(st.coefficients == WORK and st.source == WORK for st in syn)   # in place in the output
    # the neutral is subtracted where the input is read, the target added on the finest synthesis level
    assert [st.neutral for st in steps] == [st.source == INPUT for st in steps]
    assert [(st.kernel, st.level) for st in steps if st.target] == (
        [("analysis_update_map_synthesis", 0), ("synthesis_predict", 0)] if n == 1
        else [("synthesis_update", n - 1), ("synthesis_predict", n - 1)])


def test_lazy_retarget_keeps_the_target_on_the_finest_level():
    steps = schedule.retarget([True] * 3)
    assert _names(steps) == [("analysis_predict", 2), ("analysis_update", 2), ("analysis_predict", 1),
                             ("analysis_predict", 0), ("analysis_update_map_synthesis", 0),
                             ("synthesis_predict", 0), ("synthesis_predict", 1), ("synthesis_update", 2),
                             ("synthesis_predict", 2)]


def test_every_step_names_a_kernel_and_its_thread_count():
    for steps in (schedule.retarget([False, True]), schedule.analysis([False]), schedule.synthesis([True])):
        for st in steps:
            assert st.kernel in schedule.KERNELS and isinstance(getattr(K, st.kernel), wp.Kernel)
            assert st.over_new_vertices == (st.kernel in ("analysis_predict", "synthesis_predict"))


# -------------------------------------------------------------------------------------------------
# launches by name


def test_kernel_inputs_follow_the_kernel_signature():
    names = list(inspect.signature(K.synthesis_update.func).parameters)
    got = kernel_inputs(K.synthesis_update, **{n: i for i, n in enumerate(reversed(names))})
    assert got == [len(names) - 1 - i for i in range(len(names))]
    with pytest.raises(TypeError, match=r"missing arguments \['add_target'\], unknown arguments \['flag'\]"):
        kernel_inputs(K.synthesis_update, **{n: 0 for n in names[:-1]}, flag=1)


# -------------------------------------------------------------------------------------------------
# array adapters, with a copy in place of the kernels


V = 10


def _copy(src, dst, record=None, slot=0):
    wp.copy(dst, src)


@pytest.fixture
def adapters(device):
    dev = resolve_device(device)
    return Adapters(dev, cpu_threads=2, max_chunk_bytes=3 * 12 * V, device_chunk_frames=2)   # 3-frame chunks


def _frames(f=7):
    return np.random.default_rng(1).normal(size=(f, V, 3))


def test_host_adapter_round_trip_and_checks(adapters):
    x = _frames()
    assert np.array_equal(adapters.apply(x, V, V, "X", _copy), x.astype(np.float32))        # float64, chunked
    assert np.array_equal(adapters.apply(x[2], V, V, "X", _copy), x[2].astype(np.float32))
    assert adapters.apply(x[:0], V, V, "X", _copy).shape == (0, V, 3)
    out = np.zeros((7, V, 3), np.float32)
    assert adapters.apply(x, V, V, "X", _copy, out=out) is out and np.array_equal(out, x.astype(np.float32))
    with pytest.raises(ValueError, match=rf"X must have shape \(F, {V}, 3\) or \({V}, 3\), got \(7, {V + 1}, 3\)"):
        adapters.apply(np.zeros((7, V + 1, 3)), V, V, "X", _copy)
    with pytest.raises(ValueError, match="X must be a float array, got dtype complex128"):
        adapters.apply(np.zeros((V, 3), complex), V, V, "X", _copy)
    with pytest.raises(ValueError, match="out must be a writeable C-contiguous float32 array"):
        adapters.apply(x, V, V, "X", _copy, out=np.zeros((7, V, 3)))
    with pytest.raises(ValueError, match="out must be a contiguous warp cpu array"):
        adapters.apply(x, V, V, "X", _copy, out=wp.zeros((7, V), dtype=wp.int32, device="cpu"))


def test_registered_host_arrays_round_trip_and_are_released(adapters):
    """CUDA: the caller's float32 input and out= page-locked in place (register.py) give the staged
    result, each array registered once, and unregistered when it is freed. cpu: nothing to register."""
    import gc

    from warpwave.warp_bridge import register as R

    x = _frames().astype(np.float32)
    out = np.zeros_like(x)
    host = adapters.host
    host.register_host = True
    before = R.registered_count()
    assert adapters.apply(x, V, V, "X", _copy, out=out) is out and np.array_equal(out, x)
    assert adapters.apply(x[1:], V, V, "X", _copy, out=out[1:]) is not None and np.array_equal(out, x)
    if adapters.device.is_cpu:
        assert R.registered_count() == before                # the cpu adapter stages nothing
        return
    assert R.registered_count() == before + 2              # x and out, once each (views share them)
    assert R.unregister(out[1:]) and not R.unregister(out) and R.registered_count() == before + 1
    del x, out
    gc.collect()
    assert R.registered_count() == before


def test_registration_needs_memory_numpy_owns():
    """Only an array NumPy owns (or a view of one) can be registered: foreign memory is staged."""
    from warpwave.warp_bridge.register import _owner

    a = np.zeros((4, 3), np.float32)
    assert _owner(a) is a and _owner(a[1:]) is a and _owner(a.reshape(-1)) is a
    assert _owner(np.frombuffer(bytearray(48), dtype=np.float32)) is None
    from warpwave.warp_bridge.register import unregister
    assert not unregister(a)                                  # never registered


def test_warp_and_dlpack_adapter_keep_the_style(adapters):
    x = _frames(5).astype(np.float32)
    dev = adapters.device
    vec = wp.array(x, dtype=wp.vec3, device=dev)
    got = adapters.apply(vec, V, V, "X", _copy)
    assert isinstance(got, wp.array) and got.dtype == wp.vec3 and got.shape == (5, V)
    assert np.array_equal(got.numpy(), x)
    flt = adapters.apply(wp.array(x[1], dtype=wp.float32, device=dev), V, V, "X", _copy)
    assert flt.dtype == wp.float32 and flt.shape == (V, 3) and np.array_equal(flt.numpy(), x[1])
    dbl = adapters.apply(wp.array(x.astype(np.float64), dtype=wp.vec3d, device=dev), V, V, "X", _copy)
    assert dbl.dtype == wp.vec3 and np.array_equal(dbl.numpy(), x)

    assert np.array_equal(adapters.apply(DLPackProducer(vec), V, V, "X", _copy).numpy(), x)
    with pytest.raises(ValueError, match=rf"X must have shape \(F, {V}\) or \({V},\) of vec3"):
        adapters.apply(wp.zeros((2, V + 1), dtype=wp.vec3, device=dev), V, V, "X", _copy)
    with pytest.raises(ValueError, match="X must be a warp array of vec3 or float"):
        adapters.apply(wp.zeros((2, V, 3), dtype=wp.int32, device=dev), V, V, "X", _copy)
    with pytest.raises(ValueError, match=r"X: float arrays of shape \(F, V, 3\) must be contiguous"):
        adapters.apply(wp.zeros((4, V, 3), dtype=wp.float32, device=dev)[::2], V, V, "X", _copy)
    with pytest.raises(ValueError, match="out= takes host arrays"):
        adapters.apply(DLPackProducer(vec), V, V, "X", _copy, out=np.zeros((5, V, 3), np.float32))


def test_torch_adapter(adapters):
    torch = pytest.importorskip("torch")
    x = _frames(3).astype(np.float32)
    t = torch.as_tensor(x)
    got = adapters.apply(t, V, V, "X", _copy)
    assert isinstance(got, torch.Tensor) and got.device == t.device and np.array_equal(got.numpy(), x)
    with pytest.raises(ValueError, match=rf"X must have shape \(F, {V}, 3\)"):
        adapters.apply(t[:, :-1], V, V, "X", _copy)


# -------------------------------------------------------------------------------------------------
# host copies on CUDA: overlapped or one after the other, the same result


def test_staging_copies_split_and_overlap(monkeypatch):
    """NumpyCuda's staging copies (runnable anywhere: plain NumPy on its pool): a copy cut into row
    ranges over the copy threads, two copies started at once, each waited for on its own, float64 cast
    to float32 as np.copyto does; small copies run inline (no pool)."""
    from warpwave.warp_bridge import pinned
    from warpwave.warp_bridge.pinned import NumpyCuda

    monkeypatch.setattr(pinned, "available_cores", lambda: 16)      # the thread counts below, on any host
    h = NumpyCuda(resolve_device("cpu"), cpu_threads=1, max_chunk_bytes=1 << 20)
    h.copy_threads, h.split_copy_bytes, h.overlap_min_bytes = 3, 0, 0
    rng = np.random.default_rng(4)
    a, b = rng.normal(size=(7, V, 3)), rng.normal(size=(5, V, 3)).astype(np.float32)
    assert [d.shape[0] for d, _ in h.copy_pieces(np.empty((7, V, 3), np.float32), a)] == [2, 3, 2]
    da, db = np.zeros((7, V, 3), np.float32), np.zeros((5, V, 3), np.float32)
    waits = h.start_copies([(da, a), None, (db, b)])
    assert len(waits) == 3 and h._pool is not None
    for w in waits:
        w()
    assert np.array_equal(da, a.astype(np.float32)) and np.array_equal(db, b)
    h.copy_threads = 5                          # a larger thread count makes the pool again, larger
    h.host_copy(da, b[:1].repeat(7, axis=0))
    assert h._pool_size == 5 and np.array_equal(da, np.repeat(b[:1], 7, axis=0))
    h2 = NumpyCuda(resolve_device("cpu"), cpu_threads=1, max_chunk_bytes=1 << 20)   # defaults: tiny, inline
    for w in h2.start_copies([(da, a), (db, b)]):
        w()
    assert h2._pool is None and np.array_equal(da, a.astype(np.float32))


def _host_cases(device):
    """(name, run(adapters) -> result) of NumPy / pinned host data through the adapter, 7 frames."""
    x64 = _frames()
    x32 = x64.astype(np.float32)
    pinned = resolve_device(device).is_cuda

    def staged(ad):
        return ad.apply(x64, V, V, "X", _copy)

    def out_eq(ad):
        out = np.zeros_like(x32)
        return ad.apply(x32, V, V, "X", _copy, out=out)

    def in_place(ad):                           # out is the input: each chunk's rows read before written
        y = x32.copy()
        return ad.apply(y, V, V, "X", _copy, out=y)

    def shifted(ad):                            # out 5 frames on in the same memory: later input rows are
        buf = np.concatenate([x32, x32[:5]])    # overwritten before they are read, in the serial order
        ad.apply(buf[:7], V, V, "X", _copy, out=buf[5:])
        return buf

    def pinned_out(ad):
        out = wp.zeros((7, V), dtype=wp.vec3, device="cpu", pinned=pinned)
        return ad.apply(x64, V, V, "X", _copy, out=out).numpy()

    def pinned_in(ad):
        src = wp.array(x32, dtype=wp.vec3, device="cpu", pinned=pinned)
        return ad.apply(src, V, V, "X", _copy, out=np.zeros_like(x32))

    cases = [("staged", staged), ("out=", out_eq), ("in place", in_place), ("pinned out", pinned_out),
             ("pinned in", pinned_in)]
    if pinned:      # (cpu: frame ranges run on threads at once, so overlapping in and out has no one order)
        cases.append(("shifted", shifted))
    return cases, x32


def test_overlapped_host_copies_equal_serial(adapters, device):
    """CUDA: NumpyCuda.overlap_host_copies (a chunk's results out of pinned memory copied at once with a
    later chunk's input in) gives the serial path's result bit for bit, with the copies forced onto the
    pool in several row ranges each (3-frame chunks, two buffer sets, a last partial chunk), for NumPy
    in / out (new, out=, in place, out= overlapping the input) and pinned in or out. cpu: the cpu
    adapter has no staging; the same cases (but the overlapping one) agree there too."""
    host = adapters.host
    host.copy_threads, host.split_copy_bytes, host.overlap_min_bytes = 4, 0, 0
    cases, x32 = _host_cases(device)
    for name, run in cases:
        got = {}
        for overlap in (False, True):
            host.overlap_host_copies = overlap
            got[overlap] = run(adapters)
        assert np.array_equal(got[True], got[False]), name
        if name != "shifted":
            assert np.array_equal(got[True], x32), name


@pytest.fixture(params=["lazy", "eager"])
def fake_cuda(request, monkeypatch):
    """pinned.py and graphs.py on a stand-in for CUDA (tests/fake_cuda.py): the ordering of their
    copies, events and graphs runs here, without a GPU."""
    from fake_cuda import FakeCuda
    from warpwave.warp_bridge import graphs, pinned

    fake = FakeCuda(request.param)
    for mod in (pinned, graphs):
        monkeypatch.setattr(mod, "wp", fake.wp)
    monkeypatch.setattr(pinned, "np", fake.np)
    return fake


def _twice_plus_one(fake):
    """The stand-in's 'kernels': dst = 2 src + 1 (float32), as deferred device work."""
    def enqueue(src, dst, record):
        def run():
            dst.numpy()[...] = 2.0 * src.numpy() + 1.0
        fake.enqueue(run)
    return enqueue


@pytest.mark.parametrize("frames", [1, 2, 3, 7, 10])
def test_staged_chunks_keep_their_order_on_a_stand_in_device(fake_cuda, frames):
    """NumpyCuda.run (3-frame chunks, two buffer sets) with the copies forced onto the pool in row
    ranges, overlapped and serial, on the stand-in device with deferred (lazy) and immediate (eager)
    device work: every frame comes out right, in place too, and an out= overlapping the input gives
    the serial result. A wait left out (a pinned buffer reused before its DMA, a result read before
    its DMA) fails here."""
    from warpwave.warp_bridge.pinned import NumpyCuda

    x = np.random.default_rng(frames).normal(size=(frames, V, 3))
    want = 2.0 * x.astype(np.float32) + 1.0
    enqueue = _twice_plus_one(fake_cuda)

    def run(overlap, src, out):
        h = NumpyCuda(fake_cuda.device, cpu_threads=4, max_chunk_bytes=3 * 12 * V)
        h.overlap_host_copies, h.copy_threads, h.split_copy_bytes, h.overlap_min_bytes = overlap, 4, 0, 0
        h.run(src, out, V, V, enqueue)
        fake_cuda.finish(*h.streams())
        return out

    shifted = {}
    for overlap in (False, True):
        assert np.array_equal(run(overlap, x, np.zeros((frames, V, 3), np.float32)), want), overlap
        y = x.astype(np.float32)
        assert np.array_equal(run(overlap, y, y), want), overlap
        buf = np.concatenate([x, np.repeat(x[:1], 5, axis=0)]).astype(np.float32)
        run(overlap, buf[:frames], buf[5:5 + frames])
        shifted[overlap] = buf
    assert np.array_equal(shifted[True], shifted[False])


@pytest.mark.parametrize("details,lifting", [("local", "lounsbery"), ("global", "lazy")])
def test_multi_launch_retarget_on_the_real_face(ict, ict_remesh3, device, details, lifting):
    """The schedule-driven multi-launch kernels (kernel="multi"; "auto" takes the fused one on cpu) on
    the remeshed ICT face (3 levels, 8,966 vertices, lazy levels included) against the float64 path."""
    from warpwave import Retargeter
    from warpwave.warp_backend import WarpRetargetPipeline
    rm, v = ict_remesh3, ict["neutral"]
    target = rm.sample(v + 2.5 * (ict["identity000"] - v))
    frames = rm.sample(np.stack([ict[e] for e in ("smile", "jawOpen", "blink", "neutral")]))
    ref_rt = Retargeter(rm.hierarchy, rm.vertices, target, details=details, lifting=lifting)
    p = WarpRetargetPipeline.from_plan(ref_rt.plan, device=device, kernel="multi")
    assert p.fused is None
    assert (len(p._steps) < 11) if lifting == "lazy" else (len(p._steps) == 11)     # 4n - 1 launches, n = 3
    out = p.retarget(frames)
    assert_close(out, ref_rt.retarget(frames), tol(frames - rm.vertices, rm.vertices, target),
                 f"retarget multi-launch real face {details}")
    assert_preview(p.preview(frames[1]), out[1], tol(frames - rm.vertices, rm.vertices, target),
                   f"preview multi-launch real face {details}", device)


_SPLIT_SCRIPT = r"""
import sys
import numpy as np
import warp as wp
wp.config.enable_cpu_blocks = True          # Warp's cpu device then runs block_dim lanes with barriers
wp.config.quiet = True
wp.init()
from warpwave.warp_backend import WarpRetargetPipeline
d = np.load(sys.argv[1], allow_pickle=True)
out = {}
for name in ("global", "local"):
    p = WarpRetargetPipeline(list(d["N"]), list(d["A"]), d["maps"], d["S0"], d["T0"], device="cpu",
                             details_identity_from=int(d["k_" + name]) if name == "local" else int(d["k_global"]),
                             kernel="multi")
    x = wp.array(d["S"][:1].astype(np.float32), dtype=wp.vec3, device="cpu")
    y = wp.zeros_like(x)
    p._run_steps(p._steps, x, y, p._tables, None, split=True)
    out[name] = y.numpy()[0]
    out[name + "_multi"] = p.retarget(d["S"][0].astype(np.float32))
np.savez(sys.argv[2], **out)
"""


def test_split_update_rows_on_cpu_lanes(tables, tmp_path):
    """The preview's split update kernel (warpwave/kernels/split.py: a row over 8 lanes, the partial
    sums added in lane order after a tile barrier; the analysis update, the level-0 step and the
    synthesis update) through a whole retarget of one frame, on Warp's cpu device with real lanes
    (``enable_cpu_blocks``, in a subprocess), against the one-thread-per-row kernels: equal to float32
    rounding (the bound of tests/test_warp_backend.py), with and without detail maps."""
    import subprocess
    import sys

    from test_warp_backend import _pipeline_case

    N, A, s = tables
    S, S0, T0, maps, k = _pipeline_case(N, A, s, np.random.default_rng(31), local=True, frames=2)
    np.savez(tmp_path / "case.npz", N=np.array(N, dtype=object), A=np.array(A, dtype=object), maps=maps, S0=S0,
             T0=T0, S=S, k_local=k, k_global=s[0])
    subprocess.run([sys.executable, "-c", _SPLIT_SCRIPT, str(tmp_path / "case.npz"), str(tmp_path / "out.npz")],
                   check=True, timeout=600)
    got = np.load(tmp_path / "out.npz")
    for name in ("global", "local"):
        assert_close(got[name], got[name + "_multi"], tol(S - S0, S0, T0), f"preview split update rows {name}")


# -------------------------------------------------------------------------------------------------
# the fused kernel's tables: sliced ELL with entries ordered for shared-memory banks


def _rows_of(lvl, off, idx, w, level: int, n: int):
    """Row k of level ``level`` of sliced-ELL tables as a sorted list of its nonzero (index, weight)."""
    rows = []
    for k in range(n):
        s = lvl[level] + k // 32
        width = (off[s + 1] - off[s]) // 32
        at = off[s] + np.arange(width) * 32 + k % 32
        keep = w[at] != 0
        rows.append(sorted(zip(idx[at][keep].tolist(), w[at][keep].tolist())))
    return rows


def test_tables_ordered_for_banks_keep_every_row(ict_tables):
    """On ICT's real operators (Butterfly N^0: 27,871 rows of up to 10 entries; Lounsbery alpha^0:
    9,409 rows of up to ~45): ordered for 32 banks, each row keeps exactly its own (index, weight)
    entries, widths come in fours (the kernel's four gathers in flight) and no slice is wider than
    that, products equal CSR's to float32 rounding of a sum, and the modelled bank rounds per warp read
    fall (CSR order measured 2.3 on an H200; the model gives it within 0.5 of that here)."""
    from warpwave.warp_bridge.tables import gather_rounds, sliced_ell

    _, _, N, A = ict_tables
    rng = np.random.default_rng(5)
    for m, c0 in ((N[0], 0), (A[0], N[0].shape[1])):
        m = m.tocsr()
        m.sum_duplicates()
        plain = sliced_ell([m], [c0], 32)
        spread = sliced_ell([m], [c0], 32, banks=32, group=4)
        lvl, off, idx, w = spread
        widths = np.diff(off) // 32
        assert np.all(widths % 4 == 0)
        assert np.all(widths <= -(-np.diff(plain[1]) // 32 // 4) * 4)
        n = m.shape[0]
        pick = rng.choice(n, size=min(n, 400), replace=False)
        got = _rows_of(lvl, off, idx, w, 0, n)
        for k in pick:
            a, b = m.indptr[k], m.indptr[k + 1]
            want = sorted(zip((m.indices[a:b] + c0).tolist(), m.data[a:b].astype(np.float32).tolist()))
            assert got[k] == want, f"row {k}"
        x = rng.standard_normal(c0 + m.shape[1])
        dense = np.zeros((len(off) - 1, 32))
        for s in range(len(off) - 1):
            width = (off[s + 1] - off[s]) // 32
            blk_i = idx[off[s]:off[s + 1]].reshape(width, 32)
            blk_w = w[off[s]:off[s + 1]].reshape(width, 32).astype(np.float64)
            dense[s] = (blk_w * x[blk_i]).sum(0)
        ref = m.astype(np.float32).astype(np.float64) @ x[c0:]
        assert np.abs(dense.ravel()[:n] - ref).max() <= 1e-12 * np.abs(m).sum(1).max() * np.abs(x).max() * 64
        before = gather_rounds(plain[0], plain[1], plain[2], [n])
        after = gather_rounds(lvl, off, idx, [n])
        assert after < 0.75 * before and after < 1.3, (before, after)


def test_bank_order_switch(monkeypatch):
    """WARPWAVE_BANK_ORDER picks the CUDA fused tables' entry order; anything else is a clear error."""
    from warpwave.warp_bridge.fused import BANK_ORDER, bank_order
    from warpwave.warp_bridge.tables import bank_period

    monkeypatch.delenv("WARPWAVE_BANK_ORDER", raising=False)
    assert bank_order() is (BANK_ORDER == "on")
    monkeypatch.setenv("WARPWAVE_BANK_ORDER", "on")
    assert bank_order() is True
    monkeypatch.setenv("WARPWAVE_BANK_ORDER", "yes")
    with pytest.raises(ValueError, match="WARPWAVE_BANK_ORDER"):
        bank_order()
    # words per tile vertex 3 FPB: blocks agree bank for bank where indices agree mod 32 / gcd(3 FPB, 32)
    assert [bank_period(f) for f in (1, 2, 3, 4, 8)] == [32, 16, 32, 8, 4]
