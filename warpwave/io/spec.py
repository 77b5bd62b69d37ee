"""What one animation file format declares: the row it adds to :mod:`.animation`'s format table.

Each format module ends with ``FORMATS = (AnimationFormat(...), ...)``; :mod:`.animation` merges them
into one table (as trimesh's ``exchange`` modules export their loaders), so extension lookup,
``open_animation``, ``AnimationWriter`` and the float32 conversion all read the same row. A new format
is one module with its reader, its writer and this declaration, plus its name in
``animation._FORMAT_MODULES``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

__all__ = ["AnimationFormat"]


@dataclass(frozen=True)
class AnimationFormat:
    """One animation file format.

    name : the format's name (``format=`` argument, ``detect_format`` result).
    extensions : lower-case file extensions with the dot; the first is the canonical one.
    reader : ``reader(path, **options) -> AnimationReader``, ``options`` those named in ``reader_options``.
    writer : ``writer(fh, path, num_vertices, *, frame_rate, [faces], [dtype], **options)`` writing into
        the open temporary file ``fh`` of :class:`~warpwave.io.atomic.AtomicFile`; it has ``num_frames``,
        ``write(chunk)`` (``(k, V, 3)`` float, already checked finite) and ``finish()``.
    float32_only : the file stores float32: chunks are converted (and checked for overflow) before
        ``write``.
    takes_faces : the writer takes ``faces=`` ((F, 3) int or None; glb refuses to write without).
    keeps_dtype : the writer takes ``dtype=`` and stores the chunks' float dtype, exposed as its
        ``dtype`` attribute (None until the first chunk fixes it); later chunks are cast to it.
    reader_options : keyword options of ``open_animation`` that the reader takes (``key``, ``prim_path``).
    sequence_writer : for per-frame mesh formats, the writer of a folder or ``####`` pattern of files:
        ``sequence_writer(path, num_vertices, *, format, overwrite, faces, frame_rate, **options)``; a
        path with one of ``extensions`` is then a one-frame file written by ``writer``.
    refused : ``(extension, message)`` pairs of related files the format deliberately does not read
        (text ``.gltf``); the message says what to use instead.
    """

    name: str
    extensions: tuple[str, ...]
    reader: Callable
    writer: Callable
    float32_only: bool = False
    takes_faces: bool = False
    keeps_dtype: bool = False
    reader_options: tuple[str, ...] = ()
    sequence_writer: Callable | None = None
    refused: tuple[tuple[str, str], ...] = ()
