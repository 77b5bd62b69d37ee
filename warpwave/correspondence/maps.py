"""The sparse maps between the corresponded fine mesh and the two faces' own topologies."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["bary_rows", "reach_weight"]


def bary_rows(face: np.ndarray, bary: np.ndarray, faces: np.ndarray, ncols: int,
              scale: np.ndarray | None = None, rows: np.ndarray | None = None, nrows: int | None = None) -> sp.csr_matrix:
    """CSR with row r (``rows[r]`` if given) = barycentric point (faces[face[r]], bary[r]) times scale[r];
    rows with face < 0 stay empty."""
    ok = face >= 0
    r = np.arange(len(face)) if rows is None else np.asarray(rows)
    w = bary if scale is None else bary * scale[:, None]
    m = sp.csr_matrix((w[ok].ravel(), (np.repeat(r[ok], 3), faces[face[ok]].ravel())),
                      shape=(len(face) if nrows is None else nrows, ncols))
    m.eliminate_zeros()
    return m


def reach_weight(dist: np.ndarray, start: float, width: float) -> np.ndarray:
    """1 up to ``start``, a cosine fall to 0 over ``width`` beyond it (C1 in the distance)."""
    t = np.clip((dist - start) / max(width, 1e-300), 0.0, 1.0)
    return 0.5 * (1.0 + np.cos(np.pi * t))
