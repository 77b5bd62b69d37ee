"""The functions Dask runs on the workers. Module-level and importable (workers start by spawn).

- :func:`remesh_source`: the source remesh, once per (source, levels, base size);
- :func:`build_plan`: the :class:`~warpwave.pipeline.FaceRetargeter` of one (source, target) pair;
- :func:`retarget_range`: frames ``start:stop`` of one shot, read, retargeted and written (the whole
  shot straight into its output when it fits one task, else into a part file);
- :func:`assemble`: the parts of a split shot, in frame order, streamed into its one output.

Both expensive steps are results of one Dask task each, which the shot tasks take as arguments:
Dask moves the result to each worker that needs it once and keeps it there, so they are computed once
per pair and never per shot. A worker process also keeps the last few of them by content key
(:func:`cached`), so a long-lived cluster (``--scheduler``) reuses them across batches.

A bad input (an unreadable file, a NaN frame, a wrong vertex count) is not an exception for Dask: it
is returned as ``{"ok": False, "reason": ...}`` so it is not retried (it would fail again) and the
report names the file and frame. Anything else raised (an I/O hiccup, memory) is retried by Dask;
a killed worker's tasks are rescheduled by Dask. Outputs are written atomically, so neither leaves a
partial file under an output name.
"""
from __future__ import annotations

import collections
import contextlib
import os
import pickle
import shutil
import threading
import time
from dataclasses import dataclass

import numpy as np

from ..io import AnimationFileError, AnimationWriter, open_animation
from ..io.atomic import atomic_path
from . import records

__all__ = ["remesh_source", "build_plan", "retarget_range", "assemble", "Plan", "ChunkSpec", "JobSpec",
           "cached", "clear_cache", "BUILDS", "read_face"]

CACHE_SIZE = 8                          # remeshes and plans kept per worker process
_cache: "collections.OrderedDict[str, object]" = collections.OrderedDict()
_lock = threading.Lock()
BUILDS: collections.Counter = collections.Counter()   # expensive builds run in this process, by kind


def cached(key: str, build):
    """``build()`` once per ``key`` in this process (least recently used of ``CACHE_SIZE`` kept)."""
    with _lock:
        if key in _cache:
            _cache.move_to_end(key)
            return _cache[key]
    value = build()
    with _lock:
        _cache[key] = value
        while len(_cache) > CACHE_SIZE:
            _cache.popitem(last=False)
    return value


def clear_cache() -> None:
    """Forget this process's remeshes and plans (and the build counts)."""
    with _lock:
        _cache.clear()
    BUILDS.clear()


def disk_cached(folder: str | None, name: str, build):
    """``build()`` once per ``name`` in the cache ``folder`` (None: no disk cache): a pickle written
    atomically, read back by later batches (a new local cluster per ``warpwave batch`` call would
    otherwise remesh and plan again on every rerun). The name holds a hash of every input and the
    warpwave version; an unreadable entry is rebuilt. Pickles run code when loaded: the folder must be
    one only you write to (the default is beside the manifest)."""
    if folder is None:
        return build()
    path = os.path.join(folder, name + ".pickle")
    try:
        with open(path, "rb") as fh:
            return pickle.load(fh)
    except FileNotFoundError:
        pass
    except Exception:  # noqa: BLE001 - a corrupt or stale entry: rebuild it
        with contextlib.suppress(OSError):
            os.remove(path)
    value = build()
    with contextlib.suppress(OSError):
        os.makedirs(folder, exist_ok=True)
        with atomic_path(path, overwrite=True) as tmp, open(tmp, "wb") as fh:
            pickle.dump(value, fh, protocol=pickle.HIGHEST_PROTOCOL)
    return value


def one_line(e: BaseException) -> str:
    return " ".join(str(e).split()) or type(e).__name__


def read_face(path: str, what: str) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) float64, faces (F, 3) int32) of a mesh file, finite and with faces, or a
    ValueError naming the file."""
    from ..io import read_mesh
    v, f = read_mesh(path)
    if f is None or len(f) == 0:
        raise AnimationFileError(path, f"the {what} has no faces")
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        raise AnimationFileError(path, f"the {what}'s vertex {int(np.flatnonzero(bad)[0])} is not finite")
    return np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int32)


# --- the expensive one-off work -------------------------------------------------------------------
@dataclass(frozen=True)
class Broken:
    """A one-off step that failed on its input (e.g. a mesh the remesher refuses): every job that needs
    it fails with ``reason``, without retries."""
    reason: str


def remesh_source(key: str, path: str, levels: int, base_faces: int | None, cache_dir: str | None = None,
                  allow_bad_remesh: bool = False):
    """The :class:`~warpwave.Remesh` of the source neutral ``path`` (cached by ``key`` in this process
    and in ``cache_dir``), or Broken. A semi-regular source (as warpwave writes it) is its own remesh,
    as in ``warpwave retarget``; a remesh whose quality check failed is Broken unless
    ``allow_bad_remesh``."""
    def build():
        from ..hierarchy import Hierarchy
        from ..remesher import remesh, semi_regular_remesh
        v, f = read_face(path, "source neutral")
        h = Hierarchy.from_finest(f)
        if h is not None:
            return semi_regular_remesh(h, v)
        BUILDS["remesh"] += 1
        # no warning on the worker: a failed quality check becomes the jobs' reason below
        return remesh(v, f, levels=levels, base_faces=base_faces, warn=False)
    try:
        rm = cached(key, lambda: disk_cached(cache_dir, f"remesh-{key}", build))
    except ValueError as e:
        return Broken(f"{path}: cannot remesh the source: {one_line(e)}")
    q = rm.quality
    if q is not None and not getattr(q, "ok", True) and not allow_bad_remesh:
        reasons = "; ".join(getattr(q, "reasons", []) or ["quality check failed"])
        return Broken(f"{path}: the remesh is not good enough ({reasons}); try base_faces or levels, or "
                      f"allow_bad_remesh = true in [source]")
    return rm


@dataclass
class Plan:
    """One (source, target) pair ready to retarget: ``get()`` -> the FaceRetargeter.

    A SciPy plan travels between workers as it is (pickled once per worker). A Warp plan holds
    device buffers that do not pickle: it travels as its recipe (the source remesh, the target
    neutral and the options) and is built once in each worker process that uses it (cached by key).
    """
    key: str
    remesh: object
    target_vertices: np.ndarray
    target_faces: np.ndarray
    landmarks: object
    same_topology: bool
    options: dict
    seconds: float = 0.0
    error: str | None = None
    cache_dir: str | None = None
    _built: object = None

    @property
    def num_source_vertices(self) -> int:
        return int(self.remesh.num_original) if not isinstance(self.remesh, Broken) else -1

    @property
    def num_target_vertices(self) -> int:
        return int(len(self.target_vertices))

    def _build(self):
        BUILDS["plan"] += 1
        if self.same_topology:         # the vertices correspond by index
            return self.remesh.retargeter(self.target_vertices, **self.options)
        # another topology: corresponded through landmarks (Remesh.transfer), once per pair
        return self.remesh.retargeter(self.target_vertices, self.target_faces, self.landmarks["target"],
                                      transfer_options={"source_landmarks": self.landmarks["source"]},
                                      **self.options)

    def get(self):
        if self.error is not None:
            raise ValueError(self.error)
        if self._built is None:
            warp = self.options.get("backend") == "warp"     # device buffers: never pickled
            self._built = cached(self.key, self._build if warp else
                                 lambda: _disk_plan(self.cache_dir, self.key, self._build))
        return self._built

    def _hierarchy(self):
        """The Hierarchy object the built retargeter uses (one read from the disk cache has its own)."""
        return self._built.retargeter.hierarchy if self._built is not None else self.remesh.hierarchy

    def __getstate__(self):
        state = dict(self.__dict__)
        if self.options.get("backend") == "warp":
            state["_built"] = None
        elif not isinstance(self.remesh, Broken):
            state["_wavelet_operators"] = wavelet_operators(self._hierarchy())
        return state

    def __setstate__(self, state):
        operators = state.pop("_wavelet_operators", None)
        self.__dict__.update(state)
        if operators is not None:
            restore_wavelet_operators(self._hierarchy(), operators)


# The wavelet update operators are cached per Hierarchy object (warpwave.wavelets), not on it: an
# unpickled plan would rebuild them on its first frames (measured on the ICT face at 2 levels: the first
# 20 frames 3.7 s instead of 0.08 s). They travel with a pickled plan and are put back under the
# unpickled hierarchy.
def wavelet_operators(h) -> dict:
    from .. import wavelets
    return {"alpha": dict(wavelets._entry(h)["alpha"])}


def restore_wavelet_operators(h, operators: dict) -> None:
    from .. import wavelets
    wavelets._entry(h)["alpha"].update(operators["alpha"])


def _disk_plan(folder: str | None, key: str, build):
    """A SciPy FaceRetargeter through the disk cache, with its wavelet operators."""
    def build_with_operators():
        rt = build()
        return rt, wavelet_operators(rt.retargeter.hierarchy)
    rt, operators = disk_cached(folder, f"plan-{key}", build_with_operators)
    restore_wavelet_operators(rt.retargeter.hierarchy, operators)
    return rt


def build_plan(key: str, remesh, target_path: str, landmarks, same_topology: bool, options: dict,
               cache_dir: str | None = None) -> Plan:
    """The retargeting plan from the source remesh to the target neutral ``target_path``."""
    t = time.perf_counter()
    v, f = read_face(target_path, "target neutral")
    plan = Plan(key, remesh, v, f, landmarks, same_topology, dict(options), cache_dir=cache_dir)
    if isinstance(remesh, Broken):
        plan.error = remesh.reason
    elif options.get("backend") != "warp":
        try:
            plan.get()      # built here, once; the workers receive it built
        except ValueError as e:
            plan.error = f"{target_path}: cannot build the retargeting plan: {one_line(e)}"
    plan.seconds = time.perf_counter() - t
    return plan


def plan_summary(plan: Plan) -> dict:
    """What the report says of a plan (the plan itself stays on the workers)."""
    return {"seconds": round(plan.seconds, 6), "error": plan.error}


# --- per shot -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ChunkSpec:
    """Frames ``start:stop`` of shot file ``input`` (``frames`` in all, checked against the file) go to
    ``dest``; ``record`` (a producer record) is written beside ``dest`` when it is the final output."""
    input: str
    frames: int
    start: int
    stop: int
    dest: str
    io_frames: int
    record: dict | None = None


@dataclass(frozen=True)
class JobSpec:
    """A split shot: its parts (``parts``, in frame order) are assembled into ``output``."""
    input: str
    output: str
    parts: tuple[str, ...]
    frames: int
    frame_rate: float | None
    io_frames: int
    record: dict


def _failed(reason: str, **times) -> dict:
    return {"ok": False, "reason": reason, **times}


def retarget_range(plan: Plan, chunk: ChunkSpec) -> dict:
    """Read, retarget and write frames ``chunk.start:chunk.stop``; returns ``{"ok", "frames", "read",
    "retarget", "write"}`` (seconds) or ``{"ok": False, "reason"}`` for a bad input."""
    times = {"read": 0.0, "retarget": 0.0, "write": 0.0}
    try:
        rt = plan.get()          # raises ValueError (a bad source or target): every job of the pair fails
        with open_animation(chunk.input) as reader:
            if reader.num_vertices != plan.num_source_vertices:
                return _failed(f"{chunk.input}: animation has {reader.num_vertices} vertices but the source "
                               f"neutral has {plan.num_source_vertices}")
            if reader.num_frames != chunk.frames:
                return _failed(f"{chunk.input}: changed while the batch ran ({reader.num_frames} frames, "
                               f"{chunk.frames} when it started)")
            w = AnimationWriter(chunk.dest, plan.num_target_vertices, overwrite=True,
                                frame_rate=reader.frame_rate, faces=plan.target_faces)
            with w:
                for a in range(chunk.start, chunk.stop, chunk.io_frames):
                    t0 = time.perf_counter()
                    x = reader.read(a, min(a + chunk.io_frames, chunk.stop))
                    t1 = time.perf_counter()
                    y = rt.retarget(x)
                    t2 = time.perf_counter()
                    w.write(y)
                    times["read"] += t1 - t0
                    times["retarget"] += t2 - t1
                    times["write"] += time.perf_counter() - t2
                t3 = time.perf_counter()
            times["write"] += time.perf_counter() - t3          # the close: flush, fsync, rename
        if chunk.record is not None:
            records.write_side_file(chunk.dest, chunk.record, chunk.frames)
    except (AnimationFileError, ValueError) as e:
        return _failed(one_line(e), **times)
    return {"ok": True, "frames": chunk.stop - chunk.start, **times}


def assemble(plan: Plan, job: JobSpec, *results: dict) -> dict:
    """Stream the parts of a split shot into its output (atomic), record it, remove the parts.

    ``results`` are the parts' :func:`retarget_range` results in frame order; the first failure, if
    any, is the job's (and no output is written)."""
    parts_dir = os.path.dirname(job.parts[0])
    times = {k: sum(r.get(k, 0.0) for r in results) for k in ("read", "retarget", "write")}
    bad = [r for r in results if not r["ok"]]
    if bad:
        shutil.rmtree(parts_dir, ignore_errors=True)
        return _failed(bad[0]["reason"], **times)
    t = time.perf_counter()
    try:
        with AnimationWriter(job.output, plan.num_target_vertices, overwrite=True, frame_rate=job.frame_rate,
                             faces=plan.target_faces) as w:
            for part in job.parts:
                with open_animation(part) as r:
                    for c in r.iter_chunks(job.io_frames):
                        w.write(c)
        if w.num_frames != job.frames:      # a reader/writer bug, never a bad input
            raise AssertionError(f"{job.output}: assembled {w.num_frames} frames of {job.frames}")
        records.write_side_file(job.output, job.record, job.frames)
    except (AnimationFileError, ValueError) as e:
        shutil.rmtree(parts_dir, ignore_errors=True)
        return _failed(one_line(e), **times)
    # Anything else raised keeps the parts for Dask's retry (the client removes them at the end).
    shutil.rmtree(parts_dir, ignore_errors=True)
    times["write"] += time.perf_counter() - t
    return {"ok": True, "frames": job.frames, **times}
