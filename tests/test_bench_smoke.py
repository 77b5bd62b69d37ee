"""Smoke run of the benchmark script (bench/run.py) at tiny sizes on the cpu: it must keep working.

No timing is asserted (timings never go in the test suite); the checks are that every section ran,
the JSON is well formed, and every path either produced a number or says why it is not available.
"""
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def quick_results(tmp_path_factory):
    from bench.run import main
    out = tmp_path_factory.mktemp("bench")
    assert main(["--quick", "--device", "cpu", "--out", str(out)]) == 0
    return out, json.loads((out / "bench_cpu-quick.json").read_text())


def test_sections_present(quick_results):
    out, res = quick_results
    for key in ("meta", "workloads", "precompute", "batch", "preview", "stages", "scaling_vertices", "roofline",
                "cpu_threads", "peer", "not_available", "ratios"):
        assert key in res, key
    assert (out / "bench_cpu-quick.png").stat().st_size > 0
    assert res["workloads"]["paper"]["vertices"] == res["batch"][0]["vertices"]


def test_core_paths_measured(quick_results):
    _, res = quick_results
    ok = {(r["workload"], r["path"]) for r in res["batch"] if r["status"] == "ok"}
    for wl in ("paper", "production"):
        assert (wl, "scipy reference (f64)") in ok
        assert (wl, "warp cpu batch, 1 threads") in ok
        assert (wl, "numpy delta transfer (f64)") in ok
    for r in res["batch"]:
        if r["status"] == "ok":
            assert r["median_s"] > 0 and r["repeats"] >= 1
            assert r["frames_per_s"] == pytest.approx(r["frames"] / r["median_s"])
        else:
            assert r["status"] == "skipped" and r["note"]
    assert any(k.startswith("paper: warp cpu batch") for k in res["ratios"])
    assert {r["stage"] for r in res["stages"]} == {"analysis", "synthesis"}
    assert res["roofline"]["cpu"]["bandwidth_gbs"] > 0
    assert all(r["reason"] for r in res["not_available"])


def test_cuda_request_without_gpu_is_recorded(tmp_path):
    """On a machine without CUDA, --device all still runs and lists the cuda paths as not available."""
    import warp as wp
    wp.init()
    if wp.is_cuda_available():
        pytest.skip("a CUDA device is present: the cuda paths run instead (covered by the GPU bench)")
    from bench.suite import Suite, settings
    from bench.run import parse_args
    cfg = settings(parse_args(["--quick", "--device", "all", "--no-operator"]))
    suite = Suite(cfg, log=lambda s: None)
    suite._meta()
    assert any(r["path"] == "cuda" for r in suite.results["not_available"])


def test_script_entry_point():
    """``python bench/run.py --help`` works as a plain script, not only as ``-m bench.run``."""
    proc = subprocess.run([sys.executable, str(ROOT / "bench" / "run.py"), "--help"], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "--device" in proc.stdout


def test_command_line_records_no_machine_paths():
    """bench/timing.py::command_line: a results file's command has repository paths relative and any other
    absolute path replaced by its option's name."""
    from pathlib import Path

    from bench.timing import command_line

    repo = Path(__file__).resolve().parents[1]
    got = command_line("python -m bench.fused", ["--plans", "/tmp/x/plans", "--out", str(repo / "bench" / "out"),
                                                 "--only", "paper", "/var/tmp/y", "rel/z"])
    assert got == "python -m bench.fused --plans <plans> --out bench/out --only paper <path> rel/z"


def test_any_topology_fit_overrides():
    """bench.any_topology's ``--fit FIELD=VALUE``: tuples comma-separated, other fields by their type,
    an unknown field a ValueError naming it."""
    from bench.any_topology import fit_options
    from warpwave.correspondence import FitOptions

    o = fit_options(["stiffness=100,10", "iterations=4", "landmark_weight=2.5", "model=affine"])
    assert o == FitOptions(stiffness=(100.0, 10.0), iterations=4, landmark_weight=2.5, model="affine")
    assert fit_options([]) == FitOptions()
    with pytest.raises(ValueError, match="stifness"):
        fit_options(["stifness=1"])
