"""warpwave batch: many shots onto several targets on a Dask cluster (warpwave.batch, `warpwave batch`).

Small real data: the bundled ICT face (9409 vertices) as the source, two ICT identities as targets, a
few short shots (PC2 and npy) made of ICT expressions. Most tests share one in-process LocalCluster
(2 workers, processes=False) and, through the workers' plan cache, one remesh of the source; the
killed-worker test starts a real 2-process cluster.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import time

import numpy as np
import pytest

pytest.importorskip("distributed")

from distributed import Client, LocalCluster  # noqa: E402

from warpwave import batch  # noqa: E402
from warpwave.batch import tasks  # noqa: E402
from warpwave.cli import main  # noqa: E402
from warpwave.io import read_animation, write_animation, write_mesh  # noqa: E402

LEVELS = 3           # the conftest's shared ict_remesh3 is the reference's remesh
# Outputs stored as float64 (.npy) against a direct FaceRetargeter.retarget of the same frames: the
# same float64 arithmetic on the same remesh, only chunked differently -> equal to rounding (1e-12 of
# coordinates of ~10 cm). PC2 stores float32: one float32 rounding of each coordinate.
TOL64 = 1e-12


# --- data -----------------------------------------------------------------------------------------
def _shot(ict, names, frames, phase=0.0):
    """(frames, 9409, 3) float64: the neutral plus a smooth mix of ICT expressions."""
    v = ict["neutral"]
    t = np.linspace(0, 1, frames)
    out = np.repeat(v[None], frames, axis=0)
    for k, n in enumerate(names):
        w = 0.5 - 0.5 * np.cos(2 * np.pi * (t + phase + 0.3 * k))
        out += w[:, None, None] * (ict[n] - v)[None]
    return out


@pytest.fixture(scope="module")
def shots(ict):
    return {"a": _shot(ict, ["smile", "jawOpen"], 20),
            "b": _shot(ict, ["blink"], 8, 0.2),
            "c": _shot(ict, ["frown", "browInnerUp_L"], 14, 0.5)}


@pytest.fixture(scope="module")
def meshes(tmp_path_factory, ict):
    """Source and target neutral OBJs, written once (copied into each test's project)."""
    d = tmp_path_factory.mktemp("meshes")
    write_mesh(d / "actor.ply", ict["neutral"], ict["faces"])
    write_mesh(d / "hero.ply", ict["identity000"], ict["faces"])
    write_mesh(d / "villain.ply", ict["identity001"], ict["faces"])
    return d


def _manifest(root, *, pattern="out/{target}/{shot}.npy", chunk_frames=8, villain="", files='"shots/*"',
              extra="", cache=None):
    text = f'''
[source]
neutral = "actor.ply"
levels = {LEVELS}

[[targets]]
name = "hero"
neutral = "hero.ply"

[[targets]]
name = "villain"
neutral = "villain.ply"
details = "local"
{villain}

[[shots]]
files = {files}

[output]
pattern = "{pattern}"

[options]
chunk_frames = {chunk_frames}
io_frames = 4
cache = "{cache or root.parent / 'shared-cache'}"
{extra}
'''
    path = root / "batch.toml"
    path.write_text(text)
    return path


@pytest.fixture
def project(tmp_path, meshes, shots):
    """A project folder: the three meshes, shots a.pc2, b.npy, c.pc2 and a manifest (npy outputs).
    Its manifests share one plan cache folder (the remesh and the plans are tested once, cold)."""
    for name in ("actor.ply", "hero.ply", "villain.ply"):
        shutil.copy2(meshes / name, tmp_path / name)
    (tmp_path / "shots").mkdir()
    write_animation(tmp_path / "shots" / "a.pc2", shots["a"])
    write_animation(tmp_path / "shots" / "b.npy", shots["b"])
    write_animation(tmp_path / "shots" / "c.pc2", shots["c"])
    _manifest(tmp_path)
    return tmp_path


@pytest.fixture(scope="module")
def client():
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, protocol="tcp", host="127.0.0.1",
                      dashboard_address="127.0.0.1:0") as cluster, Client(cluster, set_as_default=False) as c:
        yield c


@pytest.fixture(scope="module")
def reference(ict, ict_remesh3):
    """Direct retargeting (the public pipeline, no Dask) of a shot file's frames onto a target."""
    rts = {"hero": ict_remesh3.retargeter(ict["identity000"]),
           "villain": ict_remesh3.retargeter(ict["identity001"], details="local")}
    return lambda target, shot_file: np.asarray(rts[target].retarget(read_animation(shot_file)))


def _assert_close(out, ref):
    assert out.shape == ref.shape
    np.testing.assert_allclose(out, ref, rtol=0, atol=TOL64 * np.abs(ref).max())


def _shot_file(root, shot):
    return root / "shots" / {"a": "a.pc2", "b": "b.npy", "c": "c.pc2"}[shot]


def _files(root) -> set[str]:
    """Every file under root/out, relative (hidden temporaries and part folders included)."""
    out = set()
    for folder, dirs, files in os.walk(root / "out"):
        out.update(os.path.relpath(os.path.join(folder, n), root / "out") for n in files + dirs)
    return out


def _expected_files(jobs) -> set[str]:
    names = {"batch-report.json", "hero", "villain"}
    for shot, target in jobs:
        names |= {f"{target}/{shot}.npy", f"{target}/{shot}.npy.warpwave.json"}
    return names


def _states(report) -> dict:
    return {(j.shot, j.target): j.state for j in report.jobs}


def _mtimes(root) -> dict:
    return {p: os.stat(root / "out" / p).st_mtime_ns for p in _files(root) if p.endswith(".npy")}


# --- tests ----------------------------------------------------------------------------------------
def test_outputs_equal_direct_retarget_and_plan_built_once_per_pair(project, client, shots, reference):
    cache = project.parent / "shared-cache"
    shutil.rmtree(cache, ignore_errors=True)        # no plan cache on disk
    tasks.clear_cache()                             # and none in the workers: remesh and plan here
    report = batch.run(project / "batch.toml", client=client)
    jobs = [(s, t) for s in "abc" for t in ("hero", "villain")]
    assert _states(report) == {j: "done" for j in jobs}
    # one remesh of the source and one plan per (source, target) pair, for 6 jobs in 12 shot tasks
    assert dict(tasks.BUILDS) == {"remesh": 1, "plan": 2}
    assert {(j.shot, j.chunks) for j in report.jobs} == {("a", 3), ("b", 1), ("c", 2)}
    for shot, target in jobs:
        out = read_animation(project / "out" / target / f"{shot}.npy")
        ref = reference(target, _shot_file(project, shot))
        assert out.dtype == np.float64
        _assert_close(out, ref)
    assert _files(project) == _expected_files(jobs)        # no part files or temporaries left
    data = json.loads((project / "out" / "batch-report.json").read_text())
    assert data["summary"] == {"done": 6, "skipped": 0, "failed": 0, "cancelled": 0}
    assert {(j["shot"], j["target"], j["frames"]) for j in data["jobs"]} == \
        {(s, t, len(shots[s])) for s, t in jobs}
    assert all(j["seconds"] > 0 and j["times"]["retarget"] > 0 for j in data["jobs"])
    cached = sorted(p.name.split("-")[0] for p in cache.iterdir())
    assert cached == ["plan", "plan", "remesh"]
    # a later batch (here: workers that forgot everything, as a new cluster would) reads them back
    tasks.clear_cache()
    assert _states(batch.run(project / "batch.toml", client=client, force=True)) == {j: "done" for j in jobs}
    assert dict(tasks.BUILDS) == {}


def test_split_shot_gives_the_same_file_as_unsplit(project, client, shots):
    _manifest(project, pattern="out/{target}/{shot}.pc2", chunk_frames=1000)
    assert batch.run(project / "batch.toml", client=client).ok
    whole = {p: (project / "out" / p).read_bytes() for p in ("hero/a.pc2", "villain/c.pc2")}
    _manifest(project, pattern="out/{target}/{shot}.pc2", chunk_frames=7)     # a: 3 chunks, c: 2
    report = batch.run(project / "batch.toml", client=client, force=True)
    assert {(j.shot, j.chunks) for j in report.jobs} == {("a", 3), ("b", 2), ("c", 2)}
    for p, data in whole.items():
        assert (project / "out" / p).read_bytes() == data                    # byte for byte


def test_rerun_skips_force_redoes_and_a_change_redoes_only_its_jobs(project, client):
    all_jobs = {(s, t) for s in "abc" for t in ("hero", "villain")}
    assert batch.run(project / "batch.toml", client=client).ok
    before = _mtimes(project)

    rerun = batch.run(project / "batch.toml", client=client)
    assert _states(rerun) == {j: "skipped" for j in all_jobs}
    assert _mtimes(project) == before                                          # nothing rewritten

    st = os.stat(project / "shots" / "b.npy")                                 # a changed input
    os.utime(project / "shots" / "b.npy", ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    os.remove(project / "out" / "hero" / "c.npy")                             # a removed output
    changed = batch.run(project / "batch.toml", client=client)
    assert {j for j, s in _states(changed).items() if s == "done"} == {("b", "hero"), ("b", "villain"), ("c", "hero")}
    after = _mtimes(project)
    assert {p for p in before if after[p] != before[p]} == {"hero/b.npy", "villain/b.npy", "hero/c.npy"}

    _manifest(project, villain='scale = "area"')                              # a changed option
    report = batch.run(project / "batch.toml", client=client)
    assert {j for j, s in _states(report).items() if s == "done"} == {(s, "villain") for s in "abc"}

    forced = batch.run(project / "batch.toml", client=client, force=True)
    assert _states(forced) == {j: "done" for j in all_jobs}


def test_bad_shots_fail_alone_with_file_and_frame(project, client, shots, reference):
    bad = shots["a"].copy()
    bad[17, 5, 1] = np.nan                      # frame 17: in the third chunk of 8 frames
    np.save(project / "shots" / "nan.npy", bad)
    write_animation(project / "shots" / "few.pc2", shots["a"][:, :100])      # wrong vertex count
    (project / "shots" / "junk.pc2").write_bytes(b"POINTCACHE2\0" + os.urandom(40))   # unreadable
    report = batch.run(project / "batch.toml", client=client)
    states = _states(report)
    assert {j for j, s in states.items() if s == "done"} == {(s, t) for s in "abc" for t in ("hero", "villain")}
    reasons = {(j.shot, j.target): j.reason for j in report.failed}
    assert set(reasons) == {(s, t) for s in ("nan", "few", "junk") for t in ("hero", "villain")}
    for t in ("hero", "villain"):
        assert "nan.npy" in reasons["nan", t] and "frame 17" in reasons["nan", t]
        assert "few.pc2" in reasons["few", t] and "100 vertices" in reasons["few", t]
        assert "junk.pc2" in reasons["junk", t]
        assert all("\n" not in r for r in reasons.values())
    assert not report.ok
    # the failed jobs left nothing: no output, no side file, no parts, no temporaries
    assert _files(project) == _expected_files([(s, t) for s in "abc" for t in ("hero", "villain")])
    _assert_close(read_animation(project / "out" / "hero" / "a.npy"), reference("hero", _shot_file(project, "a")))
    data = json.loads((project / "out" / "batch-report.json").read_text())
    assert data["summary"]["failed"] == 6 and data["summary"]["done"] == 6


def test_interrupted_batch_rerun_redoes_only_what_was_not_finished(project, client):
    seen = []

    def stop_after_first_job(done, total, job):
        if job is not None:
            seen.append(job)
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        batch.run(project / "batch.toml", client=client, progress=stop_after_first_job)
    # Dask's cancel does not stop a task already running in a worker thread: let those end
    deadline = time.time() + 60
    while any(client.run(lambda dask_worker: dask_worker.state.executing_count).values()) \
            and time.time() < deadline:
        time.sleep(0.05)
    data = json.loads((project / "out" / "batch-report.json").read_text())
    assert data["summary"]["done"] == 1 and data["summary"]["cancelled"] >= 1
    # every output present is complete (it has its side file); no parts or temporaries
    files = _files(project)
    assert not [p for p in files if os.path.basename(p).startswith(".")]
    outputs = {p for p in files if p.endswith(".npy")}
    assert {p + ".warpwave.json" for p in outputs} <= files
    rerun = batch.run(project / "batch.toml", client=client)
    first = (seen[0].shot, seen[0].target)
    assert _states(rerun)[first] == "skipped"
    assert rerun.count("done") == 6 - rerun.count("skipped") and rerun.ok


def test_killed_worker_still_completes_with_no_partial_file(project, shots, reference):
    """A real 2-process cluster (the default kind); one worker process is SIGKILLed mid-batch."""
    _manifest(project, chunk_frames=5)
    killed = []
    with batch.local_cluster(2) as cluster, Client(cluster, set_as_default=False) as c:
        pids = c.run(os.getpid)

        def kill_one(done, total, job):
            if not killed and done > 0 and done < total:
                pid = sorted(pids.values())[0]
                os.kill(pid, signal.SIGKILL)
                killed.append((pid, done, total))

        report = batch.run(project / "batch.toml", client=c, progress=kill_one)
    assert killed and killed[0][1] < killed[0][2]
    assert report.ok and report.count("done") == 6
    for t in ("hero", "villain"):
        for s in "abc":
            _assert_close(read_animation(project / "out" / t / f"{s}.npy"), reference(t, _shot_file(project, s)))
    assert _files(project) == _expected_files([(s, t) for s in "abc" for t in ("hero", "villain")])


def test_cli_end_to_end(project, client, capsys):
    address = client.scheduler.address
    report = project / "report.json"
    assert main(["batch", str(project / "batch.toml"), "--scheduler", address, "--report", str(report)]) == 0
    out = capsys.readouterr()
    assert "6 done, 0 skipped, 0 failed" in out.out
    assert json.loads(report.read_text())["summary"]["done"] == 6
    write_animation(project / "shots" / "few.pc2", np.zeros((3, 10, 3)))
    assert main(["batch", str(project / "batch.toml"), "--scheduler", address, "--report", str(report)]) == 1
    out = capsys.readouterr()
    assert "0 done, 6 skipped, 2 failed" in out.out
    assert "failed: few -> hero:" in out.out and "few.pc2: animation has 10 vertices" in out.out
    (project / "bad.toml").write_text('[source]\nneutral = "actor.ply"\n')
    assert main(["batch", str(project / "bad.toml")]) == 2
    assert "warpwave: error:" in capsys.readouterr().err


# --- manifests and clusters (no Dask work) --------------------------------------------------------
def test_manifest_json_same_keys_and_paths_relative_to_it(project):
    data = {"source": {"neutral": "actor.ply"}, "targets": [{"name": "hero", "neutral": "hero.ply", "scale": 1.5}],
            "shots": [{"files": ["shots/a.pc2", "shots/b.npy"]}], "output": {"pattern": "o/{shot}.mdd"}}
    (project / "m.json").write_text(json.dumps(data))
    m = batch.load_manifest(project / "m.json")
    assert [s.name for s in m.shots] == ["a", "b"] and m.shots[0].path == str(project / "shots" / "a.pc2")
    assert m.targets[0].options == {"scale": 1.5} and m.source.levels == 3
    assert m.output_path("a", "hero") == str(project / "o" / "a.mdd")
    assert m.backend == "scipy" and m.jobs() == [(m.shots[0], m.targets[0]), (m.shots[1], m.targets[0])]


@pytest.mark.parametrize("change, message", [
    ({"output": {"pattern": "out/{target}.pc2"}}, "must contain {shot}"),
    ({"output": {"pattern": "out/{shot}.pc2"}}, "must contain {target}"),
    ({"output": {"pattern": "out/{target}/{shot}_####.obj"}}, "one output file per shot"),
    ({"output": {"pattern": "out/{target}/{take}.pc2"}}, "only the fields"),
    ({"shots": [{"files": "takes/*.pc2"}]}, "matches no file"),
    ({"shots": [{"files": ["shots/a.pc2", "other/a.pc2"]}]}, "no such file"),
    ({"shots": [{"files": "shots/*", "targets": ["nobody"]}]}, "no target named nobody"),
    ({"targets": [{"name": "hero", "neutral": "hero.ply"}, {"name": "hero", "neutral": "villain.ply"}]},
     "appears twice"),
    ({"targets": [{"name": "hero", "neutral": "hero.ply", "detail": "local"}]}, "unknown key(s) detail"),
    ({"targets": [{"name": "hero", "neutral": "hero.ply", "scale": -1}]}, "positive number"),
    ({"options": {"device": "cuda", "backend": "scipy"}}, "CPU only"),
    ({"options": {"chunk_frames": 0}}, "positive integer"),
])
def test_manifest_errors_name_the_key(project, change, message):
    data = {"source": {"neutral": "actor.ply"},
            "targets": [{"name": "hero", "neutral": "hero.ply"}, {"name": "villain", "neutral": "villain.ply"}],
            "shots": [{"files": "shots/*"}], "output": {"pattern": "out/{target}/{shot}.pc2"}, **change}
    with pytest.raises(batch.ManifestError, match="batch.toml: .*" + message.replace("(", r"\(").replace(")", r"\)")
                       .replace("{", r"\{").replace("}", r"\}")):
        batch.parse_manifest(data, project / "batch.toml")


def test_target_of_another_topology_is_refused_before_any_work(project, ict):
    v, f = ict["neutral"], ict["faces"]
    keep = f[: len(f) // 2]
    used = np.unique(keep)
    remap = np.full(len(v), -1)
    remap[used] = np.arange(len(used))
    write_mesh(project / "villain.ply", v[used], remap[keep], overwrite=True)  # half the face: other topology
    with pytest.raises(ValueError, match="villain.ply: target 'villain' has another topology"):
        batch.run(project / "batch.toml", client=None)
    assert not (project / "out").exists()


def test_gpu_workers_are_pinned_and_carry_the_gpu_resource():
    spec = batch.worker_spec(cpu_workers=1, gpus=2)
    assert list(spec) == ["gpu-0", "gpu-1", "cpu-0"]
    assert [spec[f"gpu-{i}"]["options"]["env"]["CUDA_VISIBLE_DEVICES"] for i in range(2)] == ["0", "1"]
    assert all(spec[f"gpu-{i}"]["options"]["resources"] == {"GPU": 1} for i in range(2))
    assert "resources" not in spec["cpu-0"]["options"] and spec["cpu-0"]["options"]["host"] == "127.0.0.1"


def test_gpu_jobs_need_a_gpu_worker(project, client):
    _manifest(project, extra='device = "cuda"')
    with pytest.raises(ValueError, match="no worker of the cluster declares a GPU resource"):
        batch.run(project / "batch.toml", client=client)


def test_warp_plans_are_built_on_the_workers(project, client, reference):
    """backend = "warp": the plan holds Warp buffers that do not pickle; it travels as its recipe and
    each worker process builds it once (float32 output: 1e-5 of the coordinates, Warp's float32)."""
    _manifest(project, files='"shots/b.npy"', extra='backend = "warp"')
    report = batch.run(project / "batch.toml", client=client)
    assert report.ok and report.count("done") == 2
    for t in ("hero", "villain"):
        out = read_animation(project / "out" / t / "b.npy")
        ref = reference(t, _shot_file(project, "b"))
        assert out.dtype == np.float32
        np.testing.assert_allclose(out, ref, rtol=0, atol=1e-5 * np.abs(ref).max())
    plan = tasks.Plan("k", None, np.zeros((3, 3)), np.zeros((1, 3), np.int32), None, True, {"backend": "warp"},
                      _built=object())
    assert "_built" in plan.__getstate__() and plan.__getstate__()["_built"] is None


def test_target_of_another_topology_through_its_landmarks(project, client, ict_remesh3):
    """The Lee Perry-Smith scan (8838 vertices, bundled with its landmarks) beside a same-topology target:
    its plan (the correspondence, Remesh.transfer) is built once and its outputs are in its own topology,
    equal to the public pipeline run directly."""
    from warpwave.data import lee_perry_smith
    tv, tf, marks = lee_perry_smith()
    write_mesh(project / "lps.ply", tv, tf)
    (project / "lps_landmarks.json").write_text(json.dumps({k: int(i) for k, i in marks.items()}))
    text = (project / "batch.toml").read_text().replace(
        'name = "villain"\nneutral = "villain.ply"', 'name = "lps"\nneutral = "lps.ply"\nlandmarks = "lps_landmarks.json"')
    (project / "batch.toml").write_text(text.replace('files = "shots/*"', 'files = ["shots/b.npy", "shots/c.pc2"]'))
    report = batch.run(project / "batch.toml", client=client)
    assert _states(report) == {(s, t): "done" for s in "bc" for t in ("hero", "lps")}
    rt = ict_remesh3.retargeter(tv, tf, marks, details="local")
    for s in "bc":
        out = read_animation(project / "out" / "lps" / f"{s}.npy")
        assert out.shape[1:] == (len(tv), 3)
        _assert_close(out, rt.retarget(read_animation(_shot_file(project, s))))
    # the landmarks are an input of the record: touching them redoes the target's jobs only
    st = os.stat(project / "lps_landmarks.json")
    os.utime(project / "lps_landmarks.json", ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    rerun = batch.run(project / "batch.toml", client=client)
    assert {j for j, s in _states(rerun).items() if s == "done"} == {("b", "lps"), ("c", "lps")}


def test_a_source_that_cannot_be_remeshed_fails_every_job_once(project, client, monkeypatch):
    import warpwave.remesher

    def refuse(*args, **kwargs):
        raise ValueError("the mesh has 2 boundary components touching at vertex 7")
    monkeypatch.setattr(warpwave.remesher, "remesh", refuse)
    text = (project / "batch.toml").read_text()
    (project / "batch.toml").write_text(text.replace(f"levels = {LEVELS}", "levels = 2\nbase_faces = 77"))  # new key
    report = batch.run(project / "batch.toml", client=client)
    assert report.count("failed") == 6
    assert all("actor.ply: cannot remesh the source: the mesh has 2 boundary components" in j.reason
               for j in report.jobs)
    assert _files(project) == {"batch-report.json", "hero", "villain"}
