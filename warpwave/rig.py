"""Blendshape rigs: retarget a set of named shapes once each and write them as a rig for DCC tools
and engines (glTF morph targets, USD UsdSkel blend shapes).

The retargeting map is affine, ``T(S) = T0 + L (S - S0)`` (docs/design.md §5, §10), so a rig retargets
exactly: for weights ``w``, ``T(S0 + sum_i w_i (S_i - S0)) = T0 + sum_i w_i (T(S_i) - T0)``. Each
shape is retargeted once and the target's morph targets are ``T(S_i) - T0``; a tool that blends
them with any weights gets what retargeting the blended source frame would give.

Public API::

    read_shapes(path, num_vertices) -> dict[name, (V_s, 3) float64]    # folder of OBJ/PLY, or .npz
    retarget_rig(retargeter, source_neutral, shapes) -> dict[name, (V_t, 3)]
    write_rig(path, target_neutral, target_faces, shapes, *, overwrite=False, clip=False, frame_rate=None)
    RIG_FORMATS                                                         # extension -> "glb" / "usd"

Every problem with the input is an :class:`~warpwave.io.AnimationFileError` (a ValueError) naming the
file (and the shape, vertex or count), raised before any retargeting or writing.
"""
from __future__ import annotations

import os
import zipfile
from collections.abc import Mapping

import numpy as np

from .io.errors import AnimationFileError

__all__ = ["read_shapes", "retarget_rig", "write_rig", "check_shapes", "rig_format", "RIG_FORMATS",
           "SHAPE_FILE_EXTENSIONS"]

RIG_FORMATS = {".glb": "glb", ".usd": "usd", ".usda": "usd", ".usdc": "usd"}
SHAPE_FILE_EXTENSIONS = (".obj", ".ply")


# --- shapes in ------------------------------------------------------------------------------------
def _fail(where, problem: str):
    """AnimationFileError naming the file ``where``, or a ValueError for in-memory input."""
    if where is None:
        raise ValueError(problem)
    raise AnimationFileError(where, problem)


def _check_one(where, name: str, shape, num_vertices: int, against: str = "the source neutral") -> np.ndarray:
    """One shape as a (num_vertices, 3) float64 array, finite; else an error naming ``where`` and ``name``."""
    arr = np.asarray(shape)
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.dtype.kind not in "fiu":
        _fail(where, f"shape {name!r} is not a (V, 3) array of numbers (shape {arr.shape}, dtype {arr.dtype})")
    if len(arr) != num_vertices:
        _fail(where, f"shape {name!r} has {len(arr)} vertices but {against} has {num_vertices}")
    arr = arr.astype(np.float64, copy=False)
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        _fail(where, f"shape {name!r}: vertex {int(np.flatnonzero(bad)[0])} is not finite")
    return arr


def check_shapes(shapes: Mapping, num_vertices: int, where=None,
                 against: str = "the source neutral") -> tuple[list[str], np.ndarray]:
    """``(names, stack (S, num_vertices, 3) float64)`` of a name -> (V, 3) mapping, checked: at least
    one shape, names non-empty strings, each shape (num_vertices, 3) and finite. Errors name ``where``
    (a path: AnimationFileError; None: ValueError) and the shape."""
    if not isinstance(shapes, Mapping):
        _fail(where, f"shapes must be a mapping of name -> (V, 3) array, got {type(shapes).__name__}")
    if len(shapes) == 0:
        _fail(where, "no shapes given (a rig needs at least one)")
    names = list(shapes)
    for n in names:
        if not isinstance(n, str) or not n.strip():
            _fail(where, f"shape names must be non-empty strings, got {n!r}")
    stack = np.empty((len(names), num_vertices, 3), np.float64)
    for i, n in enumerate(names):
        stack[i] = _check_one(where, n, shapes[n], num_vertices, against)
    return names, stack


def _read_shape_folder(folder: str, num_vertices: int) -> dict[str, np.ndarray]:
    from .io import read_obj_positions, read_ply_positions

    # positions only: a shape shares the neutral's faces, and the fast readers skip parsing them
    read = {".obj": read_obj_positions, ".ply": read_ply_positions}
    files = sorted(e for e in os.listdir(folder)
                   if os.path.splitext(e)[1].lower() in SHAPE_FILE_EXTENSIONS and not e.startswith("."))
    if not files:
        raise AnimationFileError(folder, f"holds no shape files ({' or '.join(SHAPE_FILE_EXTENSIONS)}); a shapes "
                                         "folder has one mesh per shape, named as the shape (e.g. jawOpen.obj)")
    shapes: dict[str, np.ndarray] = {}
    source: dict[str, str] = {}
    for name in files:
        stem = os.path.splitext(name)[0]
        if stem in source:
            raise AnimationFileError(os.path.join(folder, name), f"duplicate shape name {stem!r} (also "
                                                                 f"{source[stem]}); one file per shape name")
        path = os.path.join(folder, name)
        vertices = read[os.path.splitext(name)[1].lower()](path)
        shapes[stem] = _check_one(path, stem, vertices, num_vertices)
        source[stem] = name
    return shapes


def _read_shape_npz(path: str, num_vertices: int) -> dict[str, np.ndarray]:
    try:
        with zipfile.ZipFile(path) as z:
            members = z.namelist()
    except (zipfile.BadZipFile, OSError) as e:
        raise AnimationFileError(path, f"not a readable .npz (zip) file: {e}") from None
    keys = [m[:-4] if m.endswith(".npy") else m for m in members]
    dup = next((k for i, k in enumerate(keys) if k in keys[:i]), None)
    if dup is not None:
        raise AnimationFileError(path, f"duplicate shape name {dup!r} (two arrays of that name)")
    if not keys:
        raise AnimationFileError(path, "holds no arrays; a shapes .npz has one (V, 3) array per shape, keyed by name")
    shapes: dict[str, np.ndarray] = {}
    try:
        with np.load(path, allow_pickle=False) as npz:
            for k in keys:
                shapes[k] = _check_one(path, k, npz[k], num_vertices)
    except AnimationFileError:
        raise
    except (ValueError, OSError, zipfile.BadZipFile, EOFError) as e:
        raise AnimationFileError(path, f"cannot read the .npz: {e}") from None
    return shapes


def read_shapes(path, num_vertices: int) -> dict[str, np.ndarray]:
    """Named shapes of the source face: name -> (num_vertices, 3) float64 positions.

    ``path``: a folder of ``.obj`` / ``.ply`` meshes (name = file stem, e.g. the 52 ARKit names
    ``eyeBlinkLeft.obj`` ...; read in sorted file-name order; hidden files skipped) or an ``.npz``
    (name = key, in the file's order), every shape with ``num_vertices`` vertices in the source
    neutral's order. Errors (AnimationFileError naming the file): no shapes, two files or arrays of one
    name, a wrong vertex count (the count and the expected one), a vertex that is not finite.
    """
    p = os.fspath(path)
    if os.path.isdir(p):
        return _read_shape_folder(p, int(num_vertices))
    if not os.path.exists(p):
        raise AnimationFileError(p, "no such file or folder (shapes: a folder of .obj/.ply files or an .npz)")
    if os.path.splitext(p)[1].lower() == ".npz":
        return _read_shape_npz(p, int(num_vertices))
    raise AnimationFileError(p, "shapes must be a folder of .obj/.ply files (one per shape) or an .npz "
                                "(one (V, 3) array per shape, keyed by name)")


# --- retargeting ------------------------------------------------------------------------------------
def retarget_rig(retargeter, source_neutral, shapes: Mapping) -> dict[str, np.ndarray]:
    """Retarget every shape once: name -> (V_t, 3) target shape, in the shapes' order.

    retargeter: the public pipeline's object (``Remesh.retargeter(...)``) or anything with
    ``.retarget(frames (S, V_s, 3)) -> (S, V_t, 3)`` that is affine in ``frames - source_neutral``.
    source_neutral (V_s, 3): the source's neutral the shapes move from (their vertex count is checked
    against it, and against ``retargeter.num_source_vertices`` where it has one). All shapes go through
    one batched ``retarget`` call. Values: float64 (scipy backend) or float32 (warp), views of one
    (S, V_t, 3) array.
    """
    s0 = np.asarray(source_neutral)
    if s0.ndim != 2 or s0.shape[1] != 3 or len(s0) == 0:
        raise ValueError(f"source_neutral must be a (V, 3) array, got shape {s0.shape}")
    expected = getattr(retargeter, "num_source_vertices", None)
    if expected is not None and int(expected) != len(s0):
        raise ValueError(f"the retargeter maps frames of {int(expected)} source vertices but source_neutral has "
                         f"{len(s0)}")
    names, stack = check_shapes(shapes, len(s0))
    out = np.asarray(retargeter.retarget(stack))
    if out.ndim != 3 or len(out) != len(names):
        raise ValueError(f"the retargeter returned shape {out.shape} for {len(names)} shapes")
    return dict(zip(names, out))


# --- rigs out ---------------------------------------------------------------------------------------
def rig_format(path) -> str:
    """``"glb"`` or ``"usd"`` from the extension of ``path`` (AnimationFileError otherwise)."""
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext not in RIG_FORMATS:
        raise AnimationFileError(path, f"unknown rig format {ext or '(no extension)'!r}; use .glb (glTF morph "
                                       "targets) or .usd/.usda/.usdc (UsdSkel blend shapes)")
    return RIG_FORMATS[ext]


def write_rig(path, target_neutral, target_faces, shapes: Mapping, *, overwrite: bool = False, clip: bool = False,
              frame_rate: float | None = None) -> None:
    """Write the target's neutral with one named morph target / blend shape per shape, atomically.

    target_neutral (V_t, 3) float, target_faces (F_t, 3) int (counter-clockwise), shapes: name ->
    (V_t, 3) positions (e.g. :func:`retarget_rig`'s result), stored as float32 offsets from the neutral.
    The extension picks the format:

    - ``.glb``: glTF 2.0, the neutral as the mesh, one morph target per shape in
      ``mesh.extras.targetNames`` order, weights 0, a non-metallic skin material
      (:data:`warpwave.io.gltf.SKIN_MATERIAL`); at most :data:`~warpwave.io.gltf.MAX_FRAMES` shapes.
    - ``.usd`` / ``.usda`` / ``.usdc``: a UsdSkel rig (see :mod:`warpwave.io.usd`); needs usd-core.

    ``clip``: also a clip that plays each shape once (keyframe k at time k / ``frame_rate`` weights
    shape k by 1, linear in between; ``frame_rate`` default 24). Raises OutputExistsError if ``path``
    exists and not ``overwrite``; nothing is left under ``path`` on failure.
    """
    fmt = rig_format(path)
    t0 = np.asarray(target_neutral)
    if t0.ndim != 2 or t0.shape[1] != 3 or len(t0) == 0 or t0.dtype.kind not in "fiu":
        raise AnimationFileError(path, f"target_neutral must be a (V, 3) real array, got shape {t0.shape}")
    t0 = t0.astype(np.float64, copy=False)
    bad = ~np.isfinite(t0).all(axis=1)
    if bad.any():
        raise AnimationFileError(path, f"target_neutral vertex {int(np.flatnonzero(bad)[0])} is not finite")
    names, stack = check_shapes(shapes, len(t0), where=path, against="the target neutral")
    rate = 24.0 if frame_rate is None else float(frame_rate)
    if fmt == "usd":
        from .io.usd import write_usd_rig

        write_usd_rig(path, t0, target_faces, names, stack - t0, overwrite=overwrite, clip=clip,
                      frame_rate=rate if clip else frame_rate)
        return
    from .io import AnimationWriter
    from .io.gltf import MAX_FRAMES

    if len(names) > MAX_FRAMES:
        raise AnimationFileError(path, f"a .glb rig holds at most {MAX_FRAMES} shapes, got {len(names)}")
    with AnimationWriter(path, len(t0), format="glb", overwrite=overwrite, frame_rate=rate, faces=target_faces,
                         base=t0, target_names=names, animation="linear" if clip else None) as w:
        w.write(stack)
