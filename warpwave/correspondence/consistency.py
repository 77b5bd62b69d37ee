"""Target vertices whose point on the fine mesh is cut off from their neighbours' points: a repair.

Each target vertex ``t`` is located on the fitted fine mesh by its closest point (``T``'s row: a fine
face). Where two sheets of the source lie on the same part of the target, as the lips do on a target
whose mouth is closed (both lips' fitted fine faces lie on its closed surface by the seam), the closest
point can be on the other sheet from the one the vertex's neighbours are on: the vertex then follows the
other lip, and a jaw opening leaves it behind (2x ICT identity001 with mouth and eyes closed: a
lower-lip vertex 3.2 cm off its ring, which moved with the lower lip).

Two target vertices joined by an edge are *consistent* when their fine faces are within ``rings`` edges
of each other on the fine mesh (the fine mesh's own connectivity: the lips are far apart along it, around
the mouth corner). A vertex inconsistent with at least ``CUT_OFF_SHARE`` of its neighbours is moved to
its closest point among the fine faces within ``rings`` of the faces of the neighbours it is cut off
from (those not cut off from their own rings)::

    target, by a closed mouth's seam       closest fine points
          l1 --- l2                        l1 ... l6: on the lower lip's fine faces
         /  \\   /  \\                       t: on the upper lip's, which the fit laid over the
       l6 --- t --- l3                        lower lip's by the seam
         \\  /   \\  /
          l5 --- l4                        t is more than ``rings`` fine edges from every neighbour's
                                           face: it takes its closest point among the faces around
                                           theirs, on the lower lip.

The vertices of the target's own boundary are left as they are; those over a source hole on a closed
target get their rows from :mod:`.holes` afterwards, whatever this step did.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..mesh import edge_adjacency
from .closest import barycentric

__all__ = ["repair_cut_off", "CONSISTENT_RINGS", "CUT_OFF_SHARE"]

# Fine-mesh rings within which two target neighbours' fine faces count as consistent. A target edge
# (0.5 cm on the re-triangulated identity) spans about two fine edges (the ICT remesh's median fine edge
# is 0.27 cm); the lips' sides of the ICT remesh's mouth hole are at least 7 fine edges apart along the
# mesh (median 11, measured from each rim vertex to the nearest one across the hole), and the lips'
# outer surfaces farther.
CONSISTENT_RINGS = 4
# A vertex is cut off when at least this share of its neighbours is inconsistent with it. Measured on
# the re-triangulated 2x identities 000-003 (bench/any_topology.py): the vertices left behind by a jaw
# opening on the closed variants are cut off from all their neighbours (6 of 6); at half of them, 5 of 9
# to 10 of 19, the repair moved vertices of the open identity000 that were right (jaw open's worst
# vertex 0.99x -> 4.8x the same-topology result's).
CUT_OFF_SHARE = 0.8


def repair_cut_off(points: np.ndarray, target_edges: np.ndarray, face: np.ndarray, fine_x: np.ndarray,
                   fine_faces: np.ndarray, fine_adjacency, frozen: np.ndarray,
                   rings: int = CONSISTENT_RINGS):
    """Move target vertices cut off from their ring to the fine faces their ring is on.

    points (N, 3): the target vertices (here: the skin's), target_edges (E, 2) into them; face (N,)
    int64: each one's fine face (-1: none); fine_x (Vn, 3), fine_faces (Ff, 3) and fine_adjacency (Vn, Vn)
    CSR (``MeshTopology.adjacency``): the fitted fine mesh; frozen (N,) bool: vertices left as they are
    (the target's boundary).
    Returns ``(ids (K,) int64, face (K,), bary (K, 3), dist (K,))`` for the vertices moved.
    """
    import igl

    n, nv = len(points), len(fine_x)
    empty = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros((0, 3)), np.zeros(0))
    has = face >= 0
    if not has.any():
        return empty
    # P: target vertex -> its fine face's vertices; R: -> the fine vertices within `rings` of those.
    rows = np.repeat(np.flatnonzero(has), 3)
    P = sp.csr_matrix((np.ones(rows.size), (rows, fine_faces[face[has]].ravel())), shape=(n, nv))
    step = fine_adjacency + sp.identity(nv, format="csr")
    within = step
    for _ in range(rings - 1):                                  # fine vertices within `rings` edges
        within = ((within @ step) > 0).astype(np.float64)
    R = ((P @ within) > 0).tocsr()
    R.sort_indices()
    e = np.asarray(target_edges, dtype=np.int64)
    e = e[has[e[:, 0]] & has[e[:, 1]]]
    # Edge (a, b) is consistent when a vertex of a's fine face is among R[b]'s: a sorted search of the
    # keys row * nv + column instead of gathering rows.
    keys = np.repeat(np.arange(n, dtype=np.int64), np.diff(R.indptr)) * nv + R.indices
    ok = np.zeros(len(e), dtype=bool)
    for k in range(3):
        q = e[:, 1] * nv + fine_faces[face[e[:, 0]], k]
        pos = np.minimum(np.searchsorted(keys, q), len(keys) - 1)
        ok |= keys[pos] == q
    cut = np.zeros(n)
    deg = np.zeros(n)
    for end in (e[:, 0], e[:, 1]):
        np.add.at(deg, end, 1.0)
        np.add.at(cut, end, (~ok).astype(np.float64))
    bad = np.flatnonzero(has & ~frozen & (deg >= 3) & (cut >= CUT_OFF_SHARE * deg))
    if bad.size == 0:
        return empty
    # The neighbours each vertex is cut off from; one that is itself cut off does not vouch for a place.
    adj_cut = edge_adjacency(e[~ok], n)
    good = np.ones(n, dtype=bool)
    good[bad] = False
    ids, faces_out, bary_out, dist_out = [], [], [], []
    vert_in = np.zeros(nv, dtype=bool)
    for t in bad:
        nb = adj_cut.indices[adj_cut.indptr[t]:adj_cut.indptr[t + 1]]
        nb = nb[good[nb]]
        if nb.size < 2:
            continue
        vert_in[:] = False
        vert_in[R[nb].indices] = True
        cand = np.flatnonzero(vert_in[fine_faces].all(axis=1))
        if cand.size == 0:
            continue
        d2, fi, pt = igl.point_mesh_squared_distance(points[t:t + 1], fine_x, fine_faces[cand])
        g = int(cand[int(np.asarray(fi).ravel()[0])])
        if g == face[t]:
            continue
        pt = np.asarray(pt).reshape(1, 3)
        ids.append(t)
        faces_out.append(g)
        tri = fine_x[fine_faces[g]]
        bary_out.append(barycentric(pt, tri[0][None], tri[1][None], tri[2][None])[0])
        dist_out.append(float(np.sqrt(np.asarray(d2).ravel()[0])))
    if not ids:
        return empty
    return np.asarray(ids, dtype=np.int64), np.asarray(faces_out, dtype=np.int64), np.asarray(bary_out), \
        np.asarray(dist_out)
