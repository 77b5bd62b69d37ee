"""Validation and topology of one triangle mesh (connectivity only, no positions).

Conventions (used everywhere in warpwave)::

    faces[f] = (v0, v1, v2)          counter-clockwise seen from the front
    local edge k of face f           (faces[f, k], faces[f, (k + 1) % 3]),  k = 0, 1, 2
    half-edge h = 3 * f + k          origin faces[f, k], destination faces[f, (k + 1) % 3]
    edges[e] = (a, b), a < b         numbered in order of first appearance over (f, k)

A vertex one-ring is listed counter-clockwise (the faces' orientation) around the vertex. For a
boundary vertex it starts at the neighbour ``w`` of the outgoing boundary edge ``v -> w`` and ends at
the neighbour ``u`` of the incoming one ``u -> v``; so ``ring[0]`` and ``ring[-1]`` are its two
neighbours along the boundary loop, which runs ``... u -> v -> w ...`` with the surface on its left.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .checks import check_finite

__all__ = ["MeshTopology", "edge_adjacency", "validate_faces", "validate_vertices"]


def validate_faces(faces, num_vertices: int | None = None, name: str = "faces") -> np.ndarray:
    """Check a triangle array and return it as contiguous (F, 3) int32.

    Raises ValueError naming the offending face or vertex for: a shape other than (F, 3), a
    non-integer dtype, negative or out-of-range indices, degenerate faces (a repeated index), and
    (when ``num_vertices`` is given) isolated vertices. Manifoldness and orientation are checked by
    :class:`MeshTopology`.
    """
    arr = np.asarray(faces)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (F, 3) (triangles only), got {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError(f"{name} is empty")
    if not np.issubdtype(arr.dtype, np.integer):
        if np.issubdtype(arr.dtype, np.floating) and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)):
            arr = arr.astype(np.int64)
        else:
            raise ValueError(f"{name} must hold integer vertex indices, got dtype {arr.dtype}")
    if arr.min() < 0:
        f = int(np.argmin(arr.min(axis=1)))
        raise ValueError(f"{name}[{f}] = {arr[f].tolist()} has a negative vertex index")
    nv = int(arr.max()) + 1 if num_vertices is None else int(num_vertices)
    if arr.max() >= nv:
        f = int(np.argmax(arr.max(axis=1)))
        raise ValueError(f"{name}[{f}] = {arr[f].tolist()} indexes vertex {int(arr[f].max())}, "
                         f"but there are only {nv} vertices")
    deg = (arr[:, 0] == arr[:, 1]) | (arr[:, 1] == arr[:, 2]) | (arr[:, 2] == arr[:, 0])
    if deg.any():
        f = int(np.flatnonzero(deg)[0])
        raise ValueError(f"{name}[{f}] = {arr[f].tolist()} is degenerate (repeats a vertex)")
    used = np.zeros(nv, dtype=bool)
    used[arr.ravel()] = True
    if not used.all():
        v = int(np.flatnonzero(~used)[0])
        raise ValueError(f"vertex {v} is isolated (used by no face); {int((~used).sum())} of {nv} vertices are unused")
    return np.ascontiguousarray(arr, dtype=np.int32)


def check_vertex_shape(vertices, num_vertices: int, name: str = "vertices", batch: bool = True) -> np.ndarray:
    """``vertices`` as an array (no copy, dtype kept) after checking it is real with shape (V, 3) or,
    if ``batch``, (F, V, 3); ValueError with the expected and actual shape otherwise."""
    arr = np.asarray(vertices)
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"{name} must be a real array, got dtype {arr.dtype}")
    ok_single = arr.ndim == 2 and arr.shape == (num_vertices, 3)
    ok_batch = batch and arr.ndim == 3 and arr.shape[1:] == (num_vertices, 3)
    if not (ok_single or ok_batch):
        want = f"({num_vertices}, 3)" + (f" or (F, {num_vertices}, 3)" if batch else "")
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    return arr


def validate_vertices(vertices, num_vertices: int, name: str = "vertices", batch: bool = True,
                      first_frame: int = 0) -> np.ndarray:
    """Check positions of shape (V, 3) or, if ``batch``, (F, V, 3); return them as float64.

    Raises ValueError with the expected and actual shape, and naming the first frame and vertex that
    holds a NaN or infinity (frames counted from ``first_frame``, for a chunk of a longer batch).
    """
    arr = check_vertex_shape(vertices, num_vertices, name, batch).astype(np.float64, copy=False)
    check_finite(arr, name, first_frame)
    return arr


def edge_adjacency(edges, num_vertices: int):
    """(V, V) CSR float64 vertex adjacency of the unique edges (E, 2): 1 at (a, b) and (b, a) for each
    edge, 0 elsewhere, so its row sums are the valences."""
    import scipy.sparse as sp

    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    return sp.csr_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
                         shape=(num_vertices, num_vertices))


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) float64 area of each triangle: half the norm of the edge cross product.

    vertices (V, 3) float, faces (F, 3) int (not checked here)."""
    t = np.asarray(vertices, dtype=np.float64)[faces]
    return 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)


@dataclass(frozen=True)
class MeshTopology:
    """Edges, adjacency, boundary and cyclic one-rings of a manifold, consistently oriented mesh.

    Build with :meth:`from_faces`. All index arrays are int32 (int64 where noted).

    Attributes
    ----------
    faces : (F, 3) int32
    num_vertices : int
    edges : (E, 2) int32, ``a < b``, in order of first appearance over (face, local edge).
    face_edges : (F, 3) int32, ``face_edges[f, k]`` is the edge of local edge k of face f.
    edge_faces : (E, 2) int32, the face on each side; ``edge_faces[e, 0]`` holds the directed edge
        ``a -> b`` (it lies on that face's left), ``edge_faces[e, 1]`` holds ``b -> a``; -1 if none.
    edge_opposite : (E, 2) int32, the vertex opposite the edge in ``edge_faces[e, 0]`` / ``[e, 1]``; -1 if none.
    ring_ptr, ring : CSR of the one-rings, ``ring[ring_ptr[v]:ring_ptr[v + 1]]`` counter-clockwise.
    vertex_boundary : (V,) bool; edge_boundary : (E,) bool.
    """

    faces: np.ndarray
    num_vertices: int
    edges: np.ndarray
    face_edges: np.ndarray
    edge_faces: np.ndarray
    edge_opposite: np.ndarray
    ring_ptr: np.ndarray
    ring: np.ndarray
    vertex_boundary: np.ndarray
    edge_boundary: np.ndarray

    @classmethod
    def from_faces(cls, faces, num_vertices: int | None = None, name: str = "faces") -> "MeshTopology":
        """Validate ``faces`` and compute the topology; ValueError names a non-manifold edge or vertex,
        or an edge whose two faces disagree in orientation."""
        faces = validate_faces(faces, num_vertices, name)
        nf = faces.shape[0]
        nv = int(faces.max()) + 1 if num_vertices is None else int(num_vertices)
        org = faces.reshape(-1).astype(np.int64)                      # origin of half-edge h = 3f + k
        dst = faces[:, [1, 2, 0]].reshape(-1).astype(np.int64)        # destination
        # Directed-edge uniqueness: the same a -> b twice means a non-manifold edge or flipped face.
        dkey = org * nv + dst
        order = np.argsort(dkey, kind="stable")
        dup = np.flatnonzero(np.diff(dkey[order]) == 0)
        lo = np.minimum(org, dst)
        hi = np.maximum(org, dst)
        ukey = lo * nv + hi
        if dup.size:
            h1, h2 = order[dup[0]], order[dup[0] + 1]
            a, b = int(org[h1]), int(dst[h1])
            cnt = int(np.count_nonzero(ukey == ukey[h1]))
            if cnt > 2:
                raise ValueError(f"edge ({a}, {b}) is non-manifold: it is shared by {cnt} faces "
                                 f"(faces {sorted({int(h) // 3 for h in np.flatnonzero(ukey == ukey[h1])})})")
            raise ValueError(f"faces {h1 // 3} and {h2 // 3} have inconsistent orientation: both contain "
                             f"the directed edge {a} -> {b}")
        uniq, first, inv = np.unique(ukey, return_index=True, return_inverse=True)
        counts = np.bincount(inv)
        if (counts > 2).any():
            u = int(np.flatnonzero(counts > 2)[0])
            hs = np.flatnonzero(inv == u)
            raise ValueError(f"edge ({int(lo[hs[0]])}, {int(hi[hs[0]])}) is non-manifold: it is shared by "
                             f"{counts[u]} faces (faces {sorted(int(h) // 3 for h in hs)})")
        # Renumber edges by first appearance so the numbering follows the face order.
        rank = np.empty(uniq.size, dtype=np.int64)
        rank[np.argsort(first, kind="stable")] = np.arange(uniq.size)
        eid = rank[inv]                                               # edge of half-edge h
        ne = uniq.size
        edges = np.empty((ne, 2), dtype=np.int32)
        edges[eid, 0] = lo
        edges[eid, 1] = hi
        forward = org < dst                                           # half-edge runs a -> b
        edge_faces = np.full((ne, 2), -1, dtype=np.int32)
        edge_opposite = np.full((ne, 2), -1, dtype=np.int32)
        fidx = np.arange(3 * nf) // 3
        opp = faces[:, [2, 0, 1]].reshape(-1)                          # vertex opposite local edge k
        side = np.where(forward, 0, 1)
        edge_faces[eid, side] = fidx
        edge_opposite[eid, side] = opp
        edge_boundary = (edge_faces < 0).any(axis=1)

        # twin[h]: the half-edge running the other way, -1 on the boundary.
        twin = np.full(3 * nf, -1, dtype=np.int64)
        he_of = np.full((ne, 2), -1, dtype=np.int64)
        he_of[eid, side] = np.arange(3 * nf)
        both = ~edge_boundary
        twin[he_of[both, 0]] = he_of[both, 1]
        twin[he_of[both, 1]] = he_of[both, 0]
        prev = (fidx * 3 + (np.arange(3 * nf) % 3 + 2) % 3)
        # rot(h): next outgoing half-edge counter-clockwise around org[h] (twin of the previous half-edge).
        rot = np.where(twin[prev] >= 0, twin[prev], -1)

        vertex_boundary = np.zeros(nv, dtype=bool)
        vertex_boundary[edges[edge_boundary].ravel()] = True
        out_deg = np.bincount(org, minlength=nv)
        # Start half-edge per vertex: the outgoing boundary half-edge (no twin) for boundary vertices,
        # any outgoing half-edge otherwise.
        start = np.full(nv, -1, dtype=np.int64)
        start[org[::-1]] = np.arange(3 * nf)[::-1]                    # first outgoing half-edge
        bstart = np.flatnonzero(twin < 0)
        if bstart.size:
            borg = org[bstart]
            bcount = np.bincount(borg, minlength=nv)
            if (bcount > 1).any():
                v = int(np.flatnonzero(bcount > 1)[0])
                raise ValueError(f"vertex {v} is non-manifold: {int(bcount[v])} boundary loops pass through it")
            start[borg] = bstart
        valence = out_deg + vertex_boundary                           # boundary vertices have one more neighbour
        ring_ptr = np.zeros(nv + 1, dtype=np.int64)
        np.cumsum(valence, out=ring_ptr[1:])
        ring = np.full(ring_ptr[-1], -1, dtype=np.int64)
        cur = start.copy()
        alive = np.ones(nv, dtype=bool)
        step = 0
        visited = np.zeros(nv, dtype=np.int64)
        maxdeg = int(out_deg.max())
        while alive.any() and step <= maxdeg:
            vs = np.flatnonzero(alive)
            hs = cur[vs]
            ring[ring_ptr[vs] + step] = dst[hs]
            visited[vs] += 1
            nxt = rot[hs]
            # Interior vertices stop when the walk closes; boundary ones when it leaves the surface.
            closed = (nxt == start[vs]) | (nxt < 0)
            bnd_end = (nxt < 0) & vertex_boundary[vs]
            if bnd_end.any():
                vb = vs[bnd_end]
                # Last neighbour of a boundary vertex: origin of the incoming boundary half-edge.
                ring[ring_ptr[vb] + step + 1] = org[prev[cur[vb]]]
            cur[vs] = nxt
            alive[vs[closed]] = False
            step += 1
        if (visited != out_deg).any():
            v = int(np.flatnonzero(visited != out_deg)[0])
            raise ValueError(f"vertex {v} is non-manifold: its faces form more than one fan "
                             f"({int(out_deg[v])} faces, {int(visited[v])} reached around it)")
        return cls(faces=faces, num_vertices=nv, edges=edges, face_edges=eid.reshape(nf, 3).astype(np.int32),
                   edge_faces=edge_faces, edge_opposite=edge_opposite, ring_ptr=ring_ptr,
                   ring=ring.astype(np.int32), vertex_boundary=vertex_boundary, edge_boundary=edge_boundary)

    @property
    def num_faces(self) -> int:
        return int(self.faces.shape[0])

    @property
    def num_edges(self) -> int:
        return int(self.edges.shape[0])

    @cached_property
    def adjacency(self):
        """(V, V) CSR float64 vertex adjacency of the edges (:func:`edge_adjacency`), built once per
        topology: the correspondence walks it in several places."""
        return edge_adjacency(self.edges, self.num_vertices)

    @cached_property
    def valence(self) -> np.ndarray:
        """(V,) int32 number of neighbours of each vertex."""
        return np.diff(self.ring_ptr).astype(np.int32)

    def one_ring(self, v: int) -> np.ndarray:
        """Neighbours of vertex ``v`` counter-clockwise (see the module docstring for boundary vertices)."""
        return self.ring[self.ring_ptr[v]:self.ring_ptr[v + 1]]

    @cached_property
    def boundary_loops(self) -> list[np.ndarray]:
        """Boundary loops as vertex arrays, each running with the surface on its left, sorted by
        their smallest vertex. Follows ``ring[0]`` (the next vertex along the boundary)."""
        nxt = np.full(self.num_vertices, -1, dtype=np.int64)
        bv = np.flatnonzero(self.vertex_boundary)
        nxt[bv] = self.ring[self.ring_ptr[bv]]
        seen = np.zeros(self.num_vertices, dtype=bool)
        loops = []
        for v0 in bv:
            if seen[v0]:
                continue
            loop = [v0]
            seen[v0] = True
            v = nxt[v0]
            while v != v0:
                loop.append(v)
                seen[v] = True
                v = nxt[v]
            loops.append(np.asarray(loop, dtype=np.int32))
        return loops

    @cached_property
    def inner_loops(self) -> list[np.ndarray]:
        """The boundary loops but the one with the most vertices (an open face's outer rim): its holes
        (eyes, mouth), in :attr:`boundary_loops`' order; empty with fewer than two loops."""
        loops = self.boundary_loops
        if len(loops) < 2:
            return []
        outer = int(np.argmax([len(lp) for lp in loops]))
        return [lp for k, lp in enumerate(loops) if k != outer]

    def find_edges(self, a, b) -> np.ndarray:
        """Edge ids of the vertex pairs ``(a[i], b[i])`` (any order); -1 where no such edge exists."""
        a = np.asarray(a, dtype=np.int64)
        b = np.asarray(b, dtype=np.int64)
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        nv = self.num_vertices
        keys = self.edges[:, 0].astype(np.int64) * nv + self.edges[:, 1]
        order = np.argsort(keys)
        q = lo * nv + hi
        pos = np.searchsorted(keys[order], q)
        pos = np.minimum(pos, len(keys) - 1)
        found = keys[order][pos] == q
        return np.where(found, order[pos], -1)
