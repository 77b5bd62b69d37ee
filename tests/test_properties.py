"""Property-based tests (hypothesis) of the invariants of docs/design.md §7 on random base meshes.

Meshes come from :mod:`strategies` (open disks, disks with 1-3 holes, closed convex hulls, perturbed
icosahedra, bipyramids and flowers/fans with a vertex of valence 3..12), refined 1 to 4 times (the level
count capped so the finest level plus the Gram recursion's extra levels stays small), with random
geometry. Run longer with ``WARPWAVE_HYPOTHESIS_PROFILE=long`` (or ``ci``).

Tolerances, float64 reference path. Every invariant is an identity in real arithmetic; rounding of
one sparse product is a few ulps of the values it carries times the sum of |weights| (<= ~3 for the
Butterfly rows, <= ~10 for the composed filters). Over up to 4 levels of analysis and synthesis that
stays below ~1e3 ulp, so ``1e-12`` relative to the largest value involved (4500 ulp) is asserted.

Warp vs SciPy: float32 carries 2**-24 relative per operation; the bridge tests (tests/test_warp_backend.py)
justify ``1e-5`` relative to the values at displacement scale plus ``8 eps32`` of the absolute positions.
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import event, given, note
from hypothesis import strategies as st

from strategies import CLOSED, hierarchies, profile, random_rotation, report_line
from warpwave import Hierarchy, Retargeter, WaveletTransform, subdivide
from warpwave.butterfly import butterfly_matrix, butterfly_stencils, prediction_matrix

REL64 = 1e-12
REL32 = 1e-5
EPS32 = float(np.finfo(np.float32).eps)

COUNTS: dict[str, int] = {}


def _count(name: str) -> None:
    COUNTS[name] = COUNTS.get(name, 0) + 1


@pytest.fixture(scope="module", autouse=True)
def _summary(request):
    yield
    line = "hypothesis examples run (test_properties): " + ", ".join(f"{k} {v}" for k, v in sorted(COUNTS.items())) \
        + f"; total {sum(COUNTS.values())}"
    report_line(request.config, line)


def _geometry(h: Hierarchy, v0: np.ndarray, rng, frames: int = 0, noise: float = 0.05) -> np.ndarray:
    """Finest positions: the subdivided base plus noise (one (Vn, 3) frame or (frames, Vn, 3))."""
    x = subdivide(h, v0)
    if not frames:
        return x + rng.normal(scale=noise, size=x.shape)
    return x[None] + rng.normal(scale=noise, size=(frames,) + x.shape)


def _note_mesh(family, h):
    t = h.topology(0)
    event(f"levels={h.levels}")
    event(f"family={family}")
    note(f"{family}: V0={t.num_vertices} F0={t.num_faces} levels={h.levels} valence {t.valence.min()}..{t.valence.max()} "
         f"loops={len(t.boundary_loops)}")


# -------------------------------------------------------------------------------------------------
# wavelets (reference path)


@profile(2.0)
@given(hierarchies(), st.sampled_from(["lounsbery", "lazy"]), st.integers(0, 2), st.integers(0, 3),
       st.integers(0, 2**32 - 1))
def test_synthesize_inverts_analyze(mesh, lifting, disk, frames, seed):
    family, h, v0 = mesh
    _note_mesh(family, h)
    _count("reconstruction")
    rng = np.random.default_rng(seed)
    x = _geometry(h, v0, rng, frames) * rng.uniform(0.1, 100)
    w = WaveletTransform(h, lifting=lifting, disk=disk, extra_levels=1)
    coarse, details = w.analyze(x)
    assert coarse.dtype == np.float64 and [d.shape[-2] for d in details] == [h.num_new(j) for j in range(h.levels)]
    y = w.synthesize(coarse, details)
    assert y.shape == x.shape and y.dtype == np.float64
    err = np.abs(y - x).max()
    assert err <= REL64 * np.abs(x).max(), f"reconstruction error {err:.3g} of max|x| {np.abs(x).max():.3g}"
    # and the other way round: coefficients -> positions -> the same coefficients
    c2, d2 = w.analyze(y)
    assert np.abs(c2 - coarse).max() <= REL64 * np.abs(x).max() * 10


@profile(1.5)
@given(hierarchies(), st.sampled_from(["lounsbery", "lazy"]), st.integers(0, 2))
def test_filters_are_biorthogonal(mesh, lifting, disk):
    """[A; B] [P Q] = I at every level (paper eq. 1)."""
    family, h, _ = mesh
    _note_mesh(family, h)
    _count("biorthogonality")
    w = WaveletTransform(h, lifting=lifting, disk=disk, extra_levels=1)
    for j in range(h.levels):
        A, B, P, Q = w.filters(j)
        n1 = h.num_vertices(j + 1)
        assert A.shape == (h.num_vertices(j), n1) and B.shape == (h.num_new(j), n1)
        M = (sp.vstack([A, B]) @ sp.hstack([P, Q])).tocsr() - sp.identity(n1, format="csr")
        # scale: products of |A| and |[P Q]| entries summed along a row
        scale = max(1.0, abs(sp.vstack([A, B])).sum(axis=1).max() * abs(sp.hstack([P, Q])).sum(axis=0).max())
        err = abs(M).max() if M.nnz else 0.0
        assert err <= REL64 * scale, f"level {j}: max |[A;B][P Q] - I| = {err:.3g} (scale {scale:.3g})"
        # and the other order: [P Q] [A; B] = I (square, so a left inverse is a right inverse)
        M2 = (sp.hstack([P, Q]) @ sp.vstack([A, B])).tocsr() - sp.identity(n1, format="csr")
        assert (abs(M2).max() if M2.nnz else 0.0) <= REL64 * scale


# -------------------------------------------------------------------------------------------------
# Butterfly


@profile(2.0)
@given(hierarchies(extra_levels=0), st.integers(0, 2**32 - 1), st.integers(0, 2))
def test_butterfly_affine_invariance(mesh, seed, frames):
    """Rows sum to 1, old vertices are interpolated, and subdivide(a x R + t) = a subdivide(x) R + t."""
    family, h, v0 = mesh
    _note_mesh(family, h)
    _count("butterfly_affine")
    rng = np.random.default_rng(seed)
    for j in range(h.levels):
        s = butterfly_stencils(h, j)
        sums = np.add.reduceat(s.weight, s.ptr[:-1]) if s.num_new else np.zeros(0)
        assert np.abs(sums - 1).max() <= 1e-14 * 16, f"level {j}: a stencil row sums to {sums[np.argmax(np.abs(sums - 1))]!r}"
        P = butterfly_matrix(h, j)
        top = P[:h.num_vertices(j)]
        assert (top != sp.identity(h.num_vertices(j), format="csr")).nnz == 0
    x = v0 if not frames else v0[None] + rng.normal(scale=0.1, size=(frames,) + v0.shape)
    a = rng.uniform(0.01, 100) * rng.choice([-1, 1])
    R = random_rotation(rng)
    t = rng.normal(scale=rng.uniform(0.1, 1e3), size=3)
    lhs = subdivide(h, a * x @ R + t)
    rhs = a * subdivide(h, x) @ R + t
    scale = abs(a) * np.abs(x).max() + np.abs(t).max()
    assert np.abs(lhs - rhs).max() <= REL64 * scale * 10
    # constant positions stay constant (rows sum to 1, exactly in the matrix product up to rounding)
    const = subdivide(h, np.broadcast_to(t, v0.shape))
    assert np.abs(const - t).max() <= REL64 * np.abs(t).max() * 10


# -------------------------------------------------------------------------------------------------
# retargeting


def _neutral(h, v0, rng):
    """A source neutral: the subdivided base plus small noise (so frames and curvatures are generic)."""
    return _geometry(h, v0, rng, noise=0.01)


@profile(1.0)
@given(hierarchies(extra_levels=2), st.sampled_from(["principal", "edge"]), st.sampled_from(["global", "local"]),
       st.integers(0, 2**32 - 1))
def test_retarget_onto_itself_is_identity(mesh, frames, details, seed):
    family, h, v0 = mesh
    _note_mesh(family, h)
    _count("retarget_self")
    rng = np.random.default_rng(seed)
    s0 = _neutral(h, v0, rng)
    anim = s0[None] + rng.normal(scale=0.05, size=(3,) + s0.shape)
    rt = Retargeter(h, s0, s0, frames=frames, details=details)
    assert rt.scale == 1.0
    out = rt.retarget(anim)
    assert out.shape == anim.shape and out.dtype == np.float64 and np.isfinite(out).all()
    disp = np.abs(anim - s0).max()
    err = np.abs(out - anim).max()
    assert err <= 1e-10 * disp + REL64 * np.abs(s0).max(), f"self-retarget error {err:.3g} (max displacement {disp:.3g})"


@profile(1.0)
@given(hierarchies(extra_levels=2), st.sampled_from(["principal", "edge"]), st.sampled_from(["global", "local"]),
       st.sampled_from(["length", "area", 0.7]), st.integers(0, 2**32 - 1))
def test_zero_displacement_gives_target_neutral(mesh, frames, details, scale, seed):
    family, h, v0 = mesh
    _note_mesh(family, h)
    _count("retarget_zero")
    rng = np.random.default_rng(seed)
    s0 = _neutral(h, v0, rng)
    # target: rotated, scaled, moved and slightly reshaped source
    t0 = rng.uniform(0.5, 2.0) * (s0 + rng.normal(scale=0.02, size=s0.shape)) @ random_rotation(rng) + rng.normal(size=3)
    rt = Retargeter(h, s0, t0, frames=frames, details=details, scale=scale)
    out = rt.retarget(np.stack([s0, s0]))
    assert np.array_equal(out[0], t0) and np.array_equal(out[1], t0), \
        f"zero displacement moved the target neutral by {np.abs(out - t0).max():.3g}"
    assert np.array_equal(rt.retarget(s0), t0)
    # a displacement gives a finite, different result of the right shape
    moved = rt.retarget(s0 + rng.normal(scale=0.05, size=s0.shape))
    assert moved.shape == t0.shape and np.isfinite(moved).all()


# -------------------------------------------------------------------------------------------------
# Warp (each test device, conftest.warp_test_devices) == SciPy


def _warp():
    return pytest.importorskip("warpwave.warp_backend", reason="warpwave.warp_backend is not importable yet")


class _BridgeWavelets:
    """WaveletTransform-like adapter over the bridge, for while WaveletTransform(backend='warp') is not wired."""

    def __init__(self, ref: WaveletTransform, wb, device):
        h = ref.hierarchy
        self.ww = wb.WarpWavelets([ref.prediction(j) for j in range(h.levels)],
                                  [ref.update(j) for j in range(h.levels)], device=device)

    def analyze(self, x):
        return self.ww.analyze(x)

    def synthesize(self, c, d):
        return self.ww.synthesize(c, d)


def _warp_transform(h, device, **kw):
    wb = _warp()
    ref = WaveletTransform(h, **kw)
    try:
        return ref, WaveletTransform(h, backend="warp", device=device, **kw)
    except NotImplementedError:
        return ref, _BridgeWavelets(ref, wb, device)


def _warp_subdivide(h, x, device):
    wb = _warp()
    try:
        return subdivide(h, x, backend="warp", device=device)
    except NotImplementedError:
        return wb.WarpSubdivision([prediction_matrix(h, j) for j in range(h.levels)],
                                  device=device).subdivide(x)


@profile(1.0)
@given(hierarchies(), st.sampled_from(["lounsbery", "lazy"]), st.integers(0, 3), st.integers(0, 2**32 - 1))
def test_warp_wavelets_match_scipy(device, mesh, lifting, frames, seed):
    family, h, v0 = mesh
    _note_mesh(family, h)
    _count("warp_wavelets")
    rng = np.random.default_rng(seed)
    x = _geometry(h, v0, rng, frames)
    ref, fast = _warp_transform(h, device, lifting=lifting, extra_levels=1)
    c64, d64 = ref.analyze(x)
    c32, d32 = fast.analyze(x)
    tol = REL32 * np.abs(x).max()
    assert np.asarray(c32).dtype == np.float32
    assert np.abs(np.asarray(c32) - c64).max() <= tol
    for a, b in zip(d32, d64):
        assert np.asarray(a).shape == b.shape and np.abs(np.asarray(a) - b).max() <= tol
    y = np.asarray(fast.synthesize(c64, d64))
    assert y.shape == x.shape and np.abs(y - x).max() <= tol


@profile(1.0)
@given(hierarchies(extra_levels=0), st.integers(0, 2), st.integers(0, 2**32 - 1))
def test_warp_subdivide_matches_scipy(device, mesh, frames, seed):
    family, h, v0 = mesh
    _note_mesh(family, h)
    _count("warp_subdivide")
    rng = np.random.default_rng(seed)
    x = v0 if not frames else v0[None] + rng.normal(scale=0.1, size=(frames,) + v0.shape)
    fast = np.asarray(_warp_subdivide(h, x, device))
    ref = subdivide(h, x)
    assert fast.shape == ref.shape and np.abs(fast - ref).max() <= REL32 * np.abs(x).max()


@profile(1.0)
@given(hierarchies(extra_levels=2), st.sampled_from(["global", "local"]), st.integers(0, 2**32 - 1))
def test_warp_retarget_matches_scipy(device, mesh, details, seed):
    _warp()
    family, h, v0 = mesh
    _note_mesh(family, h)
    _count("warp_retarget")
    rng = np.random.default_rng(seed)
    s0 = _neutral(h, v0, rng)
    t0 = 1.3 * s0 @ random_rotation(rng) + rng.normal(size=3)
    anim = s0[None] + rng.normal(scale=0.05, size=(4,) + s0.shape)
    ref = Retargeter(h, s0, t0, details=details).retarget(anim)
    fast = np.asarray(Retargeter(h, s0, t0, details=details, backend="warp", device=device).retarget(anim))
    assert fast.dtype == np.float32 and fast.shape == ref.shape
    tol = REL32 * np.abs(ref - t0).max() + 8 * EPS32 * (np.abs(s0).max() + np.abs(t0).max())
    assert np.abs(fast - ref).max() <= tol


# -------------------------------------------------------------------------------------------------
# the generators cover what the issue asks for


def test_generators_cover_valences_loops_and_closed_meshes():
    """Deterministic check that the families reach valence 3 and 12, several loops and closed meshes."""
    from strategies import FAMILIES, make_mesh
    from warpwave.mesh import MeshTopology

    seen_val, loops, closed = set(), set(), set()
    for fam in FAMILIES:
        for seed, k in enumerate((3, 7, 12)):
            v, f = make_mesh(fam, seed, 24, k=k, n_holes=1 + seed)
            t = MeshTopology.from_faces(f)
            seen_val.update(t.valence[~t.vertex_boundary].tolist())
            loops.add(len(t.boundary_loops))
            if fam in CLOSED:
                closed.add(fam)
                assert not t.vertex_boundary.any()
            assert v.shape == (t.num_vertices, 3) and np.isfinite(v).all()
    assert {3, 12} <= seen_val and min(seen_val) == 3
    assert {0, 1} <= loops and max(loops) >= 3
    assert closed == set(CLOSED)


# -------------------------------------------------------------------------------------------------
# the finest faces identify their hierarchy; the retarget map is one affine operator; chunking


@profile(1.0)
@given(hierarchies(extra_levels=0))
def test_finest_faces_identify_their_hierarchy(mesh):
    """What the CLI relies on to use a semi-regular mesh as it is: faces written in warpwave's order
    give back the base faces (and at least the level count) they were refined from."""
    family, h, _ = mesh
    _note_mesh(family, h)
    _count("from_finest")
    again = Hierarchy.from_finest(h.faces(), levels=h.levels)
    assert again is not None and np.array_equal(again.faces(0), h.faces(0))
    deepest = Hierarchy.from_finest(h.faces())
    assert deepest is not None and deepest.levels >= h.levels
    assert np.array_equal(deepest.faces(), h.faces())


@profile(0.5)
@given(hierarchies(extra_levels=2, max_levels=2), st.sampled_from(["global", "local"]), st.integers(0, 2**32 - 1))
def test_linear_operator_equals_retarget(mesh, details, seed):
    family, h, v0 = mesh
    _note_mesh(family, h)
    _count("linear_operator")
    rng = np.random.default_rng(seed)
    s0 = _neutral(h, v0, rng)
    t0 = 0.8 * s0 @ random_rotation(rng)
    rt = Retargeter(h, s0, t0, details=details)
    L, offset = rt.linear_operator()
    x = s0 + rng.normal(scale=0.05, size=s0.shape)
    y = rt.retarget(x)
    assert np.abs((L @ x.reshape(-1) + offset).reshape(-1, 3) - y).max() <= 1e-10 * (np.abs(x).max() + np.abs(t0).max())


@profile(1.0)
@given(hierarchies(extra_levels=2, max_levels=3), st.lists(st.integers(1, 7), min_size=1, max_size=5),
       st.integers(0, 2**32 - 1))
def test_streamed_chunks_equal_one_batch(mesh, sizes, seed):
    family, h, v0 = mesh
    _note_mesh(family, h)
    _count("chunks")
    rng = np.random.default_rng(seed)
    s0 = _neutral(h, v0, rng)
    anim = s0[None] + rng.normal(scale=0.05, size=(sum(sizes),) + s0.shape)
    rt = Retargeter(h, s0, 1.2 * s0, chunk_frames=int(rng.integers(1, 5)))
    bounds = np.cumsum([0] + sizes)
    chunks = [anim[a:b] for a, b in zip(bounds[:-1], bounds[1:])]
    streamed = np.concatenate(list(rt.retarget_chunks(iter(chunks))))
    # same arithmetic per frame, different batch shapes: equal to rounding of the sparse products
    assert np.abs(streamed - rt.retarget(anim)).max() <= REL64 * np.abs(anim).max()
