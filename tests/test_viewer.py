"""The live viewer (warpwave/viewer.py): the frame engine without a browser, the command line, and the
page itself driven in a real headless chromium (Debian's package, installed by .ci/run) through
playwright, WebGL rendered by SwiftShader.

The browser test checks on screenshots that the faces are drawn, that the frame advances while playing
(the mouth region, shot once paused past frame 120 of a jaw-open ramp, differs from frame 10's), that switching details mode re-plans and changes
the rotated target but not the source, that the error overlay colours the targets, that the page shows
the fps and the retarget time, and that the page fetched nothing from outside this machine.
"""
from __future__ import annotations

import io
import os
import re
import shutil
import socket
import time

import numpy as np
import pytest

viser = pytest.importorskip("viser", reason="the 'view' extra (viser) is not installed")

from warpwave.demo import make_targets  # noqa: E402
from warpwave.viewer import LivePlayer, PlanOptions, ViewTarget, error_colors, view  # noqa: E402

RAMP_FRAMES = 240       # a 10 s jaw-open ramp at 24 fps (20 s at the test's speed 0.5): the mouth keeps
                        # opening between two screenshots, however long a software-rendered one takes
VIEWPORT = (1000, 380)
BROWSER_ARGS = ["--enable-unsafe-swiftshader", "--use-gl=angle", "--use-angle=swiftshader"]


@pytest.fixture(scope="module")
def jaw_ramp(ict):
    """(RAMP_FRAMES, 9409, 3): the jaw opens linearly from 0 to 1."""
    w = np.linspace(0.0, 1.0, RAMP_FRAMES)
    return ict["neutral"][None] + w[:, None, None] * (ict["jawOpen"] - ict["neutral"])[None]


@pytest.fixture(scope="module")
def demo_targets(ict):
    return make_targets(ict["neutral"])


@pytest.fixture(scope="module")
def rolled(ict):
    """identity001 at 0.9 size, rolled 90 degrees about the view axis (+z): global details keep world
    axes, local ones turn with the face (at 0.9 jaw open they differ by up to 0.4 cm at 76 vertices of
    the lips and chin, measured with the scipy backend)."""
    a = np.radians(90.0)
    r = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    return 0.9 * ict["identity001"] @ r.T


# --- the frame engine, no browser -------------------------------------------------------------------
@pytest.fixture(scope="module")
def scipy_player(ict_remesh3, jaw_ramp, demo_targets):
    rot = demo_targets[1]
    return LivePlayer(ict_remesh3, jaw_ramp, [ViewTarget("rotated", rot.neutral)], PlanOptions(details="local"),
                      backend="scipy")


def test_in_between_frames_are_exact_retargets(scipy_player):
    """Retargeting is affine in the frame, so the retarget of the interpolated source equals the
    interpolation of the two retargeted neighbours (float64: 1e-9 of the displacement)."""
    a, b, mid = (scipy_player.evaluate(t) for t in (40.0, 41.0, 40.25))
    assert np.allclose(mid.source, 0.75 * a.source + 0.25 * b.source, atol=1e-12)
    expected = 0.75 * a.targets[0] + 0.25 * b.targets[0]
    scale = np.abs(b.targets[0] - scipy_player.targets[0].neutral).max()
    assert scale > 0.1                       # the jaw moves (cm)
    assert np.abs(mid.targets[0] - expected).max() < 1e-9 * max(scale, 1.0)
    # time wraps: frame F is frame 0
    assert np.array_equal(scipy_player.evaluate(RAMP_FRAMES).source, scipy_player.evaluate(0).source)


def test_error_modes(scipy_player, jaw_ramp):
    p = scipy_player
    p.error_mode = "off"
    assert p.evaluate(50).errors == [None]
    p.error_mode = "delta transfer"
    r = p.evaluate(50)
    ref = p.targets[0].neutral + (jaw_ramp[50] - p.source_neutral)
    assert np.allclose(r.errors[0], np.linalg.norm(r.targets[0] - ref, axis=1), atol=1e-12)
    assert r.errors[0].max() > 0.05           # a rotated, rescaled face is not a delta copy
    p.error_mode = "reference"                # no reference given: no error shown
    assert p.evaluate(50).errors == [None]
    p.error_mode = "off"


def test_replan_swaps_when_ready_and_keeps_serving(ict_remesh3, jaw_ramp, demo_targets):
    rot = demo_targets[1]
    p = LivePlayer(ict_remesh3, jaw_ramp, [ViewTarget("rotated", rot.neutral)], PlanOptions(details="global"),
                   backend="scipy")
    before = p.evaluate(80).targets[0]
    done = []
    p.replan(PlanOptions(details="local"), on_done=done.append)
    during = p.evaluate(80).targets[0]        # the old plan or the new one, never a failure
    assert during.shape == before.shape
    assert p.wait_for_plan(60)
    assert done == [PlanOptions(details="local")] and p.options.details == "local"
    after = p.evaluate(80).targets[0]
    # global details keep world axes on a face turned by 25 degrees: local ones turn with it (cm)
    assert np.abs(after - before).max() > 0.05


def test_onto_itself_equals_delta_transfer(ict_remesh3, jaw_ramp, ict):
    """The public pipeline retargets a face onto itself exactly (residual level): the error overlay
    against delta transfer reads zero (float64: 1e-9 cm), and the Warp float32 path agrees with the
    SciPy one within float32 rounding of ~20 cm coordinates (2e-4 cm)."""
    me = [ViewTarget("itself", ict["neutral"])]
    ref = LivePlayer(ict_remesh3, jaw_ramp, me, backend="scipy")
    ref.error_mode = "delta transfer"
    r = ref.evaluate(RAMP_FRAMES - 1.5)
    assert r.errors[0].max() < 1e-9
    fast = LivePlayer(ict_remesh3, jaw_ramp, me, backend="warp", device="cpu")
    assert np.abs(fast.evaluate(RAMP_FRAMES - 1.5).targets[0] - r.targets[0]).max() < 2e-4


@pytest.mark.parametrize("kwargs, match", [
    (dict(scale=-1.0), "scale"), (dict(scale="volume"), "scale"), (dict(details="world"), "details"),
    (dict(frames="sideways"), "frames"),
])
def test_plan_options_are_checked(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PlanOptions(**kwargs)


def test_bad_inputs_fail_before_remeshing(ict):
    v, f = ict["neutral"], ict["faces"]
    with pytest.raises(ValueError, match="target 0"):
        view(v, f, v[None], [v[:100]], remesh=object())
    with pytest.raises(ValueError, match="targets but"):
        view(v, f, v[None], [v], target_names=["a", "b"])
    with pytest.raises(ValueError, match="frame_rate"):
        view(v, f, v[None], [v], frame_rate=0.0, remesh=object())
    with pytest.raises(ValueError, match="source_frames"):
        view(v, f, v[None, :100], [v], remesh=object())


def test_error_colors_scale():
    c = error_colors(np.array([0.0, 0.5, 1.0, 7.0]), 1.0)
    assert c.dtype == np.uint8 and c.shape == (4, 3)
    assert tuple(c[0]) == (190, 210, 235) and tuple(c[2]) == (215, 30, 30) and tuple(c[3]) == tuple(c[2])
    assert tuple(c[1]) == (250, 215, 60)


# --- the command line ---------------------------------------------------------------------------------
def test_cli_needs_demo_or_inputs(capsys):
    from warpwave.cli import main

    assert main(["view"]) == 2
    assert "--source-neutral" in capsys.readouterr().err


def test_cli_warns_when_shared(monkeypatch, capsys):
    """--host other than loopback prints the no-authentication warning (view itself stubbed out: the
    browser test below runs the real one)."""
    import warpwave.viewer as viewer_module
    from warpwave.cli import main

    seen = {}

    class FakeViewer:
        url, port = "http://0.0.0.0:9", 9

        def wait(self):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

    def fake_view(**kwargs):
        seen.update(kwargs)
        return FakeViewer()

    monkeypatch.setattr(viewer_module, "view", fake_view)
    assert main(["view", "--demo", "--host", "0.0.0.0", "--backend", "scipy", "--details", "local"]) == 0
    out = capsys.readouterr()
    assert "no authentication" in out.err and "http://0.0.0.0:9" in out.out
    assert seen["host"] == "0.0.0.0" and seen["details"] == "local" and len(seen["targets"]) == 2
    assert main(["view", "--demo", "--backend", "scipy"]) == 0
    assert "no authentication" not in capsys.readouterr().err


def test_cli_reads_files_and_checks_them(tmp_path, ict, monkeypatch, capsys):
    """Files in: the animation is passed as a reader (frames read as they play), names come from the
    target files, the frame rate is --frame-rate, else the file's, else 24 (the PC2 reader reports
    none); mismatched references fail before any remeshing."""
    import warpwave.viewer as viewer_module
    from warpwave.cli import main
    from warpwave.io import write_animation, write_mesh

    v, f = ict["neutral"], ict["faces"]
    write_mesh(tmp_path / "S.obj", v, f)
    write_mesh(tmp_path / "wide.obj", v * [1.2, 1.0, 1.0], f)
    write_animation(tmp_path / "A.pc2", np.stack([v, ict["jawOpen"], v]).astype(np.float32))
    write_animation(tmp_path / "R.pc2", np.stack([v, v]).astype(np.float32))
    seen = {}

    class FakeViewer:
        url, port = "http://127.0.0.1:9", 9

        def wait(self):
            seen["frame1"] = np.asarray(seen["source_frames"][1])

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

    monkeypatch.setattr(viewer_module, "view", lambda **kw: seen.update(kw) or FakeViewer())
    files = ["view", "--source-neutral", str(tmp_path / "S.obj"), "--source-anim", str(tmp_path / "A.pc2"),
             "--target-neutral", str(tmp_path / "wide.obj"), "--backend", "scipy"]
    assert main(files) == 0
    assert seen["target_names"] == ["wide"] and seen["frame_rate"] == 24.0 and len(seen["source_frames"]) == 3
    assert np.allclose(seen["frame1"], ict["jawOpen"], atol=1e-4)       # float32 file
    assert main(files + ["--frame-rate", "30"]) == 0 and seen["frame_rate"] == 30.0
    seen.clear()
    assert main(files + ["--reference", str(tmp_path / "R.pc2")]) == 2
    err = capsys.readouterr().err
    assert "R.pc2" in err and "2 frames" in err and not seen
    assert main(files + ["--reference", str(tmp_path / "R.pc2"), str(tmp_path / "R.pc2")]) == 2
    assert "2 --reference files for 1 targets" in capsys.readouterr().err


# --- in a real browser ----------------------------------------------------------------------------------
def _chromium() -> str | None:
    for name in (os.environ.get("WARPWAVE_CHROMIUM"), "chromium-headless-shell", "chromium"):
        if name and shutil.which(name):
            return shutil.which(name)
    for path in ("/usr/lib/chromium/chromium-headless-shell", "/usr/lib/chromium/chromium"):
        if os.access(path, os.X_OK):
            return path
    return None


def _browser_or_skip():
    """(sync_playwright, executable): on CI (CI=true) a missing browser fails instead of skipping."""
    on_ci = os.environ.get("CI", "").lower() == "true"
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as e:
        msg = f"playwright is not installed ({e}); pip install -e '.[test]'"
        pytest.fail(msg) if on_ci else pytest.skip(msg)
    exe = _chromium()
    if exe is None:
        msg = ("no chromium found (apt-get install chromium-headless-shell, as .ci/run does, or set "
               "WARPWAVE_CHROMIUM)")
        pytest.fail(msg) if on_ci else pytest.skip(msg)
    return sync_playwright, exe


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _project(viewer, k: int, points: np.ndarray) -> np.ndarray:
    """(N, 3) model points of panel k -> (N, 2) pixel coordinates in the page (the viewer's initial
    camera: perspective, vertical field of view ``fov``, looking down -z)."""
    c = viewer.camera
    world = viewer.panel_unit * (points - viewer.panel_centres[k]) + np.array([viewer.panel_x[k], 0.0, 0.0])
    rel = world - np.asarray(c["position"])
    w, h = VIEWPORT
    t = np.tan(c["fov"] / 2)
    ndc_x = rel[:, 0] / (-rel[:, 2] * t * (w / h))
    ndc_y = rel[:, 1] / (-rel[:, 2] * t)
    return np.stack([(ndc_x + 1) / 2 * w, (1 - ndc_y) / 2 * h], axis=1)


def _box(viewer, k, points, pad=4):
    xy = _project(viewer, k, points)
    x0, y0 = np.floor(xy.min(axis=0)).astype(int) - pad
    x1, y1 = np.ceil(xy.max(axis=0)).astype(int) + pad
    return slice(max(y0, 0), y1), slice(max(x0, 0), x1)


def _shot(page, name: str) -> np.ndarray:
    """The page as (H, W, 3) int16; also saved as ``name``.png under $WARPWAVE_VIEW_SHOTS when set."""
    from PIL import Image

    t = time.monotonic()
    png = page.screenshot(timeout=60_000)
    _step(f"  screenshot {name} ({time.monotonic() - t:.1f} s)")
    if os.environ.get("WARPWAVE_VIEW_SHOTS"):
        with open(os.path.join(os.environ["WARPWAVE_VIEW_SHOTS"], f"{name}.png"), "wb") as fh:
            fh.write(png)
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int16)


_T0 = [time.monotonic()]


def _step(what: str) -> None:
    """With $WARPWAVE_VIEW_SHOTS set, print the seconds each step of the browser test took."""
    if os.environ.get("WARPWAVE_VIEW_SHOTS"):
        now = time.monotonic()
        print(f"{now - _T0[0]:6.2f} s  {what}")
        _T0[0] = now


def _wait(cond, timeout=30.0, what="condition"):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _settled_shot(page, name: str, boxes, timeout=40.0) -> np.ndarray:
    """A screenshot once the page has caught up: two shots half a second apart that agree on every box.
    A software-rendered page draws the frames it was sent seconds after they were sent (measured up to
    5 s behind on CI's 2 cores), so a shot taken at once can show a frame played long before."""
    end = time.monotonic() + timeout
    last = _shot(page, name)
    while time.monotonic() < end:
        time.sleep(0.5)
        now = _shot(page, name)
        if all(_changed_count(last, now, box, threshold=8) == 0 for box in boxes):
            return now
        last = now
    raise AssertionError(f"the page did not settle for the {name!r} screenshot in {timeout:.0f} s")


def _changed_count(a, b, box, threshold=24) -> int:
    """Pixels of ``box`` whose colour changed by more than ``threshold`` (of 255)."""
    return int((np.abs(a[box] - b[box]).max(axis=2) > threshold).sum())


def _type_number(page, index: int, value, done=None) -> None:
    """Type ``value`` into the ``index``-th number box of the page (0: frame, 1: speed) and press Enter;
    again (up to 4 times) until ``done()`` holds: a slider update from the server that lands while
    typing can replace the text before Enter."""
    box = page.locator('input[inputmode="decimal"]').nth(index)
    for _ in range(4):
        box.fill(str(value))
        box.press("Enter")
        end = time.monotonic() + 3.0
        while done is not None and not done() and time.monotonic() < end:
            time.sleep(0.05)
        if done is None or done():
            return
    raise AssertionError(f"typing {value} into number box {index} did not take")


def _select(page, current: str, option: str) -> None:
    """Pick ``option`` in the viser dropdown now showing ``current``."""
    page.locator(f'input[role="combobox"][value="{current}"]').click()
    page.get_by_role("option", name=option, exact=True).click()


def test_viewer_in_a_real_browser(ict, ict_remesh3, jaw_ramp, demo_targets, rolled):
    sync_playwright, exe = _browser_or_skip()
    _T0[0] = time.monotonic()
    neutral, faces = ict["neutral"], ict["faces"]
    jaw = np.linalg.norm(ict["jawOpen"] - neutral, axis=1)
    mouth = jaw > 0.3 * jaw.max()              # the vertices that jaw open moves most
    panels = [neutral, demo_targets[0].neutral, rolled]
    viewer = view(neutral, faces, jaw_ramp, panels[1:], target_names=["exaggerated", "rolled"],
                  remesh=ict_remesh3, port=_free_port(), max_fps=10.0)
    outside = []
    try:
        assert viewer.url.startswith("http://127.0.0.1:")
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=exe, args=BROWSER_ARGS)
            page = browser.new_page(viewport={"width": VIEWPORT[0], "height": VIEWPORT[1]})

            def route(r):
                if r.request.url.startswith(viewer.url) or r.request.url.startswith(("data:", "blob:")):
                    return r.continue_()
                outside.append(r.request.url)
                return r.abort()

            page.route("**/*", route)
            _step("viewer and browser started")
            # fixedDpr: viser's adaptive resolution re-sizes the canvas every few frames when the frame
            # rate is low, which under software WebGL cost 90% of the page's time (measured by profiling)
            page.goto(viewer.url + "/?fixedDpr=1")
            page.get_by_role("button", name="Pause").wait_for(timeout=20_000)
            _wait(lambda: re.search(r"([1-9]\d*\.\d) fps", page.inner_text("body")) is not None, 20,
                  "a non-zero fps on the page")
            text = page.inner_text("body")
            _step("page connected, fps shown")
            for close in page.locator(".mantine-Notification-closeButton").all():
                close.click()      # the "software WebGL" notice: it would cover the source's forehead
            assert re.search(r"\d+\.\d\d ms retarget/frame", text), text

            # 1. faces are drawn (paused at frame 10, the mouth nearly closed): every panel's box is
            # mostly shaded face, not background (the meshes may arrive a moment after the page)
            page.get_by_role("button", name="Pause").click()
            page.get_by_role("button", name="Play").wait_for(timeout=10_000)
            _type_number(page, 0, 10, lambda: viewer.stats()["time"] == 10.0)    # the frame slider's box
            _type_number(page, 1, 0.5, lambda: viewer.stats()["speed"] == 0.5)             # the speed slider's box
            face_boxes = [_box(viewer, k, n) for k, n in enumerate(panels)]
            mouth_boxes = [_box(viewer, k, n[mouth]) for k, n in enumerate(panels)]

            def drawn(img):
                return [float((img[box].min(axis=2) < 235).mean()) for box in face_boxes]

            for _ in range(10):
                a = _shot(page, "drawn")
                if min(drawn(a)) > 0.3:
                    break
                time.sleep(0.5)
            # the page played from its start (speed 1) before the pause: the baseline is frame 10 once
            # the page has drawn it, not a frame it was still behind on (the likely cause of a CI
            # failure: all three mouths' boxes differed by only 7-22 pixels from the paused frame 122-127
            # below, which the page shows within 4 s in runs that pass)
            a = _settled_shot(page, "drawn", face_boxes)
            for k, box in enumerate(face_boxes):
                assert drawn(a)[k] > 0.3, f"panel {k} looks blank ({drawn(a)[k]:.0%} of its box drawn)"
                assert a[box].std() > 10, f"panel {k} is flat"
            _step("faces drawn")

            # 2. the frame advances while playing, and the page shows it: paused past frame 120, the mouth
            # region differs from frame 10's (identical geometry renders identical pixels; from frame 100
            # several hundred pixels of the upright mouths' boxes change and 80+ of the rolled one's, which
            # is small and sideways here). Both screenshots are taken paused, once the page has caught up:
            # on CI's slower machine (10 fps, 3-5 s a screenshot, the page seconds behind the viewer)
            # shots taken while playing ran past the ramp's end (the loop wrapped to frame 3).
            page.get_by_role("button", name="Play").click()
            _wait(lambda: viewer.stats()["frame"] >= 120, 40, "the frame to advance past 120")
            assert viewer.stats()["playing"]
            page.get_by_role("button", name="Pause").click()
            page.get_by_role("button", name="Play").wait_for(timeout=10_000)
            _wait(lambda: not viewer.stats()["playing"], 10, "the viewer to pause")
            after = viewer.stats()
            assert 120 <= after["frame"] < RAMP_FRAMES - 1, after
            b = _settled_shot(page, "played", face_boxes)
            moved = [_changed_count(a, b, box) for box in mouth_boxes]
            for k, n in enumerate(moved):
                assert n >= 40, f"panel {k}: the mouth did not move while playing ({n} pixels of its box " \
                    f"changed, paused at frame {after['frame']})"
            _step("frame advanced")

            # 3. switching details mode (paused, mouth open) changes the rolled target, not the source
            # (paused since step 2: the page shows Play before the server has the click on a loaded
            # machine, and a frame typed while it still plays is overtaken by the next one)
            _type_number(page, 0, RAMP_FRAMES - 24, lambda: viewer.stats()["time"] == RAMP_FRAMES - 24)
            drawn_before = viewer.stats()["frames_drawn"]
            c = _settled_shot(page, "global", face_boxes)
            _select(page, "global", "local")
            _wait(lambda: viewer.stats()["options"].details == "local" and not viewer.stats()["planning"], 30,
                  "the local-details plan")
            _wait(lambda: viewer.stats()["frames_drawn"] > drawn_before, 10, "a redraw with the new plan")
            # (a few millimetres at the lips, 1-3 pixels here: dozens of pixels change around the rolled
            # mouth; the source is drawn from the same geometry, so its pixels stay as they were)
            d = _settled_shot(page, "local", face_boxes)
            moved = _changed_count(c, d, mouth_boxes[2], threshold=8)
            still = _changed_count(c, d, face_boxes[0], threshold=8)
            assert moved >= 40, f"the rolled target did not change with details mode ({moved} pixels)"
            assert still <= 5, f"the source changed with the target's options ({still} pixels)"

            _step("details switched")
            # 4. the error overlay colours the targets (saturated pixels), not the source
            def saturated(img, box):
                r = img[box]
                return float(((r.max(axis=2) - r.min(axis=2)) > 90).mean())

            _select(page, "off", "delta transfer")
            _wait(lambda: viewer.stats()["max_error"][1] is not None, 10, "the error overlay")
            e = _settled_shot(page, "error", face_boxes)
            assert saturated(e, face_boxes[2]) > saturated(d, face_boxes[2]) + 0.05
            assert abs(saturated(e, face_boxes[0]) - saturated(d, face_boxes[0])) < 0.01
            _step("error overlay")
            browser.close()
    finally:
        viewer.stop()
    assert outside == [], f"the page requested outside resources: {outside[:5]}"
