"""Landmark pairs between a source and a target face: parsing, checking, and surface points.

A landmark on a mesh is a vertex index or a point on a triangle, ``(triangle, (a, b, c))`` or
``{"triangle": t, "barycentric": [a, b, c]}`` (a + b + c = 1). Pairs come as a (K, 2) int array of
(source original vertex, target vertex) or as two dicts name -> landmark matched by name.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

__all__ = ["LandmarkPairs", "resolve_pairs", "MIN_LANDMARKS", "surface_point_matrix"]

# A similarity alignment needs 3 non-collinear points; one more keeps it determined when a target
# landmark is marked a little off. Lids and lips need their contours (see warpwave.data.ict_landmarks).
MIN_LANDMARKS = 4


@dataclass(frozen=True)
class LandmarkPairs:
    """K matched landmarks. source / target: (K, V) CSR float64, rows sum to 1 (barycentric points of the
    source original mesh and of the target mesh); names: K strings (``"pair_k"`` for array input)."""

    source: sp.csr_matrix
    target: sp.csr_matrix
    names: list[str]

    def __len__(self) -> int:
        return len(self.names)

    def rows(self, names) -> list[int] | None:
        """The rows of ``names`` in order, or None when one of them is not among the pairs."""
        index = self.__dict__.get("_index")
        if index is None:
            index = {n: k for k, n in enumerate(self.names)}
            object.__setattr__(self, "_index", index)          # frozen: a cache, not a field
        return [index[n] for n in names] if all(n in index for n in names) else None


def _point(value, name: str, side: str, nv: int, faces: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """One landmark -> (vertex ids, weights)."""
    if isinstance(value, dict):
        if set(value) != {"triangle", "barycentric"}:
            raise ValueError(f"{side} landmark {name!r}: a point is {{'triangle': t, 'barycentric': [a, b, c]}}, "
                             f"got keys {sorted(value)}")
        value = (value["triangle"], value["barycentric"])
    if isinstance(value, (tuple, list)) and len(value) == 2 and np.ndim(value[1]) == 1:
        t, bary = value
        if faces is None:
            raise ValueError(f"{side} landmark {name!r} is a triangle point, but the {side} faces are not known "
                             f"(pass {side}_faces or give a vertex index)")
        if isinstance(t, bool) or not isinstance(t, (int, np.integer)) or not 0 <= int(t) < len(faces):
            raise ValueError(f"{side} landmark {name!r}: triangle {t!r} is out of range [0, {len(faces)})")
        b = np.asarray(bary, dtype=np.float64)
        if b.shape != (3,) or not np.all(np.isfinite(b)) or b.min() < -1e-9 or abs(b.sum() - 1) > 1e-6:
            raise ValueError(f"{side} landmark {name!r}: barycentric {list(np.ravel(bary))} must be 3 numbers "
                             f">= 0 summing to 1")
        return faces[int(t)].astype(np.int64), b / b.sum()
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{side} landmark {name!r}: expected a vertex index or a triangle point, got {value!r}")
    if not 0 <= int(value) < nv:
        raise ValueError(f"{side} landmark {name!r}: vertex {int(value)} is out of range [0, {nv})")
    return np.array([int(value)]), np.ones(1)


def surface_point_matrix(points: list[tuple[np.ndarray, np.ndarray]], nv: int) -> sp.csr_matrix:
    """(K, nv) CSR of barycentric rows from a list of (vertex ids, weights)."""
    rows = np.concatenate([np.full(len(i), k) for k, (i, _) in enumerate(points)]) if points else np.zeros(0, int)
    cols = np.concatenate([i for i, _ in points]) if points else np.zeros(0, int)
    vals = np.concatenate([w for _, w in points]) if points else np.zeros(0)
    return sp.csr_matrix((vals, (rows, cols)), shape=(len(points), nv))


def resolve_pairs(landmarks, source_landmarks, nv_source: int, source_faces: np.ndarray | None,
                  nv_target: int, target_faces: np.ndarray) -> LandmarkPairs:
    """Check landmarks and return them as matched surface points (ValueError naming the problem).

    landmarks: (K, 2) int array of (source vertex, target vertex), or dict name -> target landmark
    (then ``source_landmarks`` is a dict name -> source landmark with at least those names).
    """
    if landmarks is None:
        raise ValueError("landmarks are required for a target of another topology: pass a (K, 2) array of "
                         "(source vertex, target vertex) pairs or a dict name -> target vertex "
                         f"(at least {MIN_LANDMARKS}; for the bundled ICT face the names of "
                         "warpwave.data.ict_landmarks())")
    if isinstance(landmarks, dict):
        if not isinstance(source_landmarks, dict):
            raise ValueError("named target landmarks need named source landmarks (source_landmarks=dict); "
                             "none are shipped for this source")
        missing = [n for n in landmarks if n not in source_landmarks]
        if missing:
            raise ValueError(f"{len(missing)} target landmark names are not among the source landmarks: "
                             f"{', '.join(map(repr, missing[:8]))}{' ...' if len(missing) > 8 else ''}")
        names = [str(n) for n in landmarks]
        src = [_point(source_landmarks[n], n, "source", nv_source, source_faces) for n in landmarks]
        tgt = [_point(landmarks[n], n, "target", nv_target, target_faces) for n in landmarks]
    else:
        arr = np.asarray(landmarks)
        if arr.ndim != 2 or arr.shape[1] != 2 or not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f"landmarks must be a (K, 2) integer array of (source vertex, target vertex) pairs "
                             f"or a dict, got shape {arr.shape} dtype {arr.dtype}")
        names = [f"pair_{k}" for k in range(len(arr))]
        src = [_point(int(s), f"pair_{k}", "source", nv_source, None) for k, s in enumerate(arr[:, 0])]
        tgt = [_point(int(t), f"pair_{k}", "target", nv_target, None) for k, t in enumerate(arr[:, 1])]
    if len(names) < MIN_LANDMARKS:
        raise ValueError(f"{len(names)} landmarks given; at least {MIN_LANDMARKS} are needed (3 non-collinear "
                         f"for the alignment, the lid and lip contours for a good fit)")
    for side, pts in (("source", src), ("target", tgt)):
        _check_distinct(pts, names, side)
    return LandmarkPairs(surface_point_matrix(src, nv_source), surface_point_matrix(tgt, nv_target), names)


def _check_distinct(points, names, side: str) -> None:
    """Two landmarks at the same point of one mesh would pull one point two ways."""
    seen: dict[tuple, str] = {}
    for (ids, w), n in zip(points, names):
        key = tuple(sorted((i, r) for i, r in zip(ids.tolist(), np.round(w, 9).tolist()) if r > 0))
        if key in seen:
            raise ValueError(f"{side} landmarks {seen[key]!r} and {n!r} are the same point "
                             f"(vertex {ids[0]}{'' if len(ids) == 1 else ' triangle point'}); landmarks must be distinct")
        seen[key] = n
