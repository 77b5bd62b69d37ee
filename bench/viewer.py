"""The live viewer's frame budget: what one displayed frame costs, and the frames per second it reaches
with a real browser attached.

    python -m bench.viewer [--seconds 8] [--large] [--no-browser] [--json PATH]

For the demo setup (the bundled ICT face, 9409 vertices, its performance and two targets; paper scale)
and, with ``--large``, the same face midpoint-subdivided once (37 280 vertices, remeshed at 4 levels)
it measures, per displayed frame:

* ``source``: the source frame at a fractional time (interpolated between two frames);
* ``retarget``: one target through the preview path (``Remesh.retargeter(...).preview``: the public
  pipeline with its residual level and contact band), for the Warp backend on its cpu device (the
  viewer's default here) and the SciPy float64 reference;
* ``error``: the per-vertex distance to delta transfer (the error overlay);
* ``draw``: the viewer's whole draw step (all of the above for every target, the float32 copies and
  queueing the vertex arrays to viser).

Then it serves the viewer (``max_fps`` 60) and counts over ``--seconds`` the frames its loop drew and
sent per second (the number the page shows): first with no browser attached, then with Debian's
headless chromium (SwiftShader WebGL, ``?fixedDpr=1``) at two window sizes, where it also counts the
browser's animation frames per second (requestAnimationFrame, which the compositor runs once per
frame it produces). The browser's software rasteriser shares the two cores with the viewer here; a
user's browser renders on its GPU.

Prints a table and writes JSON (default ``bench/results/viewer-<host>-<date>.json``).
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shutil
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from bench.timing import measure  # noqa: E402

VIEWPORTS = ((1280, 560), (480, 210))   # a full window, and a small one (software WebGL cost ~ pixels)
RAF_JS = """(ms) => new Promise(done => { let n = 0; const t0 = performance.now();
  function tick() { n++; if (performance.now() - t0 < ms) requestAnimationFrame(tick);
                    else done(n * 1000 / (performance.now() - t0)); }
  requestAnimationFrame(tick); })"""


def _quiet_warp():
    import warp as wp

    wp.config.quiet = True
    if hasattr(wp, "LOG_WARNING"):
        wp.config.log_level = wp.LOG_WARNING
    wp.init()


def demo_setup(frames: int = 240) -> dict:
    from warpwave.viewer import demo_inputs

    return demo_inputs(frames)


def large_setup(frames: int = 48) -> dict:
    """The demo face, targets and performance, each midpoint-subdivided once (shared faces)."""
    import trimesh

    d = demo_setup(frames)
    faces = d["faces"]
    sub = lambda v: trimesh.remesh.subdivide(v, faces)[0]          # noqa: E731 - deterministic in faces
    faces_big = trimesh.remesh.subdivide(d["source_neutral"], faces)[1]
    return dict(source_neutral=sub(d["source_neutral"]), faces=faces_big,
                source_frames=np.stack([sub(x) for x in d["source_frames"]]),
                targets=[sub(t) for t in d["targets"]], target_names=d["target_names"], references=None)


def stage_times(setup: dict, remesh, budget_s: float) -> dict:
    """Median ms of each per-frame stage, Warp cpu and SciPy."""
    from warpwave.viewer import LivePlayer, PlanOptions, ViewTarget

    targets = [ViewTarget(n, t) for n, t in zip(setup["target_names"], setup["targets"])]
    out = {}
    rng = np.random.default_rng(0)
    times = iter(rng.uniform(0, len(setup["source_frames"]), 100_000))
    for backend, device in (("warp", "cpu"), ("scipy", None)):
        p = LivePlayer(remesh, setup["source_frames"], targets, PlanOptions(), backend=backend, device=device)
        t = time.perf_counter()            # a re-plan (what switching a mode costs), caches warm
        p._build(PlanOptions(details="local"))
        plan_s = time.perf_counter() - t
        x = p.source_at(10.5)
        r = p._retargeters[0]
        row = {"replan_s": plan_s,
               "source_ms": 1e3 * measure(lambda: p.source_at(next(times)), budget_s=budget_s)["median_s"],
               "retarget_ms": 1e3 * measure(lambda: r.preview(x), budget_s=budget_s)["median_s"]}
        y = r.preview(x)
        p.error_mode = "delta transfer"
        row["error_ms"] = 1e3 * measure(lambda: p._error(0, x, y, 10.5), budget_s=budget_s)["median_s"]
        out[f"{backend}" + (f" {device}" if device else "")] = row
    return out


def _chromium() -> str | None:
    for name in ("chromium-headless-shell", "chromium"):
        if shutil.which(name):
            return shutil.which(name)
    return None


def live(setup: dict, remesh, seconds: float, browser: bool) -> dict:
    """Serve the viewer (Warp cpu), optionally with headless chromium attached; count frames."""
    from warpwave.viewer import view

    v = view(**setup, remesh=remesh, backend="warp", device="cpu", port=8090, max_fps=60.0, playing=False)
    try:
        time.sleep(0.5)                  # paused: the loop is idle, so one thread calls the retargeters
        draw = measure(v._draw, budget_s=1.0)
        v.play()
        res = {"draw_ms": 1e3 * draw["median_s"], "bytes_per_frame": int(
            4 * 3 * len(setup["source_neutral"]) * (1 + len(setup["targets"])))}
        time.sleep(1.0)
        n0, t0 = v.stats()["frames_drawn"], time.perf_counter()
        time.sleep(seconds)
        res["server_fps_no_client"] = (v.stats()["frames_drawn"] - n0) / (time.perf_counter() - t0)
        if not browser:
            return res
        exe = _chromium()
        if exe is None:
            res["browser"] = "no chromium found"
            return res
        from playwright.sync_api import sync_playwright

        with sync_playwright() as pw:
            b = pw.chromium.launch(executable_path=exe, args=["--enable-unsafe-swiftshader", "--use-gl=angle",
                                                              "--use-angle=swiftshader"])
            for w, h in VIEWPORTS:
                page = b.new_page(viewport={"width": w, "height": h})
                page.goto(v.url + "/?fixedDpr=1")
                page.get_by_role("button", name="Pause").wait_for(timeout=60_000)
                time.sleep(3.0)                               # shaders compiled, first frames through
                n0, t0 = v.stats()["frames_drawn"], time.perf_counter()
                raf = page.evaluate(RAF_JS, 1000 * seconds)
                res[f"{w}x{h}"] = {"server_fps": (v.stats()["frames_drawn"] - n0) / (time.perf_counter() - t0),
                                   "browser_raf_fps": raf}
                page.close()
            b.close()
        res["browser"] = os.path.basename(exe)
        return res
    finally:
        v.stop()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.viewer")
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--large", action="store_true", help="also the once-subdivided face (37k vertices)")
    ap.add_argument("--no-browser", action="store_true")
    ap.add_argument("--budget", type=float, default=1.0, help="seconds per stage timing")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    _quiet_warp()
    from warpwave import remesh

    cases = [("paper (ICT, 9409 v)", demo_setup, 3)]
    if a.large:
        cases.append(("large (ICT x4, 37280 v)", large_setup, 4))
    report = {"machine": {"host": platform.node(), "cpu": platform.processor() or platform.machine(),
                          "cores": os.cpu_count(), "load_avg": os.getloadavg()},
              "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"), "cases": {}}
    for name, make, levels in cases:
        setup = make()
        t = time.perf_counter()
        rm = remesh(setup["source_neutral"], setup["faces"], levels=levels)
        case = {"vertices": int(len(setup["source_neutral"])), "semi_regular_vertices": int(rm.num_fine),
                "targets": len(setup["targets"]), "remesh_s": time.perf_counter() - t,
                "stages": stage_times(setup, rm, a.budget)}
        case["live"] = live(setup, rm, a.seconds, browser=not a.no_browser)
        report["cases"][name] = case
        print(f"\n{name}: {case['vertices']} vertices ({case['semi_regular_vertices']} semi-regular), "
              f"{case['targets']} targets, remesh {case['remesh_s']:.1f} s")
        print(f"  {'backend':<10} {'replan s':>8} {'source ms':>10} {'retarget ms':>12} {'error ms':>9}")
        for backend, r in case["stages"].items():
            print(f"  {backend:<10} {r['replan_s']:8.2f} {r['source_ms']:10.2f} {r['retarget_ms']:12.2f} "
                  f"{r['error_ms']:9.2f}")
        lv = case["live"]
        print(f"  draw step {lv['draw_ms']:.1f} ms/frame (all faces), {lv['bytes_per_frame'] / 1e6:.2f} MB of "
              "vertices per frame")
        if "server_fps_no_client" in lv:
            print(f"  viewer loop, no browser: {lv['server_fps_no_client']:.1f} fps")
        for w, h in VIEWPORTS:
            if f"{w}x{h}" in lv:
                r = lv[f"{w}x{h}"]
                print(f"  browser {w}x{h} (SwiftShader): viewer sent {r['server_fps']:.1f} fps, browser drew "
                      f"{r['browser_raf_fps']:.1f} fps")
    report["machine"]["load_avg_end"] = os.getloadavg()
    path = a.json or Path(__file__).resolve().parent / "results" / (
        f"viewer-{platform.node()}-{datetime.date.today().isoformat()}.json")
    path.write_text(json.dumps(report, indent=2) + "\n")
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
