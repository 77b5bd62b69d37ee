"""Tests of warpwave.wavelets: filters, lifting analysis / synthesis, Lounsbery orthogonality.

Meshes are small (a few hundred to ~3k vertices) so the whole file runs in seconds. Tolerances:
float64 transforms are a handful of sparse products per level, so exact identities hold to ~1e-15
relative; 1e-12 leaves room for accumulation over levels and batches.
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import trimesh
from scipy.interpolate import LinearNDInterpolator, NearestNDInterpolator
from scipy.spatial import Delaunay

import warpwave.wavelets as wv
from warpwave.butterfly import prediction_matrix, subdivide
from warpwave.data import ict_face
from warpwave.hierarchy import Hierarchy
from warpwave.wavelets import WaveletTransform

# ---------------------------------------------------------------------------------------------------
# meshes


def _ccw(points: np.ndarray, tri: np.ndarray) -> np.ndarray:
    a, b, c = points[tri[:, 0]], points[tri[:, 1]], points[tri[:, 2]]
    cross = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]
    tri = tri.copy()
    tri[cross < 0] = tri[cross < 0][:, [0, 2, 1]]
    return tri.astype(np.int32)


def _planar_base(num: int, seed: int, lo=(0.0, 0.0), hi=(1.0, 1.0)):
    """Delaunay triangulation of jittered points (irregular valences, one boundary loop)."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(num)))
    g = np.stack(np.meshgrid(np.linspace(0, 1, side), np.linspace(0, 1, side)), -1).reshape(-1, 2)
    g = g + rng.uniform(-0.3, 0.3, g.shape) / side
    g = np.clip(g, 0, 1)
    pts = np.asarray(lo) + g * (np.asarray(hi) - np.asarray(lo))
    return pts, _ccw(pts, Delaunay(pts).simplices)


def _midpoint_positions(h: Hierarchy, base: np.ndarray) -> np.ndarray:
    """Linear (midpoint) subdivision of base positions to the finest level (any number of columns)."""
    x = np.asarray(base, dtype=np.float64)
    for j in range(h.levels):
        p = h.parents(j)
        x = np.vstack([x, 0.5 * (x[p[:, 0]] + x[p[:, 1]])])
    return x


@pytest.fixture(scope="module")
def planar():
    """Open planar mesh, 3 levels (16 base vertices -> ~800)."""
    pts, tri = _planar_base(16, seed=1)
    return Hierarchy.from_base(tri, 3)


@pytest.fixture(scope="module")
def sphere():
    """Once-subdivided icosahedron (42 vertices, valences 5 and 6) refined 3 times (2562 vertices);
    unit-sphere positions."""
    ico = trimesh.creation.icosphere(subdivisions=1)
    h = Hierarchy.from_base(np.asarray(ico.faces), 3)
    x = _midpoint_positions(h, np.asarray(ico.vertices))
    return h, x / np.linalg.norm(x, axis=1, keepdims=True)


@pytest.fixture(scope="module")
def face():
    """Real face geometry on a semi-regular mesh: the ICT neutral (and two expressions) resampled as a
    height field z(x, y) over a jittered planar base spanning the face's frontal extent, 3 levels
    (~3k vertices). Cheap stand-in for a remeshed face (the ICT mesh itself is not semi-regular)."""
    v, f = ict_face()
    lo, hi = v[:, :2].min(0), v[:, :2].max(0)
    pad = 0.1 * (hi - lo)
    pts, tri = _planar_base(49, seed=3, lo=lo + pad, hi=hi - pad)
    h = Hierarchy.from_base(tri, 3)
    xy = _midpoint_positions(h, pts)
    shapes = ("generic_neutral_mesh", "mouthSmile_L", "jawOpen")
    vals = np.hstack([ict_face(name)[0] for name in shapes])       # (9409, 9): one triangulation
    # Front-facing vertices only: the ears fold over in (x, y), which makes the height field (and the
    # Delaunay point location) ill-behaved there.
    front = trimesh.Trimesh(v, f, process=False).vertex_normals[:, 2] > 0.3
    x = LinearNDInterpolator(v[front, :2], vals[front])(xy)        # neutral xy -> shape xyz
    bad = np.isnan(x[:, 0])
    x[bad] = NearestNDInterpolator(v[front, :2], vals[front])(xy[bad])
    frames = [x[:, 3 * i:3 * i + 3] for i in range(len(shapes))]
    return h, np.stack(frames)


# ---------------------------------------------------------------------------------------------------
# filters


@pytest.mark.parametrize("lifting", ["lounsbery", "lazy"])
@pytest.mark.parametrize("mesh", ["planar", "sphere"])
def test_filters_are_biorthogonal(mesh, lifting, request):
    h = request.getfixturevalue(mesh)
    h = h[0] if isinstance(h, tuple) else h
    W = WaveletTransform(h, lifting=lifting)
    for j in range(h.levels):
        A, B, P, Q = W.filters(j)
        vj, nj = h.num_vertices(j), h.num_new(j)
        assert A.shape == (vj, vj + nj) and B.shape == (nj, vj + nj)
        assert P.shape == (vj + nj, vj) and Q.shape == (vj + nj, nj)
        E = sp.vstack([A, B]) @ sp.hstack([P, Q]) - sp.identity(vj + nj)
        assert abs(E).max() < 1e-12, (j, abs(E).max())
        # and the other way round: [P Q] is the inverse from both sides
        E2 = sp.hstack([P, Q]) @ sp.vstack([A, B]) - sp.identity(vj + nj)
        assert abs(E2).max() < 1e-12, (j, abs(E2).max())
        # block structure of eq. (1)
        N, al = W.prediction(j), W.update(j)
        assert abs(P[:vj] - sp.identity(vj)).max() == 0 and abs(P[vj:] - N).max() == 0
        assert abs(Q[:vj] + al).max() == 0
        assert abs(B[:, vj:] - sp.identity(nj)).max() == 0 and abs(B[:, :vj] + N).max() == 0


def test_operator_types_and_prediction(planar):
    W = WaveletTransform(planar)
    for j in range(planar.levels):
        N, al = W.prediction(j), W.update(j)
        assert sp.isspmatrix_csr(N) and sp.isspmatrix_csr(al)
        assert N.dtype == np.float64 and al.dtype == np.float64
        assert N.shape == (planar.num_new(j), planar.num_vertices(j))
        assert al.shape == (planar.num_vertices(j), planar.num_new(j))
        assert abs(N - prediction_matrix(planar, j)).max() == 0
        assert al.nnz > 0
        assert WaveletTransform(planar, lifting="lazy").update(j).nnz == 0


def test_operators_are_cached(planar):
    W1, W2 = WaveletTransform(planar), WaveletTransform(planar)
    assert W1.update(1) is W2.update(1)
    assert W1.gram(2) is W2.gram(2)
    assert W1.prediction(0) is W2.prediction(0)
    assert WaveletTransform(planar, disk=0).update(1) is not W1.update(1)
    lazy = WaveletTransform(planar, lifting="lazy")
    assert lazy.update(0) is lazy.update(0)
    # shared matrices are read-only, so no caller can corrupt another's filters
    for M in (W1.update(1), W1.gram(1), W1.prediction(1), lazy.update(0)):
        with pytest.raises(ValueError):
            M.data[:1] = 0.0


# ---------------------------------------------------------------------------------------------------
# analysis / synthesis


def _rel(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


@pytest.mark.parametrize("lifting", ["lounsbery", "lazy"])
def test_round_trip_random(planar, lifting):
    rng = np.random.default_rng(0)
    W = WaveletTransform(planar, lifting=lifting)
    X = rng.standard_normal((4, planar.num_vertices(), 3))
    coarse, details = W.analyze(X)
    assert coarse.shape == (4, planar.num_vertices(0), 3)
    assert [d.shape for d in details] == [(4, planar.num_new(j), 3) for j in range(planar.levels)]
    assert _rel(W.synthesize(coarse, details), X) < 1e-12
    # single frame equals the batch slice, both ways
    c1, d1 = W.analyze(X[2])
    assert c1.shape == (planar.num_vertices(0), 3)
    assert np.abs(c1 - coarse[2]).max() < 1e-13
    assert all(np.abs(a - b[2]).max() < 1e-13 for a, b in zip(d1, details))
    assert _rel(W.synthesize(c1, d1), X[2]) < 1e-12


@pytest.mark.parametrize("lifting", ["lounsbery", "lazy"])
def test_column_layout_core_equals_the_frame_api(planar, lifting):
    """analyze_columns / synthesize_columns (the retargeter's layout: frame f in columns 3f..3f+2, rows in
    vertex order) give the same numbers as analyze / synthesize, in place or into a copy."""
    rng = np.random.default_rng(1)
    W = WaveletTransform(planar, lifting=lifting)
    X = rng.standard_normal((3, planar.num_vertices(), 3))
    Y = np.ascontiguousarray(X.transpose(1, 0, 2).reshape(X.shape[1], -1))
    keep = Y.copy()
    C = W.analyze_columns(Y)
    assert np.array_equal(Y, keep)                                     # no out: input untouched
    coarse, details = W.analyze(X)
    flat = np.concatenate([coarse] + details, axis=1)                 # (3, V, 3) in vertex order
    assert np.array_equal(C.reshape(-1, 3, 3).transpose(1, 0, 2), flat)
    back = W.synthesize_columns(C)
    assert np.array_equal(back.reshape(-1, 3, 3).transpose(1, 0, 2), W.synthesize(coarse, details))
    assert _rel(back, Y) < 1e-12
    inplace = Y.copy()
    assert W.analyze_columns(inplace, out=inplace) is inplace and np.array_equal(inplace, C)
    assert W.synthesize_columns(inplace, out=inplace) is inplace and np.array_equal(inplace, back)
    with pytest.raises(ValueError, match="SciPy path"):
        WaveletTransform(planar, lifting=lifting, backend="warp", device="cpu").analyze_columns(Y)


def test_round_trip_real_face(face):
    h, X = face
    W = WaveletTransform(h)
    coarse, details = W.analyze(X)
    assert _rel(W.synthesize(coarse, details), X) < 1e-12
    c0, d0 = W.analyze(X[0])
    assert _rel(W.synthesize(c0, d0), X[0]) < 1e-12
    # float32 input is upcast: same result as analysing the float64 copy of the rounded values
    c32, _ = W.analyze(X[0].astype(np.float32))
    assert c32.dtype == np.float64
    assert np.abs(c32 - W.analyze(X[0].astype(np.float32).astype(np.float64))[0]).max() == 0


def test_analysis_equals_filter_products(planar):
    """Lifting gives exactly V^j = A^j V^{j+1}, v^j = B^j V^{j+1}, and synthesis is eq. (2)."""
    rng = np.random.default_rng(1)
    W = WaveletTransform(planar)
    X = rng.standard_normal((planar.num_vertices(), 3))
    coarse, details = W.analyze(X)
    V = X
    for j in range(planar.levels - 1, -1, -1):
        A, B, P, Q = W.filters(j)
        assert np.abs(B @ V - details[j]).max() < 1e-12
        V = A @ V
    assert np.abs(V - coarse).max() < 1e-12
    # eq. (2): V^n = (prod P) V^0 + sum_j (prod_{k>j} P^k) Q^j v^j
    n = planar.levels
    Ps = [W.filters(j)[2] for j in range(n)]
    Qs = [W.filters(j)[3] for j in range(n)]
    out = coarse
    for j in range(n):
        out = Ps[j] @ out
    for j in range(n):
        term = Qs[j] @ details[j]
        for k in range(j + 1, n):
            term = Ps[k] @ term
        out = out + term
    assert _rel(out, X) < 1e-12


@pytest.mark.parametrize("lifting", ["lounsbery", "lazy"])
def test_butterfly_subdivision_has_zero_details(sphere, lifting):
    h, _ = sphere
    rng = np.random.default_rng(2)
    V0 = rng.standard_normal((h.num_vertices(0), 3))
    X = subdivide(h, V0)
    coarse, details = WaveletTransform(h, lifting=lifting).analyze(X)
    scale = np.abs(X).max()
    assert all(np.abs(d).max() < 1e-13 * scale for d in details)
    assert np.abs(coarse - V0).max() < 1e-13 * scale


@pytest.mark.parametrize("lifting", ["lounsbery", "lazy"])
def test_smooth_surface_details_fall_level_by_level(sphere, planar, lifting):
    """RMS detail length per level falls by at least 2x per level on the sphere and on a smooth open
    height field (measured: 2.7-3x per level on the sphere, 2.2-2.8x on the height field; the ratio
    tends to 4 where the mesh is regular, since the Butterfly rule reproduces cubics there)."""
    xy = _midpoint_positions(planar, _planar_base(16, seed=1)[0])
    height = np.column_stack([xy, 0.3 * np.sin(2 * xy[:, 0] + 1) * np.cos(1.5 * xy[:, 1])])
    for h, X in (sphere, (planar, height)):
        _, details = WaveletTransform(h, lifting=lifting).analyze(X)
        rms = [np.sqrt((d ** 2).sum(1).mean()) for d in details]
        assert all(rms[j + 1] < 0.5 * rms[j] for j in range(len(rms) - 1)), rms


# ---------------------------------------------------------------------------------------------------
# Lounsbery orthogonality and the Gram matrices


@pytest.mark.parametrize("disk", [0, 1, 2])
def test_wavelets_orthogonal_to_coarse_scaling_functions_in_disk(planar, disk):
    W = WaveletTransform(planar, disk=disk)
    for j in range(planar.levels):
        _, _, P, Q = W.filters(j)
        G1, G0 = W.gram(j + 1), W.gram(j)
        C = (Q.T @ G1 @ P).toarray()                        # <psi_m, phi^j_l>, (n_j, V_j)
        norm_psi = np.sqrt((Q.T @ G1 @ Q).diagonal())
        norm_phi = np.sqrt(G0.diagonal())
        cos = np.abs(C) / np.outer(norm_psi, norm_phi)      # scale-free: cosine of the angle
        D = wv._disks(planar, j, disk).toarray() > 0
        assert D.sum(1).min() >= 2
        assert cos[D].max() < 1e-8, (j, cos[D].max())
        assert cos[~D].max() > 1e-3                          # outside the disk nothing is imposed


def _coarse_projection_ratio(W: WaveletTransform, j: int) -> np.ndarray:
    """Per wavelet: ||projection of psi_m onto span(phi^j)|| / ||psi_m|| (0 = orthogonal, 1 = inside)."""
    _, _, P, Q = W.filters(j)
    G1, G0 = W.gram(j + 1), W.gram(j)
    C = (P.T @ G1 @ Q).toarray()                            # (V_j, n_j)
    proj2 = (C * np.linalg.solve(G0.toarray(), C)).sum(0)
    return np.sqrt(proj2 / (Q.T @ G1 @ Q).diagonal())


def test_lounsbery_less_correlated_with_coarse_space_than_lazy(planar):
    for j in range(planar.levels):
        lazy = _coarse_projection_ratio(WaveletTransform(planar, lifting="lazy"), j)
        lou = _coarse_projection_ratio(WaveletTransform(planar, lifting="lounsbery", disk=1), j)
        # measured: lazy ~0.6, Lounsbery 1-disk ~0.1 (mean over wavelets)
        assert lou.mean() < 0.5 * lazy.mean(), (j, lou.mean(), lazy.mean())
        assert np.median(lou / lazy) < 0.5


def test_gram_matrices_partition_of_unity(planar, sphere):
    """Butterfly scaling functions sum to 1, so sum(G^j) = total area = number of base faces and the
    Gram matrices are symmetric positive definite; extra_levels=0 starts from the linear mass matrix."""
    for h in (planar, sphere[0]):
        f0 = h.faces(0).shape[0]
        for extra in (0, 2):
            W = WaveletTransform(h, extra_levels=extra)
            for j in range(h.levels + 1):
                G = W.gram(j)
                assert abs(G.sum() - f0) < 1e-10 * f0
                assert abs(G - G.T).max() < 1e-15
        # extra_levels=0: G^n is the linear-element mass matrix, every level-n triangle of area 4^-n
        n = h.levels
        ref = np.zeros((h.num_vertices(), h.num_vertices()))
        local = (np.ones((3, 3)) + np.eye(3)) / 12.0 * 4.0 ** -n
        for tri in h.faces(n):
            ref[np.ix_(tri, tri)] += local
        M = WaveletTransform(h, extra_levels=0).gram(n).toarray()
        assert np.abs(M - ref).max() < 1e-15
    assert np.linalg.eigvalsh(WaveletTransform(planar).gram(2).toarray()).min() > 0


def test_alpha_converges_with_extra_levels(planar):
    """One more extra level changes alpha little, and less and less (the PL start converges to the
    Butterfly limit functions). Measured on this mesh (max-abs change / max-abs alpha, all levels):
    1->2: 8.5e-2, 2->3: 2.1e-2, 3->4: 5.3e-3 (the default is 2 extra levels)."""
    def alphas(extra):
        W = WaveletTransform(planar, extra_levels=extra)
        return [W.update(j).toarray() for j in range(planar.levels)]
    d = wv.DEFAULT_EXTRA_LEVELS
    a1, a2, a3 = alphas(d - 1), alphas(d), alphas(d + 1)
    change = lambda x, y: max(np.abs(x[j] - y[j]).max() / np.abs(y[j]).max() for j in range(len(x)))
    c12, c23 = change(a2, a1), change(a3, a2)
    assert c23 < wv.EXTRA_LEVEL_TOLERANCE, c23
    assert c23 < 0.5 * c12, (c12, c23)


def test_local_solves_well_conditioned(face):
    W = WaveletTransform(face[0])
    rep = W.solve_report()
    assert rep["truncated_blocks"] == 0
    assert 1 < rep["max_condition"] < 1e4


def test_singular_block_falls_back_to_minimum_norm_least_squares():
    """The batched pseudo-inverse solves SPD blocks exactly and returns the minimum-norm least-squares
    solution (np.linalg.lstsq) for a numerically singular block, and reports it."""
    rng = np.random.default_rng(5)
    B = rng.standard_normal((3, 6, 6))
    G = B @ np.swapaxes(B, 1, 2) + 0.1 * np.eye(6)          # SPD
    v = rng.standard_normal((6, 4))
    G[1] = v @ v.T                                           # rank 4: singular
    rhs = rng.standard_normal((3, 6))
    x, truncated, cond = wv._solve_blocks(G, rhs)
    assert truncated == 1 and cond > 1
    for k in (0, 2):
        assert np.abs(x[k] - np.linalg.solve(G[k], rhs[k])).max() < 1e-10
    ref = np.linalg.lstsq(G[1], rhs[1], rcond=None)[0]
    assert np.abs(x[1] - ref).max() < 1e-8 * np.abs(ref).max()


# ---------------------------------------------------------------------------------------------------
# validation


def test_bad_inputs_raise(planar):
    W = WaveletTransform(planar)
    n = planar.num_vertices()
    with pytest.raises(ValueError, match=r"\(%d, 3\)" % n):
        W.analyze(np.zeros((n - 1, 3)))
    X = np.zeros((2, n, 3))
    X[1, 7, 2] = np.nan
    with pytest.raises(ValueError, match="frame 1, vertex 7"):
        W.analyze(X)
    coarse, details = W.analyze(np.zeros((2, n, 3)))
    with pytest.raises(ValueError, match="list of 3"):
        W.synthesize(coarse, details[:2])
    with pytest.raises(ValueError, match=r"details\[1\]"):
        W.synthesize(coarse, [details[0], details[1][0], details[2]])
    with pytest.raises(ValueError, match=r"details\[2\]"):
        W.synthesize(coarse, [details[0], details[1], details[2][:, :-1]])
    bad = [d.copy() for d in details]
    bad[0][0, 0, 0] = np.inf
    with pytest.raises(ValueError, match="details\\[0\\].*frame 0, vertex 0"):
        W.synthesize(coarse, bad)
    with pytest.raises(ValueError, match="coarse"):
        W.synthesize(coarse[:, 1:], details)
    with pytest.raises(ValueError, match="lifting"):
        WaveletTransform(planar, lifting="haar")
    with pytest.raises(ValueError, match="disk"):
        WaveletTransform(planar, disk=-1)
    with pytest.raises(ValueError, match="extra_levels"):
        WaveletTransform(planar, extra_levels=1.5)
    with pytest.raises(ValueError, match="Hierarchy"):
        WaveletTransform(planar.faces(0))
    with pytest.raises(ValueError, match="level"):
        W.filters(3)
    with pytest.raises(ValueError, match="backend"):
        WaveletTransform(planar, backend="torch")
