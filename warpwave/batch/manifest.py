"""The batch manifest: which shots go onto which targets, with which options, written where.

A manifest is TOML (``.toml``) or JSON (``.json``) with the same keys; relative paths are relative to
the manifest's folder. See :mod:`warpwave.batch` for the schema. :func:`load_manifest` checks every
key and value before any work starts and raises :class:`ManifestError` (a ValueError) naming the file
and the key.
"""
from __future__ import annotations

import glob
import json
import os
import string
import sys
from dataclasses import dataclass, field

__all__ = ["Manifest", "SourceSpec", "TargetSpec", "ShotSpec", "ManifestError", "load_manifest", "parse_manifest",
           "OUTPUT_FORMATS"]

# One output file per shot: the single-file animation formats of warpwave.io.
OUTPUT_FORMATS = ("pc2", "mdd", "npy", "npz", "usd", "glb")

_TOP = {"source", "targets", "shots", "output", "options"}
_SOURCE = {"neutral", "landmarks", "levels", "base_faces", "allow_bad_remesh"}
_METHOD = {"scale", "details", "frames", "residual"}           # FaceRetargeter options a target may set
_TARGET = {"name", "neutral", "landmarks", "levels", "base_faces"} | _METHOD
_SHOT = {"files", "targets"}
_OUTPUT = {"pattern", "report"}
_OPTIONS = {"backend", "device", "chunk_frames", "io_frames", "retries", "cache"} | _METHOD

DEFAULT_CHUNK_FRAMES = 1000   # frames per task: a longer shot is split over several workers
DEFAULT_IO_FRAMES = 128       # frames read, retargeted and written at a time inside one task
DEFAULT_RETRIES = 2           # Dask retries of a task that raised (not of a bad input: that fails at once)
DEFAULT_CACHE = ".warpwave-cache"   # remeshes and plans kept for later batches, beside the manifest


class ManifestError(ValueError):
    """A problem with the manifest: ``<manifest>: <key>: <problem>``."""


@dataclass(frozen=True)
class SourceSpec:
    """The source face: its neutral mesh (path), optional landmarks file, remesh levels and base size."""
    neutral: str
    landmarks: str | None = None
    levels: int = 3
    base_faces: int | None = None
    allow_bad_remesh: bool = False


@dataclass(frozen=True)
class TargetSpec:
    """One character: name (used in output paths), neutral mesh path, optional landmarks, the remesh
    levels / base size of the source it uses, and the retargeting options (scale, details, frames,
    residual) passed to :meth:`warpwave.Remesh.retargeter`."""
    name: str
    neutral: str
    landmarks: str | None
    levels: int
    base_faces: int | None
    options: dict = field(default_factory=dict)


@dataclass(frozen=True)
class ShotSpec:
    """One animation file of the source's topology; ``name`` is its file stem; ``targets`` the names of
    the targets it goes onto (None: all)."""
    name: str
    path: str
    targets: tuple[str, ...] | None = None


@dataclass(frozen=True)
class Manifest:
    """A parsed manifest, paths made absolute. ``jobs()`` lists its (shot, target) pairs."""
    path: str
    root: str
    source: SourceSpec
    targets: tuple[TargetSpec, ...]
    shots: tuple[ShotSpec, ...]
    output_pattern: str
    report: str | None
    backend: str
    device: str
    chunk_frames: int
    io_frames: int
    retries: int
    cache: str | None = None

    def output_path(self, shot: str, target: str) -> str:
        return os.path.join(self.root, self.output_pattern.format(shot=shot, target=target))

    def jobs(self) -> list[tuple[ShotSpec, TargetSpec]]:
        """Every (shot, target) pair, shots in manifest order, targets in manifest order."""
        return [(s, t) for s in self.shots for t in self.targets if s.targets is None or t.name in s.targets]


def _load_toml(text: str, path: str) -> dict:
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.10
        import tomli as tomllib
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ManifestError(f"{path}: not valid TOML: {e}") from None


def load_manifest(path) -> Manifest:
    """Read and check a manifest file (TOML, or JSON for a ``.json`` name)."""
    path = os.path.abspath(os.fspath(path))
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except FileNotFoundError:
        raise ManifestError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ManifestError(f"{path}: cannot read: {getattr(e, 'strerror', None) or e}") from None
    if path.lower().endswith(".json"):
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise ManifestError(f"{path}: not valid JSON: {e}") from None
    else:
        data = _load_toml(text, path)
    return parse_manifest(data, path)


class _Checker:
    """Helpers that raise ManifestError naming the manifest and the key."""

    def __init__(self, path: str):
        self.path = path
        self.root = os.path.dirname(path)

    def fail(self, where: str, problem: str):
        raise ManifestError(f"{self.path}: {where}: {problem}")

    def table(self, value, where: str, allowed: set) -> dict:
        if not isinstance(value, dict):
            self.fail(where, f"expected a table, got {type(value).__name__}")
        unknown = sorted(set(value) - allowed)
        if unknown:
            self.fail(where, f"unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}")
        return value

    def string(self, value, where: str) -> str:
        if not isinstance(value, str) or not value:
            self.fail(where, f"expected a non-empty string, got {value!r}")
        return value

    def file(self, value, where: str) -> str:
        p = os.path.join(self.root, self.string(value, where))
        if not os.path.exists(p):
            self.fail(where, f"{p}: no such file")
        return p

    def positive_int(self, value, where: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            self.fail(where, f"expected a positive integer, got {value!r}")
        return value

    def method(self, table: dict, where: str) -> dict:
        """The retargeting options present in ``table``, checked."""
        out = {}
        if "scale" in table:
            s = table["scale"]
            ok = s in ("length", "area") or (not isinstance(s, bool) and isinstance(s, (int, float))
                                             and s > 0 and s == s and s != float("inf"))
            if not ok:
                self.fail(f"{where}.scale", f"expected 'length', 'area' or a positive number, got {s!r}")
            out["scale"] = float(s) if not isinstance(s, str) else s
        for key, choices in (("details", ("global", "local")), ("frames", ("region", "principal", "edge"))):
            if key in table:
                if table[key] not in choices:
                    self.fail(f"{where}.{key}", f"expected one of {', '.join(choices)}, got {table[key]!r}")
                out[key] = table[key]
        if "residual" in table:
            if not isinstance(table["residual"], bool):
                self.fail(f"{where}.residual", f"expected true or false, got {table['residual']!r}")
            out["residual"] = table["residual"]
        return out


def _shot_files(c: _Checker, entry: dict, where: str) -> list[str]:
    files = entry.get("files")
    if files is None:
        c.fail(where, "missing key 'files' (a glob or a list of paths)")
    items = [files] if isinstance(files, str) else files
    if not isinstance(items, list) or not items:
        c.fail(f"{where}.files", f"expected a glob or a non-empty list of paths, got {files!r}")
    out = []
    for i, item in enumerate(items):
        p = os.path.join(c.root, c.string(item, f"{where}.files[{i}]"))
        if glob.has_magic(p):
            matches = sorted(glob.glob(p))
            if not matches:
                c.fail(f"{where}.files", f"{p}: the glob matches no file")
            out.extend(matches)
        elif not os.path.exists(p):
            c.fail(f"{where}.files", f"{p}: no such file")
        else:
            out.append(p)
    return out


def _shot_name(path: str) -> str:
    return os.path.splitext(os.path.basename(os.path.normpath(path)))[0]


def _check_pattern(c: _Checker, pattern: str, multiple_targets: bool) -> str:
    fields = set()
    try:
        for _, name, spec, conv in string.Formatter().parse(pattern):
            if name is not None:
                if name not in ("shot", "target") or spec or conv:
                    c.fail("output.pattern", f"only the fields {{shot}} and {{target}} are allowed, got {{{name}}}")
                fields.add(name)
    except ValueError as e:
        c.fail("output.pattern", f"not a valid pattern: {e}")
    if "shot" not in fields:
        c.fail("output.pattern", "must contain {shot} (one output file per shot)")
    if multiple_targets and "target" not in fields:
        c.fail("output.pattern", "must contain {target} when there are several targets")
    from ..io import detect_format
    try:
        fmt = detect_format(pattern.format(shot="shot", target="target"))
    except ValueError as e:
        c.fail("output.pattern", str(e))
    if fmt not in OUTPUT_FORMATS or "#" in os.path.basename(pattern):
        c.fail("output.pattern", f"one output file per shot: use one of .pc2, .mdd, .npy, .npz, .usd, .glb "
                                 f"(not a frame sequence), got {pattern!r}")
    return pattern


def parse_manifest(data: dict, path: str) -> Manifest:
    """Check the decoded manifest ``data`` (from the file ``path``, whose folder roots relative paths)."""
    path = os.path.abspath(os.fspath(path))
    c = _Checker(path)
    c.table(data, "manifest", _TOP)
    for key in ("source", "targets", "shots", "output"):
        if key not in data:
            c.fail("manifest", f"missing [{key}]" if key in ("source", "output") else f"missing [[{key}]]")

    opts = c.table(data.get("options", {}), "options", _OPTIONS)
    defaults = c.method(opts, "options")
    backend = opts.get("backend", "auto")
    if backend not in ("auto", "scipy", "warp"):
        c.fail("options.backend", f"expected auto, scipy or warp, got {backend!r}")
    device = opts.get("device", "cpu")
    if device not in ("cpu", "cuda"):
        c.fail("options.device", f"expected cpu or cuda (each GPU worker is pinned to its own GPU), got {device!r}")
    if backend == "auto":
        backend = "scipy" if device == "cpu" else "warp"
    if backend == "scipy" and device != "cpu":
        c.fail("options.backend", "scipy runs on the CPU only; use backend = \"warp\" with device = \"cuda\"")
    chunk_frames = c.positive_int(opts.get("chunk_frames", DEFAULT_CHUNK_FRAMES), "options.chunk_frames")
    io_frames = c.positive_int(opts.get("io_frames", DEFAULT_IO_FRAMES), "options.io_frames")
    retries = opts.get("retries", DEFAULT_RETRIES)
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        c.fail("options.retries", f"expected an integer >= 0, got {retries!r}")

    src = c.table(data["source"], "source", _SOURCE)
    if "neutral" not in src:
        c.fail("source", "missing key 'neutral'")
    source = SourceSpec(
        neutral=c.file(src["neutral"], "source.neutral"),
        landmarks=c.file(src["landmarks"], "source.landmarks") if "landmarks" in src else None,
        levels=c.positive_int(src.get("levels", 3), "source.levels"),
        base_faces=c.positive_int(src["base_faces"], "source.base_faces") if "base_faces" in src else None,
        allow_bad_remesh=src.get("allow_bad_remesh", False))
    if not isinstance(source.allow_bad_remesh, bool):
        c.fail("source.allow_bad_remesh", f"expected true or false, got {source.allow_bad_remesh!r}")

    raw_targets = data["targets"]
    if not isinstance(raw_targets, list) or not raw_targets:
        c.fail("targets", "expected a non-empty array of tables [[targets]]")
    targets = []
    for i, t in enumerate(raw_targets):
        where = f"targets[{i}]"
        c.table(t, where, _TARGET)
        for key in ("name", "neutral"):
            if key not in t:
                c.fail(where, f"missing key {key!r}")
        name = c.string(t["name"], f"{where}.name")
        if os.sep in name or "/" in name or name in (".", ".."):
            c.fail(f"{where}.name", f"a target name is used in file names; {name!r} is not one")
        if any(name == o.name for o in targets):
            c.fail(f"{where}.name", f"target {name!r} appears twice")
        targets.append(TargetSpec(
            name=name, neutral=c.file(t["neutral"], f"{where}.neutral"),
            landmarks=c.file(t["landmarks"], f"{where}.landmarks") if "landmarks" in t else None,
            levels=c.positive_int(t.get("levels", source.levels), f"{where}.levels"),
            base_faces=c.positive_int(t["base_faces"], f"{where}.base_faces") if "base_faces" in t
            else source.base_faces,
            options={**defaults, **c.method(t, where)}))

    raw_shots = data["shots"]
    if not isinstance(raw_shots, list) or not raw_shots:
        c.fail("shots", "expected a non-empty array of tables [[shots]]")
    shots, seen = [], {}
    names = {t.name for t in targets}
    for i, s in enumerate(raw_shots):
        where = f"shots[{i}]"
        c.table(s, where, _SHOT)
        only = None
        if "targets" in s:
            only = s["targets"]
            if not isinstance(only, list) or not all(isinstance(n, str) for n in only):
                c.fail(f"{where}.targets", f"expected a list of target names, got {only!r}")
            missing = sorted(set(only) - names)
            if missing:
                c.fail(f"{where}.targets", f"no target named {', '.join(missing)}")
            only = tuple(only)
        for p in _shot_files(c, s, where):
            name = _shot_name(p)
            if name in seen:
                if seen[name] == os.path.abspath(p):
                    continue  # the same file matched twice
                c.fail(where, f"two shots are named {name!r} ({seen[name]} and {p}); their outputs would collide")
            seen[name] = os.path.abspath(p)
            shots.append(ShotSpec(name=name, path=os.path.abspath(p), targets=only))

    out = c.table(data["output"], "output", _OUTPUT)
    if "pattern" not in out:
        c.fail("output", "missing key 'pattern' (e.g. \"out/{target}/{shot}.pc2\")")
    pattern = _check_pattern(c, c.string(out["pattern"], "output.pattern"), len(targets) > 1)
    report = os.path.join(c.root, c.string(out["report"], "output.report")) if "report" in out else None
    cache = opts.get("cache", DEFAULT_CACHE)
    if cache is not False and (not isinstance(cache, str) or not cache):
        c.fail("options.cache", f"expected a folder name or false, got {cache!r}")
    cache = os.path.join(c.root, cache) if cache else None
    return Manifest(path=path, root=c.root, source=source, targets=tuple(targets), shots=tuple(shots),
                    output_pattern=pattern, report=report, backend=backend, device=device,
                    chunk_frames=chunk_frames, io_frames=io_frames, retries=retries, cache=cache)
