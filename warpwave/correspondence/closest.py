"""Closest points on a triangle mesh (libigl AABB), with normal compatibility and rim detection.

A point whose nearest surface point faces away from it (the lips of a closed head lie next to the
inward-folding mouth bag; an eyelid next to the eye pocket) must land on a surface facing the same way.
``closest`` searches the whole mesh first and, for points whose nearest face is incompatible, searches
again among faces that face roughly the point's way: faces are binned by normal into 26 directions
(the cube's faces, edges and corners); a point of normal n searches the faces within 60 degrees of the
direction nearest n (that direction is within 35 degrees of n, so the faces searched are within 95 and
the final check, dot >= min_cos, decides).
"""
from __future__ import annotations

import hashlib
import itertools
import threading
from collections import OrderedDict

import numpy as np

__all__ = ["SurfaceQuery", "barycentric", "shared_query", "vertex_normals"]

_DIRECTIONS = np.array([d for d in itertools.product((-1, 0, 1), repeat=3) if any(d)], dtype=np.float64)
_DIRECTIONS /= np.linalg.norm(_DIRECTIONS, axis=1, keepdims=True)
_BIN_COS = np.cos(np.radians(60.0))


def barycentric(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(N, 3) barycentric coordinates of points p (N, 3) in triangles (a, b, c), each (N, 3), clipped
    to the triangle and renormalised (p are closest points, so they lie on it up to rounding)."""
    v0, v1, v2 = b - a, c - a, p - a
    d00 = np.einsum("ij,ij->i", v0, v0)
    d01 = np.einsum("ij,ij->i", v0, v1)
    d11 = np.einsum("ij,ij->i", v1, v1)
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    den = np.maximum(d00 * d11 - d01 * d01, 1e-300)
    w1 = (d11 * d20 - d01 * d21) / den
    w2 = (d00 * d21 - d01 * d20) / den
    out = np.clip(np.stack([1 - w1 - w2, w1, w2], axis=1), 0, None)
    return out / np.maximum(out.sum(axis=1, keepdims=True), 1e-300)


def face_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def vertex_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """(V, 3) area-weighted unit vertex normals (zero for unused vertices)."""
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    out = np.zeros_like(v)
    for k in range(3):
        np.add.at(out, f[:, k], n)
    return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-300)


class SurfaceQuery:
    """Closest-point queries on one fixed mesh (v (V, 3) float64, f (F, 3) int64)."""

    def __init__(self, v: np.ndarray, f: np.ndarray):
        import igl

        self.v = np.ascontiguousarray(v, dtype=np.float64)
        self.f = np.ascontiguousarray(f, dtype=np.int64)
        self.normals = face_normals(self.v, self.f)
        self._tree = igl.AABB()
        self._tree.init(self.v, self.f)
        self._bins: dict[int, tuple] = {}
        # Rim: local edge k of a face (vertices k, k+1) that no other face shares.
        e = np.sort(np.stack([self.f, np.roll(self.f, -1, axis=1)], axis=2).reshape(-1, 2), axis=1)
        _, inv, cnt = np.unique(e[:, 0] * (len(self.v) + 1) + e[:, 1], return_inverse=True, return_counts=True)
        self.rim_edge = (cnt[inv] == 1).reshape(-1, 3)
        self.rim_vertex = np.zeros(len(self.v), dtype=bool)
        rim_e = self.rim_edge
        for k in range(3):
            self.rim_vertex[self.f[rim_e[:, k], k]] = True
            self.rim_vertex[self.f[rim_e[:, k], (k + 1) % 3]] = True

    def _bin(self, b: int):
        if b not in self._bins:
            import igl

            ids = np.flatnonzero(self.normals @ _DIRECTIONS[b] > _BIN_COS)
            tree = None
            if ids.size:
                tree = igl.AABB()
                sub = np.ascontiguousarray(self.f[ids])
                tree.init(self.v, sub)
            self._bins[b] = (ids, tree, np.ascontiguousarray(self.f[ids]))
        return self._bins[b]

    def closest(self, p: np.ndarray, n: np.ndarray | None = None, min_cos: float = 0.0):
        """Closest surface point of each p (N, 3).

        n: (N, 3) unit normals of the query points or None; with n, a point's answer is a face with
        ``normal . n >= min_cos`` (searched by normal bins when the nearest face fails) or ``face = -1``.
        Returns ``(face (N,) int64, point (N, 3), bary (N, 3), dist (N,))``; dist is inf where face = -1.
        """
        p = np.ascontiguousarray(p, dtype=np.float64)
        d2, face, pt = self._tree.squared_distance(self.v, self.f, p)
        face = face.astype(np.int64)
        if n is not None:
            bad = np.flatnonzero(np.einsum("ij,ij->i", self.normals[face], n) < min_cos)
            if bad.size:
                bins = np.argmax(n[bad] @ _DIRECTIONS.T, axis=1)
                for b in np.unique(bins):
                    q = bad[bins == b]
                    ids, tree, sub = self._bin(int(b))
                    if tree is None:
                        face[q] = -1
                        continue
                    d2q, fq, pq = tree.squared_distance(self.v, sub, p[q])
                    fq = ids[fq]
                    ok = np.einsum("ij,ij->i", self.normals[fq], n[q]) >= min_cos
                    face[q] = np.where(ok, fq, -1)
                    pt[q] = pq
                    d2[q] = d2q
        valid = face >= 0
        fv = self.f[np.where(valid, face, 0)]
        bary = barycentric(pt, self.v[fv[:, 0]], self.v[fv[:, 1]], self.v[fv[:, 2]])
        dist = np.where(valid, np.sqrt(np.maximum(d2, 0)), np.inf)
        return face, pt, bary, dist

    def on_rim(self, face: np.ndarray, bary: np.ndarray, tol: float = 1e-6) -> np.ndarray:
        """(N,) bool: the surface point (face, bary) lies on a boundary edge or boundary vertex."""
        out = np.zeros(len(face), dtype=bool)
        ok = face >= 0
        fi = face[ok]
        b = bary[ok]
        hit = np.zeros(len(fi), dtype=bool)
        for k in range(3):
            # Edge k (vertices k, k+1) holds the point when the opposite vertex's weight is ~0.
            hit |= self.rim_edge[fi, k] & (b[:, (k + 2) % 3] <= tol)
            hit |= self.rim_vertex[self.f[fi, k]] & (b[:, k] >= 1 - tol)
        out[ok] = hit
        return out


_SHARED: "OrderedDict[bytes, SurfaceQuery]" = OrderedDict()
_SHARED_SIZE = 4
_SHARED_LOCK = threading.Lock()


def shared_query(v: np.ndarray, f: np.ndarray) -> SurfaceQuery:
    """A :class:`SurfaceQuery` of (v, f) shared by every call with the same contents (the last
    :data:`_SHARED_SIZE` meshes kept): the source's own surface, which every transfer of one source
    queries, is built once instead of once per target. Keyed by a hash of the arrays' bytes, so a
    changed array gets a new query."""
    v = np.ascontiguousarray(v, dtype=np.float64)
    f = np.ascontiguousarray(f, dtype=np.int64)
    h = hashlib.blake2b(digest_size=16)
    h.update(np.asarray(v.shape + f.shape, np.int64).tobytes())
    h.update(v.tobytes())
    h.update(f.tobytes())
    key = h.digest()
    with _SHARED_LOCK:
        q = _SHARED.get(key)
        if q is not None:
            _SHARED.move_to_end(key)
            return q
    q = SurfaceQuery(v, f)
    with _SHARED_LOCK:
        _SHARED[key] = q
        while len(_SHARED) > _SHARED_SIZE:
            _SHARED.popitem(last=False)
    return q
