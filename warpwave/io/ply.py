"""Stanford PLY meshes: ASCII, binary little-endian and binary big-endian read; binary LE written.

Reading keeps the vertex element's order; ``x``, ``y``, ``z`` come from the ``vertex`` element (any
numeric property type) and faces from the ``face`` element's list property ``vertex_indices`` (or
``vertex_index``), polygons fan-triangulated around their first corner as in :mod:`.obj`. Other
elements and properties are parsed (so the file's size is checked) and ignored. Every element count
is checked against the bytes (or tokens) that remain before anything is allocated; ASCII data must
end with a line break (else a cut-short last number could pass as a value).

Writing: ``binary_little_endian 1.0``, ``float`` x/y/z for float32 vertices and ``double`` for float64
(bit-exact either way), faces as ``list uchar int vertex_indices``, atomically.
"""
from __future__ import annotations

import numpy as np

from ..checks import first_nonfinite, location
from .atomic import atomic_path
from .base import check_mesh, read_bytes
from .errors import AnimationFileError

__all__ = ["read_ply", "read_ply_positions", "write_ply", "ply_bytes"]

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_MAX_HEADER = 1 << 20


class _Element:
    def __init__(self, name: str, count: int):
        self.name, self.count = name, count
        self.props: list[tuple] = []  # (name, type) or (name, count type, item type)

    @property
    def has_lists(self) -> bool:
        return any(len(p) == 3 for p in self.props)


def _parse_header(path, data: bytes):
    """Return (format, elements, data offset)."""
    if not data.startswith(b"ply"):
        raise AnimationFileError(path, "not a PLY file (does not start with 'ply')")
    end = data.find(b"end_header", 0, _MAX_HEADER)
    if end < 0:
        raise AnimationFileError(path, "no 'end_header' line in the first MB; truncated or not a PLY file")
    offset = end + len(b"end_header")
    if data[offset:offset + 2] == b"\r\n":
        offset += 2
    elif data[offset:offset + 1] in (b"\n", b"\r"):
        offset += 1
    else:
        raise AnimationFileError(path, "'end_header' is not followed by a line break")
    try:
        lines = data[:end].decode("ascii").splitlines()
    except UnicodeDecodeError as e:
        raise AnimationFileError(path, f"PLY header has a non-ASCII byte at {e.start}") from None
    fmt, elements = None, []
    for lineno, line in enumerate(lines[1:], 2):
        toks = line.split()
        if not toks or toks[0] in ("comment", "obj_info"):
            continue
        try:
            fmt, elements = _header_line(toks, fmt, elements)
        except (ValueError, IndexError, KeyError):
            raise AnimationFileError(path, f"PLY header line {lineno} is invalid: {line[:80]!r}") from None
    if fmt is None:
        raise AnimationFileError(path, "PLY header has no 'format' line")
    return fmt, elements, offset


def _header_line(toks, fmt, elements):
    if toks[0] == "format":
        if len(toks) != 3 or toks[1] not in _FORMATS or toks[2] != "1.0":
            raise ValueError
        return toks[1], elements
    if toks[0] == "element":
        count = int(toks[2])
        if len(toks) != 3 or count < 0:
            raise ValueError
        elements.append(_Element(toks[1], count))
        return fmt, elements
    if toks[0] == "property" and elements:
        if toks[-1] in (prop[0] for prop in elements[-1].props):     # a repeated name: two columns, one key
            raise ValueError
        if toks[1] == "list" and len(toks) == 5:
            ct, it = _TYPES[toks[2]], _TYPES[toks[3]]
            if ct[0] == "f":
                raise ValueError
            elements[-1].props.append((toks[4], ct, it))
        elif len(toks) == 3:
            elements[-1].props.append((toks[2], _TYPES[toks[1]]))
        else:
            raise ValueError
        return fmt, elements
    raise ValueError


def _binary_element(path, el: _Element, data: bytes, pos: int, order: str):
    """Parse one element from binary data at ``pos``; return ({prop: array or list}, new pos)."""
    scalar = [(p[0], order + p[1]) for p in el.props if len(p) == 2]
    if not el.has_lists:
        dt = np.dtype(scalar) if scalar else np.dtype([])
        need = el.count * dt.itemsize
        if len(data) - pos < need:
            raise AnimationFileError(path, f"element '{el.name}' declares {el.count:,} rows ({need:,} bytes) but "
                                           f"only {len(data) - pos:,} bytes remain; truncated")
        rows = np.frombuffer(data, dt, count=el.count, offset=pos) if dt.itemsize else None
        return ({n: rows[n] for n, _ in scalar} if rows is not None else {}), pos + need
    min_row = sum(np.dtype(p[1]).itemsize for p in el.props)  # every list empty
    if (len(data) - pos) < el.count * min_row:
        raise AnimationFileError(path, f"element '{el.name}' declares {el.count:,} rows (at least "
                                       f"{el.count * min_row:,} bytes) but only {len(data) - pos:,} bytes remain")
    fast = _binary_uniform_lists(el, data, pos, order)
    return fast if fast is not None else _binary_rows(path, el, data, pos, order)


def _binary_uniform_lists(el, data, pos, order):
    """Vectorised parse assuming every list has the length of the first row's lists; None if not."""
    if el.count == 0:
        return {p[0]: (np.empty((0, 0), np.int64) if len(p) == 3 else np.empty(0)) for p in el.props}, pos
    fields, p0 = [], pos
    for k, p in enumerate(el.props):
        if len(p) == 2:
            fields.append((p[0], order + p[1]))
            p0 += np.dtype(p[1]).itemsize
        else:
            if p0 + np.dtype(p[1]).itemsize > len(data):
                return None
            c = int(np.frombuffer(data, order + p[1], 1, p0)[0])
            if c < 0:
                return None
            fields += [(f"_n{k}", order + p[1]), (p[0], order + p[2], (c,))]
            p0 += np.dtype(p[1]).itemsize + c * np.dtype(p[2]).itemsize
    dt = np.dtype(fields)
    if len(data) - pos < el.count * dt.itemsize:
        return None
    rows = np.frombuffer(data, dt, count=el.count, offset=pos)
    for k, p in enumerate(el.props):
        if len(p) == 3 and not np.all(rows[f"_n{k}"] == rows[p[0]].shape[1]):
            return None
    return {p[0]: rows[p[0]] for p in el.props}, pos + el.count * dt.itemsize


def _binary_rows(path, el, data, pos, order):
    """Row-by-row parse for lists of varying length (mixed polygons)."""
    out = {p[0]: [] for p in el.props}
    for row in range(el.count):
        for p in el.props:
            t = np.dtype(order + p[1])
            if pos + t.itemsize > len(data):
                raise AnimationFileError(path, f"element '{el.name}' row {row} is truncated")
            val = np.frombuffer(data, t, 1, pos)[0]
            pos += t.itemsize
            if len(p) == 3:
                c, it = int(val), np.dtype(order + p[2])
                if c < 0 or pos + c * it.itemsize > len(data):
                    raise AnimationFileError(path, f"element '{el.name}' row {row}: list of {c} items "
                                                   "does not fit the file")
                val = np.frombuffer(data, it, c, pos)
                pos += c * it.itemsize
            out[p[0]].append(val)
    return {k: (v if any(len(q) == 3 and q[0] == k for q in el.props) else np.array(v)) for k, v in out.items()}, pos


def _ascii_element(path, el: _Element, toks: list, pos: int):
    """Parse one element from the ASCII token list at ``pos``; return (dict, new pos)."""
    k = len(el.props)
    if len(toks) - pos < el.count * k:
        raise AnimationFileError(path, f"element '{el.name}' declares {el.count:,} rows of {k} values but only "
                                       f"{len(toks) - pos:,} values remain; truncated")
    if not el.has_lists:
        try:
            rows = np.array(toks[pos:pos + el.count * k], dtype=np.float64).reshape(el.count, k)
        except ValueError:
            _ascii_bad_number(path, el, toks, pos, k)
        return {p[0]: rows[:, j] for j, p in enumerate(el.props)}, pos + el.count * k
    out = {p[0]: [] for p in el.props}
    for row in range(el.count):
        for p in el.props:
            if pos >= len(toks):
                raise AnimationFileError(path, f"element '{el.name}' row {row} is truncated")
            if len(p) == 2:
                out[p[0]].append(_ascii_number(path, el, row, toks[pos]))
                pos += 1
                continue
            c = _ascii_number(path, el, row, toks[pos])
            if c != int(c) or c < 0 or pos + 1 + int(c) > len(toks):
                raise AnimationFileError(path, f"element '{el.name}' row {row}: invalid list length {toks[pos]!r}")
            items = [_ascii_number(path, el, row, t) for t in toks[pos + 1:pos + 1 + int(c)]]
            out[p[0]].append(np.array(items, dtype=np.float64))
            pos += 1 + int(c)
    return out, pos


def _ascii_number(path, el, row, tok) -> float:
    try:
        return float(tok)
    except ValueError:
        raise AnimationFileError(path, f"element '{el.name}' row {row}: {tok[:40]!r} is not a number") from None


def _ascii_bad_number(path, el, toks, pos, k):
    for i in range(el.count * k):
        _ascii_number(path, el, i // k, toks[pos + i])
    raise AnimationFileError(path, f"element '{el.name}' has an unparsable value")


def _parse(path, want_faces: bool):
    """Parse the file; return (vertex dict, vertex float dtype, face list or array or None)."""
    data = read_bytes(path)
    fmt, elements, offset = _parse_header(path, data)
    names = [e.name for e in elements]
    if "vertex" not in names:
        raise AnimationFileError(path, "PLY file has no 'vertex' element")
    vel = elements[names.index("vertex")]
    vprops = {p[0]: p for p in vel.props}
    for c in "xyz":
        if c not in vprops or len(vprops[c]) != 2:
            raise AnimationFileError(path, f"PLY vertex element has no scalar property '{c}'")
    if fmt == "ascii":
        if data[offset:].strip() and not data.endswith((b"\n", b"\r")):
            # a cut-short last number ("12" -> "1") would still give the declared number of values
            raise AnimationFileError(path, "ASCII PLY data ends without a line break; truncated?")
        try:
            toks = data[offset:].split()
        except MemoryError:
            raise AnimationFileError(path, "too large to parse as ASCII PLY") from None
    got, pos = {}, offset if fmt != "ascii" else 0
    last = names.index("vertex") if not want_faces else len(elements) - 1
    for el in elements[:last + 1]:
        if fmt == "ascii":
            got[el.name], pos = _ascii_element(path, el, toks, pos)
        else:
            got[el.name], pos = _binary_element(path, el, data, pos, _FORMATS[fmt])
    if want_faces:
        _check_trailing(path, fmt, data, toks if fmt == "ascii" else None, pos)
    vdt = np.float32 if all(vprops[c][1] == "f4" for c in "xyz") else np.float64
    return got["vertex"], vdt, (_face_lists(path, elements, got) if want_faces else None)


def _check_trailing(path, fmt, data, toks, pos):
    if fmt == "ascii":
        if pos != len(toks):
            raise AnimationFileError(path, f"{len(toks) - pos:,} values after the last declared element")
    elif data[pos:].strip(b" \t\r\n\0"):
        raise AnimationFileError(path, f"{len(data) - pos:,} bytes after the last declared element")


def _face_lists(path, elements, got):
    el = next((e for e in elements if e.name == "face"), None)
    if el is None:
        return None
    lists = [p for p in el.props if len(p) == 3]
    prop = next((p for p in lists if p[0] in ("vertex_indices", "vertex_index")), lists[0] if len(lists) == 1 else None)
    if prop is None:
        raise AnimationFileError(path, "PLY face element has no 'vertex_indices' list")
    return got["face"][prop[0]]


def _positions(path, vdict, vdt) -> np.ndarray:
    pos = np.stack([np.asarray(vdict[c], dtype=np.float64) for c in "xyz"], axis=1)
    index = first_nonfinite(pos)
    if index is not None:
        raise AnimationFileError(path, f"{location(index)} is not finite {tuple(pos[index].tolist())}")
    if len(pos) == 0:
        raise AnimationFileError(path, "holds no vertices")
    return pos.astype(vdt) if vdt == np.float32 else pos


def _triangulate(path, lists, nv: int) -> np.ndarray:
    if lists is None:
        return np.empty((0, 3), np.int32)
    if isinstance(lists, np.ndarray) and lists.ndim == 2:  # uniform polygons
        polys = [lists] if len(lists) else []
        ids = [np.arange(len(lists))]
    else:
        polys, ids = [], []
        for n in sorted({len(a) for a in lists}):
            sel = [i for i, a in enumerate(lists) if len(a) == n]
            polys.append(np.array([lists[i] for i in sel]))
            ids.append(np.array(sel))
    tris, owner = [], []
    for P, I in zip(polys, ids):
        if P.shape[1] < 3:
            raise AnimationFileError(path, f"face {int(I[0])} has {P.shape[1]} corners; a face needs at least 3")
        for k in range(1, P.shape[1] - 1):
            tris.append(np.stack([P[:, 0], P[:, k], P[:, k + 1]], axis=1))
            owner.append(I)
    if not tris:
        return np.empty((0, 3), np.int32)
    T, O = np.concatenate(tris), np.concatenate(owner)
    order = np.argsort(O, kind="stable")  # triangles in face order, fans in corner order
    T, O = T[order], O[order]
    if not np.all(T == np.round(T)):
        raise AnimationFileError(path, f"face {int(O[np.flatnonzero((T != np.round(T)).any(1))[0]])} has a "
                                       "non-integer vertex index")
    bad = (T < 0) | (T >= nv)
    if bad.any():
        t = int(np.flatnonzero(bad.any(axis=1))[0])
        raise AnimationFileError(path, f"face {int(O[t])} refers to vertex {int(T[t][bad[t]][0])} but the file "
                                       f"has {nv} vertices")
    return T.astype(np.int32)


def read_ply(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a PLY mesh: ``(vertices (V, 3) float64, faces (F, 3) int32)``, file vertex order.

    F may be 0 (no face element). Raises AnimationFileError naming the file and problem.
    """
    vdict, _, lists = _parse(path, want_faces=True)
    pos = _positions(path, vdict, np.float64)
    return pos, _triangulate(path, lists, len(pos))


def read_ply_positions(path) -> np.ndarray:
    """Only the vertex positions (V, 3), float32 if x/y/z are stored as ``float`` else float64.

    Elements after ``vertex`` (usually the faces) are not parsed.
    """
    vdict, vdt, _ = _parse(path, want_faces=False)
    return _positions(path, vdict, vdt)


def ply_bytes(vertices: np.ndarray, faces: np.ndarray | None = None) -> bytes:
    """Binary little-endian PLY contents for (V, 3) float32/float64 vertices and (F, 3) faces."""
    t = "float" if vertices.dtype == np.float32 else "double"
    head = ["ply", "format binary_little_endian 1.0", "comment warpwave", f"element vertex {len(vertices)}",
            f"property {t} x", f"property {t} y", f"property {t} z"]
    if faces is not None:
        head += [f"element face {len(faces)}", "property list uchar int vertex_indices"]
    head.append("end_header\n")
    body = np.ascontiguousarray(vertices, dtype=vertices.dtype.newbyteorder("<")).tobytes()
    if faces is not None:
        rows = np.empty(len(faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
        rows["n"], rows["i"] = 3, faces
        body += rows.tobytes()
    return "\n".join(head).encode("ascii") + body


def write_ply(path, vertices, faces=None, *, overwrite: bool = False) -> None:
    """Write a binary little-endian PLY mesh atomically.

    vertices: (V, 3) float32 (written as ``float``) or float64 (``double``); other reals as float64.
    faces: (F, 3) int 0-based triangles, or None (no face element).
    """
    v, f = check_mesh(path, vertices, faces)
    data = ply_bytes(v, f)
    with atomic_path(path, overwrite) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
