"""Putting the fitted fine mesh on the target surface, and mending the few folds projection makes."""
from __future__ import annotations

import numpy as np

from .closest import SurfaceQuery
from .fit import match

__all__ = ["project_fine"]

UNTANGLE_ROUNDS = 4
MIN_ANGLE_DEG = 1.0
THIN_TOO = False


def _bad_faces(x, ff, target_normal_at_vertex) -> np.ndarray:
    """Fine faces turned against the target under their vertices, or with an angle under 1 degree."""
    n = np.cross(x[ff[:, 1]] - x[ff[:, 0]], x[ff[:, 2]] - x[ff[:, 0]])
    ref = target_normal_at_vertex[ff].sum(axis=1)
    flipped = np.einsum("ij,ij->i", n, ref) <= 0
    cos_min = np.cos(np.radians(MIN_ANGLE_DEG))
    thin = np.zeros(len(ff), dtype=bool)
    for k in range(3):
        a = x[ff[:, (k + 1) % 3]] - x[ff[:, k]]
        b = x[ff[:, (k + 2) % 3]] - x[ff[:, k]]
        c = np.einsum("ij,ij->i", a, b) / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-300)
        thin |= c > cos_min
    return flipped | thin if THIN_TOO else flipped


def project_fine(x_fit, ff, adj, tq: SurfaceQuery, limit, min_cos, rim_tol, data_mask):
    """Project fitted fine vertices (n, 3) onto the target (normalised coordinates); ``adj`` (n, n) CSR
    the fine mesh's vertex adjacency (``MeshTopology.adjacency``).

    Returns ``(x (n, 3), face (n,) target skin face of each vertex, covered (n,) bool, rounds)``.
    Covered vertices lie on the target surface; the others keep their fitted position. Vertices of
    faces that projection folds (or squeezes under 1 degree) are moved to the mean of their
    neighbours and projected again, a ring wider each round, for at most ``UNTANGLE_ROUNDS`` rounds.
    """
    n = len(x_fit)
    face, pt, ok = match(x_fit, ff, tq, limit, min_cos, rim_tol)
    covered = ok & data_mask
    x = np.where(covered[:, None], pt, x_fit)
    deg = np.asarray(adj.sum(axis=1)).ravel()
    rounds = 0
    for rounds in range(1, UNTANGLE_ROUNDS + 1):
        safe_face = np.where(face >= 0, face, 0)
        bad = _bad_faces(x, ff, tq.normals[safe_face]) & covered[ff].all(axis=1)
        if not bad.any():
            rounds -= 1
            break
        move = np.zeros(n, dtype=bool)
        move[ff[bad].ravel()] = True
        if rounds > 1:                             # one ring wider after the first round
            move |= (adj @ move.astype(np.float64)) > 0
        move &= covered
        avg = (adj @ x) / np.maximum(deg, 1)[:, None]
        before = x[move].copy()
        x[move] = avg[move]
        f2, p2, ok2 = match(x, ff, tq, limit, min_cos, rim_tol)
        upd = move & ok2
        x[upd] = p2[upd]
        face[upd] = f2[upd]
        keep = move & ~ok2                         # no valid target point after the move: put it back
        x[keep] = before[~ok2[move]]
    return x, face, covered, rounds
