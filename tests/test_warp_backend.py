"""Warp kernels and bridge (warpwave.warp_backend) against a float64 NumPy/SciPy oracle.

Every test runs on the Warp ``cpu`` device and on each CUDA device when one is present (the cuda
parameters skip cleanly otherwise). Tables: random Butterfly-like stencils on real Hierarchy level
sizes (rows sum to 1, parents plus nearby vertices), random lifting updates, and the real operators
of :class:`warpwave.WaveletTransform` on the ICT face crop (9409 -> 37280 vertices, one level).

Tolerance (float32 against float64). Each kernel rounds every product and sum to float32 (relative
eps = 2**-24 per operation, about 6e-8); a stencil of ~10 weights with sum |w| <= 2 and 2n stages of
lifting add up to a few hundred eps of the values they carry at most. So results at displacement scale
are asserted to ``1e-5 * max|displacement|`` (~80 eps of headroom). Where absolute positions enter
(inputs S, S0 rounded to float32 on the way in, outputs T0 + E rounded on the way out, the last
prediction gathering T0 + E) the error also has a part of a few ulps of the neutral's magnitude:
``4 * eps32 * (max|S0| + max|T0|)`` with eps32 = 2**-23 (measured: about 1 eps32 of it).
"""
import re

import numpy as np
import pytest
import scipy.sparse as sp
import warp as wp

from warpwave import Hierarchy
from warpwave.kernels import lifting as K
from warpwave.warp_backend import (WarpRetargetPipeline, WarpSubdivision, WarpWavelets, resolve_device)
from warpwave.warp_bridge.launch import kernel_inputs

import stage_errors
from dlpack_producer import DLPackProducer

EPS32 = float(np.finfo(np.float32).eps)
REL = 1e-5

# -------------------------------------------------------------------------------------------------
# float64 oracle


def apply_sparse(M, Y):
    """(rows, V) sparse times each frame of Y (F, V, 3) -> (F, rows, 3)."""
    F, V, _ = Y.shape
    return (M @ Y.transpose(1, 0, 2).reshape(V, -1)).reshape(M.shape[0], F, 3).transpose(1, 0, 2)


def sizes_of(N):
    s = [N[0].shape[1]]
    for m in N:
        s.append(s[-1] + m.shape[0])
    return s


def oracle_analyze(X, N, A):
    s, Y = sizes_of(N), np.array(X, dtype=np.float64)
    for j in reversed(range(len(N))):
        d = Y[:, s[j]:s[j + 1]] - apply_sparse(N[j], Y[:, :s[j]])
        Y[:, s[j]:s[j + 1]] = d
        Y[:, :s[j]] += apply_sparse(A[j], d)
    return Y


def oracle_synthesize(C, N, A):
    s, Y = sizes_of(N), np.array(C, dtype=np.float64)
    for j in range(len(N)):
        d = Y[:, s[j]:s[j + 1]].copy()
        Y[:, :s[j]] -= apply_sparse(A[j], d)
        Y[:, s[j]:s[j + 1]] = apply_sparse(N[j], Y[:, :s[j]]) + d
    return Y


def oracle_retarget(S, N, A, maps, S0, T0):
    c = oracle_analyze(S - S0, N, A)
    return T0 + oracle_synthesize(np.einsum("vab,fvb->fva", maps, c), N, A)


def oracle_subdivide(C0, N):
    s = sizes_of(N)
    Y = np.zeros((C0.shape[0], s[-1], 3))
    Y[:, :s[0]] = C0
    for j in range(len(N)):
        Y[:, s[j]:s[j + 1]] = apply_sparse(N[j], Y[:, :s[j]])
    return Y


# -------------------------------------------------------------------------------------------------
# tables


def random_tables(h: Hierarchy, rng, lazy=False):
    """Butterfly-like N^j (parents ~1/2 each plus a few one-ring vertices of the parents, rows sum to 1)
    and a random update alpha^j touching each new vertex's parents and one more old vertex."""
    N, A = [], []
    for j in range(h.levels):
        V, n, par = h.num_vertices(j), h.num_new(j), h.parents(j)
        topo = h.topology(j)
        rows, cols, vals, arow, acol, aval = [], [], [], [], [], []
        for k in range(n):
            a, b = par[k]
            ring = np.r_[topo.one_ring(a), topo.one_ring(b)]
            cs = np.unique(np.r_[a, b, rng.choice(ring, min(4, len(ring)), replace=False)])
            w = rng.normal(0, 0.08, len(cs))
            w[cs == a] += 0.5
            w[cs == b] += 0.5
            w += (1.0 - w.sum()) / len(cs)
            rows += [k] * len(cs); cols += list(cs); vals += list(w)
            extra = rng.choice(ring)
            arow += [a, b, extra]; acol += [k] * 3; aval += list(rng.normal(0, 0.15, 3))
        N.append(sp.csr_matrix((vals, (rows, cols)), shape=(n, V)))
        A.append(sp.csr_matrix((V, n)) if lazy else sp.csr_matrix((aval, (arow, acol)), shape=(V, n)))
    return N, A


def random_rotations(rng, n):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                     np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                     np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], 1)


def octahedron():
    return np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1], [5, 2, 1], [5, 3, 2], [5, 4, 3], [5, 1, 4]])


def grid_faces(n=4):
    f = []
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i
            f += [[a, a + 1, a + n + 2], [a, a + n + 2, a + n + 1]]
    return np.array(f)


@pytest.fixture(scope="module", params=["octahedron-3", "grid-2", "grid-2-lazy"])
def tables(request):
    """(N list, alpha list, sizes) on a closed (octahedron, 3 levels) and an open mesh (grid, 2 levels)."""
    rng = np.random.default_rng(len(request.param))
    if request.param.startswith("octahedron"):
        h = Hierarchy.from_base(octahedron(), 3)
    else:
        h = Hierarchy.from_base(grid_faces(4), 2)
    N, A = random_tables(h, rng, lazy=request.param.endswith("lazy"))
    return N, A, sizes_of(N)


@pytest.fixture(scope="module")
def ict_tables():
    """Real operators on the ICT face crop: Butterfly N^0 and Lounsbery alpha^0, 9409 -> 37280."""
    from warpwave.data import ict_face
    from warpwave.wavelets import WaveletTransform
    v, f = ict_face()
    h = Hierarchy.from_base(f, 1)
    wt = WaveletTransform(h)
    return wt, v, [wt.prediction(0)], [wt.update(0)]


def tol(disp, *neutrals):
    """See the module docstring."""
    return REL * float(np.abs(disp).max()) + 4 * EPS32 * sum(float(np.abs(n).max()) for n in neutrals)


def assert_close(got, ref, bound, what):
    """Assert and record (stage_errors.py) the worst error of one stage; " level j" is folded into the
    stage so the table has one row per kernel and device."""
    stage_errors.check(got, ref, bound, re.sub(r" level \d+$", "", what))


def assert_preview(got, batch_row, bound, what, device):
    """A preview frame against the batch's: bit for bit on cpu; on CUDA within the stage's float32
    bound, since its update rows run split over lanes there (PREVIEW_FORM "grid",
    warpwave/kernels/preview.py: the same sums in another order)."""
    if resolve_device(device).is_cpu:
        assert np.array_equal(got, batch_row), what
    else:
        assert_close(got, batch_row, bound, what)


# -------------------------------------------------------------------------------------------------
# single kernels (one stage of one level)


def _wp(x, device):
    return wp.array(np.asarray(x, dtype=np.float32), dtype=wp.vec3, device=device)


def _rt(device, maps=None, map_details=0, target=None):
    """The kernels' RetargetTables: ``maps``, ``target`` (as target neutral) or one-element stand-ins."""
    nb = wp.zeros(1, dtype=wp.vec3, device=device)
    t = K.RetargetTables()
    t.source_neutral, t.target_neutral, t.target_residual = nb, nb if target is None else target, nb
    t.maps = wp.zeros(1, dtype=wp.mat33, device=device) if maps is None else maps
    t.map_details = map_details
    return t


@pytest.mark.parametrize("F", [1, 5])
def test_stage_kernels_equal_oracle(tables, device, F):
    """Each kernel on one level (frame blocks of 4: F = 5 ends in a partial block)."""
    N, A, s = tables
    rng = np.random.default_rng(3)
    ww = WarpWavelets(N, A, device=device)
    for j, lv in enumerate(ww.levels):
        V, V1 = s[j], s[j + 1]
        X = rng.normal(size=(F, V1, 3))
        X32 = X.astype(np.float32).astype(np.float64)        # the oracle sees the rounded input
        rt, t = _rt(device), lv.table
        bound = tol(X)

        def run(kernel, count, **named):
            wp.launch(kernel, dim=(-(-F // K.FRAMES_PER_THREAD), count), inputs=kernel_inputs(kernel, **named),
                      device=device)

        # prediction: d = new - N old
        buf = _wp(X, device)
        run(K.analysis_predict, lv.n_new, src=buf, dst=buf, lv=t, rt=rt, has_neutral=0)
        d_ref = X32[:, V:] - apply_sparse(N[j], X32[:, :V])
        assert_close(buf.numpy()[:, V:], d_ref, bound, f"analysis_predict level {j}")
        # update: old += alpha d (d taken from the buffer as the kernel sees it)
        got_d = buf.numpy().astype(np.float64)
        run(K.analysis_update, V, src=buf, dst=buf, lv=t, rt=rt, has_neutral=0)
        assert_close(buf.numpy()[:, :V], X32[:, :V] + apply_sparse(A[j], got_d[:, V:]), bound,
                     f"analysis_update level {j}")
        # synthesis update and prediction on the same coefficients
        C = _wp(X, device)
        run(K.synthesis_update, V, old_src=C, coef=C, dst=C, lv=t, rt=rt, add_target=0)
        old_ref = X32[:, :V] - apply_sparse(A[j], X32[:, V:])
        assert_close(C.numpy()[:, :V], old_ref, bound, f"synthesis_update level {j}")
        old = C.numpy().astype(np.float64)[:, :V]
        run(K.synthesis_predict, lv.n_new, coef=C, dst=C, lv=t, rt=rt, add_residual=0)
        assert_close(C.numpy()[:, V:], apply_sparse(N[j], old) + X32[:, V:], bound, f"synthesis_predict level {j}")
        # subdivision step
        P = _wp(X, device)
        run(K.subdivide_predict, lv.n_new, dst=P, lv=t)
        assert_close(P.numpy()[:, V:], apply_sparse(N[j], X32[:, :V]), bound, f"subdivide_predict level {j}")
        assert np.array_equal(P.numpy()[:, :V], X.astype(np.float32)[:, :V])


def test_fused_level0_kernel_equals_oracle(tables, device):
    """Analysis update + coefficient maps + synthesis update of level 0, with mapped details."""
    N, A, s = tables
    rng = np.random.default_rng(4)
    ww = WarpWavelets(N, A, device=device)
    lv, V, F = ww.levels[0], s[0], 3
    X = rng.normal(size=(F, s[-1], 3))
    X32 = X.astype(np.float32).astype(np.float64)
    maps = 1.3 * random_rotations(rng, s[-1])
    T0 = rng.normal(size=(s[-1], 3))
    buf = _wp(X, device)
    wmaps = wp.array(maps.astype(np.float32), dtype=wp.mat33, device=device)
    rt = _rt(device, wmaps, 1, _wp(T0, device))
    wp.launch(K.analysis_update_map_synthesis, dim=(1, V),
              inputs=kernel_inputs(K.analysis_update_map_synthesis, src=buf, dst=buf, lv=lv.table, rt=rt,
                                   has_neutral=0, add_target=1), device=device)
    d = X32[:, V:s[1]]
    c = np.einsum("vab,fvb->fva", maps[:V], X32[:, :V] + apply_sparse(A[0], d))
    ref = c - apply_sparse(A[0], np.einsum("vab,fvb->fva", maps[V:s[1]], d)) + T0[:V]
    assert_close(buf.numpy()[:, :V], ref, tol(X, T0), "analysis_update_map_synthesis")


# -------------------------------------------------------------------------------------------------
# transforms


@pytest.mark.parametrize("frames", [None, 7])
def test_analyze_synthesize_equal_oracle(tables, device, frames):
    N, A, s = tables
    rng = np.random.default_rng(5)
    X = rng.normal(size=(s[-1], 3) if frames is None else (frames, s[-1], 3))
    ww = WarpWavelets(N, A, device=device)
    C = ww.analyze_flat(X)
    assert C.shape == X.shape and C.dtype == np.float32
    Xb = X[None] if frames is None else X
    Cref = oracle_analyze(Xb.astype(np.float32), N, A)
    assert_close(C.reshape(Cref.shape), Cref, tol(X), "analyze (all levels)")
    Y = ww.synthesize_flat(Cref)
    assert_close(Y.reshape(Xb.shape), oracle_synthesize(Cref.astype(np.float32), N, A), tol(X),
                 "synthesize (all levels)")
    assert_close(ww.synthesize_flat(C).reshape(Xb.shape), Xb, tol(X), "synthesize(analyze(X)) == X")
    # the WaveletTransform-style split API
    coarse, details = ww.analyze(X)
    assert coarse.shape[-2] == s[0] and [d.shape[-2] for d in details] == list(np.diff(s))
    assert np.array_equal(np.concatenate([coarse] + details, axis=-2), C)
    assert np.array_equal(ww.synthesize(coarse, details), ww.synthesize_flat(C))


def test_one_level_analysis_and_synthesis(tables, device):
    N, A, s = tables
    X = np.random.default_rng(6).normal(size=(4, s[1], 3))
    ww = WarpWavelets(N[:1], A[:1], device=device)
    assert_close(ww.analyze_flat(X), oracle_analyze(X.astype(np.float32), N[:1], A[:1]), tol(X), "one-level analysis")
    assert_close(ww.synthesize_flat(X), oracle_synthesize(X.astype(np.float32), N[:1], A[:1]), tol(X),
                 "one-level synthesis")


@pytest.mark.parametrize("frames", [None, 7])
def test_subdivide_equals_oracle(tables, device, frames):
    N, _, s = tables
    C0 = np.random.default_rng(7).normal(size=(s[0], 3) if frames is None else (frames, s[0], 3))
    out = WarpSubdivision(N, device=device).subdivide(C0)
    ref = oracle_subdivide(C0.reshape(-1, s[0], 3).astype(np.float32), N)
    assert out.shape == ref.shape[1:] if frames is None else out.shape == ref.shape
    assert_close(out.reshape(ref.shape), ref, tol(C0), "subdivide")


# -------------------------------------------------------------------------------------------------
# retarget pipeline


def _pipeline_case(N, A, s, rng, local: bool, frames=7):
    vn = s[-1]
    S0 = 10.0 * rng.normal(size=(vn, 3)) + 20.0           # neutral magnitude >> displacement (like cm faces)
    T0 = 12.0 * rng.normal(size=(vn, 3)) - 15.0
    maps = np.broadcast_to(np.eye(3), (vn, 3, 3)).copy()
    k = vn if local else s[0]
    maps[:k] = 1.3 * random_rotations(rng, k)
    S = S0 + 0.5 * rng.normal(size=(frames, vn, 3))
    return S, S0, T0, maps, k


def _oracle_case(N, A, s, seed: int, local: bool, frames: int):
    """:func:`_pipeline_case` plus its float64 oracle and the float32 bound: (S, S0, T0, maps, k, ref,
    bound)."""
    S, S0, T0, maps, k = _pipeline_case(N, A, s, np.random.default_rng(seed), local, frames=frames)
    ref = oracle_retarget(S.astype(np.float32).astype(np.float64), N, A, maps, S0, T0)
    return S, S0, T0, maps, k, ref, tol(S - S0, S0, T0)


@pytest.mark.parametrize("local", [False, True], ids=["global", "local"])
def test_retarget_equals_oracle(tables, device, local):
    N, A, s = tables
    S, S0, T0, maps, k = _pipeline_case(N, A, s, np.random.default_rng(8), local)
    p = WarpRetargetPipeline(N, A, maps, S0, T0, device=device, details_identity_from=k)
    assert p.map_details == int(local)
    ref = oracle_retarget(S.astype(np.float32).astype(np.float64), N, A, maps, S0, T0)
    bound = tol(S - S0, S0, T0)
    out = p.retarget(S)
    assert out.shape == S.shape and out.dtype == np.float32
    assert_close(out, ref, bound, "retarget batch")
    assert_close(p.retarget(S[2]), ref[2], bound, "retarget single frame")
    # preview equals the batch path, bit for bit, and buffers are reused safely across calls
    for f in (4, 0, 4):
        assert_preview(p.preview(S[f]), out[f], bound, "preview", device)
    assert np.array_equal(p.preview(S[4]), p.preview(S[4]))
    # zero displacement gives the target neutral
    assert_close(p.retarget(S0), T0, 4 * EPS32 * (np.abs(S0).max() + np.abs(T0).max()), "zero displacement")


@pytest.mark.parametrize("local", [False, True], ids=["global", "local"])
def test_both_table_layouts_on_cpu(tables, monkeypatch, local):
    """The multi-launch kernels read sliced-ELL tables on CUDA and CSR on cpu (warp_bridge/tables.py,
    ROW_SLICE): the CUDA layout on the cpu device gives the same results bit for bit (the same entries
    in the same order; padding adds exact zeros), through every kernel (analysis, synthesis, the
    level-0 map, subdivision, the retarget)."""
    from warpwave.warp_bridge import tables as T

    N, A, s = tables
    S, S0, T0, maps, k = _pipeline_case(N, A, s, np.random.default_rng(12), local)
    C0 = np.random.default_rng(13).normal(size=(5, s[0], 3))
    got = {}
    for rows in (0, 32, 5):                  # CSR, a warp per slice, and slices that split a warp's rows
        monkeypatch.setitem(T.ROW_SLICE, "cpu", rows)
        p = WarpRetargetPipeline(N, A, maps, S0, T0, device="cpu", details_identity_from=k, kernel="multi")
        assert all(lv.p.slice == rows and lv.u.slice == rows for lv in p.levels)
        ww = WarpWavelets(N, A, device="cpu")
        got[rows] = (p.retarget(S), ww.analyze_flat(S), ww.synthesize_flat(S - S0),
                     WarpSubdivision(N, device="cpu").subdivide(C0))
    ref = oracle_retarget(S.astype(np.float32).astype(np.float64), N, A, maps, S0, T0)
    assert_close(got[32][0], ref, tol(S - S0, S0, T0), "retarget multi-launch, sliced tables")
    for rows in (32, 5):
        assert all(np.array_equal(a, b) for a, b in zip(got[rows], got[0]))


def test_preview_forms(tables, device):
    """Every preview form agrees with the batch to float32 rounding, and bit for bit where it runs the
    batch's kernels (the fused form with the fused batch, the multi-launch form with the multi-launch
    batch); a form set after a preview takes effect on the next one; an unknown form is a ValueError
    naming the choices."""
    N, A, s = tables
    S, S0, T0, maps, k = _pipeline_case(N, A, s, np.random.default_rng(14), local=True, frames=3)
    p = WarpRetargetPipeline(N, A, maps, S0, T0, device=device, details_identity_from=k)
    out = p.retarget(S)
    same = "fused" if p.fused is not None else "multi"
    assert p.preview_form == ("fused" if p.device.is_cpu else "grid")
    for form in p.PREVIEW_FORMS:
        p.preview_form = form
        got = p.preview(S[1])
        assert_close(got, out[1], tol(S - S0, S0, T0), f"preview {form}")
        if form == same:
            assert np.array_equal(got, out[1]), form
    with pytest.raises(ValueError, match="preview_form must be one of"):
        p.preview_form = "Split"


def test_base_maps_only_means_identity_details(tables, device):
    N, A, s = tables
    S, S0, T0, maps, k = _pipeline_case(N, A, s, np.random.default_rng(9), local=False, frames=3)
    full = WarpRetargetPipeline(N, A, maps, S0, T0, device=device)
    base = WarpRetargetPipeline(N, A, maps[:s[0]], S0, T0, device=device)
    assert full.map_details == 1 and base.map_details == 0
    assert_close(base.retarget(S), full.retarget(S).astype(np.float64), tol(S - S0, S0, T0), "base-only maps")


def test_ict_face_real_operators(ict_tables, device):
    """Real Butterfly + Lounsbery operators on the ICT face crop, against WaveletTransform itself."""
    wt, v, N, A = ict_tables
    rng = np.random.default_rng(10)
    vn = wt.hierarchy.num_vertices()
    fine = WarpSubdivision(N, device=device).subdivide(v)
    assert_close(fine, oracle_subdivide(v[None].astype(np.float32), N)[0], tol(v), "ict subdivide")
    S0 = oracle_subdivide(v[None], N)[0]
    S = S0 + 0.3 * rng.normal(size=(3, vn, 3))
    ww = WarpWavelets(N, A, device=device)
    coarse, details = ww.analyze(S - S0)
    rc, rd = wt.analyze((S - S0).astype(np.float32))
    assert_close(coarse, rc, tol(S - S0), "ict analyze coarse")
    assert_close(details[0], rd[0], tol(S - S0), "ict analyze details")
    assert_close(ww.synthesize(coarse, details), S - S0, tol(S - S0), "ict round trip")
    T0 = 1.1 * S0[:, [1, 0, 2]]
    maps = np.broadcast_to(np.eye(3), (vn, 3, 3)).copy()
    maps[:9409] = 1.1 * random_rotations(rng, 9409)
    p = WarpRetargetPipeline(N, A, maps, S0, T0, device=device, details_identity_from=9409)
    ref = oracle_retarget(S.astype(np.float32).astype(np.float64), N, A, maps, S0, T0)
    out = p.retarget(S)
    assert_close(out, ref, tol(S - S0, S0, T0), "ict retarget")
    assert_preview(p.preview(S[1]), out[1], tol(S - S0, S0, T0), "ict preview", device)


@pytest.mark.parametrize("details", ["global", "local"])
def test_retargeter_warp_backend_equals_scipy(device, details):
    """warpwave.Retargeter(backend="warp") against backend="scipy" on a bumpy open grid."""
    from warpwave import Retargeter, subdivide
    n = 5
    xs = np.linspace(-1.0, 1.0, n + 1)
    xy = np.array([[x, y] for y in xs for x in xs])
    h = Hierarchy.from_base(grid_faces(n), 2)
    fine = subdivide(h, np.column_stack([xy, np.zeros(len(xy))]))
    src = fine.copy()
    src[:, 2] = 0.3 * np.exp(-(src[:, 0] ** 2 + src[:, 1] ** 2))
    tgt = 1.4 * src[:, [1, 0, 2]] + np.array([0.5, -2.0, 3.0])
    tgt[:, 2] += 0.1 * np.sin(3 * tgt[:, 0])
    rng = np.random.default_rng(11)
    frames = src + 0.05 * rng.normal(size=(6,) + src.shape)
    ref = Retargeter(h, src, tgt, details=details).retarget(frames)
    warp_rt = Retargeter(h, src, tgt, details=details, backend="warp", device=device)
    out = warp_rt.retarget(frames)
    assert_close(out, ref, tol(frames - src, src, tgt), f"Retargeter {details}")
    assert_preview(warp_rt.preview(frames[3]), out[3], tol(frames - src, src, tgt), f"Retargeter preview {details}",
                   device)


@pytest.mark.parametrize("details", ["global", "local"])
def test_retargeter_warp_backend_on_the_real_face(ict, ict_remesh3, device, details):
    """The whole Retargeter on the remeshed ICT face (3 levels, 8,966 vertices, default region frames), six
    expressions onto the 2.5x identity000 face: warp (float32) against scipy (float64), batch and preview."""
    from warpwave import Retargeter
    rm, v = ict_remesh3, ict["neutral"]
    target = rm.sample(v + 2.5 * (ict["identity000"] - v))
    frames = rm.sample(np.stack([ict[e] for e in ("smile", "frown", "blink", "jawOpen", "browInnerUp_L", "neutral")]))
    ref_rt = Retargeter(rm.hierarchy, rm.vertices, target, details=details)
    ref = ref_rt.retarget(frames)
    warp_rt = Retargeter(rm.hierarchy, rm.vertices, target, details=details, backend="warp", device=device)
    out = warp_rt.retarget(frames)
    assert out.shape == ref.shape and out.dtype == np.float32
    assert_close(out, ref, tol(frames - rm.vertices, rm.vertices, target), f"Retargeter real face {details}")
    assert_preview(warp_rt.preview(frames[2]), out[2], tol(frames - rm.vertices, rm.vertices, target),
                   f"Retargeter real face preview {details}", device)


# -------------------------------------------------------------------------------------------------
# array kinds, chunking, threads


def test_warp_arrays_stay_on_device(tables, device):
    N, A, s = tables
    S, S0, T0, maps, k = _pipeline_case(N, A, s, np.random.default_rng(12), local=False, frames=4)
    p = WarpRetargetPipeline(N, A, maps, S0, T0, device=device)
    ref = p.retarget(S)
    vec = wp.array(S.astype(np.float32), dtype=wp.vec3, device=device)               # (F, V) vec3
    out = p.retarget(vec)
    assert isinstance(out, wp.array) and out.device == vec.device and out.dtype == wp.vec3
    assert out.shape == (4, s[-1]) and np.array_equal(out.numpy(), ref)
    flt = wp.array(S.astype(np.float32), dtype=wp.float32, device=device)             # (F, V, 3) float32
    out = p.retarget(flt)
    assert out.dtype == wp.float32 and out.shape == (4, s[-1], 3) and np.array_equal(out.numpy(), ref)
    one = p.retarget(wp.array(S[1].astype(np.float32), dtype=wp.float32, device=device))   # (V, 3)
    assert one.shape == (s[-1], 3) and np.array_equal(one.numpy(), ref[1])
    dbl = p.retarget(wp.array(S, dtype=wp.vec3d, device=device))                      # float64 -> cast
    assert dbl.dtype == wp.vec3 and np.array_equal(dbl.numpy(), ref)
    pv = p.preview(wp.array(S[2].astype(np.float32), dtype=wp.vec3, device=device))
    assert isinstance(pv, wp.array)
    assert_preview(pv.numpy(), ref[2], tol(S - S0, S0, T0), "preview device array", device)
    # a generic DLPack producer comes back as a warp array
    got = p.retarget(DLPackProducer(vec))
    assert isinstance(got, wp.array) and np.array_equal(got.numpy(), ref)
    # wavelets and subdivision keep the kind too
    ww = WarpWavelets(N, A, device=device)
    c = ww.analyze_flat(vec)
    assert isinstance(c, wp.array) and np.array_equal(c.numpy(), ww.analyze_flat(S))
    coarse, details = ww.analyze(vec)
    assert isinstance(coarse, wp.array) and coarse.shape == (4, s[0])
    assert np.array_equal(ww.synthesize(coarse, details).numpy(), ww.synthesize_flat(c.numpy()))
    sub = WarpSubdivision(N, device=device).subdivide(coarse)
    assert isinstance(sub, wp.array) and sub.shape == (4, s[-1])


def test_torch_tensors_zero_copy(tables, device):
    torch = pytest.importorskip("torch")
    N, A, s = tables
    S, S0, T0, maps, k = _pipeline_case(N, A, s, np.random.default_rng(13), local=True, frames=3)
    p = WarpRetargetPipeline(N, A, maps, S0, T0, device=device)
    ref = p.retarget(S)
    t = torch.as_tensor(S, dtype=torch.float32, device=wp.device_to_torch(p.device))
    out = p.retarget(t)
    assert isinstance(out, torch.Tensor) and out.device == t.device and out.dtype == torch.float32
    assert np.array_equal(out.cpu().numpy(), ref)
    assert np.array_equal(p.retarget(t.double()).cpu().numpy(), ref)
    assert_preview(p.preview(t[1]).cpu().numpy(), ref[1], tol(S - S0, S0, T0), "preview torch", device)
    home = p.retarget(torch.as_tensor(S))                       # a cpu tensor comes back on the cpu
    assert home.device.type == "cpu" and np.array_equal(home.numpy(), ref)


def test_chunks_threads_and_dtypes_do_not_change_the_result(tables, device):
    N, A, s = tables
    S, S0, T0, maps, k = _pipeline_case(N, A, s, np.random.default_rng(14), local=True, frames=7)
    ref = WarpRetargetPipeline(N, A, maps, S0, T0, device=device).retarget(S)
    small = WarpRetargetPipeline(N, A, maps, S0, T0, device=device, cpu_threads=2,
                                 max_chunk_bytes=2 * 12 * s[-1])           # chunks of 2 frames
    assert np.array_equal(small.retarget(S), ref)                          # float64, cast per chunk
    for f in range(7):      # every frame alone (a block of one real frame) equals its row of the batch
        assert np.array_equal(small.retarget(S[f]), ref[f])
    chunked = WarpRetargetPipeline(N, A, maps, S0, T0, device=device, device_chunk_frames=3)
    on_device = wp.array(S.astype(np.float32), dtype=wp.vec3, device=device)
    assert np.array_equal(chunked.retarget(on_device).numpy(), ref)
    assert np.array_equal(small.retarget(S.astype(np.float32)), ref)       # float32, zero-copy on cpu
    assert np.array_equal(small.retarget(np.asfortranarray(S)), ref)       # non-contiguous input
    assert small.retarget(S[:0]).shape == (0, s[-1], 3)


# -------------------------------------------------------------------------------------------------
# errors


def test_bad_shapes_name_expected_and_actual(tables):
    N, A, s = tables
    vn = s[-1]
    S, S0, T0, maps, k = _pipeline_case(N, A, s, np.random.default_rng(15), local=False, frames=2)
    p = WarpRetargetPipeline(N, A, maps, S0, T0, device="cpu")
    with pytest.raises(ValueError, match=rf"\(F, {vn}, 3\) or \({vn}, 3\), got \(2, {vn + 1}, 3\)"):
        p.retarget(np.zeros((2, vn + 1, 3)))
    with pytest.raises(ValueError, match=rf"got \({vn}, 2\)"):
        p.retarget(np.zeros((vn, 2)))
    with pytest.raises(ValueError, match=rf"frame must have shape \({vn}, 3\), got \(2, {vn}, 3\)"):
        p.preview(np.zeros((2, vn, 3)))
    with pytest.raises(ValueError, match=rf"frame must have shape \({vn}, 3\), got \(2, {vn}, 3\)"):
        p.preview(wp.zeros((2, vn), dtype=wp.vec3, device="cpu"))
    for bad in (np.zeros((vn, 3), complex), np.zeros((vn, 3), bool)):
        with pytest.raises(ValueError, match="frame must be a float array"):
            p.preview(bad)               # the same dtype check as retarget, not a silent cast
    with pytest.raises(ValueError, match=r"shape \(F, \d+\) or \(\d+,\) of vec3"):
        p.retarget(wp.zeros((2, vn - 1), dtype=wp.vec3, device="cpu"))
    ww = WarpWavelets(N, A, device="cpu")
    with pytest.raises(ValueError, match=rf"X must have shape \(F, {vn}, 3\)"):
        ww.analyze(np.zeros((3, s[0], 3)))
    coarse, details = ww.analyze(np.zeros((3, vn, 3)))
    with pytest.raises(ValueError, match=r"details\[0\] must have shape \(3, \d+, 3\), got \(2, \d+, 3\)"):
        ww.synthesize(coarse, [details[0][:2]] + details[1:])
    with pytest.raises(ValueError, match=r"list of \d+ arrays"):
        ww.synthesize(coarse, details[:-1])
    with pytest.raises(ValueError, match=rf"coarse must have shape \(F, {s[0]}, 3\)"):
        WarpSubdivision(N, device="cpu").subdivide(np.zeros((s[0] + 1, 3)))
    with pytest.raises(ValueError, match=rf"prediction\[1\] must have shape \(n_1, {s[1]}\)"):
        WarpWavelets([N[0], N[0]] + N[2:], device="cpu")
    with pytest.raises(ValueError, match=r"update\[0\] must have shape"):
        WarpWavelets(N, [a.T for a in A], device="cpu")
    with pytest.raises(ValueError, match=r"coefficient_maps must have shape"):
        WarpRetargetPipeline(N, A, maps[:, :2], S0, T0, device="cpu")
    with pytest.raises(ValueError, match=rf"target_neutral must have shape \({vn}, 3\), got \({vn - 1}, 3\)"):
        WarpRetargetPipeline(N, A, maps, S0, T0[1:], device="cpu")
    with pytest.raises(ValueError, match=r"details_identity_from"):
        WarpRetargetPipeline(N, A, maps, S0, T0, device="cpu", details_identity_from=s[0] - 1)
    with pytest.raises(ValueError, match=r"cpu_threads"):
        WarpWavelets(N, A, device="cpu", cpu_threads=0)
    with pytest.raises(ValueError, match=r"device_chunk_frames"):
        WarpWavelets(N, A, device="cpu", device_chunk_frames=0)
    with pytest.raises(ValueError, match=r"unknown or unavailable Warp device 'banana'"):
        resolve_device("banana")


def test_resolve_device_default():
    d = resolve_device(None)
    assert d.is_cuda == (wp.get_cuda_device_count() > 0)
