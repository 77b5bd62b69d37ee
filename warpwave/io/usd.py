"""USD animations: the time-sampled ``points`` of one mesh (or other point-based) prim.

Needs the optional extra ``warpwave[usd]`` (PyPI ``usd-core``, module ``pxr``); without it every
call raises AnimationFileError saying so.

Reading: the prim at ``prim_path``, or else the first ``UsdGeom.PointBased`` prim (Mesh, Points,
...) in the stage whose ``points`` are time-sampled (else the first with any points: one frame).
Frames are the time samples in increasing time-code order; ``frame_rate`` is the layer's authored
``timeCodesPerSecond`` (or ``framesPerSecond``), else None. Frames are read sample by sample, but
USD itself loads the layer's samples when the stage opens, so USD is not memory-mapped here.

Writing: a ``UsdGeom.Mesh`` at ``prim_path`` (default ``/Face``, the default prim; ``UsdGeom.Points``
when no faces are given) with ``faceVertexCounts``/``faceVertexIndices`` from ``faces`` (CCW =
USD's default ``rightHanded`` orientation), ``points`` (float32) and ``extent`` sampled at time codes
``start_time + i``, the stage's time range and ``timeCodesPerSecond``/``framesPerSecond`` =
``frame_rate`` (when given). The format follows the extension: ``.usda`` text, ``.usd``/``.usdc``
binary crate. Samples are kept in memory until the writer closes (a USD layer is written whole).

Blendshape rigs (:func:`write_usd_rig`, used by :func:`warpwave.rig.write_rig`): UsdSkel, the
schema DCC tools (usdview, Blender, Houdini, Maya) load as a rig::

    /Rig            SkelRoot (the default prim; the stage's up axis is Y, metersPerUnit authored:
                    0.01 by default, USD's own fallback, the bundled ICT face's centimetres)
      Skeleton      Skeleton with one joint "root" (identity bind and rest transforms); its
                    skel:animationSource is /Rig/Animation
      Face          Mesh: the neutral's points and triangles, SkelBindingAPI with skel:skeleton,
                    skel:blendShapes (the shape names, any text) and skel:blendShapeTargets (its
                    BlendShape children), every point bound rigidly to "root" (weight 1)
        <name>      one UsdSkel.BlendShape per shape: offsets = shape - neutral (float32), with
                    pointIndices listing only the points that move where that stores less (fewer
                    than 3/4 of the points move: 16 bytes a listed point against 12 for every point)
      Animation     SkelAnimation: the root joint's identity transform, blendShapes = the names,
                    blendShapeWeights = 0 (the rest pose is the neutral); with ``clip=True`` also
                    time samples k = 0 .. S-1 weighting shape k by 1 (each shape once, blending)

BlendShape prim names are the shape names made valid USD identifiers (``Tf.MakeValidIdentifier``,
``_2``, ``_3`` ... appended where two collide); the original names are the skel:blendShapes tokens.

Robustness: usd-core's binary (crate) parser trusts counts inside the file and, fed a corrupt file,
can allocate until the process is killed. So a crate file's table of contents is checked against
the file size first, and the file is then parsed once in a child process with a heap limit
(:func:`probe_crate`, about 1 s extra) before it is opened here. Text ``.usda`` files are parsed
directly (fuzzing found no such failure there).
"""
from __future__ import annotations

import os
import re
import struct

import numpy as np

from .base import AnimationReader, file_size
from .errors import AnimationFileError
from .spec import AnimationFormat

__all__ = ["UsdReader", "UsdWriter", "require_pxr", "write_usd_rig"]

DEFAULT_PRIM = "/Face"


def require_pxr(path):
    """Import pxr's modules or raise AnimationFileError naming the ``warpwave[usd]`` extra."""
    try:
        from pxr import Sdf, Usd, UsdGeom, Vt
    except ImportError:
        raise AnimationFileError(path, "USD files need the optional dependency usd-core: "
                                       "pip install 'warpwave[usd]'") from None
    return Usd, UsdGeom, Sdf, Vt


def _usd_message(err: Exception) -> str:
    """First readable message of a (multi-line) pxr Tf error (whose str() may itself fail to decode)."""
    try:
        text = str(err)
    except Exception:  # Tf.ErrorException.__str__ decodes file bytes quoted in the message as UTF-8
        text = "the USD library's error message is not valid UTF-8 (corrupt text in the file)"
    msgs = re.findall(r": '(.*)'\s*$", text, flags=re.M)
    return (msgs[0] if msgs else text.strip().splitlines()[0] if text.strip() else type(err).__name__)[:300]


_CRATE_MAGIC = b"PXR-USDC"
_CRATE_SECTIONS = 64  # a crate file has 6 sections (TOKENS, STRINGS, FIELDS, FIELDSETS, PATHS, SPECS)


def is_crate(path) -> bool:
    with open(path, "rb") as fh:
        return fh.read(8) == _CRATE_MAGIC


def check_crate(path, size: int) -> None:
    """Sanity-check a binary crate file's table of contents against the file size before usd-core
    parses it: usd-core trusts the section sizes and allocates what they declare (a shifted or forged
    table made it allocate gigabytes in fuzzing). Text (.usda) files are not affected."""
    with open(path, "rb") as fh:
        head = fh.read(24)
        if head[:8] != _CRATE_MAGIC:
            return
        if len(head) < 24:
            raise AnimationFileError(path, "truncated USD crate header")
        toc = struct.unpack("<Q", head[16:24])[0]
        if not 24 <= toc <= size - 8:
            raise AnimationFileError(path, f"USD crate table of contents at byte {toc:,} is outside the "
                                           f"{size:,}-byte file (truncated or corrupt)")
        fh.seek(toc)
        count = struct.unpack("<Q", fh.read(8))[0]
        if not 0 < count <= _CRATE_SECTIONS or toc + 8 + 32 * count > size:
            raise AnimationFileError(path, f"USD crate declares {count:,} sections; corrupt")
        table = fh.read(32 * count)
    for k in range(count):
        name = table[32 * k:32 * k + 16].split(b"\0", 1)[0]
        start, length = struct.unpack("<qq", table[32 * k + 16:32 * k + 32])
        if not (name.isalpha() and name.isupper()) or start < 24 or length < 0 or start + length > toc:
            raise AnimationFileError(path, f"USD crate section {k} ({name[:16]!r}) at {start:,}+{length:,} "
                                           f"does not fit before the table at {toc:,}; corrupt")


# Run in a child process: parse the stage and every points sample under a memory limit.
_PROBE = """
import sys
from pxr import Usd, UsdGeom
stage = Usd.Stage.Open(sys.argv[1])
for prim in stage.Traverse():
    if prim.IsA(UsdGeom.PointBased):
        attr = UsdGeom.PointBased(prim).GetPointsAttr()
        for t in attr.GetTimeSamples() or [Usd.TimeCode.Default()]:
            attr.Get(t)
"""


def probe_crate(path, size: int) -> None:
    """Parse a binary crate file in a child process limited to ``2 GB + 16 x file size`` of heap.

    usd-core's crate reader trusts the counts inside its compressed sections; in fuzzing, single
    flipped bytes made it allocate until the process was killed. A child that runs out of memory or
    crashes is reported as AnimationFileError instead of taking this process down.
    """
    import resource
    import subprocess
    import sys

    limit = (2 << 30) + 16 * size

    def cap():  # runs in the child before exec
        resource.setrlimit(resource.RLIMIT_DATA, (limit, limit))

    try:
        run = subprocess.run([sys.executable, "-c", _PROBE, path], capture_output=True, preexec_fn=cap,
                             timeout=120 + size / 5e6)
    except subprocess.TimeoutExpired:
        raise AnimationFileError(path, "usd-core did not finish parsing it in time; corrupt?") from None
    if run.returncode == 0:
        return
    text = run.stderr.decode("utf8", errors="replace")
    msgs = re.findall(r": '(.*)'\s*$", text, flags=re.M)
    if msgs and "bad_alloc" not in msgs[0]:
        raise AnimationFileError(path, f"cannot open as USD: {msgs[0][:300]}")
    raise AnimationFileError(path, f"usd-core failed to parse it within {limit / 1e9:.1f} GB of memory "
                                   f"(exit status {run.returncode}); the file is corrupt")


# customData key on the points attribute of an animation of no frames: its vertex count (int).
NUM_VERTICES_KEY = "warpwave:numVertices"


def _declared_vertices(attr) -> int | None:
    """The vertex count a 0-frame animation declares on its points attribute, or None."""
    n = attr.GetCustomDataByKey(NUM_VERTICES_KEY)
    return int(n) if isinstance(n, int) and not isinstance(n, bool) and n > 0 else None


class UsdReader(AnimationReader):
    """Time-sampled points of one USD prim. Extra attributes: ``prim_path``, ``times`` (F,) float64."""

    def __init__(self, path, prim_path: str | None = None):
        self.path = str(path)
        Usd, UsdGeom, Sdf, _ = require_pxr(self.path)
        size = file_size(self.path)
        check_crate(self.path, size)
        if is_crate(self.path):
            probe_crate(self.path, size)
        try:
            layer = Sdf.Layer.Find(os.path.abspath(self.path))
            if layer:  # the layer registry caches open layers; the file may have been replaced since
                layer.Reload(True)
            self._stage = Usd.Stage.Open(self.path)
        except Exception as e:  # pxr raises Tf.ErrorException (and others) on unreadable files
            raise AnimationFileError(self.path, f"cannot open as USD: {_usd_message(e)}") from None
        prim = self._find_prim(UsdGeom, prim_path)
        self.prim_path = str(prim.GetPath())
        self._attr = UsdGeom.PointBased(prim).GetPointsAttr()
        samples = list(self._attr.GetTimeSamples())
        declared = _declared_vertices(self._attr)
        if not samples and not self._attr.HasValue() and declared is not None:
            # an animation of no frames, as UsdWriter writes one: its vertex count is declared instead
            self._codes, self.times = [], np.zeros(0, dtype=np.float64)
            self.num_frames, self.num_vertices, self.dtype = 0, declared, np.dtype(np.float32)
        else:
            self._codes = samples if samples else [Usd.TimeCode.Default()]
            self.times = np.array(samples if samples else [0.0], dtype=np.float64)
            first = self._get(0)
            self.num_frames, self.num_vertices, self.dtype = len(self._codes), len(first), first.dtype
        if self.num_vertices == 0:
            raise AnimationFileError(self.path, f"prim {self.prim_path} has no points")
        lay = self._stage.GetRootLayer()
        rate = (lay.timeCodesPerSecond if lay.HasTimeCodesPerSecond()
                else lay.framesPerSecond if lay.HasFramesPerSecond() else None)
        self.frame_rate = float(rate) if rate else None

    def _find_prim(self, UsdGeom, prim_path):
        if prim_path is not None:
            try:
                prim = self._stage.GetPrimAtPath(prim_path)
            except Exception:  # not a valid SdfPath string
                prim = None
            if not prim or not prim.IsA(UsdGeom.PointBased):
                raise AnimationFileError(self.path, f"has no point-based prim (Mesh, Points) at {prim_path}")
            return prim
        candidates = [p for p in self._stage.Traverse() if p.IsA(UsdGeom.PointBased)]
        timed = [p for p in candidates if UsdGeom.PointBased(p).GetPointsAttr().GetNumTimeSamples() > 0]
        with_points = [p for p in candidates if UsdGeom.PointBased(p).GetPointsAttr().HasValue()]
        declared = [p for p in candidates if _declared_vertices(UsdGeom.PointBased(p).GetPointsAttr()) is not None]
        if not (timed or with_points or declared):
            raise AnimationFileError(self.path, "holds no mesh or points prim with points")
        return (timed or with_points or declared)[0]

    def _get(self, i: int) -> np.ndarray:
        try:
            value = self._attr.Get(self._codes[i])
            arr = np.asarray(value) if value is not None else None
        except Exception as e:
            raise AnimationFileError(self.path, f"cannot read points at time {self.times[i]:g}: {_usd_message(e)}") from None
        if arr is None or arr.ndim != 2 or arr.shape[1] != 3 or arr.dtype.kind != "f":
            raise AnimationFileError(self.path, f"points of {self.prim_path} at time {self.times[i]:g} are not "
                                                "an array of 3-vectors")
        return arr.astype(np.float32 if arr.dtype.itemsize <= 4 else np.float64)

    def _read(self, start, stop):
        out = np.empty((stop - start, self.num_vertices, 3), self.dtype)
        for i in range(start, stop):
            pts = self._get(i)
            if len(pts) != self.num_vertices:
                raise AnimationFileError(self.path, f"frame {i} (time {self.times[i]:g}) of {self.prim_path} has "
                                                    f"{len(pts)} points, frame 0 has {self.num_vertices}")
            out[i - start] = pts
        return out

    def close(self):
        self._attr = None
        self._stage = None


class UsdWriter:
    """USD writer (used by :class:`AnimationWriter`); exports the layer to ``fh.name`` on finish."""

    def __init__(self, fh, path, num_vertices: int, *, faces=None, frame_rate=None, prim_path: str = DEFAULT_PRIM,
                 start_time: float = 0.0):
        Usd, UsdGeom, Sdf, Vt = require_pxr(path)
        self._Vt, self.fh, self.path, self.num_vertices = Vt, fh, path, num_vertices
        self.start_time, self.num_frames = float(start_time), 0
        try:
            self.stage = Usd.Stage.CreateInMemory()
            UsdGeom.SetStageUpAxis(self.stage, UsdGeom.Tokens.y)
            if faces is not None:
                f = np.asarray(faces, dtype=np.int64)
                if f.ndim != 2 or f.shape[1] != 3 or (f.size and (f.min() < 0 or f.max() >= num_vertices)):
                    raise AnimationFileError(path, f"faces must be (F, 3) indices into {num_vertices} vertices")
                geom = UsdGeom.Mesh.Define(self.stage, prim_path)
                geom.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(f), 3, np.int32)))
                geom.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(f.astype(np.int32).ravel()))
                geom.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
            else:
                geom = UsdGeom.Points.Define(self.stage, prim_path)
            self.stage.SetDefaultPrim(geom.GetPrim())
            if frame_rate is not None:
                self.stage.SetTimeCodesPerSecond(float(frame_rate))
                self.stage.SetFramesPerSecond(float(frame_rate))
        except AnimationFileError:
            raise
        except Exception as e:
            raise AnimationFileError(path, f"cannot create USD prim {prim_path!r}: {_usd_message(e)}") from None
        self._points, self._extent = geom.CreatePointsAttr(), geom.CreateExtentAttr()

    def write(self, chunk32: np.ndarray) -> None:
        for frame in chunk32:
            t = self.start_time + self.num_frames
            self._points.Set(self._Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(frame, np.float32)), t)
            ext = np.stack([frame.min(axis=0), frame.max(axis=0)]).astype(np.float32)
            self._extent.Set(self._Vt.Vec3fArray.FromNumpy(ext), t)
            self.num_frames += 1

    def finish(self) -> None:
        if self.num_frames:
            self.stage.SetStartTimeCode(self.start_time)
            self.stage.SetEndTimeCode(self.start_time + self.num_frames - 1)
        else:
            # No frames: the points attribute has no value, so its vertex count is declared in its
            # customData for UsdReader (other tools see an empty prim).
            self._points.SetCustomDataByKey(NUM_VERTICES_KEY, int(self.num_vertices))
        try:
            ok = self.stage.GetRootLayer().Export(self.fh.name)
        except Exception as e:
            raise AnimationFileError(self.path, f"USD export failed: {_usd_message(e)}") from None
        if not ok:
            raise AnimationFileError(self.path, "USD export failed")


# The row of this format in warpwave.io.animation's format table (see warpwave.io.spec).
FORMATS = (AnimationFormat("usd", (".usd", ".usda", ".usdc"), UsdReader, UsdWriter, float32_only=True,
                           takes_faces=True, reader_options=("prim_path",)),)


# -------------------------------------------------------------------------------------------------
# blendshape rigs (UsdSkel)

RIG_ROOT = "/Rig"


def _prim_names(names: list[str]) -> list[str]:
    """Valid, distinct USD prim names for ``names`` (the names themselves where already valid)."""
    from pxr import Tf

    out, used = [], set()
    for name in names:
        base = Tf.MakeValidIdentifier(name)
        ident, k = base, 1
        while ident in used or ident in ("Skeleton", "Animation"):
            k += 1
            ident = f"{base}_{k}"
        used.add(ident)
        out.append(ident)
    return out


def _points_that_move(offsets: np.ndarray) -> np.ndarray | None:
    """Indices of the points whose float32 offset is not zero, or None where listing all is smaller."""
    moving = np.flatnonzero((offsets != 0).any(axis=1))
    return moving if 0 < len(moving) < 0.75 * len(offsets) else None


def write_usd_rig(path, neutral, faces, names, offsets, *, overwrite: bool = False, clip: bool = False,
                  frame_rate: float | None = None, meters_per_unit: float = 0.01) -> None:
    """Write a UsdSkel blendshape rig (layout in the module docstring), atomically.

    neutral (V, 3) float, faces (F, 3) int (counter-clockwise), names S distinct non-empty strings,
    offsets (S, V, 3) float (shape - neutral; stored as float32). ``clip``: add the time-sampled
    weights that play each shape once; ``frame_rate``: the stage's time codes per second (with a clip);
    ``meters_per_unit``: the stage's linear unit (authored, as usd-core's validators ask).
    The extension picks the format (``.usda`` text, ``.usd``/``.usdc`` binary crate).
    """
    from .atomic import AtomicFile

    Usd, UsdGeom, Sdf, Vt = require_pxr(path)
    from pxr import Gf, UsdSkel

    neutral = np.asarray(neutral, dtype=np.float64)
    offsets = np.asarray(offsets)
    f = np.asarray(faces, dtype=np.int64)
    v = len(neutral)
    if neutral.ndim != 2 or neutral.shape[1] != 3 or v == 0:
        raise AnimationFileError(path, f"neutral must be a (V, 3) array, got shape {neutral.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0 or f.min() < 0 or f.max() >= v:
        raise AnimationFileError(path, f"faces must be a non-empty (F, 3) array of indices into {v} vertices")
    if offsets.shape != (len(names), v, 3):
        raise AnimationFileError(path, f"offsets must be ({len(names)}, {v}, 3) for {len(names)} names, got "
                                       f"{offsets.shape}")
    names = [str(n) for n in names]
    atomic = AtomicFile(path, overwrite)
    try:
        stage = Usd.Stage.CreateInMemory()
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
        UsdGeom.SetStageMetersPerUnit(stage, float(meters_per_unit))
        root = UsdSkel.Root.Define(stage, RIG_ROOT)
        stage.SetDefaultPrim(root.GetPrim())
        identity = Vt.Matrix4dArray([Gf.Matrix4d(1.0)])

        skel = UsdSkel.Skeleton.Define(stage, f"{RIG_ROOT}/Skeleton")
        skel.CreateJointsAttr(Vt.TokenArray(["root"]))
        skel.CreateBindTransformsAttr(identity)
        skel.CreateRestTransformsAttr(identity)

        anim = UsdSkel.Animation.Define(stage, f"{RIG_ROOT}/Animation")
        anim.CreateJointsAttr(Vt.TokenArray(["root"]))
        anim.CreateTranslationsAttr(Vt.Vec3fArray([Gf.Vec3f(0.0)]))
        anim.CreateRotationsAttr(Vt.QuatfArray([Gf.Quatf(1.0)]))
        anim.CreateScalesAttr(Vt.Vec3hArray([Gf.Vec3h(1.0)]))
        anim.CreateBlendShapesAttr(Vt.TokenArray(names))
        weights = anim.CreateBlendShapeWeightsAttr(Vt.FloatArray(len(names)))  # zeros: the rest pose
        UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])

        mesh = UsdGeom.Mesh.Define(stage, f"{RIG_ROOT}/Face")
        pts = neutral.astype(np.float32)
        mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pts))
        mesh.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(np.stack([pts.min(axis=0), pts.max(axis=0)])))
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(f), 3, np.int32)))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(f.astype(np.int32).ravel()))
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
        binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
        binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
        binding.CreateJointIndicesPrimvar(True, 1).Set(Vt.IntArray([0]))     # constant: every point on root
        binding.CreateJointWeightsPrimvar(True, 1).Set(Vt.FloatArray([1.0]))
        binding.CreateBlendShapesAttr(Vt.TokenArray(names))
        targets = []
        for name, ident, off in zip(names, _prim_names(names), offsets):
            shape = UsdSkel.BlendShape.Define(stage, mesh.GetPath().AppendChild(ident))
            off32 = np.ascontiguousarray(off, dtype=np.float32)
            moving = _points_that_move(off32)
            if moving is not None:
                shape.CreatePointIndicesAttr(Vt.IntArray.FromNumpy(moving.astype(np.int32)))
                off32 = np.ascontiguousarray(off32[moving])
            shape.CreateOffsetsAttr(Vt.Vec3fArray.FromNumpy(off32))
            targets.append(shape.GetPath())
        binding.CreateBlendShapeTargetsRel().SetTargets(targets)

        if clip and names:
            for k in range(len(names)):
                one_hot = np.zeros(len(names), np.float32)
                one_hot[k] = 1.0
                weights.Set(Vt.FloatArray.FromNumpy(one_hot), float(k))
            stage.SetStartTimeCode(0.0)
            stage.SetEndTimeCode(float(len(names) - 1))
        if frame_rate is not None:
            stage.SetTimeCodesPerSecond(float(frame_rate))
            stage.SetFramesPerSecond(float(frame_rate))
        if not stage.GetRootLayer().Export(atomic.tmp):
            raise AnimationFileError(path, "USD export failed")
    except AnimationFileError:
        atomic.abort()
        raise
    except Exception as e:
        atomic.abort()
        raise AnimationFileError(path, f"cannot write the USD rig: {_usd_message(e)}") from None
    except BaseException:
        atomic.abort()
        raise
    atomic.commit()
