"""glTF 2.0 binary (``.glb``) animations: one mesh whose morph targets are the frames.

Layout written (one file, little-endian; every block a multiple of 4 bytes)::

    header   char[4] "glTF", uint32 version 2, uint32 total file length
    chunk 0  uint32 length, char[4] "JSON", UTF-8 JSON padded with spaces to 4 bytes
    chunk 1  uint32 length, char[4] "BIN\\0", the binary buffer, padded with zeros to 4 bytes:
             uint32  indices[T][3]      the triangles (``faces``, counter-clockwise = front)
             float32 base[V][3]         frame 0: the primitive's POSITION
             float32 delta[F][V][3]     morph target f: frame f - frame 0 (target 0 is all zeros)
             float32 times[F]           f / frame_rate seconds (frame_rate default 24)
             float32 weights[F][F]      keyframe f: weight 1 on target f, 0 on every other

The JSON holds one mesh with one triangle primitive (mode 4) with ``POSITION`` (the base shape),
``indices``, the material ``SKIN_MATERIAL`` and one morph target per frame (its ``POSITION``
displacement); ``mesh.weights`` = ``[1, 0, 0, ...]`` (the rest pose is frame 0) and
``mesh.extras.targetNames`` = ``["frame_0000", ...]`` (the names three.js, Blender and Babylon give
the morph targets); one node referencing the mesh, one scene, and one animation whose single channel
drives the node's ``weights`` through a ``STEP`` sampler (input: the times; output: the one-hot
weights), so a glTF viewer plays the frames one after the other. Every ``POSITION`` accessor and the
times carry ``min``/``max``, as the spec requires. The frame rate is also kept in
``animation.extras.frameRate``. ``faces`` are required (a glb mesh is triangles). No normals are
written: viewers then compute flat normals from the morphed positions, which stay right in every
pose (stored normals would keep the rest pose's shading unless every target carried normal deltas).

The material (``SKIN_MATERIAL``): ``pbrMetallicRoughness`` with ``metallicFactor`` 0, roughness 0.6
and a light skin base colour, double-sided (the face crops are open surfaces seen through their
holes). Without a material glTF's default is metallic 1, which renders black in viewers without an
environment map (three.js and others).

Blendshape rigs (``base=``, ``target_names=``, ``animation=``; :func:`warpwave.rig.write_rig`): the
primitive's ``POSITION`` is the given rest shape (the neutral), every written frame is one named
morph target (frame - base), ``mesh.weights`` are all 0 (the rest pose is the neutral) and the
animation is optional: ``None`` writes none, ``"linear"`` a clip whose keyframe k weights target k by
1, so it plays each shape once, blending from one to the next (and :class:`GltfReader` reads such a
file back as the shapes, one frame each).

Precision: frames are stored as float32 displacements from frame 0 (glTF morph targets are
displacements), and read back as ``frame 0 + displacement`` in float32 arithmetic. Frame 0 comes
back bit exact; every other coordinate comes back within 1 float32 ulp of the larger magnitude of
the coordinate and of frame 0's (``np.spacing(max(|x|, |x0|))``; the rounding of ``x - x0`` and
of ``x0 + delta``), and exactly whenever it has the sign of frame 0's and lies within a factor 2 of
it (Sterbenz: the difference is then exact), which is most coordinates of a face animation.

Limit: at most 2000 frames (``MAX_FRAMES``). The weights animation is a frames x frames float32
array (one weight per target per keyframe, as glTF needs), so the file grows quadratically: 2000
frames already carry 16 MB of weights and every frame of playback blends 2000 targets. Write long
animations as PC2, MDD or USD. The limit is checked as chunks arrive, so a longer animation fails
at its 2001st frame, not after it was written.

Writing streams: the displacements go to a side file beside the temporary output (memory stays
bounded by one chunk plus frame 0) and header, JSON and binary chunk are assembled when the writer
closes; on failure nothing is left (see :mod:`.atomic`).

Reading (:class:`GltfReader`): this writer's files, and any glb with one mesh of one primitive whose
morph targets all have a float ``POSITION`` (plain, strided or sparse accessors) animated by a
channel on a node's ``weights`` whose keyframes are one-hot (``STEP`` or ``LINEAR``: the keyframe
poses are the frames). Frame k is ``POSITION + target t`` for the target t weighted 1 at keyframe k.
A mesh without morph targets or animation is a one-frame animation. Node transforms are ignored
(positions are in the mesh's space). The header, the chunk lengths against the file size and every
accessor's extent against its buffer view, buffer and the binary chunk are checked before anything
is read; anything else is an :class:`AnimationFileError` naming the file and the reason.
"""
from __future__ import annotations

import json
import shutil
import struct

import numpy as np

from .base import AnimationReader, SideFileWriter, file_size
from .errors import AnimationFileError, format_bytes
from .spec import AnimationFormat
from .mdd import frame_rate_from_times

__all__ = ["GltfReader", "GltfWriter", "MAX_FRAMES", "DEFAULT_FRAME_RATE", "SKIN_MATERIAL"]

MAX_FRAMES = 2000
DEFAULT_FRAME_RATE = 24.0

_MAGIC = b"glTF"
_HEADER = struct.Struct("<4sII")   # magic, version, total length
_CHUNK = struct.Struct("<II")      # chunk length, chunk type
_JSON = 0x4E4F534A                 # "JSON"
_BIN = 0x004E4942                  # "BIN\0"
_UINT32_MAX = 2**32 - 1

_FLOAT, _UINT = 5126, 5125
_COMPONENTS = {5120: ("i1", 1), 5121: ("u1", 1), 5122: ("<i2", 2), 5123: ("<u2", 2), 5125: ("<u4", 4),
               5126: ("<f4", 4)}
_TYPES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963

# Not metallic (glTF's default metallicFactor is 1: black without an environment map), a light skin
# colour (linear RGB, about sRGB (231, 190, 173)), roughness 0.6: a matte, skin-like surface.
SKIN_MATERIAL = {"name": "Skin", "doubleSided": True,
                 "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.52, 0.42, 1.0], "metallicFactor": 0.0,
                                          "roughnessFactor": 0.6}}
_ANIMATIONS = {"step": "STEP", "linear": "LINEAR", None: None}


def _pad(data: bytes, fill: bytes) -> bytes:
    return data + fill * (-len(data) % 4)


def _floats(a) -> list[float]:
    """float32 values as JSON numbers (Python's repr of the float64 value parses back to it exactly)."""
    return [float(x) for x in np.asarray(a, dtype=np.float32).ravel()]


class GltfWriter(SideFileWriter):
    """glb writer (used by :class:`AnimationWriter`); displacements go to ``<tmp>.targets`` first.

    Options: ``base`` (V, 3) the primitive's rest shape (default: frame 0, then target 0 is zero and
    ``mesh.weights`` is one-hot on it; with a base every frame is a target and the weights are 0);
    ``target_names`` one name per frame (default ``frame_0000``, ...; checked against the frame count
    when the writer closes); ``animation``: ``"step"`` (default: the frames one after the other),
    ``"linear"`` (blend from each to the next) or None (no animation; a rig of morph targets).
    """

    def __init__(self, fh, path, num_vertices: int, *, faces=None, frame_rate=None, base=None, target_names=None,
                 animation: str | None = "step"):
        self.fh, self.path, self.num_vertices = fh, path, int(num_vertices)
        if faces is None:
            raise AnimationFileError(path, "a .glb animation needs the mesh's faces (faces=...; glTF "
                                           "meshes are triangles); for positions only use PC2, MDD or npy")
        f = np.asarray(faces)
        if (f.dtype.kind not in "iu" or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0
                or f.min() < 0 or f.max() >= self.num_vertices):
            raise AnimationFileError(path, f"faces must be a non-empty (F, 3) integer array of indices into "
                                           f"{self.num_vertices} vertices")
        if self.num_vertices > _UINT32_MAX // 12:
            raise AnimationFileError(path, f"a .glb cannot store {self.num_vertices} vertices")
        self.faces = np.ascontiguousarray(f, dtype="<u4")
        rate = DEFAULT_FRAME_RATE if frame_rate is None else float(frame_rate)
        if not (np.isfinite(rate) and rate > 0):
            raise AnimationFileError(path, f"frame_rate must be positive, got {frame_rate!r}")
        self.frame_rate = rate
        if animation not in _ANIMATIONS:
            raise AnimationFileError(path, f"animation must be 'step', 'linear' or None, got {animation!r}")
        self._interpolation = _ANIMATIONS[animation]
        self._names = self._check_names(target_names)
        self._base = None if base is None else self._check_base(base)
        self._rest_is_frame0 = base is None
        self.num_frames = 0
        self._mins: list[np.ndarray] = []
        self._maxs: list[np.ndarray] = []
        self._open_side(".targets", "wb")

    def _check_names(self, names) -> list[str] | None:
        if names is None:
            return None
        names = list(names)
        bad = [n for n in names if not isinstance(n, str) or not n]
        if bad:
            raise AnimationFileError(self.path, f"target_names must be non-empty strings, got {bad[0]!r}")
        return names

    def _check_base(self, base) -> np.ndarray:
        b = np.asarray(base)
        if b.shape != (self.num_vertices, 3) or b.dtype.kind not in "fiu":
            raise AnimationFileError(self.path, f"base must be a ({self.num_vertices}, 3) real array, got shape "
                                                f"{b.shape}")
        with np.errstate(over="ignore"):
            b32 = b.astype(np.float32)
        bad = ~np.isfinite(b32).all(axis=1)
        if bad.any():
            raise AnimationFileError(self.path, f"base vertex {int(np.flatnonzero(bad)[0])} is not finite in float32")
        return b32

    def _bin_size(self, frames: int) -> int:
        v = self.num_vertices
        anim = 4 * frames + 4 * frames * frames if self._interpolation else 0
        return self.faces.nbytes + 12 * v + 12 * v * frames + anim

    def write(self, chunk32: np.ndarray) -> None:
        """Append (k, V, 3) float32 frames (their displacements from frame 0 go to the side file)."""
        n = self.num_frames + len(chunk32)
        if n > MAX_FRAMES:
            raise AnimationFileError(
                self.path, f"a .glb stores at most {MAX_FRAMES} frames; refusing frame {MAX_FRAMES} and beyond "
                           f"(this chunk would make {n}): its one-hot weights animation is frames x frames floats, "
                           "so it grows quadratically; write long animations as .pc2, .mdd or .usd")
        if 12 + 8 + 8 + self._bin_size(n) + 100 * n > _UINT32_MAX:  # the JSON takes > 100 bytes a frame
            raise AnimationFileError(self.path, f"{n} frames of {self.num_vertices} vertices exceed the 4 GB "
                                                "size limit of a .glb; use .pc2, .mdd or .usd")
        if not len(chunk32):
            return
        if self._base is None:
            self._base = np.array(chunk32[0], dtype=np.float32)
        delta = np.subtract(chunk32, self._base, dtype=np.float32)
        self._side.write(delta.astype("<f4", copy=False).tobytes())
        self._mins.extend(delta.min(axis=1))
        self._maxs.extend(delta.max(axis=1))
        self.num_frames = n

    def _json(self) -> bytes:
        nf, v, F = len(self.faces), self.num_vertices, self.num_frames
        o_idx = 0
        o_base = o_idx + self.faces.nbytes
        o_tgt = o_base + 12 * v
        o_time = o_tgt + 12 * v * F
        o_w = o_time + 4 * F
        total = self._bin_size(F)
        times = self._times()
        views = [
            {"buffer": 0, "byteOffset": o_idx, "byteLength": self.faces.nbytes, "target": _ELEMENT_ARRAY_BUFFER},
            {"buffer": 0, "byteOffset": o_base, "byteLength": 12 * v, "target": _ARRAY_BUFFER},
            {"buffer": 0, "byteOffset": o_tgt, "byteLength": 12 * v * F, "byteStride": 12, "target": _ARRAY_BUFFER},
        ]
        accessors = [
            {"bufferView": 0, "componentType": _UINT, "count": 3 * nf, "type": "SCALAR"},
            {"bufferView": 1, "componentType": _FLOAT, "count": v, "type": "VEC3",
             "min": _floats(self._base.min(axis=0)), "max": _floats(self._base.max(axis=0))},
        ]
        if self._interpolation:  # accessors 2 and 3: keyframe times and one-hot weights
            views += [{"buffer": 0, "byteOffset": o_time, "byteLength": 4 * F},
                      {"buffer": 0, "byteOffset": o_w, "byteLength": 4 * F * F}]
            accessors += [{"bufferView": 3, "componentType": _FLOAT, "count": F, "type": "SCALAR",
                           "min": _floats(times[:1]), "max": _floats(times[-1:])},
                          {"bufferView": 4, "componentType": _FLOAT, "count": F * F, "type": "SCALAR"}]
        targets = []
        for f in range(F):
            targets.append({"POSITION": len(accessors)})
            accessors.append({"bufferView": 2, "byteOffset": 12 * v * f, "componentType": _FLOAT, "count": v,
                              "type": "VEC3", "min": _floats(self._mins[f]), "max": _floats(self._maxs[f])})
        from .. import __version__
        names = self._names if self._names is not None else [f"frame_{f:04d}" for f in range(F)]
        weights = [1.0] + [0.0] * (F - 1) if self._rest_is_frame0 else [0.0] * F
        doc = {
            "asset": {"version": "2.0", "generator": f"warpwave {__version__}"},
            "scene": 0,
            "scenes": [{"nodes": [0]}],
            "nodes": [{"mesh": 0, "name": "Face"}],
            "materials": [SKIN_MATERIAL],
            "meshes": [{"name": "Face",
                        "primitives": [{"attributes": {"POSITION": 1}, "indices": 0, "mode": 4, "material": 0,
                                        "targets": targets}],
                        "weights": weights,
                        "extras": {"targetNames": names}}],
            "buffers": [{"byteLength": total}],
            "bufferViews": views,
            "accessors": accessors,
        }
        if self._interpolation:
            doc["animations"] = [{"name": "frames" if self._rest_is_frame0 else "shapes",
                                  "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
                                  "samplers": [{"input": 2, "output": 3, "interpolation": self._interpolation}],
                                  "extras": {"frameRate": self.frame_rate}}]
        return _pad(json.dumps(doc, separators=(",", ":")).encode("utf-8"), b" ")

    def _times(self) -> np.ndarray:
        return (np.arange(self.num_frames, dtype=np.float64) / self.frame_rate).astype("<f4")

    def finish(self) -> None:
        """Write header, JSON chunk and BIN chunk (indices, base, the spooled targets, times, weights)."""
        self._side.close()
        if self.num_frames == 0:
            raise AnimationFileError(self.path, "no frames written; a .glb needs at least one (frame 0 is its mesh)")
        if self._names is not None and len(self._names) != self.num_frames:
            raise AnimationFileError(self.path, f"{len(self._names)} target_names for {self.num_frames} frames")
        js = self._json()
        bin_len = self._bin_size(self.num_frames)
        total = _HEADER.size + 2 * _CHUNK.size + len(js) + bin_len
        if total > _UINT32_MAX:
            raise AnimationFileError(self.path, f"the .glb would be {format_bytes(total)}, over the 4 GB limit of "
                                                "the format; use .pc2, .mdd or .usd")
        fh = self.fh
        fh.write(_HEADER.pack(_MAGIC, 2, total))
        fh.write(_CHUNK.pack(len(js), _JSON))
        fh.write(js)
        fh.write(_CHUNK.pack(bin_len, _BIN))
        fh.write(self.faces.tobytes())
        fh.write(self._base.astype("<f4").tobytes())
        with open(self._side_path, "rb") as side:
            shutil.copyfileobj(side, fh, 1 << 20)  # 1 MB buffer: memory stays bounded
        if self._interpolation:
            self._write_one_hot_weights(fh)
        self.discard()

    def _write_one_hot_weights(self, fh) -> None:
        fh.write(self._times().tobytes())
        F = self.num_frames
        rows = max(1, (1 << 20) // (4 * F))  # one-hot rows, about 1 MB at a time
        for start in range(0, F, rows):
            stop = min(F, start + rows)
            block = np.zeros((stop - start, F), "<f4")
            block[np.arange(stop - start), np.arange(start, stop)] = 1.0
            fh.write(block.tobytes())


# -------------------------------------------------------------------------------------------------
# reading


class GltfReader(AnimationReader):
    """Frames of a glb's morph-target animation (see the module docstring for what is accepted).

    Extra attributes: ``times`` (F,) float64 seconds of the keyframes, ``targets`` (F,) the morph
    target of each frame, :meth:`read_faces` the triangles (T, 3) int64.
    """

    def __init__(self, path):
        self.path = str(path)
        self.dtype = np.dtype(np.float32)
        self._fh = None
        size = file_size(self.path)
        try:
            self._fh = open(self.path, "rb")
        except OSError as e:
            raise AnimationFileError(self.path, f"cannot read: {e.strerror or e}") from None
        try:
            self._parse(size)
        except BaseException:
            self.close()
            raise

    # --- file structure ---------------------------------------------------------------------------

    def _fail(self, problem: str):
        raise AnimationFileError(self.path, problem)

    def _read_at(self, offset: int, length: int) -> bytes:
        try:
            self._fh.seek(offset)
            data = self._fh.read(length)
        except OSError as e:
            raise AnimationFileError(self.path, f"cannot read: {e.strerror or e}") from None
        if len(data) != length:
            self._fail(f"file ended at byte {offset + len(data):,} while reading {length:,} bytes at {offset:,} "
                       "(truncated?)")
        return data

    def _parse(self, size: int) -> None:
        if size < _HEADER.size:
            self._fail(f"too short for a glb header ({size} of {_HEADER.size} bytes)")
        magic, version, length = _HEADER.unpack(self._read_at(0, _HEADER.size))
        if magic != _MAGIC:
            self._fail(f"not a binary glTF file (magic {magic!r}, expected {_MAGIC!r})")
        if version != 2:
            self._fail(f"glTF version {version}; only version 2 is read")
        if length != size:
            self._fail(f"header declares {length:,} bytes but the file holds {size:,} "
                       f"({'truncated' if size < length else 'unexplained bytes at the end'})")
        chunks, pos = [], _HEADER.size
        while pos < size:
            if pos + _CHUNK.size > size:
                self._fail(f"chunk header at byte {pos:,} runs past the end of the {size:,}-byte file")
            clen, ctype = _CHUNK.unpack(self._read_at(pos, _CHUNK.size))
            if pos + _CHUNK.size + clen > size:
                self._fail(f"chunk at byte {pos:,} declares {clen:,} bytes, past the end of the {size:,}-byte file")
            chunks.append((ctype, pos + _CHUNK.size, clen))
            pos += _CHUNK.size + clen
        if not chunks or chunks[0][0] != _JSON:
            self._fail("the first chunk is not the JSON chunk")
        _, jpos, jlen = chunks[0]
        try:
            doc = json.loads(self._read_at(jpos, jlen).decode("utf-8"))
        except (UnicodeDecodeError, ValueError, RecursionError) as e:
            self._fail(f"JSON chunk is not valid JSON: {str(e)[:200]}")
        if not isinstance(doc, dict):
            self._fail("JSON chunk is not a glTF object")
        self._doc = doc
        self._bin = next(((p, n) for t, p, n in chunks[1:] if t == _BIN), None)
        asset = doc.get("asset")
        ver = asset.get("version") if isinstance(asset, dict) else None
        if not isinstance(ver, str) or not ver.startswith("2."):
            self._fail(f"asset.version is {ver!r}; only glTF 2.x is read")
        self._setup()

    def _list(self, key: str) -> list:
        v = self._doc.get(key, [])
        if not isinstance(v, list):
            self._fail(f"'{key}' is not an array")
        return v

    def _item(self, key: str, i, what: str) -> dict:
        items = self._list(key)
        if type(i) is not int or not 0 <= i < len(items) or not isinstance(items[i], dict):
            self._fail(f"{what} refers to {key}[{i!r}], which does not exist ({len(items)} {key})")
        return items[i]

    @staticmethod
    def _uint(obj: dict, key: str, default=None):
        v = obj.get(key, default)
        return v if type(v) is int and v >= 0 else None

    def _view_span(self, vi, what: str) -> tuple[int, int, int | None]:
        """(absolute file offset, byte length, byteStride or None) of buffer view ``vi``, checked."""
        view = self._item("bufferViews", vi, what)
        bi, off, length = self._uint(view, "buffer"), self._uint(view, "byteOffset", 0), self._uint(view, "byteLength")
        stride = view.get("byteStride")
        if bi is None or off is None or length is None or (stride is not None and (type(stride) is not int or
                                                                                   not 4 <= stride <= 252)):
            self._fail(f"bufferViews[{vi}] ({what}) has a missing or invalid buffer, byteOffset, byteLength or "
                       "byteStride")
        buf = self._item("buffers", bi, f"bufferViews[{vi}]")
        if buf.get("uri") is not None or bi != 0:
            self._fail(f"bufferViews[{vi}] ({what}) uses buffers[{bi}], which is not the glb's BIN chunk "
                       "(external or embedded buffers are not read)")
        blen = self._uint(buf, "byteLength")
        if blen is None:
            self._fail("buffers[0].byteLength is missing or invalid")
        if self._bin is None:
            self._fail(f"{what} needs the binary chunk, but the file has none")
        bpos, bsize = self._bin
        if blen > bsize:
            self._fail(f"buffers[0] declares {blen:,} bytes but the BIN chunk holds {bsize:,} (truncated or corrupt)")
        if off + length > blen:
            self._fail(f"bufferViews[{vi}] ({what}) at {off:,}+{length:,} runs past the {blen:,}-byte buffer")
        return bpos + off, length, stride

    def _accessor(self, ai, what: str, types: tuple[str, ...], float_only: bool = True) -> np.ndarray:
        """Accessor ``ai`` as a (count, components) array (float32, or the stored integer type),
        every extent checked against the buffer view, the buffer and the BIN chunk before reading."""
        acc = self._item("accessors", ai, what)
        ct, typ, count = acc.get("componentType"), acc.get("type"), self._uint(acc, "count")
        if typ not in types or type(ct) is not int or ct not in _COMPONENTS or count is None or count < 1:
            self._fail(f"accessors[{ai}] ({what}) must be a non-empty {'/'.join(types)} accessor "
                       f"(type {typ!r}, componentType {ct!r}, count {acc.get('count')!r})")
        if float_only and ct != _FLOAT:
            self._fail(f"accessors[{ai}] ({what}) has componentType {ct}; only float (5126) is read")
        if acc.get("normalized"):
            self._fail(f"accessors[{ai}] ({what}) is normalized; not supported")
        dt, csize = _COMPONENTS[ct]
        ncomp = _TYPES[typ]
        elem = csize * ncomp
        if "bufferView" in acc:
            pos, vlen, stride = self._view_span(acc["bufferView"], f"accessors[{ai}]")
            off = self._uint(acc, "byteOffset", 0)
            if off is None:
                self._fail(f"accessors[{ai}] ({what}) has an invalid byteOffset")
            stride = stride or elem
            span = off + stride * (count - 1) + elem
            if span > vlen:
                self._fail(f"accessors[{ai}] ({what}): {count:,} elements of {elem} bytes (stride {stride}) at "
                           f"offset {off:,} need {span:,} bytes, the buffer view holds {vlen:,}")
            raw = self._read_at(pos + off, span - off)
            arr = np.ndarray((count, ncomp), dtype=dt, buffer=raw, strides=(stride, csize)).copy()
        else:
            arr = np.zeros((count, ncomp), dtype=dt)
        sparse = acc.get("sparse")
        if sparse is not None:
            self._apply_sparse(ai, what, sparse, arr, dt, csize, ncomp)
        return arr.astype(np.float32 if ct == _FLOAT else arr.dtype.newbyteorder("="), copy=False)

    def _apply_sparse(self, ai, what, sparse, arr, dt, csize, ncomp) -> None:
        bad = f"accessors[{ai}] ({what}) has an invalid sparse block"
        if not isinstance(sparse, dict) or not isinstance(sparse.get("indices"), dict) \
                or not isinstance(sparse.get("values"), dict):
            self._fail(bad)
        n = self._uint(sparse, "count")
        idx, val = sparse["indices"], sparse["values"]
        ict = idx.get("componentType")
        if n is None or n < 1 or n > len(arr) or type(ict) is not int or ict not in (5121, 5123, 5125):
            self._fail(bad)
        idt, isize = _COMPONENTS[ict]
        parts = []
        for block, bdt, esize in ((idx, idt, isize), (val, dt, csize * ncomp)):
            pos, vlen, _ = self._view_span(block.get("bufferView"), f"accessors[{ai}].sparse")
            off = self._uint(block, "byteOffset", 0)
            if off is None or off + n * esize > vlen:
                self._fail(f"{bad}: {n:,} entries of {esize} bytes do not fit its buffer view")
            parts.append(np.frombuffer(self._read_at(pos + off, n * esize), dtype=bdt))
        where = parts[0].astype(np.int64)
        if where.max() >= len(arr):
            self._fail(f"{bad}: index {int(where.max())} is not below the count {len(arr)}")
        arr[where] = parts[1].reshape(n, ncomp)

    # --- the mesh and its animation ---------------------------------------------------------------

    def _setup(self) -> None:
        meshes = self._list("meshes")
        if len(meshes) != 1:
            self._fail(f"holds {len(meshes)} meshes; only a glb with exactly one mesh is read")
        mesh = self._item("meshes", 0, "the mesh")
        prims = mesh.get("primitives")
        if not isinstance(prims, list) or len(prims) != 1 or not isinstance(prims[0], dict):
            self._fail(f"the mesh has {len(prims) if isinstance(prims, list) else 'no'} primitives; only a mesh "
                       "with exactly one primitive is read")
        prim = prims[0]
        attrs = prim.get("attributes")
        if not isinstance(attrs, dict) or "POSITION" not in attrs:
            self._fail("the mesh primitive has no POSITION attribute")
        self._prim = prim
        self._base = self._accessor(attrs["POSITION"], "POSITION", ("VEC3",))
        self.num_vertices = len(self._base)
        targets = prim.get("targets", [])
        if not isinstance(targets, list):
            self._fail("the primitive's targets are not an array")
        self._target_acc = []
        for t, tgt in enumerate(targets):
            if not isinstance(tgt, dict) or "POSITION" not in tgt:
                self._fail(f"morph target {t} has no POSITION displacement; only position morph targets are read")
            self._target_acc.append(tgt["POSITION"])
        anim = self._weights_animation()
        if anim is None:
            if targets:
                self._fail(f"the mesh has {len(targets)} morph targets but no animation of its node's weights")
            self.times, self.targets, self.frame_rate = np.zeros(1), np.array([-1]), None
        else:
            self.times, self.targets, self.frame_rate = anim
        self.num_frames = len(self.targets)

    def _weights_animation(self):
        """(times, target per keyframe, frame_rate) of the first channel animating the weights of a
        node that shows the mesh; None if there is none."""
        nodes = self._list("nodes")
        mesh_nodes = [i for i, n in enumerate(nodes) if isinstance(n, dict) and type(n.get("mesh")) is int
                      and n["mesh"] == 0]
        for a, anim in enumerate(self._list("animations")):
            if not isinstance(anim, dict) or not isinstance(anim.get("channels"), list):
                self._fail(f"animations[{a}] has no channels array")
            for c, ch in enumerate(anim["channels"]):
                tgt = ch.get("target") if isinstance(ch, dict) else None
                if not isinstance(tgt, dict) or tgt.get("path") != "weights" or type(tgt.get("node")) is not int \
                        or tgt["node"] not in mesh_nodes:
                    continue
                samplers = anim.get("samplers")
                si = ch.get("sampler")
                if not isinstance(samplers, list) or type(si) is not int or not 0 <= si < len(samplers) \
                        or not isinstance(samplers[si], dict):
                    self._fail(f"animations[{a}].channels[{c}] refers to a missing sampler {si!r}")
                return self._one_hot(a, samplers[si], anim)
        return None

    def _one_hot(self, a: int, sampler: dict, anim: dict):
        interp = sampler.get("interpolation", "LINEAR")
        if interp not in ("STEP", "LINEAR"):
            self._fail(f"animations[{a}]'s weights use {interp!r} interpolation; only STEP (or LINEAR) one-hot "
                       "keyframes are read")
        n_t = len(self._target_acc)
        if n_t == 0:
            self._fail(f"animations[{a}] animates the weights of a mesh without morph targets")
        times = self._accessor(sampler.get("input"), "keyframe times", ("SCALAR",))[:, 0].astype(np.float64)
        k = len(times)
        if not np.isfinite(times).all() or (k > 1 and not (np.diff(times) > 0).all()):
            self._fail(f"animations[{a}]'s keyframe times are not finite and increasing")
        w = self._accessor(sampler.get("output"), "morph weights", ("SCALAR",))[:, 0]
        if len(w) != k * n_t:
            self._fail(f"animations[{a}] has {len(w):,} weights for {k:,} keyframes of {n_t:,} morph targets "
                       f"(expected {k * n_t:,})")
        w = w.reshape(k, n_t)
        ones = w == 1.0
        hot = (ones.sum(axis=1) == 1) & ((ones | (w == 0.0)).all(axis=1))
        if not hot.all():
            bad = int(np.flatnonzero(~hot)[0])
            self._fail(f"keyframe {bad} of animations[{a}] does not weight exactly one morph target by 1 (and the "
                       "others by 0); only one-hot weight animations are read as frames")
        rate = None
        extras = anim.get("extras")
        if isinstance(extras, dict):
            r = extras.get("frameRate")
            if type(r) in (int, float) and np.isfinite(r) and r > 0:
                rate = float(r)
        if rate is None:
            rate = frame_rate_from_times(times)
        return times, ones.argmax(axis=1), rate

    def _target(self, t: int) -> np.ndarray | None:
        if t < 0:
            return None
        arr = self._accessor(self._target_acc[t], f"morph target {t}", ("VEC3",))
        if len(arr) != self.num_vertices:
            self._fail(f"morph target {t} has {len(arr)} displacements for {self.num_vertices} vertices")
        return arr

    def _read(self, start, stop):
        if self._fh is None:
            self._fail("reader is closed")
        out = np.empty((stop - start, self.num_vertices, 3), np.float32)
        for i in range(start, stop):
            out[i - start] = self._base
            delta = self._target(int(self.targets[i]))
            if delta is not None:  # where the displacement is 0 the base is kept bit for bit (also -0.0)
                with np.errstate(all="ignore"):  # inf or NaN: reported by read() naming the frame
                    np.add(out[i - start], delta, out=out[i - start], where=delta != 0)
        return out

    def read_faces(self) -> np.ndarray:
        """The primitive's triangles (T, 3) int64 (mode 4 with indices only)."""
        if self._prim.get("mode", 4) != 4 or "indices" not in self._prim:
            self._fail("the primitive is not an indexed triangle list (mode 4 with indices)")
        idx = self._accessor(self._prim["indices"], "indices", ("SCALAR",), float_only=False)[:, 0]
        if idx.dtype.kind not in "u" or len(idx) % 3 or idx.max() >= self.num_vertices:
            self._fail(f"the indices are not triangles of unsigned indices below {self.num_vertices}")
        return idx.astype(np.int64).reshape(-1, 3)

    def close(self):
        if self._fh is not None:
            self._fh.close()
            self._fh = None


# The row of this format in warpwave.io.animation's format table (see warpwave.io.spec).
FORMATS = (AnimationFormat(
    "glb", (".glb",), GltfReader, GltfWriter, float32_only=True, takes_faces=True,
    refused=((".gltf", "text glTF (.gltf) is not supported: only binary glTF (.glb, one file with the buffer "
                       "inside) is written and read; use a .glb name"),)),)
