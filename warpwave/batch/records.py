"""What produced an output, and whether a rerun may skip it.

Beside every output ``O`` the batch writes ``O.warpwave.json`` once ``O`` is complete (after its
atomic rename). It records the producer: every input (the shot, the source and target neutrals and
landmarks) by path relative to the manifest's folder, size and modification time (ns), the options
that change the numbers (remesh levels and base size, scale, details, frames, residual, backend), the
warpwave version, and the output's own size and modification time. A rerun skips a job when the side
file's producer equals the current one and the output is still the file it describes; anything else
(a touched input, a changed option, a new warpwave, an output edited or removed, no side file) redoes
the job. A killed job leaves no side file, so it is redone too.
"""
from __future__ import annotations

import json
import os

from ..io.atomic import atomic_path

__all__ = ["fingerprint", "side_file", "producer", "read_side_file", "write_side_file", "is_up_to_date",
           "SIDE_SUFFIX"]

SIDE_SUFFIX = ".warpwave.json"


def side_file(output: str) -> str:
    return output + SIDE_SUFFIX


def _stat(path: str) -> list:
    st = os.stat(path)
    return [int(st.st_size), int(st.st_mtime_ns)]


def fingerprint(path: str, root: str) -> dict:
    """``{"path": relative path, "stat": [size, mtime_ns]}``; a folder (an OBJ/PLY sequence) lists its
    files' names and stats."""
    rel = os.path.relpath(path, root)
    if os.path.isdir(path):
        files = sorted(os.listdir(path))
        return {"path": rel, "files": [[n, *_stat(os.path.join(path, n))] for n in files
                                       if os.path.isfile(os.path.join(path, n))]}
    return {"path": rel, "stat": _stat(path)}


def producer(inputs: dict[str, str | None], options: dict, root: str, version: str) -> dict:
    """The record of what produces one output: inputs (role -> path, None skipped), options, version."""
    return {"warpwave": version,
            "inputs": {role: fingerprint(p, root) for role, p in sorted(inputs.items()) if p is not None},
            "options": {k: options[k] for k in sorted(options)}}


def read_side_file(output: str) -> dict | None:
    try:
        with open(side_file(output), encoding="utf-8") as fh:
            data = json.load(fh)
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def write_side_file(output: str, produced_by: dict, frames: int) -> None:
    """Record ``produced_by`` for the just-written ``output`` (atomically; replaces an old record)."""
    record = {"producer": produced_by, "frames": int(frames), "output": {"stat": _stat(output)}}
    with atomic_path(side_file(output), overwrite=True) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(record, fh, indent=1)


def is_up_to_date(output: str, produced_by: dict) -> dict | None:
    """The side-file record when ``output`` is complete and was produced by ``produced_by``, else None."""
    record = read_side_file(output)
    if record is None or record.get("producer") != json.loads(json.dumps(produced_by)):
        return None
    try:
        if record.get("output", {}).get("stat") != _stat(output):
            return None
    except OSError:
        return None
    return record
