"""Shared pieces of the animation readers and writers: the streaming reader base class and checks.

Array conventions: an animation is ``frames`` of shape (F, V, 3) (frame, vertex, xyz), float32 or
float64. Frame and vertex numbers in messages are 0-based.
"""
from __future__ import annotations

import mmap
import os

import numpy as np

from ..checks import first_bad_row, first_nonfinite, location
from .errors import AnimationFileError, format_bytes

__all__ = ["AnimationReader", "MemmapReader", "SideFileWriter", "check_finite", "check_frames", "file_size", "expect_size"]

_FLOAT32_MAX = float(np.finfo(np.float32).max)
INT32_MAX = 2**31 - 1          # frame and vertex counts of the PC2 and MDD headers are int32


def file_size(path) -> int:
    """Size in bytes; AnimationFileError if the file is missing or unreadable."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise AnimationFileError(path, "no such file") from None
    except OSError as e:
        raise AnimationFileError(path, f"cannot read: {e.strerror or e}") from None
    if os.path.isdir(path):
        raise AnimationFileError(path, "is a folder, expected a file")
    return st.st_size


def read_bytes(path, limit: int | None = None) -> bytes:
    """The file's bytes (at most ``limit``); AnimationFileError on any OS error."""
    try:
        with open(path, "rb") as fh:
            return fh.read() if limit is None else fh.read(limit)
    except FileNotFoundError:
        raise AnimationFileError(path, "no such file") from None
    except IsADirectoryError:
        raise AnimationFileError(path, "is a folder, expected a file") from None
    except OSError as e:
        raise AnimationFileError(path, f"cannot read: {e.strerror or e}") from None


def read_point_cache_header(path, header, what: str) -> tuple[int, tuple]:
    """(file size, the unpacked fields) of a fixed-size point-cache header ``header`` (a
    :class:`struct.Struct`); AnimationFileError naming the format ``what`` if the file is shorter."""
    size = file_size(path)
    head = read_bytes(path, header.size)
    if len(head) < header.size:
        raise AnimationFileError(path, f"too short for {what} header ({len(head)} of {header.size} bytes)")
    return size, header.unpack(head)


def check_counts(path, frames: int, points: int) -> None:
    """A point cache's declared counts: points > 0, frames >= 0 (AnimationFileError otherwise)."""
    if points <= 0:
        raise AnimationFileError(path, f"header declares {points} points; must be positive")
    if frames < 0:
        raise AnimationFileError(path, f"header declares {frames} frames; must not be negative")


def expect_size(path, actual: int, header: int, frames: int, vertices: int, itemsize: int = 4,
                extra: int = 0) -> None:
    """Check that a point cache holds exactly ``header + extra + frames*vertices*3*itemsize`` bytes.

    Done before any array is allocated or mapped, so a header declaring billions of frames fails at
    once. Python ints, so the product cannot overflow.
    """
    data = frames * vertices * 3 * itemsize
    want = header + extra + data
    if actual < want:
        raise AnimationFileError(
            path, f"header declares {frames} frames of {vertices} vertices ({format_bytes(data)}) "
                  f"but the file holds {format_bytes(actual)} (truncated or corrupt; expected {want:,} bytes)")
    if actual > want:
        raise AnimationFileError(
            path, f"header declares {frames} frames of {vertices} vertices ({want:,} bytes in all) "
                  f"but the file holds {actual:,} bytes ({actual - want:,} unexplained bytes at the end)")


def append_point_cache_frames(path, fh, num_frames: int, chunk32: np.ndarray, dtype: str, what: str) -> int:
    """Append (k, V, 3) float32 frames to ``fh`` as ``dtype`` (``"<f4"`` PC2, ``">f4"`` MDD) and return
    the new frame count; AnimationFileError past the int32 frame count the point-cache headers hold."""
    if num_frames + len(chunk32) > INT32_MAX:
        raise AnimationFileError(path, f"{what} cannot store more than {INT32_MAX} frames")
    fh.write(np.ascontiguousarray(chunk32, dtype=dtype).tobytes())
    return num_frames + len(chunk32)


def check_finite(path, chunk: np.ndarray, first_frame: int = 0) -> None:
    """Raise AnimationFileError naming the first frame and vertex of ``chunk`` (k, V, 3) with a NaN/inf."""
    index = first_nonfinite(chunk)
    if index is not None:
        raise AnimationFileError(path, f"{location(index, first_frame)} is not finite: ({_xyz(chunk[index])})")


def _xyz(row: np.ndarray) -> str:
    """A position as the message quotes it, ``"1.0, nan, 3.0"``."""
    return ", ".join(repr(float(c)) for c in row)


def check_frames(path, frames, num_vertices: int | None = None, what: str = "frames") -> np.ndarray:
    """Validate an array to be written: shape (F, V, 3) (or (V, 3) -> one frame), real, finite.

    Returns the array (float32 and float64 kept, other reals as float64). Raises AnimationFileError
    naming the output ``path`` and the offending frame/vertex.
    """
    arr = np.asarray(frames)
    if arr.dtype.kind not in "fiu":
        raise AnimationFileError(path, f"{what} must be a real array, got dtype {arr.dtype}")
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise AnimationFileError(path, f"{what} must have shape (F, V, 3), got {np.shape(frames)}")
    if num_vertices is not None and arr.shape[1] != num_vertices:
        raise AnimationFileError(path, f"{what} have {arr.shape[1]} vertices, expected {num_vertices}")
    return _finite_float(path, arr)


def _finite_float(path, arr: np.ndarray) -> np.ndarray:
    """Real positions (..., 3) to be written: float32 / float64 kept, other reals as float64;
    AnimationFileError naming ``path`` and the first (frame, vertex) or vertex that is not finite."""
    if arr.dtype not in (np.float32, np.float64):
        arr = arr.astype(np.float64)
    index = first_nonfinite(arr)
    if index is not None:
        raise AnimationFileError(path, f"refusing to write: {location(index)} is not finite ({_xyz(arr[index])})")
    return arr


def to_float32(path, arr: np.ndarray, first_frame: int = 0) -> np.ndarray:
    """Cast to float32 for a float32 format; values beyond float32's range are an error, not inf."""
    if arr.dtype == np.float32:
        return arr
    index = first_bad_row(arr, lambda values: np.abs(values) > _FLOAT32_MAX)
    if index is not None:
        raise AnimationFileError(path, f"refusing to write: {location(index, first_frame)} "
                                       f"({arr[index].tolist()}) is outside the float32 range")
    return arr.astype(np.float32)


def drop_mapped_frames(m, start: int, stop: int) -> None:
    """Release the pages of frames ``start:stop`` of a read-only ``np.memmap`` (F, V, 3) once they have
    been copied out: mapped pages otherwise stay in the process's resident set until the map is closed,
    so streaming a long file would grow RSS by the file size. They stay in the page cache (a later read
    faults them back in). No-op for anything else, or where madvise is unavailable."""
    mm = getattr(m, "_mmap", None) if isinstance(m, np.memmap) else None
    if mm is None or not hasattr(mmap, "MADV_DONTNEED") or not m.flags.c_contiguous or stop <= start:
        return
    first = m.offset % mmap.ALLOCATIONGRANULARITY + start * m.strides[0]   # where np.memmap maps the data
    # also the MiB before: the kernel's fault-around maps a few pages ahead of and behind each fault,
    # re-mapping the end of the previous chunk (measured: ~15% of the file stayed resident without)
    lo = max(0, first - (1 << 20))
    lo -= lo % mmap.PAGESIZE
    hi = min(len(mm), first + (stop - start) * m.strides[0])
    try:
        mm.madvise(mmap.MADV_DONTNEED, lo, hi - lo)
    except (OSError, ValueError):
        pass


class AnimationReader:
    """Streaming access to an animation file, frame chunk by frame chunk.

    Subclasses set ``path``, ``num_frames``, ``num_vertices``, ``dtype`` and ``frame_rate`` (frames
    per second, or None where the format does not store it) and implement ``_read(start, stop)``.
    :meth:`read` checks every chunk for NaN/inf as it is read, so a memory-mapped file is validated
    lazily, chunk by chunk. Usable as a context manager; :meth:`close` releases the file.
    """

    path: str
    num_frames: int
    num_vertices: int
    dtype: np.dtype
    frame_rate: float | None = None

    def __len__(self) -> int:
        return self.num_frames

    @property
    def shape(self) -> tuple[int, int, int]:
        return (self.num_frames, self.num_vertices, 3)

    def read(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Frames ``start:stop`` as a new (k, V, 3) array of ``self.dtype`` (Python slice rules,
        negative indices allowed; a step is not)."""
        start, stop, _ = slice(start, stop).indices(self.num_frames)
        stop = max(stop, start)
        chunk = np.ascontiguousarray(self._read(start, stop), dtype=self.dtype)
        if chunk.shape != (stop - start, self.num_vertices, 3):  # a reader bug, not a file problem
            raise AssertionError(f"reader returned {chunk.shape} for frames {start}:{stop}")
        check_finite(self.path, chunk, start)
        drop_mapped_frames(getattr(self, "_map", None), start, stop)
        return chunk

    def __getitem__(self, index):
        """``reader[i]`` -> (V, 3) frame; ``reader[a:b]`` -> (k, V, 3)."""
        if isinstance(index, slice):
            if index.step not in (None, 1):
                raise ValueError("animation readers take slices without a step")
            return self.read(index.start if index.start is not None else 0, index.stop)
        i = int(index)
        if not -self.num_frames <= i < self.num_frames:
            raise IndexError(f"frame {i} out of range for {self.num_frames} frames")
        i %= self.num_frames
        return self.read(i, i + 1)[0]

    def iter_chunks(self, chunk_frames: int = 256):
        """Yield chunks (k, V, 3), k <= chunk_frames, covering all frames in order (frames
        ``i*chunk_frames ...`` in the i-th chunk)."""
        chunk_frames = int(chunk_frames)
        if chunk_frames < 1:
            raise ValueError(f"chunk_frames must be >= 1, got {chunk_frames}")
        for start in range(0, self.num_frames, chunk_frames):
            yield self.read(start, min(start + chunk_frames, self.num_frames))

    def _read(self, start: int, stop: int) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def close(self) -> None:
        """Release the file (memory map, zip handle). Further reads are not allowed."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def __repr__(self) -> str:
        fr = f", frame_rate={self.frame_rate:g}" if self.frame_rate else ""
        return (f"{type(self).__name__}({self.path!r}, frames={self.num_frames}, "
                f"vertices={self.num_vertices}, dtype={np.dtype(self.dtype).name}{fr})")


class MemmapReader(AnimationReader):
    """Shared part of the memory-mapped readers (PC2, MDD, npy): a subclass parses its header, sets
    ``num_frames``, ``num_vertices`` and ``dtype``, then calls :meth:`_open_map`; reads copy the
    requested frames out of the map (cast to ``dtype``)."""

    _map = None

    def _open_map(self, file_dtype, offset: int, order: str = "C") -> None:
        """Map the (num_frames, num_vertices, 3) frame block of ``file_dtype`` at byte ``offset``."""
        self._map = None
        if not (self.num_frames and self.num_vertices):
            return
        try:
            self._map = np.memmap(self.path, dtype=file_dtype, mode="r", offset=offset,
                                  shape=(self.num_frames, self.num_vertices, 3), order=order)
        except (OSError, ValueError, TypeError) as e:
            raise AnimationFileError(self.path, f"cannot memory-map the frames: {e}") from None

    def _read(self, start, stop):
        if self._map is None:
            if self.num_frames:
                raise AnimationFileError(self.path, "reader is closed")
            return np.empty((0, self.num_vertices, 3), self.dtype)
        return self._map[start:stop].astype(self.dtype)          # a copy, not a view of the map

    def close(self):
        self._map = None


def check_mesh(path, vertices, faces=None) -> tuple[np.ndarray, np.ndarray | None]:
    """Validate a mesh to be written: vertices (V, 3) finite real -> float32/float64 (kept) or float64;
    faces (F, 3) integer indices in [0, V) -> int64, or None. Errors name the output ``path``."""
    v = np.asarray(vertices)
    if v.ndim != 2 or v.shape[1:] != (3,) or v.dtype.kind not in "fiu":
        raise AnimationFileError(path, f"vertices must be a real (V, 3) array, got {v.dtype} {v.shape}")
    v = _finite_float(path, v)
    if faces is None:
        return v, None
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1:] != (3,) or (f.size and f.dtype.kind not in "iu"):
        raise AnimationFileError(path, f"faces must be an integer (F, 3) array, got {f.dtype} {f.shape}")
    f = f.astype(np.int64)
    out = (f < 0) | (f >= len(v))
    if out.any():
        i = int(np.flatnonzero(out.any(axis=1))[0])
        raise AnimationFileError(path, f"refusing to write: face {i} = {f[i].tolist()} indexes outside the "
                                       f"{len(v)} vertices")
    return v, f



class SideFileWriter:
    """Shared part of the writers that cannot append in place (MDD, npz): frames go to a side file
    next to the temporary output and are assembled at ``finish``; :meth:`discard` removes it, also
    after a failure."""

    def _open_side(self, suffix: str, mode: str = "wb"):
        self._side_path = self.fh.name + suffix
        self._side = open(self._side_path, mode)
        return self._side

    def discard(self) -> None:
        """Close and remove the side file (also after a failure)."""
        if not self._side.closed:
            self._side.close()
        try:
            os.remove(self._side_path)
        except OSError:
            pass
