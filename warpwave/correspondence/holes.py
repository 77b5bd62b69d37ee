"""Target surface inside the source's holes: follow the hole's rim smoothly, not its nearest side.

A target whose eyes or mouth are closed (a scan, a sculpt) has surface where the source has a hole.
Mapped to their closest fine point, the vertices there follow whichever lid or lip side is nearest:
in a blink the upper half of the covered eye moves down with the upper lid and the lower half stays,
and the faces between them flip (measured on the Lee Perry-Smith scan, ICT source: 670 of 17,672
faces flipped at a full blink, 617 of them off the fine mesh, in the eyes). Those vertices get,
instead, the harmonic interpolation of the maps of the target vertices around them (Dirichlet data on
the region's border, uniform graph Laplacian of the target): each row of ``T``, ``source_map`` and the
reach becomes a fixed convex combination of border rows, so the covered eye stretches with the lids
and the map stays linear.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import splu

__all__ = ["inside_source_holes", "harmonic_fill"]

# A region larger than this fraction of the skin vertices is not a hole interior (e.g. the back of a
# head beyond the source's rim, which keeps the neutral through the reach blend instead).
MAX_REGION_FRACTION = 0.05


def inside_source_holes(tface: np.ndarray, tdist: np.ndarray, fine_faces: np.ndarray, inner_fine: np.ndarray,
                        tol: float) -> np.ndarray:
    """(n,) bool: target vertices whose closest fine point lies on an inner-hole rim of the fine mesh (its
    face has two vertices there) at more than ``tol`` from it (so they are off the fine surface, over the
    hole). tface (n,) closest fine face, tdist (n,) distance, inner_fine (Vn,) bool."""
    on_rim = inner_fine[fine_faces[tface]].sum(axis=1) >= 2
    return on_rim & (tdist > tol)


def harmonic_fill(mask: np.ndarray, faces: np.ndarray, maps: list[sp.csr_matrix],
                  max_fraction: float = MAX_REGION_FRACTION) -> tuple[list[sp.csr_matrix], int]:
    """Rows of each (n, m) map inside ``mask`` replaced by the harmonic interpolation of the border rows.

    mask (n,) bool over the (compact) vertices of ``faces`` (F, 3); connected regions of ``mask`` larger
    than ``max_fraction`` of n are left as they are. Returns (new maps, vertices filled)."""
    n = len(mask)
    a, b = np.r_[faces[:, 0], faces[:, 1], faces[:, 2]], np.r_[faces[:, 1], faces[:, 2], faces[:, 0]]
    adj = sp.csr_matrix((np.ones(2 * len(a)), (np.r_[a, b], np.r_[b, a])), shape=(n, n))
    adj.data[:] = 1.0
    inside = np.flatnonzero(mask)
    if inside.size == 0:
        return maps, 0
    _, labels = connected_components(adj[inside][:, inside], directed=False)
    keep = np.zeros(n, dtype=bool)
    for lab in np.unique(labels):
        members = inside[labels == lab]
        if members.size <= max_fraction * n:
            keep[members] = True
    u = np.flatnonzero(keep)
    if u.size == 0:
        return maps, 0
    border = np.setdiff1d(adj[u].indices, u)
    lap = sp.diags(np.asarray(adj.sum(axis=1)).ravel()) - adj
    luu = splu(sp.csc_matrix(lap[u][:, u]))
    rhs = -(lap[u][:, border]).toarray()                        # (|U|, |B|)
    h = luu.solve(rhs)                                          # harmonic weights, rows sum to 1
    h[np.abs(h) < 1e-6] = 0.0
    h = sp.csr_matrix(h / np.maximum(h.sum(axis=1, keepdims=True), 1e-300))
    out = []
    for m in maps:
        m = sp.csr_matrix(m)
        filled = (h @ m[border]).tocsr()
        rows = sp.csr_matrix((np.ones(u.size), (u, np.arange(u.size))), shape=(n, u.size))
        keep_rows = sp.diags((~keep).astype(float))
        out.append((keep_rows @ m + rows @ filled).tocsr())
    return out, int(u.size)
