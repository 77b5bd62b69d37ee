"""Semi-regular points in the parameter domain, and the sparse maps between the two surfaces.

Fine parameter points. Each refinement puts a new vertex at the parameter midpoint of its parent
edge; a new vertex on a boundary edge is placed instead at the arc-length midpoint of the original
boundary between the edge's ends (so it lies on the original boundary, in 3D as well). The shift
from chord midpoint to boundary point is spread inward once, at the finest level, by a harmonic
(uniform-weight) extension over the fine mesh, so boundary rows do not fold where the boundary bends.

Maps. ``S`` (Vn, V_orig): fine vertex = barycentric combination of the original triangle its
parameter point lies in (two weights for a boundary vertex: the original boundary edge it lies on).
``T`` (V_orig, Vn): original vertex = barycentric combination of the fine triangle its parameter
point lies in (two weights on the boundary, by arc length along the fine boundary).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..hierarchy import Hierarchy
from ..mesh import edge_adjacency
from .arcs import LoopArcs
from .base import BaseMesh
from .locate import locate

__all__ = ["fine_parameter_points", "surface_map", "inverse_map"]


def fine_parameter_points(h: Hierarchy, base: BaseMesh, arcs: LoopArcs, uv: np.ndarray):
    """Parameter points of the finest level.

    Returns ``(P (Vn, 2) float64, loop (Vn,) int64 (-1 inside), s (Vn,) float64 arc position, NaN inside)``.
    """
    p = base.uv.copy()
    loop = base.loop.copy()
    s = base.s.copy()
    lengths = np.array([arcs.length(l) for l in range(len(arcs.loops))])
    for j in range(h.levels):
        topo = h.topology(j)
        e = topo.edges
        mid = 0.5 * (p[e[:, 0]] + p[e[:, 1]])
        nl = np.full(len(e), -1, dtype=np.int64)
        ns = np.full(len(e), np.nan)
        eb = np.flatnonzero(topo.edge_boundary)
        # The loop runs along the directed boundary edge that its one face holds (surface on the left):
        # a -> b when the face is on side 0, b -> a otherwise.
        fwd = topo.edge_faces[eb, 0] >= 0
        a = np.where(fwd, e[eb, 0], e[eb, 1])
        b = np.where(fwd, e[eb, 1], e[eb, 0])
        if (loop[a] != loop[b]).any() or (loop[a] < 0).any():
            k = int(eb[np.flatnonzero((loop[a] != loop[b]) | (loop[a] < 0))[0]])
            raise ValueError(f"level {j} boundary edge {k} does not run along one original boundary loop")
        nl[eb] = loop[a]
        ns[eb] = LoopArcs.midpoint(s[a], s[b], lengths[loop[a]])
        p = np.vstack([p, mid])
        loop = np.r_[loop, nl]
        s = np.r_[s, ns]
    bnd = np.flatnonzero(loop >= 0)
    target = np.empty((len(bnd), 2))
    for l in range(len(arcs.loops)):
        sel = loop[bnd] == l
        target[sel] = arcs.point(l, s[bnd][sel], uv)
    p = _spread(h.topology(h.levels), p, bnd, target - p[bnd])
    return p, loop, s


def _spread(topo, p: np.ndarray, bnd: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """Move boundary vertices by ``shift`` and interior ones by its uniform-weight harmonic extension."""
    n = p.shape[0]
    e = topo.edges
    adj = edge_adjacency(e, n)
    lap = (sp.diags(np.asarray(adj.sum(axis=1)).ravel()) - adj).tocsr()
    inner = np.setdiff1d(np.arange(n), bnd)
    d = np.zeros_like(p)
    d[bnd] = shift
    if inner.size:
        d[inner] = spla.splu(lap[inner][:, inner].tocsc()).solve(-(lap[inner][:, bnd] @ shift))
    return p + d


def surface_map(p: np.ndarray, loop: np.ndarray, s: np.ndarray, uv: np.ndarray, faces: np.ndarray,
                arcs: LoopArcs):
    """``S`` (Vn, V_orig) CSR float64. Interior fine points are located among the original (unfilled)
    faces in the parameter domain; boundary ones interpolate the original boundary edge they lie on."""
    n, n_orig = p.shape[0], uv.shape[0]
    rows, cols, vals = [], [], []
    inner = np.flatnonzero(loop < 0)
    tri, lam, _ = locate(uv, faces, p[inner])
    rows.append(np.repeat(inner, 3))
    cols.append(faces[tri].ravel())
    vals.append(lam.ravel())
    for l in range(len(arcs.loops)):
        idx = np.flatnonzero(loop == l)
        a, b, t = arcs.edge_weights(l, s[idx])
        rows += [idx, idx]
        cols += [a, b]
        vals += [1 - t, t]
    m = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n_orig))
    m.eliminate_zeros()
    return m


def inverse_map(p: np.ndarray, loop: np.ndarray, s: np.ndarray, fine_faces: np.ndarray, uv: np.ndarray,
                orig_loop: np.ndarray, arcs: LoopArcs) -> sp.csr_matrix:
    """``T`` (V_orig, Vn) CSR float64: each original vertex as weights of fine vertices.

    orig_loop: (V_orig,) loop id of each original vertex (-1 inside).
    """
    n_orig, n = uv.shape[0], p.shape[0]
    rows, cols, vals = [], [], []
    inner = np.flatnonzero(orig_loop < 0)
    tri, lam, _ = locate(p, fine_faces, uv[inner])
    rows.append(np.repeat(inner, 3))
    cols.append(fine_faces[tri].ravel().astype(np.int64))
    vals.append(lam.ravel())
    for l in range(len(arcs.loops)):
        fv = np.flatnonzero(loop == l)
        order = np.argsort(s[fv], kind="stable")
        fv, fs = fv[order], s[fv][order]
        length = arcs.length(l)
        ov = arcs.loops[l]
        os_ = arcs.vertex_arc(l)
        # Fine boundary vertex k is followed by k + 1 along the loop (wrapping at the loop start).
        k = np.searchsorted(fs, os_, side="right") - 1           # -1: before the first fine vertex
        a = fv[k % len(fv)]
        b = fv[(k + 1) % len(fv)]
        sa = np.where(k >= 0, fs[k % len(fv)], fs[-1] - length)
        gap = np.mod(fs[(k + 1) % len(fv)] - sa, length)
        gap = np.where(gap == 0, length, gap)
        t = np.clip((os_ - sa) / gap, 0, 1)
        rows += [ov, ov]
        cols += [a, b]
        vals += [1 - t, t]
    m = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n_orig, n))
    m.eliminate_zeros()
    return m
