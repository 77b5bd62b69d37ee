"""The ``warpwave`` command: demo end to end, retarget against the library, render, bad input.

Remeshing the ICT face takes a few seconds, so one remesh per (mesh, levels) is shared by every test
here: ``shared_remesh`` wraps :func:`warpwave.remesh` in a cache for this module (the first
call runs the real remesher; the demo and ``warpwave retarget`` then reuse its result).
"""
import json
import os

import numpy as np
import pytest

pytest.importorskip("matplotlib")  # the `plot` extra (render, demo sheet); installed for the tests

import matplotlib.image as mpimg

import warpwave.remesher as remesh_module
from warpwave.cli import _bar, _NoBar, main
from warpwave.data import ict_face
from warpwave.io import open_animation, read_animation, write_animation, write_mesh
from warpwave.remesher import semi_regular_remesh
from warpwave.retarget import Retargeter

FRAMES = 12
LEVELS = 2   # the remesher's 2-level ICT mesh (about 5k vertices) keeps the tests quick


@pytest.fixture(scope="module")
def shared_remesh():
    """Cache of remesh(vertices, faces, levels, base_faces) results keyed by the exact input."""
    real = remesh_module.remesh
    cache = {}

    def cached(vertices, faces, levels=3, base_faces=None, **kw):
        v, f = np.asarray(vertices, np.float64), np.asarray(faces)
        key = (v.tobytes(), f.tobytes(), levels, base_faces, tuple(sorted(kw.items())))
        if key not in cache:
            cache[key] = real(v, f, levels=levels, base_faces=base_faces, **kw)
        return cache[key]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(remesh_module, "remesh", cached)
        yield cached


def run(capsys, *argv):
    """main(argv) -> (exit code, stdout, stderr)."""
    capsys.readouterr()
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_error_line(err: str, name) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("warpwave: error: ") and str(name) in lines[0], lines[0]
    assert "Traceback" not in err
    return lines[0]


def no_temp_files(folder) -> bool:
    return not [p for p in os.listdir(folder) if ".part" in p]


# --- demo --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def demo(shared_remesh, tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    rc = main(["demo", "--out", str(out), "--frames", str(FRAMES), "--levels", str(LEVELS), "--quiet"])
    return rc, out


def test_demo_writes_every_output(demo):
    rc, out = demo
    assert rc == 0
    try:
        import pxr  # noqa: F401
        usd = True
    except ImportError:
        usd = False
    names = ["source.pc2", "source_neutral.obj", "sheet.png", "report.json", "report.md", "scan.pc2",
             "scan_neutral.obj"]
    for t in ("exaggerated", "rotated"):
        names += [f"{t}.pc2", f"{t}_neutral.obj"]
        assert os.path.exists(out / f"{t}.usd") == usd
    for n in names:
        assert (out / n).stat().st_size > 0, n
    assert no_temp_files(out)
    for t in ("source", "exaggerated", "rotated"):
        frames = read_animation(out / f"{t}.pc2")
        assert frames.shape == (FRAMES, 9409, 3) and frames.dtype == np.float32
        assert np.isfinite(frames).all()
    scan = read_animation(out / "scan.pc2")   # the third target has another topology, its own vertices
    assert scan.shape == (FRAMES, 8838, 3) and np.isfinite(scan).all()
    img = mpimg.imread(out / "sheet.png")
    assert img.shape[:2] == (4 * 360, 4 * 320)  # rows: 4 key frames; columns: source | 2 targets | scan


def test_demo_report_has_stages_and_small_errors(demo):
    _, out = demo
    report = json.loads((out / "report.json").read_text())
    for stage in ("load", "remesh", "precompute", "retarget", "write", "sheet"):
        assert report["stages_seconds"][stage] >= 0
    assert report["frames"] == FRAMES and report["levels"] == LEVELS
    assert report["remesh_quality"]["loops_kept"] is True
    assert set(report["key_frames"]) == {"smile", "crying", "jaw open", "blink"}
    for t in report["targets"].values():
        for r in t["runs"].values():
            e = r["errors"]
            assert all(np.isfinite([e["rel_mean"], e["rel_max"], e["rel_frobenius"]]))
            assert r["frames_per_second"] > 0
    # Measured at 12 frames, 2 levels (2-core CPU): exaggerated edge/global mean 0.14, max 0.31 of the
    # reference displacement; 0.11 of the mean is the scale factor alone (s = 0.89, the reference adds
    # the delta unscaled). The bounds leave room for remesher changes, not for a wrong map.
    ex = report["targets"]["exaggerated"]
    e = ex["runs"][ex["written"]]["errors"]
    scale = ex["runs"][ex["written"]]["scale"]
    assert 0.8 < scale < 1.0
    assert e["rel_mean"] < abs(1 - scale) + 0.08 and e["rel_max"] < 0.4
    # The rotated target: local details follow the rotation, so they beat global details.
    runs = report["targets"]["rotated"]["runs"]
    assert runs["principal/local"]["errors"]["rel_mean"] < runs["principal/global"]["errors"]["rel_mean"]
    assert runs["edge/local"]["errors"]["rel_mean"] < 0.1
    assert "Errors against ICT" in (out / "report.md").read_text()


def test_demo_written_target_matches_its_neutral_plus_displacement(demo):
    """The exaggerated PC2 is the target neutral plus a displacement of the source's size."""
    _, out = demo
    from warpwave.io import read_mesh

    neutral, _ = read_mesh(out / "exaggerated_neutral.obj")
    src = read_animation(out / "source.pc2").astype(np.float64)
    tgt = read_animation(out / "exaggerated.pc2").astype(np.float64)
    src_n, _ = read_mesh(out / "source_neutral.obj")
    d_src = np.linalg.norm(src - src_n, axis=2).max(axis=1)
    d_tgt = np.linalg.norm(tgt - neutral, axis=2).max(axis=1)
    moving = d_src > 0.05
    assert moving.sum() >= FRAMES // 2
    assert np.all(np.abs(d_tgt[moving] / d_src[moving] - 1) < 0.4)


def test_demo_does_not_overwrite_without_force(demo, capsys):
    _, out = demo
    before = (out / "report.json").read_bytes()
    rc, _, err = run(capsys, "demo", "--out", out, "--frames", 4, "--levels", LEVELS)
    assert rc == 2
    line = assert_one_error_line(err, out)
    assert "--force" in line
    assert (out / "report.json").read_bytes() == before


@pytest.mark.parametrize("chunk", [0, -1])
def test_run_demo_refuses_a_chunk_size_below_one(chunk, tmp_path):
    from warpwave.demo import run_demo

    with pytest.raises(ValueError, match="chunk_frames"):
        run_demo(tmp_path / "out", num_frames=4, chunk_frames=chunk)
    assert not (tmp_path / "out").exists()      # refused before any work


# --- retarget ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def smile_case(tmp_path_factory):
    """ICT neutral (source), identity000 (target) and 5 smile frames (weights 0 .. 1) as files."""
    d = tmp_path_factory.mktemp("retarget")
    neutral, faces = ict_face()
    target, _ = ict_face("identity000")
    smile = ict_face("mouthSmile_L")[0] + ict_face("mouthSmile_R")[0] - 2 * neutral
    w = np.linspace(0.0, 1.0, 5)
    frames = neutral[None] + w[:, None, None] * smile[None]
    write_mesh(d / "neutral.obj", neutral, faces)
    write_mesh(d / "target.obj", target, faces)
    np.save(d / "smile.npy", frames)
    return d, neutral, faces, target, frames


def test_retarget_remeshed_matches_the_library(smile_case, shared_remesh, capsys):
    d, neutral, faces, target, frames = smile_case
    out = d / "out.pc2"
    rc, stdout, err = run(capsys, "retarget", "--source-neutral", d / "neutral.obj", "--source-anim",
                          d / "smile.npy", "--target-neutral", d / "target.obj", "--out", out,
                          "--levels", LEVELS, "--chunk", 2)
    assert rc == 0, err
    assert "remeshed" in stdout and "wrote" in stdout
    got = read_animation(out)
    assert got.shape == (5, 9409, 3)
    rm = shared_remesh(neutral, faces, levels=LEVELS)
    want = rm.retargeter(target).retarget(frames)
    # PC2 stores float32: coordinates up to ~20 cm round to within 2e-6 cm; the retargeting itself
    # is the same float64 computation chunked differently (sums reordered, ~1e-12).
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)
    # Weight 0 is the neutral: the target neutral comes back (to float32 rounding).
    np.testing.assert_allclose(got[0], target, rtol=0, atol=1e-5)
    assert np.abs(got[-1] - target).max() > 0.3  # and the smile moved it
    assert no_temp_files(d)


def test_retarget_semi_regular_input_skips_remeshing(smile_case, shared_remesh, tmp_path, capsys):
    _, neutral, faces, target, frames = smile_case
    rm = shared_remesh(neutral, faces, levels=LEVELS)
    h = rm.hierarchy
    s0, t0, x = rm.sample(neutral), rm.sample(target), rm.sample(frames)
    write_mesh(tmp_path / "s.obj", s0, h.faces())
    write_mesh(tmp_path / "t.ply", t0, h.faces())
    write_animation(tmp_path / "a.pc2", x.astype(np.float32))
    rc, stdout, err = run(capsys, "retarget", "--source-neutral", tmp_path / "s.obj", "--source-anim",
                          tmp_path / "a.pc2", "--target-neutral", tmp_path / "t.ply",
                          "--out", tmp_path / "o.npy", "--details", "local", "--scale", "1.5")
    assert rc == 0, err
    assert "semi-regular input" in stdout and "remeshed" not in stdout
    got = np.load(tmp_path / "o.npy")
    assert got.shape == (5, h.num_vertices(), 3)
    x = read_animation(tmp_path / "a.pc2").astype(np.float64)
    own = semi_regular_remesh(h, s0)          # identity maps: no residual, the contact band still applies
    want = own.retargeter(t0, details="local", scale=1.5).retarget(x)
    bare = Retargeter(h, s0, t0, details="local", scale=1.5).retarget(x)
    np.testing.assert_allclose(own.retargeter(t0, details="local", scale=1.5, contacts=False).retarget(x), bare,
                               rtol=0, atol=1e-9)
    # npy keeps the float64 result; the OBJ stores %.17g, so the inputs round-trip exactly.
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


def test_retarget_existing_output_needs_force(smile_case, shared_remesh, capsys):
    d = smile_case[0]
    out = d / "exists.pc2"
    out.write_bytes(b"keep me")
    args = ["retarget", "--source-neutral", d / "neutral.obj", "--source-anim", d / "smile.npy",
            "--target-neutral", d / "target.obj", "--out", out, "--levels", LEVELS]
    rc, _, err = run(capsys, *args)
    assert rc == 2
    assert "--force" in assert_one_error_line(err, out)
    assert out.read_bytes() == b"keep me"
    rc, _, err = run(capsys, *args, "--force", "--quiet")
    assert rc == 0, err
    assert open_animation(out).shape == (5, 9409, 3)


def _tiny_mesh_files(folder):
    """A 5-vertex fan (manifold) and its 2-frame animation."""
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], float)
    f = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]])
    write_mesh(folder / "tiny.obj", v, f)
    return v, f


@pytest.mark.parametrize("case", ["missing", "corrupt", "anim_count", "target_count", "nan", "non_manifold",
                                  "target_faces"])
def test_retarget_bad_input_is_one_line_and_exit_code_2(case, smile_case, shared_remesh, tmp_path, capsys):
    d, neutral, faces, target, frames = smile_case
    src, anim, tgt = d / "neutral.obj", d / "smile.npy", d / "target.obj"
    if case == "missing":
        anim = bad = tmp_path / "nothere.pc2"
    elif case == "corrupt":
        anim = bad = tmp_path / "corrupt.pc2"
        bad.write_bytes(b"POINTCACHE2\0" + b"\x01\x02\x03")  # header cut short
    elif case == "anim_count":
        anim = bad = tmp_path / "short.npy"
        np.save(bad, frames[:, :100])
    elif case == "target_count":
        tgt = bad = tmp_path / "tiny.obj"
        _tiny_mesh_files(tmp_path)
    elif case == "nan":
        anim = bad = tmp_path / "nan.npy"
        x = frames.copy()
        x[3, 17, 1] = np.nan
        np.save(bad, x)
    elif case == "non_manifold":
        # Three triangles on edge (0, 1): not a manifold.
        v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], float)
        f = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
        src = bad = tmp_path / "nonmanifold.obj"
        write_mesh(bad, v, f)
        anim = tmp_path / "nm.npy"
        np.save(anim, v[None].repeat(2, axis=0))
        tgt = src
    elif case == "target_faces":
        tgt = bad = tmp_path / "flipped.obj"
        write_mesh(bad, target, faces[:, ::-1])
    out = tmp_path / "out.pc2"
    rc, _, err = run(capsys, "retarget", "--source-neutral", src, "--source-anim", anim,
                     "--target-neutral", tgt, "--out", out, "--levels", LEVELS, "--chunk", 2)
    assert rc == 2
    line = assert_one_error_line(err, bad)
    if case == "nan":
        assert "frame 3" in line and "vertex 17" in line
    assert not out.exists() and no_temp_files(tmp_path)


def test_debug_shows_the_exception(tmp_path):
    with pytest.raises(ValueError, match="nothere.obj"):
        main(["retarget", "--source-neutral", str(tmp_path / "nothere.obj"), "--source-anim", "a.pc2",
              "--target-neutral", "t.obj", "--out", str(tmp_path / "o.pc2"), "--debug"])


def test_interrupted_retarget_leaves_no_output(smile_case, shared_remesh, tmp_path, capsys, monkeypatch):
    """Ctrl-C (or any failure) in the middle of the stream: nothing appears under the output name."""
    d = smile_case[0]
    calls = {"n": 0}
    real = Retargeter.retarget

    def flaky(self, frames):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(self, frames)

    monkeypatch.setattr(Retargeter, "retarget", flaky)
    out = tmp_path / "out.pc2"
    rc, _, err = run(capsys, "retarget", "--source-neutral", d / "neutral.obj", "--source-anim", d / "smile.npy",
                     "--target-neutral", d / "target.obj", "--out", out, "--levels", LEVELS, "--chunk", 2)
    assert rc == 130 and calls["n"] == 2
    assert "interrupted" in err
    assert not out.exists() and os.listdir(tmp_path) == []


def test_help_documents_every_retarget_option(capsys):
    with pytest.raises(SystemExit) as e:
        main(["retarget", "--help"])
    assert e.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for opt in ("--source-neutral", "--source-anim", "--target-neutral", "--out", "--levels", "--base-faces",
                "--scale", "--frames", "--details", "--device", "--backend", "--chunk", "--force", "--debug"):
        assert opt in text
    assert "not resumable" in text and "no partial file" in text


def test_progress_bar_degrades_without_tqdm(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "tqdm", None)  # makes `from tqdm import tqdm` raise ImportError
    bar = _bar(10, "x", True)
    assert isinstance(bar, _NoBar)
    bar.update(3)
    bar.close()


# --- render ------------------------------------------------------------------------------------------
def test_render_writes_a_png_of_the_requested_size(smile_case, tmp_path, capsys):
    d = smile_case[0]
    out = tmp_path / "sheet.png"
    rc, stdout, err = run(capsys, "render", d / "smile.npy", "--mesh", d / "neutral.obj", "--frames", "0,2,4",
                          "--out", out, "--cols", 2, "--size", "120x140")
    assert rc == 0, err
    assert "240x280" in stdout
    img = mpimg.imread(out)
    assert img.shape[:2] == (280, 240) and out.stat().st_size > 1000
    assert (img[:140, :120, :3].min(axis=2) < 0.9).mean() > 0.2   # the face is drawn
    assert not np.array_equal(img[:140, :120], img[:140, 120:])    # frame 0 (neutral) != frame 2 (smile)
    # A single mesh needs no --mesh; an existing PNG is kept without --force.
    rc, _, err = run(capsys, "render", d / "target.obj", "--out", out, "--size", "64x64")
    assert rc == 2 and "--force" in assert_one_error_line(err, out)
    rc, _, err = run(capsys, "render", d / "target.obj", "--out", out, "--size", "64x64", "--force")
    assert rc == 0 and mpimg.imread(out).shape[:2] == (64, 64)


def test_render_sequence_to_one_png_per_frame(smile_case, tmp_path, capsys):
    """An OBJ sequence with faces needs no --mesh; a '#' pattern writes one image per frame."""
    _, neutral, faces, _, frames = smile_case
    (tmp_path / "seq").mkdir()
    write_animation(tmp_path / "seq" / "f_###.obj", frames[:3], faces=faces)
    rc, stdout, err = run(capsys, "render", tmp_path / "seq", "--frames", "0,2", "--out", tmp_path / "img_##.png",
                          "--size", "80x96")
    assert rc == 0, err
    for i in (0, 2):
        assert mpimg.imread(tmp_path / f"img_{i:02d}.png").shape[:2] == (96, 80)
    assert not (tmp_path / "img_01.png").exists()
    assert not np.array_equal(mpimg.imread(tmp_path / "img_00.png"), mpimg.imread(tmp_path / "img_02.png"))


@pytest.mark.parametrize("case", ["no_mesh", "count", "frame"])
def test_render_bad_input(case, smile_case, tmp_path, capsys):
    d = smile_case[0]
    args = ["render", d / "smile.npy", "--out", tmp_path / "x.png"]
    if case == "no_mesh":
        bad = d / "smile.npy"
    elif case == "count":
        _tiny_mesh_files(tmp_path)
        args += ["--mesh", tmp_path / "tiny.obj"]
        bad = d / "smile.npy"
    else:
        args += ["--mesh", d / "neutral.obj", "--frames", "1,9"]
        bad = d / "smile.npy"
    rc, _, err = run(capsys, *args)
    assert rc == 2
    line = assert_one_error_line(err, bad)
    if case == "frame":
        assert "frame 9" in line
    assert not (tmp_path / "x.png").exists()


# --- small synthetic semi-regular face: Warp backend, killed runs ----------------------------------------
def _semi_regular_files(folder, num_frames: int, n: int = 5, levels: int = 2):
    """A bumpy (n x n) grid refined ``levels`` times (warpwave order), a larger target, and frames."""
    from warpwave import Hierarchy, subdivide

    ii, jj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    idx = ii * n + jj
    f = [[idx[i, j], idx[i + 1, j], idx[i + 1, j + 1]] for i in range(n - 1) for j in range(n - 1)]
    f += [[idx[i, j], idx[i + 1, j + 1], idx[i, j + 1]] for i in range(n - 1) for j in range(n - 1)]
    h = Hierarchy.from_base(np.array(f), levels)
    u, w = ii.ravel() / (n - 1), jj.ravel() / (n - 1)
    s0 = subdivide(h, np.c_[u, w, 0.2 * np.sin(3 * u) * np.cos(2 * w)])
    t0 = 1.3 * s0 + np.c_[0 * s0[:, 0], 0 * s0[:, 0], 0.1 * s0[:, 0] ** 2]
    t = np.linspace(0, 1, num_frames)[:, None, None]
    frames = s0[None] + 0.05 * np.sin(6 * t) * np.exp(-((s0[None, :, :1] - 0.5) ** 2) * 8)
    write_mesh(folder / "s.obj", s0, h.faces())
    write_mesh(folder / "t.obj", t0, h.faces())
    np.save(folder / "a.npy", frames.astype(np.float32))
    return h, s0, t0, frames


def test_retarget_warp_backend_on_cpu_matches_scipy(tmp_path, capsys):
    h, s0, t0, _ = _semi_regular_files(tmp_path, 6)
    common = ["retarget", "--source-neutral", tmp_path / "s.obj", "--source-anim", tmp_path / "a.npy",
              "--target-neutral", tmp_path / "t.obj", "--details", "local", "--quiet"]
    assert run(capsys, *common, "--out", tmp_path / "ref.npy")[0] == 0
    rc, _, err = run(capsys, *common, "--out", tmp_path / "warp.npy", "--backend", "warp", "--device", "cpu")
    assert rc == 0, err
    ref, got = np.load(tmp_path / "ref.npy"), np.load(tmp_path / "warp.npy")
    assert got.shape == ref.shape == (6, h.num_vertices(), 3)
    # Warp computes in float32 (eps 6e-8) on coordinates up to ~1.4 through 2 levels of lifting: a few
    # ulps, far below 1e-5; a wrong map or a float32 cancellation on positions would be >= 1e-4.
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-5)


def test_retarget_to_a_frame_pattern_in_a_new_folder(tmp_path, capsys):
    """--out seq/f_####.ply creates the missing folder seq (one level, like the library's writer);
    a pattern two missing folders deep is refused before any work, naming the path."""
    h, s0, t0, frames = _semi_regular_files(tmp_path, 3)
    common = ["retarget", "--source-neutral", tmp_path / "s.obj", "--source-anim", tmp_path / "a.npy",
              "--target-neutral", tmp_path / "t.obj", "--quiet"]
    rc, _, err = run(capsys, *common, "--out", tmp_path / "seq" / "f_####.ply")
    assert rc == 0, err
    assert sorted(p.name for p in (tmp_path / "seq").iterdir()) == ["f_0000.ply", "f_0001.ply", "f_0002.ply"]
    assert run(capsys, *common, "--out", tmp_path / "ref.npy")[0] == 0
    np.testing.assert_array_equal(read_animation(tmp_path / "seq"), np.load(tmp_path / "ref.npy"))  # float64 PLY
    deep = tmp_path / "no" / "such" / "f_####.ply"
    rc, _, err = run(capsys, *common, "--out", deep)
    assert rc == 2 and "does not exist" in assert_one_error_line(err, deep)
    assert not (tmp_path / "no").exists()


def test_retarget_to_glb(tmp_path, capsys, monkeypatch):
    """.glb output reads back as the retargeted frames (float32 displacements from frame 0); a source
    longer than the format's frame limit is refused before the slow stages, leaving no file."""
    import warpwave.io.gltf as gltf
    h, s0, t0, frames = _semi_regular_files(tmp_path, 4)
    common = ["retarget", "--source-neutral", tmp_path / "s.obj", "--source-anim", tmp_path / "a.npy",
              "--target-neutral", tmp_path / "t.obj", "--quiet"]
    assert run(capsys, *common, "--out", tmp_path / "ref.npy")[0] == 0
    rc, _, err = run(capsys, *common, "--out", tmp_path / "o.glb")
    assert rc == 0, err
    got, ref = read_animation(tmp_path / "o.glb"), np.load(tmp_path / "ref.npy").astype(np.float32)
    assert got.shape == ref.shape and np.array_equal(got[0], ref[0])
    # frames 1.. are frame 0 + a float32 delta: within one ulp of the larger magnitude
    np.testing.assert_array_less(np.abs(got - ref), np.spacing(np.maximum(np.abs(ref), np.abs(ref[:1]))) * 1.01)
    monkeypatch.setattr(gltf, "MAX_FRAMES", 3)
    import warpwave.cli as cli_module
    monkeypatch.setattr(cli_module, "_build_pipeline", lambda *a, **k: pytest.fail("precomputed before refusing"))
    rc, _, err = run(capsys, *common, "--out", tmp_path / "long.glb")
    assert rc == 2 and "at most 3 frames" in assert_one_error_line(err, tmp_path / "long.glb")
    assert not (tmp_path / "long.glb").exists()


def test_retarget_scipy_backend_refuses_cuda(tmp_path, capsys):
    rc, _, err = run(capsys, "retarget", "--source-neutral", "s.obj", "--source-anim", "a.npy", "--target-neutral",
                     "t.obj", "--out", tmp_path / "o.npy", "--backend", "scipy", "--device", "cuda")
    assert rc == 2 and "CPU only" in assert_one_error_line(err, "--backend scipy")


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_killed_retarget_leaves_no_file_under_the_output_name(sig, tmp_path):
    """A real process killed mid-stream (issue 9): SIGTERM cleans up; SIGKILL may leave only the
    hidden temporary file, never the output name."""
    import signal
    import subprocess
    import sys
    import time

    _semi_regular_files(tmp_path, 3000)
    out = tmp_path / "out.pc2"
    cmd = [sys.executable, "-m", "warpwave.cli", "retarget", "--source-neutral", str(tmp_path / "s.obj"),
           "--source-anim", str(tmp_path / "a.npy"), "--target-neutral", str(tmp_path / "t.obj"),
           "--out", str(out), "--chunk", "1", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while not [p for p in os.listdir(tmp_path) if ".part" in p]:   # the writer has started
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.01)
        time.sleep(0.2)  # let a few chunks land in the temporary file
        proc.send_signal(getattr(signal, sig))
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert not out.exists()
    if sig == "SIGTERM":
        assert proc.returncode == 130 and b"interrupted" in err
        assert no_temp_files(tmp_path)
    else:
        assert proc.returncode == -signal.SIGKILL
