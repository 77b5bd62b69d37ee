"""File input and output: meshes (OBJ, PLY) and animations (PC2, MDD, npy/npz, OBJ/PLY sequences, USD,
glTF binary .glb morph targets).

Public API::

    read_mesh(path) -> (vertices (V, 3) float64, faces (F, 3) int32)
    read_landmarks(path) -> dict name -> vertex index or (triangle, [a, b, c])
    write_mesh(path, vertices, faces, *, overwrite=False)
    read_obj(path), read_obj_positions(path), write_obj(...), read_ply(path), write_ply(...)
    read_animation(path, *, format=None, dtype=None, start=0, stop=None, key=None, prim_path=None) -> (F, V, 3)
    write_animation(path, frames, *, overwrite=False, format=None, frame_rate=None, faces=None, **options)
    open_animation(path, *, format=None, key=None, prim_path=None) -> AnimationReader
    AnimationWriter(path, num_vertices, *, format=None, overwrite=False, frame_rate=None, faces=None,
                    dtype=None, **options)
    AnimationFileError (ValueError), OutputExistsError (AnimationFileError, FileExistsError)

See :mod:`warpwave.io.animation` for the format table and each format's module for its layout.
"""
from .animation import ANIMATION_FORMATS, AnimationWriter, detect_format, open_animation, read_animation, write_animation
from .base import AnimationReader
from .errors import AnimationFileError, OutputExistsError
from .landmarks import read_landmarks
from .meshes import read_mesh, write_mesh
from .obj import read_obj, read_obj_positions, write_obj
from .ply import read_ply, read_ply_positions, write_ply

__all__ = [
    "AnimationFileError", "OutputExistsError", "AnimationReader", "AnimationWriter", "ANIMATION_FORMATS",
    "detect_format", "open_animation", "read_animation", "write_animation", "read_mesh", "write_mesh",
    "read_obj", "read_obj_positions", "write_obj", "read_ply", "read_ply_positions", "write_ply", "read_landmarks",
]
