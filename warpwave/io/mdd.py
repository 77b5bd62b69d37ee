"""MDD point caches (LightWave, Blender "Mesh Cache", 3ds Max, Modo).

Layout, all big-endian::

    int32   frameCount      F
    int32   pointCount      V
    float32 times[F]        seconds of each frame
    float32 xyz[F][V][3]

``frame_rate`` on reading is ``1 / (times[1] - times[0])`` when there are two or more frames with
increasing times (else None). On writing, ``times[i] = i / frame_rate`` (default 30 fps). Reading is
memory-mapped. Writing streams the frames into a side file and assembles header, times and frames
when the writer is closed (the times block, whose length is the frame count, precedes the frames),
so memory stays bounded at the cost of copying the data once.
"""
from __future__ import annotations

import shutil
import struct

import numpy as np

from ..checks import first_nonfinite
from .base import (INT32_MAX, MemmapReader, SideFileWriter, append_point_cache_frames, check_counts, expect_size,
                   read_bytes, read_point_cache_header)
from .errors import AnimationFileError
from .spec import AnimationFormat

__all__ = ["MddReader", "MddWriter", "DEFAULT_FRAME_RATE"]

_HEADER = struct.Struct(">ii")
HEADER_SIZE = _HEADER.size  # 8
DEFAULT_FRAME_RATE = 30.0


def read_header(path) -> dict:
    """Parse and validate header and times; checks the file size before reading the times."""
    size, (frames, points) = read_point_cache_header(path, _HEADER, "an MDD")
    check_counts(path, frames, points)
    expect_size(path, size, HEADER_SIZE, frames, points, extra=4 * frames)
    times = np.frombuffer(read_bytes(path, HEADER_SIZE + 4 * frames)[HEADER_SIZE:], dtype=">f4")
    index = first_nonfinite(times)
    if index is not None:
        i = index[0]
        raise AnimationFileError(path, f"time of frame {i} is not finite ({float(times[i])!r})")
    return {"num_frames": frames, "num_vertices": points, "times": times.astype(np.float64)}


def frame_rate_from_times(times: np.ndarray) -> float | None:
    """Frames per second implied by the first two times, or None."""
    if len(times) < 2 or not times[1] > times[0]:
        return None
    # times are float32 seconds: round the rate to 6 significant digits so 1/30 s gives 30.0
    return float(f"{1.0 / (float(times[1]) - float(times[0])):.6g}")


class MddReader(MemmapReader):
    """Memory-mapped MDD reader; chunks are native float32 copies, checked for NaN/inf as read.

    Extra attribute: ``times`` (F,) float64 seconds.
    """

    def __init__(self, path):
        self.path = str(path)
        h = read_header(self.path)
        self.num_frames, self.num_vertices, self.times = h["num_frames"], h["num_vertices"], h["times"]
        self.dtype = np.dtype(np.float32)
        self.frame_rate = frame_rate_from_times(self.times)
        self._open_map(">f4", HEADER_SIZE + 4 * self.num_frames)


class MddWriter(SideFileWriter):
    """Incremental MDD writer (used by :class:`AnimationWriter`); frames go to ``<tmp>.frames`` first."""

    def __init__(self, fh, path, num_vertices: int, *, frame_rate=None):
        if not 0 < num_vertices <= INT32_MAX:
            raise AnimationFileError(path, f"MDD cannot store {num_vertices} vertices")
        rate = DEFAULT_FRAME_RATE if frame_rate is None else float(frame_rate)
        if not (np.isfinite(rate) and rate > 0):
            raise AnimationFileError(path, f"frame_rate must be positive, got {frame_rate!r}")
        self.fh, self.path, self.num_vertices, self.frame_rate = fh, path, num_vertices, rate
        self.num_frames = 0
        self._open_side(".frames", "wb")

    def write(self, chunk32: np.ndarray) -> None:
        """Append (k, V, 3) float32 frames."""
        self.num_frames = append_point_cache_frames(self.path, self._side, self.num_frames, chunk32, ">f4", "MDD")

    def finish(self) -> None:
        """Write header, times and the frames into the output file."""
        self._side.close()
        self.fh.write(_HEADER.pack(self.num_frames, self.num_vertices))
        times = (np.arange(self.num_frames, dtype=np.float64) / self.frame_rate).astype(">f4")
        self.fh.write(times.tobytes())
        with open(self._side_path, "rb") as side:
            shutil.copyfileobj(side, self.fh, 1 << 20)  # 1 MB buffer: memory stays bounded
        self.discard()


# The row of this format in warpwave.io.animation's format table (see warpwave.io.spec).
FORMATS = (AnimationFormat("mdd", (".mdd",), MddReader, MddWriter, float32_only=True),)
