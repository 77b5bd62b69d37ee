"""The public API reaches the Warp kernels: WaveletTransform(backend="warp") and subdivide(backend="warp")
equal the SciPy reference to float32 rounding, on cpu and on every CUDA device present."""
import numpy as np
import pytest
import trimesh
import warp as wp

from warpwave import Hierarchy, WaveletTransform, subdivide

from stage_errors import check

_CUDA = wp.get_cuda_device_count()
DEVICES = ["cpu"] + [f"cuda:{i}" for i in range(_CUDA)] + (
    [] if _CUDA else [pytest.param("cuda", marks=pytest.mark.skip(reason="no CUDA device"))])


@pytest.fixture(scope="module")
def lumpy():
    ico = trimesh.creation.icosahedron()
    h = Hierarchy.from_base(ico.faces, 3)
    x = subdivide(h, ico.vertices)
    x *= 1 + 0.2 * np.sin(4 * x[:, :1])
    rng = np.random.default_rng(3)
    return h, ico.vertices, x + 0.01 * rng.standard_normal((5,) + x.shape)


# float32 tolerance: values are O(1); each output is a few short sums over stencils of O(1) weights,
# so rounding stays within a few hundred float32 ulps (6e-8 each) of the magnitude.
TOL = 1e-5


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("lifting", ["lounsbery", "lazy"])
def test_wavelet_transform_warp_equals_scipy(lumpy, device, lifting):
    h, _, frames = lumpy
    ref = WaveletTransform(h, lifting=lifting)
    fast = WaveletTransform(h, lifting=lifting, backend="warp", device=device)
    for x in (frames, frames[0]):
        c_ref, d_ref = ref.analyze(x)
        c, d = fast.analyze(x)
        assert c.dtype == np.float32 and c.shape == c_ref.shape
        check(c, c_ref, TOL, f"WaveletTransform.analyze {lifting}", device)
        for a, b in zip(d, d_ref):
            assert a.shape == b.shape
            check(a, b, TOL, f"WaveletTransform.analyze {lifting}", device)
        check(fast.synthesize(c_ref, d_ref), x, TOL, f"WaveletTransform.synthesize {lifting}", device)


@pytest.mark.parametrize("device", DEVICES)
def test_subdivide_warp_equals_scipy(lumpy, device):
    h, base, _ = lumpy
    batch = np.stack([base, 2 * base + 1, base[:, ::-1]])
    for level in (1, 3):
        got, ref = subdivide(h, batch, level, backend="warp", device=device), subdivide(h, batch, level)
        assert got.shape == ref.shape
        check(got, ref, TOL, "subdivide (public API)", device)


def test_scipy_backend_refuses_a_device(lumpy):
    h = lumpy[0]
    with pytest.raises(ValueError, match="device must be None"):
        WaveletTransform(h, device="cuda")
    with pytest.raises(ValueError, match="device must be None"):
        subdivide(h, lumpy[1], device="cpu")
