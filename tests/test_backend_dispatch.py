"""The public API reaches the Warp kernels: WaveletTransform(backend="warp") and subdivide(backend="warp")
equal the SciPy reference to float32 rounding, on cpu and on every CUDA device present."""
import numpy as np
import pytest
import trimesh

from warpwave import Hierarchy, WaveletTransform, subdivide

from stage_errors import check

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


def test_the_device_list_names_every_warp_device():
    """conftest.warp_test_devices: cpu first, then every CUDA device Warp sees; with none, one skipped
    'cuda' entry (so CPU-only runs report the GPU checks as skipped, not as absent)."""
    import warp as wp
    from conftest import warp_test_devices

    devices = warp_test_devices()
    names = [d if isinstance(d, str) else d.values[0] for d in devices]
    assert names[0] == "cpu"
    count = wp.get_cuda_device_count()
    if count:
        assert names[1:] == [f"cuda:{i}" for i in range(count)] and all(isinstance(d, str) for d in devices)
    else:
        assert names[1:] == ["cuda"] and devices[1].marks[0].name == "skip"
