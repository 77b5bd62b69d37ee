"""NumPy ``.npy`` and ``.npz`` animations: one array of shape (F, V, 3), float16/32/64.

``.npy`` is memory-mapped on reading (``np.memmap`` at the data offset, after the header has been
checked against the file size) and written incrementally: the header reserves room for a 20-digit
frame count and is rewritten with the real shape when the writer is closed, so the file is a plain
``np.save``-compatible array. ``.npz`` (a zip of ``.npy`` members, ``np.savez``) holds the animation
under ``key`` (default ``"frames"``, or the only array in the archive); it is read chunk by chunk
from the zip member, so also bounded in memory, and written by streaming a temporary ``.npy`` into
the archive when the writer is closed; a ``frame_rate`` given to the writer is stored as a scalar
member ``frame_rate`` and read back. float16 files are read as float32.
"""
from __future__ import annotations

import ast
import lzma
import struct
import zipfile
import zlib

import numpy as np

from .base import AnimationReader, MemmapReader, SideFileWriter, file_size
from .errors import AnimationFileError, format_bytes
from .spec import AnimationFormat

__all__ = ["NpyReader", "NpzReader", "NpyWriter", "NpzWriter", "DEFAULT_KEY"]

DEFAULT_KEY = "frames"
_MAGIC = b"\x93NUMPY"
_MAX_HEADER = 10_000  # numpy's own default limit on header size
# what numpy's header parser and zipfile raise on garbage (NotImplementedError: unknown compression
# method; RuntimeError: encrypted member; LZMAError: corrupt lzma member)
_ERRORS = (ValueError, OSError, EOFError, SyntaxError, struct.error, UnicodeDecodeError, TypeError,
           KeyError, MemoryError, RecursionError, zipfile.BadZipFile, zlib.error, OverflowError,
           NotImplementedError, RuntimeError, lzma.LZMAError)


def _read_npy_header(path, fh) -> tuple[np.dtype, tuple, bool]:
    """Parse a .npy header from ``fh`` (positioned at the magic) without numpy's pickle paths."""
    head = fh.read(8)
    if len(head) < 8 or head[:6] != _MAGIC:
        raise AnimationFileError(path, "not a .npy array (missing the \\x93NUMPY signature)")
    major = head[6]
    if major == 1:
        raw = fh.read(2)
        hlen = struct.unpack("<H", raw)[0] if len(raw) == 2 else -1
    elif major in (2, 3):
        raw = fh.read(4)
        hlen = struct.unpack("<I", raw)[0] if len(raw) == 4 else -1
    else:
        raise AnimationFileError(path, f"unsupported .npy format version {major}.{head[7]}")
    if hlen < 0:
        raise AnimationFileError(path, "truncated .npy header")
    if hlen > _MAX_HEADER:
        raise AnimationFileError(path, f".npy header declares {hlen:,} bytes (limit {_MAX_HEADER:,})")
    text = fh.read(hlen)
    if len(text) < hlen:
        raise AnimationFileError(path, f"truncated .npy header ({len(text)} of {hlen} bytes)")
    try:
        d = ast.literal_eval(text.decode("utf8" if major == 3 else "latin1"))
        descr, fortran, shape = d["descr"], d["fortran_order"], d["shape"]
        if not isinstance(descr, str):
            raise ValueError("structured dtype")
        dtype = np.dtype(descr)
    except (AnimationFileError,):
        raise
    except Exception as e:  # literal_eval can raise several types on garbage
        raise AnimationFileError(path, f"unparsable .npy header ({type(e).__name__}: {e})") from None
    if not (isinstance(shape, tuple) and all(isinstance(n, int) and not isinstance(n, bool) for n in shape)):
        raise AnimationFileError(path, f".npy header has an invalid shape {shape!r}")
    if dtype.kind != "f" or dtype.itemsize not in (2, 4, 8):
        raise AnimationFileError(path, f"array dtype {dtype} is not float16/32/64")
    if len(shape) != 3 or shape[2] != 3 or shape[1] <= 0 or shape[0] < 0:
        raise AnimationFileError(path, f"array shape {shape} is not (frames, vertices > 0, 3)")
    return dtype, shape, bool(fortran)


def _out_dtype(dtype: np.dtype) -> np.dtype:
    return np.dtype(np.float32) if dtype.itemsize <= 4 else np.dtype(np.float64)


class NpyReader(MemmapReader):
    """Memory-mapped (F, V, 3) ``.npy`` reader."""

    def __init__(self, path):
        self.path = str(path)
        size = file_size(self.path)
        try:
            with open(self.path, "rb") as fh:
                dtype, shape, fortran = _read_npy_header(self.path, fh)
                offset = fh.tell()
        except AnimationFileError:
            raise
        except _ERRORS as e:
            raise AnimationFileError(self.path, f"cannot read .npy header: {e}") from None
        nbytes = shape[0] * shape[1] * 3 * dtype.itemsize
        if size != offset + nbytes:
            raise AnimationFileError(self.path, f"header declares shape {shape} {dtype} ({format_bytes(nbytes)}) "
                                                f"but the file holds {format_bytes(size - offset)} of data "
                                                f"({'truncated' if size < offset + nbytes else 'extra bytes'})")
        self.num_frames, self.num_vertices = shape[0], shape[1]
        self.dtype = _out_dtype(dtype)
        self._open_map(dtype, offset, order="F" if fortran else "C")


class NpzReader(AnimationReader):
    """(F, V, 3) array ``key`` of an ``.npz`` archive, read chunk by chunk from the zip member.

    Extra attribute: ``key`` (the member name without ``.npy``).
    """

    def __init__(self, path, key: str | None = None):
        self.path = str(path)
        file_size(self.path)
        try:
            self._zip = zipfile.ZipFile(self.path)
            names = [n[:-4] for n in self._zip.namelist() if n.endswith(".npy")]
        except _ERRORS as e:
            raise AnimationFileError(self.path, f"not a readable .npz archive: {e}") from None
        try:
            self.key = self._choose_key(names, key)
            info = self._zip.getinfo(self.key + ".npy")
            if info.flag_bits & 0x1:
                raise AnimationFileError(self.path, f"array {self.key!r} is encrypted")
            self._stream = self._zip.open(info)
            dtype, shape, fortran = _read_npy_header(self.path, self._stream)
            offset = self._stream.tell()
        except AnimationFileError:
            self._zip.close()
            raise
        except _ERRORS as e:
            self._zip.close()
            raise AnimationFileError(self.path, f"cannot read array {key or DEFAULT_KEY!r}: {e}") from None
        nbytes = shape[0] * shape[1] * 3 * dtype.itemsize
        self._check_sizes(info, offset, nbytes, shape, dtype)
        if fortran and shape[0] > 1:
            self._zip.close()
            raise AnimationFileError(self.path, f"array {self.key!r} is Fortran-ordered; save it C-ordered "
                                                "(np.ascontiguousarray) to stream it")
        self.num_frames, self.num_vertices = shape[0], shape[1]
        self._file_dtype, self._offset = dtype, offset
        self.dtype = _out_dtype(dtype)
        self.frame_rate = self._read_frame_rate(names)

    def _read_frame_rate(self, names):
        """The optional scalar ``frame_rate`` member written by warpwave (None if absent or invalid)."""
        if "frame_rate" not in names or self.key == "frame_rate":
            return None
        try:
            with self._zip.open("frame_rate.npy") as fh:
                version = np.lib.format.read_magic(fh)
                shape, fortran, dtype = (np.lib.format.read_array_header_1_0(fh) if version == (1, 0)
                                         else np.lib.format.read_array_header_2_0(fh))
                ok = shape == () and dtype.kind in "fiu"  # checked before reading: never a large array
                raw = fh.read(dtype.itemsize) if ok else b""
            rate = float(np.frombuffer(raw, dtype)[0]) if ok and len(raw) == dtype.itemsize else None
        except _ERRORS:
            rate = None
        if rate is None or not np.isfinite(rate) or rate <= 0:
            self._zip.close()
            raise AnimationFileError(self.path, "member 'frame_rate' is not a positive scalar")
        return rate

    def _choose_key(self, names, key):
        if key is not None:
            if key not in names:
                raise AnimationFileError(self.path, f"has no array {key!r}; arrays: {', '.join(names) or 'none'}")
            return key
        if DEFAULT_KEY in names:
            return DEFAULT_KEY
        arrays = [n for n in names if n != "frame_rate"]
        if len(arrays) == 1:
            return arrays[0]
        raise AnimationFileError(self.path, f"holds {len(names)} arrays ({', '.join(names) or 'none'}) and none is "
                                            f"named {DEFAULT_KEY!r}; pass key=...")

    def _check_sizes(self, info, offset, nbytes, shape, dtype):
        if info.file_size != offset + nbytes:
            self._zip.close()
            raise AnimationFileError(self.path, f"array {self.key!r} declares shape {shape} {dtype} "
                                                f"({format_bytes(nbytes)}) but its member holds "
                                                f"{format_bytes(max(info.file_size - offset, 0))} of data")
        # deflate cannot expand more than ~1032:1; a bigger claim is a forged directory (zip bomb)
        if info.file_size > 1100 * max(info.compress_size, 1) + 1024:
            self._zip.close()
            raise AnimationFileError(self.path, f"array {self.key!r} claims {format_bytes(info.file_size)} from "
                                                f"{format_bytes(info.compress_size)} compressed; implausible")

    def _read(self, start, stop):
        frame_bytes = self.num_vertices * 3 * self._file_dtype.itemsize
        want = (stop - start) * frame_bytes
        if want == 0:
            return np.empty((0, self.num_vertices, 3), self.dtype)
        try:
            self._stream.seek(self._offset + start * frame_bytes)
            data = self._stream.read(want)
        except _ERRORS as e:
            raise AnimationFileError(self.path, f"array {self.key!r} is corrupt near frame {start}: {e}") from None
        if len(data) != want:
            raise AnimationFileError(self.path, f"array {self.key!r} is truncated at frame {start}")
        arr = np.frombuffer(data, dtype=self._file_dtype).reshape(stop - start, self.num_vertices, 3)
        return arr.astype(self.dtype)

    def close(self):
        try:
            self._stream.close()
            self._zip.close()
        except (OSError, AttributeError):
            pass


def _npy_header(dtype: np.dtype, frames: int, vertices: int, length: int | None = None) -> bytes:
    """A version-1.0 .npy header for a C-ordered (frames, vertices, 3) array, padded to ``length``."""
    text = f"{{'descr': {np.lib.format.dtype_to_descr(dtype)!r}, 'fortran_order': False, " \
           f"'shape': ({frames}, {vertices}, 3), }}"
    if length is None:  # room for the largest frame count, then align the data to 64 bytes
        longest = len(text) + 20 - len(str(frames))
        length = -(-(10 + longest + 1) // 64) * 64
    text = text.ljust(length - 10 - 1) + "\n"
    if len(text) + 10 != length:
        raise AssertionError("npy header overflow")
    return _MAGIC + bytes([1, 0]) + struct.pack("<H", len(text)) + text.encode("latin1")


class NpyWriter:
    """Incremental ``.npy`` writer (used by :class:`AnimationWriter`); dtype fixed by the first chunk
    unless given (float32 or float64)."""

    def __init__(self, fh, path, num_vertices: int, *, dtype=None, frame_rate=None):
        self.fh, self.path, self.num_vertices = fh, path, num_vertices
        self.dtype = None if dtype is None else np.dtype(dtype)
        if self.dtype is not None and self.dtype not in (np.float32, np.float64):
            raise AnimationFileError(path, f"dtype must be float32 or float64, got {self.dtype}")
        self.num_frames = 0
        self._header_len = None

    def write(self, chunk: np.ndarray) -> None:
        if self.dtype is None:
            self.dtype = chunk.dtype
        if self._header_len is None:
            head = _npy_header(self.dtype.newbyteorder("<"), 0, self.num_vertices)
            self._header_len = len(head)
            self.fh.write(head)
        self.fh.write(np.ascontiguousarray(chunk, dtype=self.dtype.newbyteorder("<")).tobytes())
        self.num_frames += len(chunk)

    def finish(self) -> None:
        if self._header_len is None:  # no frames written: an empty (0, V, 3) array
            self.write(np.empty((0, self.num_vertices, 3), self.dtype or np.float32))
        self.fh.seek(0)
        self.fh.write(_npy_header(self.dtype.newbyteorder("<"), self.num_frames, self.num_vertices,
                                  self._header_len))
        self.fh.seek(0, 2)


class NpzWriter(SideFileWriter):
    """``.npz`` writer: frames stream into a side ``.npy`` file, zipped as ``key`` on close."""

    def __init__(self, fh, path, num_vertices: int, *, key: str = DEFAULT_KEY, compress: bool = False,
                 dtype=None, frame_rate=None):
        if not key or "/" in key:
            raise AnimationFileError(path, f"invalid array key {key!r}")
        if frame_rate is not None and not (np.isfinite(frame_rate) and frame_rate > 0):
            raise AnimationFileError(path, f"frame_rate must be positive, got {frame_rate!r}")
        self.fh, self.path, self.key, self.compress = fh, path, key, compress
        self.frame_rate = frame_rate
        self._open_side(".npy", "w+b")
        self._npy = NpyWriter(self._side, path, num_vertices, dtype=dtype)

    @property
    def num_frames(self):
        return self._npy.num_frames

    @property
    def dtype(self):
        """The stored float dtype, None until the first chunk fixes it (see :class:`NpyWriter`)."""
        return self._npy.dtype

    def write(self, chunk: np.ndarray) -> None:
        self._npy.write(chunk)

    def finish(self) -> None:
        self._npy.finish()
        self._side.close()
        method = zipfile.ZIP_DEFLATED if self.compress else zipfile.ZIP_STORED
        with zipfile.ZipFile(self.fh, "w", method, allowZip64=True) as zf:
            zf.write(self._side_path, arcname=self.key + ".npy")
            if self.frame_rate is not None:
                with zf.open("frame_rate.npy", "w") as member:
                    np.lib.format.write_array(member, np.array(float(self.frame_rate)), allow_pickle=False)
        self.discard()


# The row of this format in warpwave.io.animation's format table (see warpwave.io.spec).
FORMATS = (AnimationFormat("npy", (".npy",), NpyReader, NpyWriter, keeps_dtype=True),
           AnimationFormat("npz", (".npz",), NpzReader, NpzWriter, keeps_dtype=True, reader_options=("key",)))
