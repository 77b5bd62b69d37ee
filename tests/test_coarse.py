"""The coarse form of the retarget (warpwave.kernels.coarse, ``kernel="coarse"``): with global details
``T = T0 + E + B (M - I) R E``.

The operators R and B against the float64 lifting oracle of tests/test_warp_backend.py (exact to
float64 rounding: 1e-12 of the values), the pipeline against the float64 retarget oracle with that
file's float32 bound (``1e-5 * max|displacement| + 4 * eps32 * (max|S0| + max|T0|)``), on every
device; the tiled kernels (the CUDA form) also on Warp's cpu device with real lanes and barriers, in a
subprocess, on tables whose base needs two blocks of the projection's rows."""
import numpy as np
import pytest

from warpwave import Hierarchy
from warpwave.kernels import coarse as CK
from warpwave.warp_backend import WarpRetargetPipeline
from warpwave.warp_bridge.coarse import (MAX_BASE_VERTICES, auto_takes_coarse, coarse_auto, coarse_operators,
                                         slice_unions)

from cpu_lanes import run_with_lanes
from test_warp_backend import (EPS32, _oracle_case, _pipeline_case, assert_close, grid_faces,  # noqa: F401
                               oracle_analyze, oracle_retarget, oracle_synthesize, random_tables, sizes_of, tables,
                               tol)

FRAMES = CK.PROJECT_FRAMES + CK.CORRECT_FRAMES // 2 + 3     # a full and a partial block of each kernel


def test_operators_are_the_transform_at_the_base(tables):  # noqa: F811 (tables: the imported fixture)
    N, A, s = tables
    R, B = coarse_operators(N, A, s)
    assert R.shape == (s[0], s[-1]) and B.shape == (s[-1], s[0])
    E = np.random.default_rng(3).normal(size=(4, s[-1], 3))
    analyzed = oracle_analyze(E, N, A)
    assert np.abs(np.einsum("kv,fvd->fkd", R, E) - analyzed[:, :s[0]]).max() <= 1e-12 * np.abs(analyzed).max()
    C = np.zeros_like(E)
    C[:, :s[0]] = E[:, :s[0]]                          # base coefficients, zero details
    ref = oracle_synthesize(C, N, A)
    assert np.abs(np.einsum("vk,fkd->fvd", B.toarray(), E[:, :s[0]]) - ref).max() <= 1e-12 * np.abs(ref).max()
    # zero details: the update stages add nothing, so B is the predictions alone (rows of the base are I)
    assert np.array_equal(B[:s[0]].toarray(), np.eye(s[0]))
    # the tiled correction's table: each slice of 32 rows dense over its columns' union, B exactly again
    off, u, uw = slice_unions(B, 32)
    dense = np.zeros((-(-s[-1] // 32) * 32, s[0]), np.float32)
    for sl in range(len(off) - 1):
        e = np.arange(off[sl], off[sl + 1])
        assert len(e) % 4 == 0                                  # padded to fours with zero weights
        real = e[np.r_[True, np.diff(u[e]) > 0]]                 # ascending, the pads repeat the last
        assert np.all(np.diff(u[real]) > 0) and not uw.reshape(-1, 32)[np.setdiff1d(e, real)].any()
        dense[32 * sl:32 * sl + 32][:, u[real]] = uw.reshape(-1, 32)[real].T
    assert np.array_equal(dense[:s[-1]], B.toarray().astype(np.float32)) and not dense[s[-1]:].any()


def test_coarse_form_equals_oracle(tables, device):  # noqa: F811
    N, A, s = tables
    S, S0, T0, maps, k, ref, bound = _oracle_case(N, A, s, 31, False, FRAMES)
    p = WarpRetargetPipeline(N, A, maps, S0, T0, device=device, details_identity_from=k, kernel="coarse")
    assert p.coarse is not None and p.fused is None
    out = p.retarget(S)
    assert out.shape == S.shape and out.dtype == np.float32
    assert_close(out, ref, bound, "retarget coarse")
    assert np.array_equal(p.retarget(S[7]), out[7])                 # a frame alone: the batch's bits
    multi = WarpRetargetPipeline(N, A, maps, S0, T0, device=device, details_identity_from=k, kernel="multi")
    assert np.abs(out - multi.retarget(S)).max() <= bound          # to float32 rounding, not bit for bit
    import warp as wp
    x = wp.array(S.astype(np.float32), dtype=wp.vec3, device=device)
    p._enqueue(x, x, None)                                           # in place: src and dst one array
    assert np.array_equal(x.numpy(), out)
    assert_close(p.retarget(S0), T0, 4 * EPS32 * (np.abs(S0).max() + np.abs(T0).max()), "zero displacement")


def test_coarse_form_needs_global_details(tables):  # noqa: F811
    N, A, s = tables
    S, S0, T0, maps, k = _pipeline_case(N, A, s, np.random.default_rng(5), True, frames=2)
    with pytest.raises(ValueError, match="kernel='coarse' needs global details"):
        WarpRetargetPipeline(N, A, maps, S0, T0, device="cpu", details_identity_from=k, kernel="coarse")


_LANES_SCRIPT = r"""
from warpwave.warp_bridge.coarse import CoarseForm, coarse_tables
dev = wp.get_device("cpu")
tb = coarse_tables(N, A, sizes, d["maps"][:sizes[0]], vec(d["S0"]), vec(d["T0"]), dev)
out = {}
for name in ("tiled", "plain", "tiled 3 splits, 2 parts", "tiled chunk 16", "tiled chunk 8"):
    form = CoarseForm(tb, sizes[0], dev, tiled=name != "plain", chunk=int(name.split()[-1]) if "chunk" in name else 32)
    if name.endswith("parts"):        # a large mesh's shape: the fine vertices in three splits, two parts
        form.launch_shape = lambda frames, vn: (3, 2)
    src = vec(d["S"])
    dst = wp.zeros_like(src)
    form.enqueue(src, dst)
    out[name] = dst.numpy()
    if name == "tiled":               # frame 3 alone: the same sums in the same order as in the batch
        one = vec(d["S"][3:4])
        form.enqueue(one, one)
        out["tiled frame 3 alone"] = one.numpy()
np.savez(sys.argv[2], **out)
"""


@pytest.mark.parametrize("case", ["tables", "base-169"])
def test_tiled_kernels_with_real_lanes_on_cpu(case, tables, tmp_path):  # noqa: F811
    """The CUDA form of both kernels (shared chunks, double buffering, barriers, partial frame blocks, and
    for a base of 169 vertices two blocks of the projection's rows and the 256-row correction) on
    Warp's cpu device with ``enable_cpu_blocks``, in a subprocess so that the setting does not change
    this process's kernels (tests/cpu_lanes.py)."""
    if case == "tables":
        N, A, s = tables
    else:
        h = Hierarchy.from_base(grid_faces(12), 1)
        N, A = random_tables(h, np.random.default_rng(41))
        s = sizes_of(N)
        assert s[0] > CK.PROJECT_ROWS
    S, S0, T0, maps, k = _pipeline_case(N, A, s, np.random.default_rng(37), False, frames=FRAMES)
    got = run_with_lanes(_LANES_SCRIPT, tmp_path, N, A, s, maps=maps, S0=S0, T0=T0, S=S)
    ref = oracle_retarget(S.astype(np.float32).astype(np.float64), N, A, maps, S0, T0)
    bound = tol(S - S0, S0, T0)
    assert np.array_equal(got["tiled frame 3 alone"][0], got["tiled"][3])
    for name in got.files:
        if name.endswith("alone"):
            continue
        assert_close(got[name], ref, bound, f"retarget coarse {name.split()[0]}, cpu lanes")
        assert np.abs(got[name] - got["plain"]).max() <= bound
    assert len(got.files) == 6


def test_auto_choice(monkeypatch):
    """kernel="auto" takes the coarse form on CUDA with global details where no fused tile fits (the
    measured case), everywhere with "on", nowhere with "off"; never on cpu, with local details or a base
    too large for a correction block."""
    assert coarse_auto() == "unfit"
    assert auto_takes_coarse(True, False, 97, fused_fits=False)
    assert not auto_takes_coarse(True, False, 97, fused_fits=True)
    assert auto_takes_coarse(True, False, 97, True, "on") and not auto_takes_coarse(True, False, 97, False, "off")
    assert not auto_takes_coarse(False, False, 97, False, "on")
    assert not auto_takes_coarse(True, True, 97, False, "on")
    assert not auto_takes_coarse(True, False, MAX_BASE_VERTICES + 1, False, "on")
    monkeypatch.setenv("WARPWAVE_COARSE_AUTO", "on")
    assert coarse_auto() == "on" and auto_takes_coarse(True, False, 97, True)
    monkeypatch.setenv("WARPWAVE_COARSE_AUTO", "always")
    with pytest.raises(ValueError, match="WARPWAVE_COARSE_AUTO must be one of"):
        coarse_auto()
