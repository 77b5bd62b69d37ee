"""``run(manifest)``: plan the (shot, target) jobs on this machine, run them on Dask, write the report."""
from __future__ import annotations

import contextlib
import glob
import hashlib
import json
import math
import os
import shutil
import time
import uuid
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np

from .. import __version__
from ..io import AnimationFileError, open_animation
from ..io.atomic import atomic_path
from . import records, tasks
from .cluster import GPU, gpu_workers, local_cluster
from .manifest import Manifest, ManifestError, TargetSpec, load_manifest

__all__ = ["run", "JobRecord", "BatchReport", "DEFAULT_REPORT"]

DEFAULT_REPORT = "batch-report.json"
_METHOD_DEFAULTS = {"scale": "length", "details": "global", "frames": "region", "residual": True}


@dataclass
class JobRecord:
    """One (shot, target) job. ``state``: pending, done, skipped, failed or cancelled; ``reason`` a
    one line for failed; ``frames`` the shot's frame count; ``seconds`` worker time spent on it this
    run, split in ``times`` (read, retarget, write); ``chunks`` the tasks it was split into."""
    shot: str
    target: str
    input: str
    output: str
    state: str = "pending"
    frames: int = 0
    seconds: float = 0.0
    reason: str | None = None
    chunks: int = 0
    times: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class BatchReport:
    """What a batch did: every job, the one-off steps (``plans``), wall ``seconds``, ``workers``."""
    manifest: str
    path: str
    jobs: list[JobRecord]
    seconds: float = 0.0
    workers: int = 0
    plans: list[dict] = field(default_factory=list)

    def count(self, state: str) -> int:
        return sum(j.state == state for j in self.jobs)

    @property
    def failed(self) -> list[JobRecord]:
        return [j for j in self.jobs if j.state == "failed"]

    @property
    def ok(self) -> bool:
        return all(j.state in ("done", "skipped") for j in self.jobs)

    def summary(self) -> dict:
        return {s: self.count(s) for s in ("done", "skipped", "failed", "cancelled")}

    def to_dict(self) -> dict:
        return {"manifest": self.manifest, "warpwave": __version__, "seconds": self.seconds,
                "workers": self.workers, "summary": self.summary(), "plans": self.plans,
                "jobs": [j.to_dict() for j in self.jobs]}

    def write(self) -> None:
        os.makedirs(os.path.dirname(self.path), exist_ok=True)
        with atomic_path(self.path, overwrite=True) as tmp:
            with open(tmp, "w", encoding="utf-8") as fh:
                json.dump(self.to_dict(), fh, indent=1)


Progress = Callable[[int, int, "JobRecord | None"], None]


# --- planning on the client -----------------------------------------------------------------------
def _digest(*parts) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(p.tobytes() if isinstance(p, np.ndarray) else json.dumps(p, sort_keys=True).encode())
        h.update(b"\0")
    return h.hexdigest()[:20]


@dataclass
class _Pair:
    """What the client knows of one target: its options and the cache keys of its one-off steps."""
    target: TargetSpec
    same_topology: bool
    landmarks: object
    options: dict             # passed to Remesh.retargeter
    recorded: dict            # the options a side file records
    remesh_key: str
    plan_key: str


def _pairs(m: Manifest, s_v: np.ndarray, s_f: np.ndarray) -> dict[str, _Pair]:
    """Read every target neutral (ValueError naming the file before any work)."""
    pairs = {}
    for t in m.targets:
        t_v, t_f = tasks.read_face(t.neutral, f"target neutral of {t.name!r}")
        same = len(t_v) == len(s_v) and t_f.shape == s_f.shape and np.array_equal(t_f, s_f)
        landmarks = None
        if not same:
            landmarks = _landmarks(m, t, len(t_v), len(s_v))
        method = {**_METHOD_DEFAULTS, **t.options}
        options = dict(method, backend=m.backend, device=m.device if m.backend == "warp" else None)
        remesh_key = _digest(s_v, s_f, [t.levels, t.base_faces, __version__])
        plan_key = _digest(t_v, t_f, [remesh_key, options, t.landmarks and records.fingerprint(t.landmarks, m.root),
                                      m.source.landmarks and records.fingerprint(m.source.landmarks, m.root)])
        recorded = dict(method, levels=t.levels, base_faces=t.base_faces, backend=m.backend)
        pairs[t.name] = _Pair(t, same, landmarks, options, recorded, remesh_key, plan_key)
    return pairs


def _landmarks(m: Manifest, t: TargetSpec, nt: int, ns: int) -> dict:
    """Landmarks for a target of another topology: ``{"target": ..., "source": ... or None}`` read with
    warpwave.io.read_landmarks (JSON ``{name: vertex index}``; the source's are built in for the ICT
    face), as ``warpwave retarget --target-landmarks`` reads them."""
    if t.landmarks is None:
        raise ManifestError(f"{t.neutral}: target {t.name!r} has another topology than the source "
                            f"{m.source.neutral} ({nt} against {ns} vertices, or other faces): give it "
                            f"landmarks = \"T.json\" ({{name: vertex index}}; for a source other than the ICT "
                            f"face also [source] landmarks)")
    try:
        from ..io import read_landmarks
    except ImportError:
        raise ManifestError(f"{t.neutral}: target {t.name!r} has another topology than the source "
                            f"{m.source.neutral}; this warpwave cannot read landmarks (warpwave.io.read_landmarks) "
                            f"and retargets onto the source's topology only") from None

    def read(path):
        try:
            return read_landmarks(path)
        except (OSError, ValueError) as e:
            raise ManifestError(f"{path}: cannot read landmarks: {tasks.one_line(e)}") from None
    return {"target": read(t.landmarks), "source": None if m.source.landmarks is None else read(m.source.landmarks)}


@dataclass
class _Shot:
    frames: int = 0
    frame_rate: float | None = None
    reason: str | None = None


def _inspect_shot(path: str, num_vertices: int, source: str) -> _Shot:
    """The shot's header (frames, frame rate), or the reason it cannot be retargeted."""
    try:
        with open_animation(path) as r:
            n, nv, rate = r.num_frames, r.num_vertices, r.frame_rate
    except (AnimationFileError, ValueError, OSError) as e:
        return _Shot(reason=tasks.one_line(e))
    if nv != num_vertices:
        return _Shot(n, rate, f"{path}: animation has {nv} vertices but the source neutral {source} has "
                              f"{num_vertices}")
    if n == 0:
        return _Shot(0, rate, f"{path}: animation has no frames")
    return _Shot(n, rate)


def _default_report(jobs: list[JobRecord]) -> str:
    folders = sorted({os.path.dirname(j.output) for j in jobs})
    return os.path.join(os.path.commonpath(folders), DEFAULT_REPORT)


def _parts_dir(output: str) -> str:
    folder, name = os.path.split(output)
    return os.path.join(folder, f".{name}.parts")


def _clean_leftovers(output: str) -> None:
    """Remove a job's part files and the hidden temporaries a killed writer may have left
    (``.<name>.*.part*``, see warpwave.io.atomic); never the output itself."""
    shutil.rmtree(_parts_dir(output), ignore_errors=True)
    folder, name = os.path.split(output)
    for p in glob.glob(os.path.join(glob.escape(folder), f".{glob.escape(name)}.*.part*")):
        with contextlib.suppress(OSError):
            os.remove(p)


def _chunk_bounds(frames: int, chunk_frames: int) -> list[tuple[int, int]]:
    k = max(1, math.ceil(frames / chunk_frames))
    edges = np.linspace(0, frames, k + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


# --- running on Dask ------------------------------------------------------------------------------
@contextlib.contextmanager
def _client(client, scheduler: str | None, workers: int | None, gpu: bool):
    if client is not None:
        yield client
        return
    from distributed import Client
    if scheduler is not None:
        try:
            c = Client(scheduler, set_as_default=False, timeout=30)
        except (OSError, TimeoutError, ValueError) as e:
            raise ValueError(f"{scheduler}: cannot connect to the Dask scheduler ({tasks.one_line(e)})") from None
        with c:
            yield c
        return
    with local_cluster(workers, gpu=gpu) as cluster, Client(cluster, set_as_default=False) as c:
        yield c


class _Execution:
    """The futures of one batch and the bookkeeping as they complete."""

    def __init__(self, client, m: Manifest, pairs: dict[str, _Pair], progress: Progress | None):
        self.client, self.m, self.pairs, self.progress = client, m, pairs, progress
        self.token = uuid.uuid4().hex[:8]
        self.role = {}            # future key -> (job, "chunk" | "job")
        self.accounted = {}       # id(job) -> frames counted in the progress so far
        self.done_frames = 0
        self.total_frames = 0
        self.plan_futures = {}
        self.plan_summaries = {}
        self.resources = {GPU: 1} if m.device == "cuda" else None

    def submit_plans(self, pending: list[JobRecord]) -> None:
        remeshes = {}
        for name in dict.fromkeys(j.target for j in pending):
            p = self.pairs[name]
            if p.remesh_key not in remeshes:
                remeshes[p.remesh_key] = self.client.submit(
                    tasks.remesh_source, p.remesh_key, self.m.source.neutral, p.target.levels, p.target.base_faces,
                    self.m.cache, self.m.source.allow_bad_remesh, key=f"warpwave-remesh-{p.remesh_key}",
                    retries=self.m.retries)
            self.plan_futures[name] = self.client.submit(
                tasks.build_plan, p.plan_key, remeshes[p.remesh_key], p.target.neutral, p.landmarks,
                p.same_topology, p.options, self.m.cache, key=f"warpwave-plan-{p.plan_key}", retries=self.m.retries)
            self.plan_summaries[name] = self.client.submit(tasks.plan_summary, self.plan_futures[name],
                                                           key=f"warpwave-{self.token}-plan-{name}")

    def submit_job(self, i: int, job: JobRecord, shot: _Shot, record: dict) -> list:
        m, plan = self.m, self.plan_futures[job.target]
        kw = dict(retries=m.retries, resources=self.resources)
        os.makedirs(os.path.dirname(job.output), exist_ok=True)
        _clean_leftovers(job.output)
        bounds = _chunk_bounds(shot.frames, m.chunk_frames)
        job.chunks = len(bounds)
        self.total_frames += shot.frames
        self.accounted[id(job)] = 0
        base = f"warpwave-{self.token}-{i}-{job.shot}-{job.target}"
        if len(bounds) == 1:
            f = self.client.submit(tasks.retarget_range, plan,
                                   tasks.ChunkSpec(job.input, shot.frames, 0, shot.frames, job.output, m.io_frames,
                                                   record), key=f"{base}-all", **kw)
            self.role[f.key] = (job, "job")
            return [f]
        parts_dir = _parts_dir(job.output)
        os.makedirs(parts_dir)
        parts = [os.path.join(parts_dir, f"{a:012d}.npy") for a, _ in bounds]
        chunks = [self.client.submit(tasks.retarget_range, plan,
                                     tasks.ChunkSpec(job.input, shot.frames, a, b, part, m.io_frames),
                                     key=f"{base}-{a}", **kw)
                  for (a, b), part in zip(bounds, parts)]
        spec = tasks.JobSpec(job.input, job.output, tuple(parts), shot.frames, shot.frame_rate, m.io_frames, record)
        # the writer first once its parts are there: parts are removed as early as possible
        f = self.client.submit(tasks.assemble, plan, spec, *chunks, key=f"{base}-assemble", priority=10,
                               retries=m.retries)
        for c in chunks:
            self.role[c.key] = (job, "chunk")
        self.role[f.key] = (job, "job")
        return chunks + [f]

    def _count(self, job: JobRecord, frames: int, final: bool) -> None:
        if final:
            frames = job.frames - self.accounted[id(job)]
        self.accounted[id(job)] += frames
        self.done_frames += frames
        if self.progress is not None:
            self.progress(self.done_frames, self.total_frames, job if final else None)

    def finish(self, future) -> None:
        job, role = self.role[future.key]
        if future.status == "finished":
            result = future.result()
        else:   # raised after its retries, or its worker kept dying (KilledWorker), or a dependency did
            e = future.exception()
            result = {"ok": False, "reason": f"{type(e).__name__}: {tasks.one_line(e)}"}
        if role == "chunk":
            if result["ok"]:
                self._count(job, result["frames"], final=False)
            return
        times = {k: round(result.get(k, 0.0), 6) for k in ("read", "retarget", "write")}
        job.times, job.seconds = times, round(sum(times.values()), 6)
        if result["ok"]:
            job.state = "done"
        else:
            job.state, job.reason = "failed", result["reason"]
        _clean_leftovers(job.output)
        self._count(job, 0, final=True)

    def plans(self) -> list[dict]:
        return [dict(f.result(), target=name) for name, f in self.plan_summaries.items() if f.status == "finished"]


def run(manifest, client=None, *, workers: int | None = None, scheduler: str | None = None,
        report: str | None = None, force: bool = False, progress: Progress | None = None) -> BatchReport:
    """Retarget every shot of ``manifest`` onto every target; see :mod:`warpwave.batch`.

    manifest : a path (TOML or JSON) or a :class:`Manifest`.
    client : a ``distributed.Client`` to run on (left open); else ``scheduler`` (an address such as
        ``tcp://host:8786``) is attached to, else a local cluster of ``workers`` (default one per core;
        one per GPU for ``device = "cuda"``) is started and closed again.
    report : the report JSON (default: the manifest's ``[output] report``, else ``batch-report.json``
        in the outputs' common folder).
    force : redo every job, even those whose output is up to date.
    progress : called as ``progress(frames_done, frames_total, job)`` when a chunk of frames is done
        (``job`` None) and when a job ends (``job`` the :class:`JobRecord`, skipped ones included,
        before anything is submitted).

    Returns the :class:`BatchReport` (also written as JSON). Raises ValueError (a ManifestError or an
    AnimationFileError naming the file) for a bad manifest, source or target before any work; a bad
    shot only fails its own jobs. A KeyboardInterrupt cancels the rest, writes the report (unfinished
    jobs ``cancelled``) and is raised again; a rerun then redoes only those.
    """
    t0 = time.perf_counter()
    m = manifest if isinstance(manifest, Manifest) else load_manifest(manifest)
    s_v, s_f = tasks.read_face(m.source.neutral, "source neutral")
    pairs = _pairs(m, s_v, s_f)
    num_source = len(s_v)
    shots = {s.path: _inspect_shot(s.path, num_source, m.source.neutral) for s in m.shots}
    fmt_limit = _frame_limit(m)
    jobs, work = [], []
    for s, t in m.jobs():
        job = JobRecord(shot=s.name, target=t.name, input=s.path, output=m.output_path(s.name, t.name))
        jobs.append(job)
        info = shots[s.path]
        job.frames = info.frames
        inputs = {"shot": s.path, "source": m.source.neutral, "source_landmarks": m.source.landmarks,
                  "target": t.neutral, "target_landmarks": t.landmarks}
        record = json.loads(json.dumps(records.producer(inputs, pairs[t.name].recorded, m.root, __version__)))
        if info.reason is None and fmt_limit is not None and info.frames > fmt_limit:
            info = _Shot(info.frames, info.frame_rate, f"{job.output}: this format stores at most {fmt_limit} "
                                                       f"frames and {s.path} has {info.frames}")
        if info.reason is not None:
            job.state, job.reason = "failed", info.reason
        elif not force and (done := records.is_up_to_date(job.output, record)) is not None:
            job.state = "skipped"
        elif not force and os.path.lexists(job.output) and records.read_side_file(job.output) is None:
            job.state, job.reason = "failed", (f"{job.output}: exists and was not written by warpwave batch "
                                               "(no side file); pass --force to replace it")
        else:
            work.append((job, info, record))
    out = BatchReport(manifest=m.path, path=os.path.abspath(report or m.report or _default_report(jobs)), jobs=jobs)
    if progress is not None:
        for j in jobs:
            if j.state != "pending":
                progress(0, sum(i.frames for _, i, _ in work), j)
    try:
        if work:
            with _client(client, scheduler, workers, m.device == "cuda") as c:
                out.workers = len(c.scheduler_info().get("workers", {}))
                if m.device == "cuda" and gpu_workers(c) == 0:
                    raise ValueError(f"{m.path}: device = \"cuda\" but no worker of the cluster declares a "
                                     f"{GPU} resource (start GPU workers with --resources {GPU}=1)")
                _execute(c, m, pairs, work, progress, out)
    except BaseException:
        if out.count("cancelled"):          # stopped while running: say what was finished
            out.seconds = round(time.perf_counter() - t0, 3)
            with contextlib.suppress(Exception):
                out.write()
        raise
    out.seconds = round(time.perf_counter() - t0, 3)
    out.write()
    return out


def _frame_limit(m: Manifest) -> int | None:
    from ..io import detect_format
    if detect_format(m.output_pattern.format(shot="s", target="t")) == "glb":
        from ..io.gltf import MAX_FRAMES
        return MAX_FRAMES
    return None


def _execute(c, m: Manifest, pairs, work, progress, out: BatchReport) -> None:
    from distributed import as_completed

    ex = _Execution(c, m, pairs, progress)
    futures = []
    try:
        ex.submit_plans([j for j, _, _ in work])
        for i, (job, info, record) in enumerate(work):
            futures += ex.submit_job(i, job, info, record)
        for f in as_completed(futures, loop=c.loop):
            ex.finish(f)
        out.plans = ex.plans()
    except BaseException:
        c.cancel(futures + list(ex.plan_futures.values()) + list(ex.plan_summaries.values()))
        for job, _, _ in work:
            if job.state == "pending":
                job.state = "cancelled"
                _clean_leftovers(job.output)
        raise
