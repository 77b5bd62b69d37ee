"""Wavefront OBJ meshes: positions in the file's own vertex order, faces fan-triangulated.

Reading (bytes-based, NumPy only; no loader that splits vertices at UV seams):

- ``v x y z [w | r g b [a]]``: a vertex, in file order; only x, y, z are kept (w and colours are
  checked to be numbers and dropped).
- ``f a b c ...``: a face; each corner is ``i``, ``i/t``, ``i//n`` or ``i/t/n`` and only ``i``
  (before the first ``/``) is used. Indices are 1-based; negative indices count back from the last
  vertex defined so far (``-1`` = the previous ``v``). A polygon of n > 3 corners becomes the n - 2
  triangles ``(c0, ck, ck+1)`` (a fan around its first corner, the order of the file kept, so the
  orientation is kept; exact for convex polygons, the usual quads).
- ``vt``, ``vn``, ``vp``, ``usemtl``, ``mtllib``, ``g``, ``o``, ``s``, ``l``, ``p`` and the other
  OBJ keywords are ignored; ``#`` starts a comment. An unknown keyword, a number that does not parse,
  a face with fewer than 3 corners, index 0, or an index outside the vertices is an
  :class:`AnimationFileError` naming the line. So is a file that ends inside a ``v`` or ``f``
  statement with no final line break (a truncated file would otherwise give a cut-short number).
  NUL bytes at the end of the file (block padding some exporters write) are ignored; a NUL anywhere
  before them is refused as binary content.

Writing: ``v`` lines with ``%.9g`` for float32 (exact float32 round trip) and ``%.17g`` for float64
(exact float64 round trip), then ``f`` lines (1-based), atomically.
"""
from __future__ import annotations

import numpy as np

from ..checks import first_nonfinite
from .atomic import atomic_path
from .base import check_mesh, read_bytes
from .errors import AnimationFileError

__all__ = ["read_obj", "read_obj_positions", "write_obj"]

# Every statement keyword of the OBJ specification (Wavefront Technologies, appendix B1).
_KEYWORDS = frozenset(
    b"v vt vn vp f l p fo g o s mg usemtl mtllib usemap maplib bevel c_interp d_interp lod shadow_obj "
    b"trace_obj ctech stech cstype deg bmat step curv curv2 surf parm trim hole scrv sp end con call "
    b"csh res".split())


def _text(b: bytes, limit: int = 60) -> str:
    s = b.decode("utf8", errors="replace")
    return s if len(s) <= limit else s[:limit] + "..."


def _strip_comment(line: bytes) -> bytes:
    i = line.find(b"#")
    return line if i < 0 else line[:i]


def _parse_v(path, lineno: int, toks: list, flat: list) -> None:
    """Append x, y, z tokens of a ``v`` line to ``flat``; check the optional extra values."""
    n = len(toks) - 1
    if n == 3:
        flat.extend(toks[1:])
        return
    if not 3 <= n <= 7:
        raise AnimationFileError(path, f"line {lineno}: 'v' needs 3 coordinates (optionally w or a colour), "
                                       f"got {n} values: {_text(b' '.join(toks))!r}")
    for t in toks[4:]:
        _float(path, lineno, t)
    flat.extend(toks[1:4])


def _float(path, lineno, tok) -> float:
    try:
        return float(tok)
    except ValueError:
        raise AnimationFileError(path, f"line {lineno}: {_text(tok)!r} is not a number") from None


def _to_positions(path, flat: list, v_lines: list) -> np.ndarray:
    """Convert the flat list of coordinate tokens; on failure find and name the bad line."""
    try:
        pos = np.array(flat, dtype=np.float64).reshape(-1, 3)
    except ValueError:
        for k, tok in enumerate(flat):
            _float(path, v_lines[k // 3], tok)
        raise AnimationFileError(path, "unparsable vertex coordinates") from None
    index = first_nonfinite(pos)
    if index is not None:
        v = index[0]
        raise AnimationFileError(path, f"line {v_lines[v]}: vertex {v} is not finite {tuple(pos[v].tolist())}")
    if len(pos) == 0:
        raise AnimationFileError(path, "holds no vertices ('v' lines); not an OBJ mesh")
    return pos


def _split_lines(path, data: bytes):
    """Yield (1-based line number, stripped line without comment) for non-empty lines.

    A file whose last ``v`` or ``f`` statement has no line break after it is refused as truncated:
    a number cut short (``-68.53`` -> ``-6``) would otherwise be read as a wrong value.
    """
    # Some exporters pad the file to a block size with NUL bytes: trailing NULs end the text (the
    # padding also says the writer finished, so the last line counts as complete). A NUL before the
    # end is binary content.
    padded = data.rstrip(b"\0")
    padding = len(data) - len(padded)
    data = padded
    nul = data.find(b"\0")
    if nul >= 0:
        raise AnimationFileError(path, f"contains a NUL byte at byte {nul}; a binary file, not an OBJ")
    if data.startswith(b"\xef\xbb\xbf"):  # a UTF-8 byte-order mark written by some Windows tools
        data = data[3:]
    lines = data.splitlines()
    if lines and not padding and not data.endswith((b"\n", b"\r")):
        last = _strip_comment(lines[-1]).split()
        if last and last[0] in (b"v", b"f"):
            raise AnimationFileError(path, f"line {len(lines)}: the file ends inside a '{last[0].decode()}' "
                                           "statement without a line break; truncated?")
    for i, line in enumerate(lines, 1):
        line = _strip_comment(line).strip()
        if line:
            yield i, line


def read_obj_positions(path) -> np.ndarray:
    """Only the vertex positions of an OBJ file, in file order: (V, 3) float64.

    Fast path for animation sequences and large meshes: only ``v`` lines are parsed (faces and other
    statements are not looked at, so they are not validated either).
    """
    data = read_bytes(path)
    flat, v_lines = [], []
    for lineno, line in _split_lines(path, data):
        if line[0] == 0x76 and (len(line) == 1 or line[1] in b" \t\f\v"):  # a "v" statement
            _parse_v(path, lineno, line.split(), flat)
            v_lines.append(lineno)
    return _to_positions(path, flat, v_lines)


def _face_corners(path, lineno: int, toks: list, nv: int) -> list:
    """0-based vertex indices of one ``f`` statement (``nv`` = vertices defined so far)."""
    if len(toks) < 4:
        raise AnimationFileError(path, f"line {lineno}: a face needs at least 3 corners, got {len(toks) - 1}")
    out = []
    for t in toks[1:]:
        head = t.split(b"/", 1)[0]
        try:
            i = int(head)
        except ValueError:
            raise AnimationFileError(path, f"line {lineno}: face corner {_text(t)!r} has no vertex index") from None
        if i > 0:
            out.append(i - 1)
        elif i < 0 and nv + i >= 0:
            out.append(nv + i)
        elif i < 0:
            raise AnimationFileError(path, f"line {lineno}: relative index {i} reaches before the first vertex "
                                           f"({nv} defined so far)")
        else:
            raise AnimationFileError(path, f"line {lineno}: vertex index 0 (OBJ indices start at 1)")
    return out


def read_obj(path) -> tuple[np.ndarray, np.ndarray]:
    """Read an OBJ mesh: ``(vertices (V, 3) float64, faces (F, 3) int32)`` in the file's vertex order.

    Polygons are fan-triangulated (see the module docstring); F may be 0 (a point cloud). Raises
    AnimationFileError naming the file and line for anything unparsable or an index out of range.
    """
    data = read_bytes(path)
    flat, v_lines, tris, tri_lines = [], [], [], []
    for lineno, line in _split_lines(path, data):
        toks = line.split()
        key = toks[0]
        if key == b"v":
            _parse_v(path, lineno, toks, flat)
            v_lines.append(lineno)
        elif key == b"f" or key == b"fo":
            c = _face_corners(path, lineno, toks, len(v_lines))
            for k in range(1, len(c) - 1):
                tris.append((c[0], c[k], c[k + 1]))
                tri_lines.append(lineno)
        elif key not in _KEYWORDS:
            raise AnimationFileError(path, f"line {lineno}: unknown OBJ statement {_text(line)!r}")
    pos = _to_positions(path, flat, v_lines)
    faces = np.array(tris, dtype=np.int64).reshape(-1, 3)
    if faces.size and faces.max() >= len(pos):
        t = int(np.flatnonzero(faces.max(axis=1) >= len(pos))[0])
        raise AnimationFileError(path, f"line {tri_lines[t]}: face refers to vertex {int(faces[t].max()) + 1} "
                                       f"but the file has {len(pos)} vertices")
    if len(pos) > np.iinfo(np.int32).max:
        raise AnimationFileError(path, f"{len(pos)} vertices exceed int32 face indices")
    return pos, faces.astype(np.int32)


def _format_vertices(vertices: np.ndarray) -> str:
    """``v`` lines, exact for the array's precision (float32: 9, float64: 17 significant digits)."""
    fmt = "v %.9g %.9g %.9g\n" if vertices.dtype == np.float32 else "v %.17g %.17g %.17g\n"
    return "".join(fmt * len(vertices)) % tuple(vertices.ravel().tolist())


def obj_text(vertices: np.ndarray, faces: np.ndarray | None = None) -> bytes:
    """The OBJ file contents for (V, 3) float32/float64 vertices and optional (F, 3) 0-based faces."""
    parts = ["# warpwave OBJ\n", _format_vertices(vertices)]
    if faces is not None and len(faces):
        f1 = np.asarray(faces, dtype=np.int64) + 1
        parts.append(("f %d %d %d\n" * len(f1)) % tuple(f1.ravel().tolist()))
    return "".join(parts).encode("ascii")


def write_obj(path, vertices, faces=None, *, overwrite: bool = False) -> None:
    """Write an OBJ mesh atomically (temporary file, then rename).

    vertices: (V, 3) float32 or float64 (other reals are written as float64), finite.
    faces: (F, 3) int 0-based triangle indices, or None for positions only.
    Raises OutputExistsError if ``path`` exists and not ``overwrite``.
    """
    v, f = check_mesh(path, vertices, faces)
    data = obj_text(v, f)
    with atomic_path(path, overwrite) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
