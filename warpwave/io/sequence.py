"""Animations stored as one OBJ or PLY file per frame (a folder, a glob, or a ``#`` pattern).

Reading: ``path`` is a folder (every ``.obj`` or every ``.ply`` file in it, hidden files skipped;
a folder holding both kinds is an error) or a glob such as ``"shot/face_*.obj"``. Files are sorted
naturally (``f2`` before ``f10``: digit runs compare as numbers). Each file's vertices, in file order,
are one frame; a file whose vertex count differs from the first file's is an error naming it. OBJ
frames are float64 (text), PLY frames float32 if stored as ``float``.

Writing: ``path`` is a pattern with a run of ``#`` for the zero-padded frame number (``"out/face_####.obj"``),
or a folder (then frames are named ``frame_00000.<ext>``, the extension from ``format``). All frames
are written into a hidden temporary folder beside the target and moved into place only when the
writer closes successfully; files of the same pattern left from an earlier, longer sequence are
removed on ``overwrite=True`` (so the folder never mixes two takes). Without ``overwrite`` any
existing file of the pattern raises OutputExistsError.
"""
from __future__ import annotations

import glob
import os
import re
import shutil
import tempfile
import weakref

import numpy as np

from .base import AnimationReader
from .errors import AnimationFileError, OutputExistsError
from .spec import AnimationFormat
from .obj import obj_text, read_obj_positions
from .ply import ply_bytes, read_ply_positions

__all__ = ["SequenceReader", "SequenceWriter", "MeshFrameWriter", "natural_key", "sequence_files", "is_pattern"]

_READERS = {".obj": read_obj_positions, ".ply": read_ply_positions}
_GLOB_CHARS = re.compile(r"[*?\[]")


def natural_key(path: str):
    """Sort key comparing digit runs as numbers: ``a2.obj`` < ``a10.obj``."""
    parts = re.split(r"(\d+)", os.path.basename(path))
    return [(0, int(p), p) if p.isdigit() else (1, 0, p) for p in parts], path


def is_glob(path) -> bool:
    return bool(_GLOB_CHARS.search(os.path.basename(os.fspath(path))))


def is_pattern(path) -> bool:
    """True for a ``#`` frame-number pattern such as ``face_####.obj``."""
    return "#" in os.path.basename(os.fspath(path))


def sequence_files(path) -> list[str]:
    """The frame files of a folder or glob, naturally sorted; AnimationFileError if none or mixed."""
    path = os.fspath(path)
    if is_pattern(path) and not os.path.exists(path):
        folder, _, rx, _ = _frame_namer(path, None)
        names = os.listdir(folder) if os.path.isdir(folder) else []
        files = [os.path.join(folder, n) for n in names if rx.match(n)]
        if not files:
            raise AnimationFileError(path, "no files match this frame pattern")
    elif os.path.isdir(path):
        names = [os.path.join(path, n) for n in os.listdir(path)
                 if not n.startswith(".") and os.path.splitext(n)[1].lower() in _READERS]
        files = [f for f in names if os.path.isfile(f)]
        exts = {os.path.splitext(f)[1].lower() for f in files}
        if len(exts) > 1:
            raise AnimationFileError(path, "folder holds both .obj and .ply files; give a glob such as "
                                           f"{os.path.join(path, '*.obj')!r}")
        if not files:
            raise AnimationFileError(path, "folder holds no .obj or .ply files")
    else:
        files = [f for f in glob.glob(path) if os.path.isfile(f)]
        if not files:
            raise AnimationFileError(path, "no files match this pattern")
        bad = [f for f in files if os.path.splitext(f)[1].lower() not in _READERS]
        if bad:
            raise AnimationFileError(bad[0], "is not an .obj or .ply file (matched by the sequence pattern)")
    return sorted(files, key=natural_key)


class SequenceReader(AnimationReader):
    """One frame per OBJ/PLY file; files are read when their frames are requested.

    Extra attribute: ``files`` (the sorted list of paths). ``frame_rate`` is None.
    """

    def __init__(self, path):
        self.path = os.fspath(path)
        self.files = sequence_files(self.path)
        first = self._load(0)
        self.num_frames, self.num_vertices = len(self.files), len(first)
        self.dtype = first.dtype
        self.frame_rate = None

    def _load(self, i: int) -> np.ndarray:
        f = self.files[i]
        return _READERS[os.path.splitext(f)[1].lower()](f)

    def _read(self, start, stop):
        out = np.empty((stop - start, self.num_vertices, 3), self.dtype)
        for k in range(start, stop):
            pos = self._load(k)
            if len(pos) != self.num_vertices:
                raise AnimationFileError(self.files[k], f"frame {k} of the sequence has {len(pos)} vertices, but "
                                                        f"{os.path.basename(self.files[0])} has {self.num_vertices}")
            out[k - start] = pos
        return out


def _frame_namer(path: str, fmt: str | None):
    """Return (folder, name(i) function, regex matching any frame file of the pattern, extension)."""
    if is_pattern(path):
        folder, base = os.path.split(os.path.abspath(path))
        m = re.search(r"#+", base)
        head, tail, width = base[:m.start()], base[m.end():], m.end() - m.start()
        if "#" in tail:
            raise AnimationFileError(path, "a frame pattern may hold only one run of '#'")
    else:
        folder, head, width = os.path.abspath(path), "frame_", 5
        tail = "." + (fmt or "obj").lower().lstrip(".")
    ext = ("." + tail.rsplit(".", 1)[1].lower()) if "." in tail else ""
    if ext not in _READERS:
        raise AnimationFileError(path, f"frame files must end in .obj or .ply, not {ext or 'nothing'!r}")
    rx = re.compile(re.escape(head) + r"\d+" + re.escape(tail) + r"\Z")
    return folder, (lambda i: f"{head}{i:0{width}d}{tail}"), rx, ext


def _remove_tree(path: str) -> None:
    shutil.rmtree(path, ignore_errors=True)


class SequenceWriter:
    """Write frames as numbered OBJ/PLY files, atomically per sequence (see the module docstring).

    ``faces`` (F, 3) 0-based are written into every frame file (None: positions only).
    """

    def __init__(self, path, num_vertices: int, *, format: str | None = None, overwrite: bool = False,
                 faces=None, start_number: int = 0, frame_rate=None):
        self.path = os.fspath(path)
        self.folder, self._name, self._rx, self.ext = _frame_namer(self.path, format)
        self.overwrite, self.num_vertices, self.start_number = overwrite, num_vertices, int(start_number)
        self.faces = None if faces is None else np.asarray(faces, dtype=np.int64)
        if self.faces is not None and (self.faces.ndim != 2 or self.faces.shape[1] != 3 or
                                       (self.faces.size and (self.faces.min() < 0 or
                                                             self.faces.max() >= num_vertices))):
            raise AnimationFileError(self.path, f"faces must be (F, 3) indices into {num_vertices} vertices")
        self._new_folder = not os.path.exists(self.folder)
        parent = os.path.dirname(self.folder) if self._new_folder else self.folder
        if not os.path.isdir(parent):
            raise AnimationFileError(self.path, f"cannot write: folder {parent} does not exist")
        if not self._new_folder and not overwrite and self._existing():
            raise OutputExistsError(os.path.join(self.folder, self._existing()[0]),
                                    "already exists (a frame of this sequence); pass overwrite=True (--force)")
        try:
            self.tmpdir = tempfile.mkdtemp(prefix=f".{os.path.basename(self.folder)}.", suffix=".part", dir=parent)
        except OSError as e:
            raise AnimationFileError(self.path, f"cannot create a temporary folder in {parent}: {e}") from None
        self._finalizer = weakref.finalize(self, _remove_tree, self.tmpdir)
        self.num_frames = 0
        self._written: list[str] = []

    def _existing(self) -> list[str]:
        return sorted((n for n in os.listdir(self.folder) if self._rx.match(n)), key=natural_key)

    def write(self, chunk: np.ndarray) -> None:
        for frame in chunk:
            name = self._name(self.start_number + self.num_frames)
            data = obj_text(frame, self.faces) if self.ext == ".obj" else ply_bytes(frame, self.faces)
            with open(os.path.join(self.tmpdir, name), "wb") as fh:
                fh.write(data)
            self._written.append(name)
            self.num_frames += 1

    def finish(self) -> None:
        """Move the frames into place; remove stale frames of the pattern (overwrite only)."""
        self._finalizer.detach()
        try:
            if self._new_folder:
                os.rename(self.tmpdir, self.folder)
                return
            if not self.overwrite and self._existing():
                raise OutputExistsError(os.path.join(self.folder, self._existing()[0]),
                                        "appeared while writing; not replaced (pass overwrite=True)")
            new = set(self._written)
            for name in self._written:
                os.replace(os.path.join(self.tmpdir, name), os.path.join(self.folder, name))
            for name in self._existing():
                if name not in new:
                    os.remove(os.path.join(self.folder, name))
        except OSError as e:
            raise AnimationFileError(self.path, f"cannot move the frames into place: {e}") from None
        finally:
            _remove_tree(self.tmpdir)

    def abort(self) -> None:
        self._finalizer()


class MeshFrameWriter:
    """One frame written as a single OBJ/PLY file (``write_animation("neutral.obj", frame)``); used by
    :class:`AnimationWriter` on its temporary file. More than one frame is an error."""

    def __init__(self, fh, path, num_vertices: int, *, faces=None, frame_rate=None):
        self.fh, self.path, self.faces, self.num_frames = fh, path, faces, 0
        self.ext = os.path.splitext(path)[1].lower()
        self._frame = None
        if faces is not None:
            f = np.asarray(faces)
            if f.ndim != 2 or f.shape[1] != 3 or (f.size and (f.min() < 0 or f.max() >= num_vertices)):
                raise AnimationFileError(path, f"faces must be (F, 3) indices into {num_vertices} vertices")
            self.faces = f.astype(np.int64)

    def write(self, chunk: np.ndarray) -> None:
        if self.num_frames + len(chunk) > 1:
            raise AnimationFileError(self.path, "an .obj/.ply file holds one frame; write a sequence with a "
                                                "frame pattern such as 'face_####" + self.ext + "' or a folder")
        if len(chunk):
            self._frame = chunk[0]
            self.num_frames = 1

    def finish(self) -> None:
        if self._frame is None:
            raise AnimationFileError(self.path, "no frame was written")
        self.fh.write(obj_text(self._frame, self.faces) if self.ext == ".obj" else ply_bytes(self._frame, self.faces))


# The row of this format in warpwave.io.animation's format table (see warpwave.io.spec).
FORMATS = tuple(AnimationFormat(name, ("." + name,), SequenceReader, MeshFrameWriter, takes_faces=True,
                                sequence_writer=SequenceWriter) for name in ("obj", "ply"))
