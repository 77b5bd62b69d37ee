"""Landmark-guided non-rigid ICP of the source's fine mesh onto the target, after Amberg et al. 2007
("Optimal Step Nonrigid ICP Algorithms for Surface Registration").

Model "affine" (Amberg's): each fine vertex i carries an affine map X_i (4 x 3), the deformed vertex is
[v_i, 1] X_i and the energy is

    alpha^2 sum_edges w_e |(X_i - X_j) G|^2 + sum_i w_i |[v_i, 1] X_i - c_i|^2 + beta^2 sum_k |B_k D X - l_k|^2

(G = diag(1, 1, 1, gamma); c_i the closest target point; B_k the barycentric row of landmark k on the
fine mesh, l_k its target point). Model "displacement" (the default, measured faster and closer to the
ground truth, see FitOptions): the unknowns are the positions x, the stiffness term is
alpha^2 sum_edges w_e |(x_i - x_i0) - (x_j - x_j0)|^2. Either is minimised for a decreasing stiffness alpha. The data weights w_i
are fixed at the start of each stiffness step, so the normal matrix is factorised once per step and the
inner iterations (new closest points) are back-substitutions; a vertex whose new closest point is
rejected keeps its current position as its target (it does not pull) until the next step re-weights it.
Closest points are rejected beyond ``max_distance``, on the target's rim, or against the vertex normal
(``min_normal_cos``); source regions named in ``exclude`` have no data term and stiffer edges.
Coordinates are normalised (target landmark centroid at 0, target bbox diagonal 1), so the defaults
do not depend on units.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .closest import SurfaceQuery, vertex_normals

__all__ = ["FitOptions", "similarity", "nicp", "match"]


@dataclass(frozen=True)
class FitOptions:
    """model: "displacement" (the unknowns are the fine positions, the stiffness penalises differences of
    neighbouring displacements; n unknowns, one n x n factorisation per step shared by x, y and z) or
    "affine" (Amberg's per-vertex 4 x 3 affine maps; 4n unknowns). On the ICT remesh (8,966 fine
    vertices) to a re-triangulated ICT identity, 2 cores: displacement 3.8 s, source-map error mean 0.43 /
    p99 1.78 source median edges; affine 35 s, 0.60 / 2.24 (the 4n x 4n SuperLU factorisation is 4.3 s).
    stiffness: the alpha schedule; iterations: closest-point updates per stiffness step;
    landmark_weight: beta; gamma: weight of the translation column against the linear part;
    max_distance: rejection distance (fraction of the target diagonal) at the first and the last step
    (interpolated geometrically); min_normal_cos: cos of the largest normal angle of a match;
    excluded_stiffness: edge weight multiplier in excluded regions; contour_samples: matched points
    added between each two landmarks of a lip contour whose names are all given (0: none;
    :mod:`.contours`); rim_weight: weight, relative to a landmark's, of each fine vertex of a lid rim
    both faces have, matched along the rim (0: not matched; measured on the re-triangulated 2x
    identity000: 1 and 0.25 gave the blink's mean error 1.69x / 1.65x the same-topology result's and
    its worst vertex 6.5x / 6.9x, 0.5 1.67x / 6.6x; at 1 one face flips in the blink, the reference's 0)."""

    model: str = "displacement"
    stiffness: tuple = (100.0, 50.0, 20.0, 10.0, 5.0, 2.0, 1.0)
    iterations: int = 3
    landmark_weight: float = 10.0
    gamma: float = 1.0
    max_distance: tuple = (0.08, 0.02)
    min_normal_cos: float = 0.5
    excluded_stiffness: float = 10.0
    contour_samples: int = 3
    rim_weight: float = 0.5


def similarity(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity ``dst ~ s R src + t`` (Umeyama 1991): (s, R (3, 3), t (3,))."""
    ms, md = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - ms, dst - md
    u, sig, vt = np.linalg.svd(b.T @ a)
    d = np.ones(3)
    d[2] = np.sign(np.linalg.det(u @ vt)) or 1.0
    r = u @ np.diag(d) @ vt
    s = float((sig * d).sum() / max((a * a).sum(), 1e-300))
    return s, r, md - s * r @ ms


def _stiffness_matrix(n: int, edges: np.ndarray, weight: np.ndarray, gamma: float) -> sp.csr_matrix:
    """(4n, 4n) ``(M (x) G)^T W (M (x) G) = kron(M^T W M, G^2)`` for the node-arc incidence M of ``edges``."""
    return sp.kron(_graph_laplacian(n, edges, weight), sp.diags([1.0, 1.0, 1.0, gamma * gamma]), format="csr")


def _graph_laplacian(n: int, edges: np.ndarray, weight: np.ndarray) -> sp.csr_matrix:
    i, j = edges[:, 0], edges[:, 1]
    off = sp.coo_matrix((np.concatenate([-weight, -weight]), (np.concatenate([i, j]), np.concatenate([j, i]))),
                        shape=(n, n))
    diag = np.bincount(i, weights=weight, minlength=n) + np.bincount(j, weights=weight, minlength=n)
    return (off + sp.diags(diag)).tocsr()


def _affine_rows(x: np.ndarray) -> sp.csr_matrix:
    """(n, 4n) D with row i = [x_i, 1] at columns 4i..4i+3."""
    n = len(x)
    vals = np.hstack([x, np.ones((n, 1))]).ravel()
    cols = np.arange(4 * n)
    rows = np.repeat(np.arange(n), 4)
    return sp.csr_matrix((vals, (rows, cols)), shape=(n, 4 * n))


def nicp(x0: np.ndarray, faces: np.ndarray, edges: np.ndarray, lm_rows: sp.csr_matrix, lm_points: np.ndarray,
         query: SurfaceQuery, rim_tolerance, data_mask: np.ndarray, edge_weight: np.ndarray,
         opts: FitOptions, progress=None) -> tuple[np.ndarray, dict]:
    """Deform x0 (n, 3) (already aligned, normalised coordinates) onto the target of ``query``.

    faces (Ff, 3) / edges (E, 2): the fine mesh; lm_rows (K, n) barycentric landmark rows on it,
    lm_points (K, 3) their target points; rim_tolerance: float or (n,) (see :func:`match`); data_mask (n,)
    bool, False = no data term (excluded region);
    edge_weight (E,) stiffness multipliers. Returns (x (n, 3), info dict with per-step counts).
    """
    n = len(x0)
    if opts.model not in ("displacement", "affine"):
        raise ValueError(f"FitOptions.model must be 'displacement' or 'affine', got {opts.model!r}")
    if opts.model == "displacement":
        D = sp.identity(n, format="csr")
        K = _graph_laplacian(n, edges, edge_weight)
    else:
        D = _affine_rows(x0)
        K = _stiffness_matrix(n, edges, edge_weight, opts.gamma)
    DL = (lm_rows @ D).tocsr()
    beta2 = opts.landmark_weight ** 2
    LtL = beta2 * (DL.T @ DL)
    Lrhs = beta2 * (DL.T @ lm_points)
    # The unknowns at rest (the identity affine map per vertex, or the positions themselves): the
    # stiffness acts on the change from rest, K (X - rest), so K rest moves to the right-hand side (it
    # is zero for the affine model, whose rest is the same at every vertex). reg keeps A definite
    # where a piece has no data term.
    rest = x0.copy() if opts.model == "displacement" else np.tile(np.vstack([np.eye(3), np.zeros((1, 3))]), (n, 1))
    K_rest = K @ rest
    reg = 1e-6
    x = x0.copy()
    steps = []
    na = len(opts.stiffness)
    for s, alpha in enumerate(opts.stiffness):
        frac = s / max(na - 1, 1)
        limit = opts.max_distance[0] ** (1 - frac) * opts.max_distance[1] ** frac
        c, ok = _matches(x, faces, query, limit, opts.min_normal_cos, rim_tolerance)
        w = (ok & data_mask).astype(np.float64)
        A = (alpha * alpha * K + D.T @ sp.diags(w) @ D + LtL + reg * sp.identity(D.shape[1])).tocsc()
        solve = spla.factorized(A)
        for it in range(opts.iterations):
            if it:
                c_new, ok_new = _matches(x, faces, query, limit, opts.min_normal_cos, rim_tolerance)
                c = np.where(ok_new[:, None], c_new, x)
            rhs = D.T @ (w[:, None] * c) + Lrhs + alpha * alpha * K_rest + reg * rest
            x_new = D @ np.column_stack([solve(rhs[:, k]) for k in range(3)])
            change = float(np.abs(x_new - x).max())
            x = x_new
            if progress is not None:
                progress(s, it, change)
            if change < 1e-4:
                break
        steps.append(dict(alpha=float(alpha), matched=int(w.sum()), limit=float(limit), change=change))
    return x, dict(steps=steps)


def _matches(x, faces, query: SurfaceQuery, limit: float, min_cos: float, rim_tolerance):
    """Closest target points of the deformed vertices and whether each is a valid match."""
    face, pt, ok = match(x, faces, query, limit, min_cos, rim_tolerance)
    return pt, ok


def match(x, faces, query: SurfaceQuery, limit: float, min_cos: float, rim_tolerance):
    """Closest target point of each vertex of the mesh (x, faces) with a compatible normal:
    (face (n,) int64, point (n, 3), ok (n,) bool). Not ok: no compatible face, farther than ``limit``,
    or on the target's rim and farther than ``rim_tolerance`` (a float or one per vertex: the vertex lies
    beyond the target)."""
    nrm = vertex_normals(x, faces)
    face, pt, bary, dist = query.closest(x, nrm, min_cos)
    ok = (face >= 0) & (dist <= limit) & ~(query.on_rim(face, bary) & (dist > rim_tolerance))
    return face, pt, ok
