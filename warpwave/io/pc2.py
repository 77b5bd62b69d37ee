"""PC2 point caches (Point Cache 2: 3ds Max, Blender "Mesh Cache", Maya, Houdini).

Layout, all little-endian::

    char    signature[12]   b"POINTCACHE2\\0"
    int32   version         1
    int32   numPoints       V
    float32 startFrame
    float32 sampleRate      frames between samples (1.0 = every frame); not frames per second
    int32   numSamples      F
    float32 xyz[F][V][3]    32-byte header, then frame after frame

PC2 stores no frames-per-second, so ``frame_rate`` is None on reading and ignored on writing.
Reading is memory-mapped; writing appends frames and fixes ``numSamples`` when the file is closed.
"""
from __future__ import annotations

import struct

import numpy as np

from .base import INT32_MAX, MemmapReader, append_point_cache_frames, check_counts, expect_size, read_point_cache_header
from .errors import AnimationFileError
from .spec import AnimationFormat

__all__ = ["Pc2Reader", "Pc2Writer", "SIGNATURE"]

SIGNATURE = b"POINTCACHE2\0"
_HEADER = struct.Struct("<12siiffi")
HEADER_SIZE = _HEADER.size  # 32


def read_header(path) -> dict:
    """Parse and validate the 32-byte header; checks the file size against the declared counts."""
    size, (sig, version, points, start, rate, samples) = read_point_cache_header(path, _HEADER, "a PC2")
    if sig != SIGNATURE:
        raise AnimationFileError(path, f"not a PC2 file: signature {sig!r}, expected {SIGNATURE!r}")
    if version != 1:
        raise AnimationFileError(path, f"unsupported PC2 version {version} (only version 1 exists)")
    check_counts(path, samples, points)
    if not (np.isfinite(start) and np.isfinite(rate) and rate > 0):
        raise AnimationFileError(path, f"header has startFrame {start!r}, sampleRate {rate!r}; "
                                       "need finite values and sampleRate > 0")
    expect_size(path, size, HEADER_SIZE, samples, points)
    return {"num_vertices": points, "num_frames": samples, "start_frame": float(start),
            "sample_rate": float(rate)}


class Pc2Reader(MemmapReader):
    """Memory-mapped PC2 reader; chunks are float32 copies, checked for NaN/inf as read.

    Extra attributes: ``start_frame``, ``sample_rate`` (from the header).
    """

    def __init__(self, path):
        self.path = str(path)
        h = read_header(self.path)
        self.num_frames, self.num_vertices = h["num_frames"], h["num_vertices"]
        self.start_frame, self.sample_rate = h["start_frame"], h["sample_rate"]
        self.dtype = np.dtype(np.float32)
        self.frame_rate = None
        self._open_map("<f4", HEADER_SIZE)


class Pc2Writer:
    """Incremental PC2 writer on an open binary file (used by :class:`AnimationWriter`)."""

    def __init__(self, fh, path, num_vertices: int, *, start_frame: float = 0.0, sample_rate: float = 1.0,
                 frame_rate=None):
        if not 0 < num_vertices <= INT32_MAX:
            raise AnimationFileError(path, f"PC2 cannot store {num_vertices} vertices")
        if not (np.isfinite(start_frame) and np.isfinite(sample_rate) and sample_rate > 0):
            raise AnimationFileError(path, f"PC2 needs finite start_frame and sample_rate > 0, got "
                                           f"{start_frame!r}, {sample_rate!r}")
        self.fh, self.path, self.num_vertices = fh, path, num_vertices
        self.start_frame, self.sample_rate = float(start_frame), float(sample_rate)
        self.num_frames = 0
        fh.write(self._header())

    def _header(self) -> bytes:
        return _HEADER.pack(SIGNATURE, 1, self.num_vertices, self.start_frame, self.sample_rate, self.num_frames)

    def write(self, chunk32: np.ndarray) -> None:
        """Append (k, V, 3) float32 frames."""
        self.num_frames = append_point_cache_frames(self.path, self.fh, self.num_frames, chunk32, "<f4", "PC2")

    def finish(self) -> None:
        """Fix the frame count in the header (the file stays open; the caller closes it)."""
        self.fh.seek(0)
        self.fh.write(self._header())
        self.fh.seek(0, 2)


# The row of this format in warpwave.io.animation's format table (see warpwave.io.spec).
FORMATS = (AnimationFormat("pc2", (".pc2",), Pc2Reader, Pc2Writer, float32_only=True),)
