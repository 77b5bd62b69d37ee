"""Reading and writing animations (F, V, 3) in every supported format, whole or streamed.

Formats, chosen by extension (or ``format=``):

============  ======================================  ===========================  ===========
format        files                                   reading                      frame_rate
============  ======================================  ===========================  ===========
``pc2``       ``.pc2`` point cache (LE float32)        memory-mapped                not stored
``mdd``       ``.mdd`` point cache (BE float32)        memory-mapped                from times
``npy``       ``.npy`` array (F, V, 3) float16/32/64   memory-mapped                not stored
``npz``       ``.npz`` array ``key`` (default frames)  chunked from the zip member  optional
``usd``       ``.usd`` ``.usda`` ``.usdc`` (usd-core)  sample by sample             time codes/s
``glb``       ``.glb`` binary glTF 2.0: one morph      target by target             from times
              target per frame (float32, <= 2000
              frames; needs ``faces``)
``sequence``  folder, glob or ``####`` pattern of       file by file                 not stored
              ``.obj`` / ``.ply`` files; one ``.obj``/
              ``.ply`` file is a one-frame animation
============  ======================================  ===========================  ===========

Every reader checks its header against the file size before allocating or mapping anything and
checks each chunk for NaN/inf as it is read; every failure is an :class:`AnimationFileError` naming
the file. Every writer writes to a temporary file beside the target and renames it on success
(:mod:`.atomic`); an existing target is an :class:`OutputExistsError` unless ``overwrite=True``.
glTF is written and read as binary ``.glb`` only (text ``.gltf`` is refused); see :mod:`.gltf` for
its layout, its precision (displacements from frame 0) and its 2000-frame limit.
"""
from __future__ import annotations

import os
import weakref

import numpy as np

from . import gltf, mdd, npy, pc2, sequence, usd
from .atomic import AtomicFile
from .base import AnimationReader, check_frames, to_float32
from .errors import AnimationFileError
from .sequence import is_glob, is_pattern
from .spec import AnimationFormat

__all__ = ["open_animation", "read_animation", "write_animation", "AnimationWriter", "detect_format",
           "ANIMATION_FORMATS", "FORMATS"]

# One row per format, declared in the format's own module (warpwave.io.spec); the order is the order
# of ANIMATION_FORMATS and of the extensions in error messages.
_FORMAT_MODULES = (pc2, mdd, npy, usd, gltf, sequence)
#: format name -> :class:`~warpwave.io.spec.AnimationFormat`.
FORMATS: dict[str, AnimationFormat] = {spec.name: spec for module in _FORMAT_MODULES for spec in module.FORMATS}
ANIMATION_FORMATS = tuple(FORMATS)
_EXT = {ext: spec.name for spec in FORMATS.values() for ext in spec.extensions}
_ALIASES = {ext.lstrip("."): spec.name for spec in FORMATS.values() for ext in spec.extensions[1:]}
_REFUSED = {ext: message for spec in FORMATS.values() for ext, message in spec.refused}
_FILE_EXTENSIONS = ", ".join("/".join(s.extensions) for s in FORMATS.values() if s.sequence_writer is None)
_FRAME_FILE_EXTENSIONS = tuple(e for s in FORMATS.values() if s.sequence_writer is not None for e in s.extensions)


def detect_format(path, format: str | None = None) -> str:
    """The format name for ``path``: one of ``ANIMATION_FORMATS`` (obj/ply = per-frame files).

    ``format`` overrides the extension. A folder, a glob (``*?[``) or a ``#`` pattern is an OBJ/PLY
    sequence; its format is its extension (or ``format``, or None for a folder to read).
    """
    p = os.fspath(path)
    if format is not None:
        f = _ALIASES.get(str(format).lower().lstrip("."), str(format).lower().lstrip("."))
        if "." + f in _REFUSED:
            raise AnimationFileError(p, _REFUSED["." + f])
        if f not in FORMATS:
            raise AnimationFileError(p, f"unknown animation format {format!r}; known: {', '.join(ANIMATION_FORMATS)}")
        return f
    ext = os.path.splitext(p)[1].lower()
    if ext in _EXT:
        return _EXT[ext]
    if ext in _REFUSED:
        raise AnimationFileError(p, _REFUSED[ext])
    if os.path.isdir(p) or is_glob(p) or is_pattern(p):
        return "obj"  # a folder: SequenceReader finds out whether it holds .obj or .ply files
    raise AnimationFileError(p, f"unknown animation format {ext or '(no extension)'!r}; use {_FILE_EXTENSIONS}, "
                                f"or a folder / pattern of {' or '.join(_FRAME_FILE_EXTENSIONS)} files")


def open_animation(path, *, format: str | None = None, key: str | None = None,
                   prim_path: str | None = None) -> AnimationReader:
    """Open an animation for streaming: a reader with ``num_frames``, ``num_vertices``, ``dtype``,
    ``frame_rate`` (fps or None), ``len()``, ``read(start, stop)`` -> (k, V, 3) and
    ``iter_chunks(chunk_frames)``. Use it as a context manager (``close()`` releases the file).

    ``key``: the array of an ``.npz`` (default ``"frames"`` or its only array). ``prim_path``: the
    USD prim (default: the first mesh with time-sampled points). Options the format does not take are
    ignored.
    """
    spec = FORMATS[detect_format(path, format)]
    given = {"key": key, "prim_path": prim_path}
    return spec.reader(path, **{name: given[name] for name in spec.reader_options})


def read_animation(path, *, format: str | None = None, dtype=None, start: int = 0, stop: int | None = None,
                   key: str | None = None, prim_path: str | None = None) -> np.ndarray:
    """Read frames ``start:stop`` (default all) into memory: (F, V, 3) array.

    dtype: None keeps the file's precision (float32 for PC2/MDD/USD/glb/float PLY, float64 for OBJ text,
    the stored dtype for npy/npz); or a float dtype to cast to. For files larger than memory use
    :func:`open_animation` and read chunks.
    """
    with open_animation(path, format=format, key=key, prim_path=prim_path) as reader:
        frames = reader.read(start, stop)
    return frames if dtype is None else frames.astype(dtype, copy=False)


def _discard(fh, backend, atomic) -> None:
    """Finalizer of an unclosed or failed writer: close handles, remove temporary files."""
    try:
        if fh is not None:
            fh.close()
    except OSError:
        pass
    for obj, method in ((backend, "discard"), (backend, "abort"), (atomic, "abort")):
        fn = getattr(obj, method, None)
        if fn is not None:
            try:
                fn()
            except OSError:
                pass


class AnimationWriter:
    """Write an animation chunk by chunk; the output appears only when the writer closes successfully.

    Usage::

        with AnimationWriter("out.pc2", num_vertices=V, overwrite=False) as w:
            for chunk in chunks:          # (k, V, 3) or (V, 3)
                w.write(chunk)

    Frames go to a hidden temporary file in the target's folder (PC2/npy: appended in place, header
    frame count fixed up at close; MDD/npz/glb: a side file assembled at close; USD: samples kept in
    memory and exported at close; OBJ/PLY sequences: a temporary folder) which is renamed onto the
    target by :meth:`close`. If the ``with`` block raises, if :meth:`abort` is called, or if the
    writer is garbage collected unclosed, the temporary data is removed and the target is untouched.

    Parameters: ``format`` overrides the extension (see :func:`detect_format`); ``overwrite``: replace
    an existing target (else OutputExistsError, raised here, before anything is written);
    ``frame_rate``: fps, stored by MDD (times, default 30), npz, USD and glb (times, default 24), ignored
    by PC2/npy/sequences; ``faces`` (F, 3): topology for OBJ/PLY sequences and USD, required by glb
    (AnimationFileError without), ignored elsewhere; ``dtype``: float32 or
    float64 for npy/npz (default: the first chunk's). Format options: PC2 ``start_frame``,
    ``sample_rate``; npz ``key``, ``compress``; USD ``prim_path``, ``start_time``; sequences
    ``start_number`` (first frame number in the file names). PC2, MDD, USD and glb store float32;
    glb holds at most 2000 frames (refused at the chunk that passes it).
    """

    def __init__(self, path, num_vertices: int, *, format: str | None = None, overwrite: bool = False,
                 frame_rate: float | None = None, faces=None, dtype=None, **options):
        self.path = os.fspath(path)
        self.format = detect_format(self.path, format)
        self.num_vertices = int(num_vertices)
        if self.num_vertices <= 0:
            raise AnimationFileError(self.path, f"num_vertices must be positive, got {num_vertices}")
        self.closed = False
        self._fh = self._atomic = None
        self._spec = spec = FORMATS[self.format]
        single = (not is_pattern(self.path) and not os.path.isdir(self.path)
                  and os.path.splitext(self.path)[1].lower() in _FRAME_FILE_EXTENSIONS)
        if spec.sequence_writer is not None and not single:
            self._backend = spec.sequence_writer(self.path, self.num_vertices, format=self.format,
                                                 overwrite=overwrite, faces=faces, frame_rate=frame_rate,
                                                 **options)
        else:
            if is_pattern(self.path) or os.path.isdir(self.path):
                raise AnimationFileError(self.path, f"a {self.format} animation is one file; give a file name")
            kwargs = dict(options, frame_rate=frame_rate)
            if spec.keeps_dtype:
                kwargs["dtype"] = dtype
            if spec.takes_faces:
                kwargs["faces"] = faces
            self._check_options(spec.writer, options)
            self._atomic = AtomicFile(self.path, overwrite)
            try:
                self._fh = open(self._atomic.tmp, "r+b")
                self._backend = spec.writer(self._fh, self.path, self.num_vertices, **kwargs)
            except BaseException:
                _discard(self._fh, None, self._atomic)
                raise
        self._finalizer = weakref.finalize(self, _discard, self._fh, self._backend, self._atomic)

    @staticmethod
    def _check_options(cls, options):
        import inspect
        allowed = set(inspect.signature(cls.__init__).parameters) - {"self", "fh", "path", "num_vertices"}
        unknown = set(options) - allowed
        if unknown:
            raise TypeError(f"unknown option(s) for this format: {', '.join(sorted(unknown))}")

    @property
    def num_frames(self) -> int:
        """Frames written so far."""
        return self._backend.num_frames

    def write(self, chunk) -> None:
        """Append frames: (k, V, 3) or one frame (V, 3), real and finite (else AnimationFileError
        naming the frame and vertex; nothing of that chunk is written)."""
        if self.closed:
            raise AnimationFileError(self.path, "writer is closed")
        arr = check_frames(self.path, chunk, self.num_vertices, what="chunk")
        if self._spec.float32_only:
            arr = to_float32(self.path, arr, self.num_frames)
        elif self._spec.keeps_dtype:
            want = self._backend.dtype  # None until the first chunk fixes it
            if want is not None and want != arr.dtype:
                arr = to_float32(self.path, arr, self.num_frames) if want == np.float32 else arr.astype(want)
        try:
            self._backend.write(arr)
        except AnimationFileError:
            raise
        except OSError as e:
            raise AnimationFileError(self.path, f"write failed: {e.strerror or e}") from None

    def close(self) -> None:
        """Finish the file and move it into place (no-op if already closed)."""
        if self.closed:
            return
        self.closed = True
        try:
            self._backend.finish()
            if self._fh is not None:
                self._fh.flush()
                os.fsync(self._fh.fileno())
                self._fh.close()
                self._atomic.commit()
        except BaseException as e:
            self._finalizer()
            if isinstance(e, OSError) and not isinstance(e, AnimationFileError):
                raise AnimationFileError(self.path, f"write failed: {e.strerror or e}") from None
            raise
        self._finalizer.detach()

    def abort(self) -> None:
        """Discard everything written; the target is left as it was."""
        self.closed = True
        self._finalizer()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False


def write_animation(path, frames, *, overwrite: bool = False, format: str | None = None,
                    frame_rate: float | None = None, faces=None, **options) -> None:
    """Write (F, V, 3) frames (or one (V, 3) frame) atomically; see :class:`AnimationWriter` for the
    formats, options and overwrite policy."""
    arr = check_frames(os.fspath(path), frames)
    with AnimationWriter(path, arr.shape[1], format=format, overwrite=overwrite, frame_rate=frame_rate,
                         faces=faces, **options) as w:
        w.write(arr)
