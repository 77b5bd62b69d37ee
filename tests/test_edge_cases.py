"""Numerical edge cases: extreme valences, umbilic and flat base vertices, near-degenerate base triangles,
float32 on the reference path and float64 / non-finite input on the Warp path.

What is asserted everywhere: results are finite (never NaN), the exact invariants still hold
(perfect reconstruction to 1e-12 relative, zero displacement returns the target neutral bit for bit,
a source retargeted onto itself returns its frames to 1e-10 of the displacement), and where the
input cannot be handled the error is a ValueError that says why.
"""
from __future__ import annotations

import numpy as np
import pytest

from strategies import bipyramid_mesh, flower_mesh, icosahedron_mesh, make_mesh
from warpwave import Hierarchy, Retargeter, WaveletTransform, principal_frames, subdivide
from warpwave.butterfly import Rule, butterfly_stencils
from warpwave.mesh import MeshTopology

EPS32 = float(np.finfo(np.float32).eps)


def _check_all(h, s0, t0, frames=("principal", "edge"), details=("global", "local")):
    """The invariants on one mesh pair; returns the principal-mode retargeter."""
    rng = np.random.default_rng(0)
    w = WaveletTransform(h)
    x = s0 + rng.normal(scale=0.01, size=s0.shape)
    c, d = w.analyze(x)
    assert np.isfinite(c).all() and all(np.isfinite(k).all() for k in d)
    assert np.abs(w.synthesize(c, d) - x).max() <= 1e-12 * np.abs(x).max()
    assert w.solve_report()["truncated_blocks"] == 0
    out = None
    for fm in frames:
        for dm in details:
            rt = Retargeter(h, s0, t0, frames=fm, details=dm)
            assert np.isfinite(rt.source_frames0).all() and np.isfinite(rt.target_frames0).all()
            # frames are orthonormal and right-handed
            for fr in (rt.source_frames0, rt.target_frames0):
                assert np.abs(np.einsum("vab,vac->vbc", fr, fr) - np.eye(3)).max() < 1e-9
                assert np.allclose(np.linalg.det(fr), 1.0)
            assert np.array_equal(rt.retarget(s0), t0)
            y = rt.retarget(x)
            assert np.isfinite(y).all()
            self_rt = Retargeter(h, s0, s0, frames=fm, details=dm)
            assert np.abs(self_rt.retarget(x) - x).max() <= 1e-10 * np.abs(x - s0).max() + 1e-12 * np.abs(s0).max()
            if fm == "principal":
                out = rt
    return out


# -------------------------------------------------------------------------------------------------
# valence


@pytest.mark.parametrize("k", [3, 4, 5, 7, 12, 16, 20])
@pytest.mark.parametrize("family", ["flower", "fan", "bipyramid"])
def test_extreme_valence(family, k):
    rng = np.random.default_rng(k)
    v, f = bipyramid_mesh(rng, k) if family == "bipyramid" else flower_mesh(rng, k, open_fan=family == "fan")
    h = Hierarchy.from_base(f, 2)
    topo = h.topology(0)
    centre = 0
    assert topo.valence[centre] == k and not topo.vertex_boundary[centre]
    s = butterfly_stencils(h, 0)
    # edges at the centre: R4 (the centre's one-sided valence-k stencil) in the fan, whose ring is on the
    # border; R2 elsewhere (flower ring vertices have valence 5, bipyramid equators 4: never regular)
    at_centre = np.flatnonzero((h.parents(0) == centre).any(axis=1))
    want = Rule.NEAR_BOUNDARY if family == "fan" else Rule.EXTRAORDINARY
    assert set(s.rule[at_centre].tolist()) == {want}, s.rule[at_centre]
    if family == "fan":   # one-sided stencil: the centre carries 3/4
        for m in at_centre:
            row = slice(s.ptr[m], s.ptr[m + 1])
            assert s.weight[row][s.index[row] == centre] == pytest.approx(0.75, abs=1e-15)
    sums = np.add.reduceat(s.weight, s.ptr[:-1])
    assert np.abs(sums - 1).max() < 1e-14
    s0 = subdivide(h, v)
    assert np.isfinite(s0).all()
    _check_all(h, s0, 1.3 * s0 + [0.2, -0.1, 0.4])


# -------------------------------------------------------------------------------------------------
# umbilic (sphere) and flat (plane) base vertices


def test_sphere_every_base_vertex_umbilic():
    """On an exact sphere every point is an umbilic: principal directions are undefined, so every base
    vertex takes the edge-tangent fallback frame and the result stays finite and consistent."""
    v, f = icosahedron_mesh(np.random.default_rng(0), jitter=0.0)
    h = Hierarchy.from_base(f, 2)
    s0 = subdivide(h, v)
    s0 /= np.linalg.norm(s0, axis=1, keepdims=True)
    pf = principal_frames(v, f)
    assert np.isfinite(pf.normals).all()
    rt = _check_all(h, s0, 2.0 * s0)
    assert rt.fallback0.all(), f"{(~rt.fallback0).sum()} umbilic base vertices kept a principal frame"
    assert rt.scale == pytest.approx(2.0)


def test_plane_stays_planar_and_flat_vertices_fall_back():
    v, f = make_mesh("disk", 5, 24)
    v[:, 2] = 0.0
    h = Hierarchy.from_base(f, 3)
    s0 = subdivide(h, v)
    assert np.all(s0[:, 2] == 0.0), "an affine scheme keeps a plane exactly planar"
    rt = _check_all(h, s0, s0 * [1.5, 1.5, 1.0])
    assert rt.fallback0.all(), "flat base vertices have no principal directions; the edge frame is used"
    # an in-plane expression stays in the plane (normal component exactly zero in both frames)
    rng = np.random.default_rng(1)
    x = s0 + np.column_stack([rng.normal(scale=0.01, size=(len(s0), 2)), np.zeros(len(s0))])
    y = rt.retarget(x)
    assert np.abs(y[:, 2]).max() <= 1e-12


# -------------------------------------------------------------------------------------------------
# near-degenerate base triangles


def _disk_with_interior_vertex():
    v, f = make_mesh("disk", 3, 20)
    topo = MeshTopology.from_faces(f)
    iv = int(np.flatnonzero(~topo.vertex_boundary)[0])
    return v, f, iv, topo.one_ring(iv)


@pytest.mark.parametrize("height", [1e-3, 1e-8, 1e-14, 0.0])
def test_sliver_base_triangles_give_finite_results(height):
    """An interior base vertex moved onto (or ``height`` above) the segment between two of its
    neighbours: the triangles there are slivers or have zero area. Frames, coefficients and retargeted
    frames stay finite and the invariants hold."""
    v, f, iv, ring = _disk_with_interior_vertex()
    v = v.copy()
    v[iv] = 0.5 * (v[ring[0]] + v[ring[1]]) + [0.0, 0.0, height]
    h = Hierarchy.from_base(f, 2)
    s0 = subdivide(h, v)
    _check_all(h, s0, 1.2 * s0 + 0.1)


def test_coincident_base_vertices_give_finite_results():
    v, f, iv, ring = _disk_with_interior_vertex()
    v = v.copy()
    v[iv] = v[ring[0]]
    h = Hierarchy.from_base(f, 2)
    s0 = subdivide(h, v)
    _check_all(h, s0, 1.2 * s0 + 0.1)


def test_needle_base_triangles_give_finite_results():
    v, f, _, _ = _disk_with_interior_vertex()
    topo = MeshTopology.from_faces(f)
    v = v.copy()
    v[np.flatnonzero(topo.vertex_boundary)[0]] *= 1e6
    h = Hierarchy.from_base(f, 2)
    s0 = subdivide(h, v)
    _check_all(h, s0, 1.2 * s0 + 0.1)


def test_collapsed_base_mesh_is_a_clear_error():
    v, f, _, _ = _disk_with_interior_vertex()
    h = Hierarchy.from_base(f, 1)
    s0 = np.zeros((h.num_vertices(), 3))
    with pytest.raises(ValueError, match="area must be positive"):
        Retargeter(h, s0, s0 + 1.0)


def test_nonfinite_neutral_is_a_clear_error():
    v, f, _, _ = _disk_with_interior_vertex()
    h = Hierarchy.from_base(f, 1)
    s0 = subdivide(h, v)
    bad = s0.copy()
    bad[7, 1] = np.nan
    with pytest.raises(ValueError, match="vertex 7"):
        Retargeter(h, bad, s0)
    with pytest.raises(ValueError, match="vertex 7"):
        Retargeter(h, s0, bad)


# -------------------------------------------------------------------------------------------------
# dtypes


def _small():
    v, f = make_mesh("holes", 2, 30, n_holes=2)
    h = Hierarchy.from_base(f, 2)
    return h, subdivide(h, v)


def test_float32_inputs_are_upcast_on_the_reference_path():
    h, s0 = _small()
    x32 = (s0 + 0.01).astype(np.float32)
    x64 = x32.astype(np.float64)
    w = WaveletTransform(h)
    c32, d32 = w.analyze(x32)
    c64, d64 = w.analyze(x64)
    assert c32.dtype == np.float64 and all(d.dtype == np.float64 for d in d32)
    assert np.array_equal(c32, c64) and all(np.array_equal(a, b) for a, b in zip(d32, d64))
    assert w.synthesize(c32.astype(np.float32), [d.astype(np.float32) for d in d32]).dtype == np.float64
    sub = subdivide(h, x32[:h.num_vertices(0)])
    assert sub.dtype == np.float64 and np.array_equal(sub, subdivide(h, x64[:h.num_vertices(0)]))
    rt = Retargeter(h, s0.astype(np.float32), (1.1 * s0).astype(np.float32))
    y32 = rt.retarget(x32)
    assert y32.dtype == np.float64 and np.array_equal(y32, rt.retarget(x64))
    # integer positions are accepted as well
    assert Retargeter(h, s0, s0).retarget(np.round(s0 * 100).astype(np.int32)).dtype == np.float64


def _warp_retargeter(h, s0, t0, device):
    pytest.importorskip("warpwave.warp_backend")
    return Retargeter(h, s0, t0, backend="warp", device=device)


def test_float64_on_the_warp_path_is_rounded_to_float32(device):
    """Documented (warpwave/warp_backend.py): the Warp path computes in float32; float64 NumPy input is
    rounded to float32 on the way in and the result is float32, equal to passing the rounded input."""
    h, s0 = _small()
    rt = _warp_retargeter(h, s0, 1.1 * s0, device)
    x64 = s0 + np.random.default_rng(0).normal(scale=0.01, size=s0.shape)
    y = rt.retarget(x64)
    assert y.dtype == np.float32
    assert np.array_equal(y, rt.retarget(x64.astype(np.float32)))
    ref = Retargeter(h, s0, 1.1 * s0).retarget(x64)
    tol = 1e-5 * np.abs(ref - 1.1 * s0).max() + 8 * EPS32 * 2.1 * np.abs(s0).max()
    assert np.abs(y - ref).max() <= tol


@pytest.mark.parametrize("bad", [np.nan, np.inf, 1e39], ids=["nan", "inf", "beyond-float32"])
def test_nonfinite_input_on_the_warp_path_is_an_error(bad, device):
    """The reference path refuses NaN/inf naming frame and vertex; the float32 Warp path must too
    (and refuse float64 values beyond float32's range, which would round to inf) instead of returning
    frames full of NaN."""
    h, s0 = _small()
    rt = _warp_retargeter(h, s0, 1.1 * s0, device)
    x = np.stack([s0, s0, s0])
    x[2, 5, 1] = bad
    with pytest.raises(ValueError, match="frame 2, vertex 5"):
        rt.retarget(x)
    with pytest.raises(ValueError, match="vertex 5"):
        rt.retarget(x[2])
    ref = Retargeter(h, s0, 1.1 * s0)
    if np.isfinite(bad):   # float64 holds it: the reference path computes a finite result
        assert np.isfinite(ref.retarget(x)).all()
    else:
        with pytest.raises(ValueError, match="frame 2, vertex 5"):
            ref.retarget(x)
