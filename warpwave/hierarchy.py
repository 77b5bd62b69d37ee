"""Semi-regular mesh hierarchy: a base mesh refined ``levels`` times by 1-to-4 splits (connectivity only).

Vertex order (docs/design.md §1). Level ``j + 1`` keeps every level-``j`` vertex at the same index ("old"
vertices) and appends one "new" vertex per level-``j`` edge, in edge order: the vertex on edge ``e``
of level ``j`` gets index ``num_vertices(j) + e``. So every level-``j`` array is a prefix of the
level-``j + 1`` array, and ``parents(j)[i]`` is the level-``j`` edge ``(a, b)``, ``a < b``, of vertex
``num_vertices(j) + i``.

Edges of a level are numbered in order of first appearance over (face, local edge), local edge ``k``
of face ``(v0, v1, v2)`` being ``(v_k, v_{k+1 mod 3})`` (see :mod:`warpwave.mesh`).

Child faces. Face ``f = (v0, v1, v2)`` of level ``j`` with edge midpoints ``m0`` on (v0, v1),
``m1`` on (v1, v2), ``m2`` on (v2, v0) becomes faces ``4f .. 4f + 3`` of level ``j + 1``::

                v2
                /\\
               /  \\
              / 2  \\
          m2 /------\\ m1          4f + 0 = (v0, m0, m2)
            / \\  3 / \\           4f + 1 = (m0, v1, m1)
           / 0 \\  / 1 \\          4f + 2 = (m2, m1, v2)
          /     \\/     \\         4f + 3 = (m0, m1, m2)   (the middle face)
        v0------m0------v1

All four keep the orientation of their parent.
"""
from __future__ import annotations

import numpy as np

from .checks import check_int
from .mesh import MeshTopology

__all__ = ["Hierarchy"]


class Hierarchy:
    """Connectivity of a semi-regular mesh, levels ``0..n``; computed once and shared by every frame.

    Build with :meth:`from_base`. Level-``j`` topology (:class:`~warpwave.mesh.MeshTopology`: edges,
    adjacency, cyclic one-rings, boundary flags) is available as :meth:`topology`.
    """

    def __init__(self, faces: list[np.ndarray], topologies: list[MeshTopology]):
        # Topology of the finest level is built on first use: refinement needs it only below the
        # finest level, and callers that want just the finest faces (e.g. Gram matrices of a deeper
        # hierarchy) skip its cost, about a third of the whole build.
        self._faces = faces
        self._topo: list[MeshTopology | None] = list(topologies) + [None] * (len(faces) - len(topologies))

    @classmethod
    def from_base(cls, faces0, levels: int) -> "Hierarchy":
        """Refine the base triangles ``faces0`` ((F0, 3) integer array) ``levels`` times.

        ``V0 = faces0.max() + 1``; every index below it must be used by a face. Raises ValueError for
        ``levels < 1``, non-triangles, negative indices, degenerate faces, isolated vertices,
        non-manifold edges or vertices and inconsistently oriented faces (naming the element).
        """
        levels = check_int("levels", levels, 1)
        topo = [MeshTopology.from_faces(faces0, name="faces0")]
        faces = [topo[0].faces]
        for j in range(int(levels)):
            faces.append(_split_faces(topo[-1]))
            if j + 1 < levels:
                topo.append(MeshTopology.from_faces(faces[-1], topo[-1].num_vertices + topo[-1].num_edges))
        return cls(faces, topo)

    @classmethod
    def from_finest(cls, faces, levels: int | None = None, max_levels: int = 8) -> "Hierarchy | None":
        """Recognise finest-level faces written in warpwave's order (e.g. by :meth:`faces` of a
        hierarchy saved to a file) and rebuild their hierarchy; None if they are not such faces.

        The base face of each group of four children is ``(c0[0], c1[1], c2[2])`` (module docstring);
        the guess is accepted only if refining it reproduces ``faces`` exactly. With ``levels=None``
        the deepest matching level count up to ``max_levels`` is returned.
        """
        faces = np.asarray(faces)
        if faces.ndim != 2 or faces.shape[1] != 3 or not np.issubdtype(faces.dtype, np.integer):
            return None
        candidates = [levels] if levels is not None else range(max_levels, 0, -1)
        for n in candidates:
            if n < 1 or faces.shape[0] % (4 ** n):
                continue
            base = faces
            for _ in range(n):
                g = base.reshape(-1, 4, 3)
                base = np.stack([g[:, 0, 0], g[:, 1, 1], g[:, 2, 2]], axis=1)
            try:
                h = cls.from_base(base, n)
            except ValueError:
                continue
            if h.faces(n).shape == faces.shape and np.array_equal(h.faces(n), faces):
                return h
        return None

    @property
    def levels(self) -> int:
        """Number of refinements n (levels are 0..n)."""
        return len(self._faces) - 1

    def _check_level(self, j: int, top: int) -> int:
        return check_int("level", j, 0, top)

    def topology(self, j: int) -> MeshTopology:
        """Topology of level ``j`` (0..n)."""
        j = self._check_level(j, self.levels)
        if self._topo[j] is None:
            self._topo[j] = MeshTopology.from_faces(self._faces[j], self.num_vertices(j))
        return self._topo[j]

    def num_vertices(self, j: int | None = None) -> int:
        """Number of vertices at level ``j`` (default: the finest level n)."""
        j = self._check_level(self.levels if j is None else j, self.levels)
        if self._topo[j] is not None:
            return self._topo[j].num_vertices
        below = self._topo[j - 1]                    # the finest level: one new vertex per edge below
        return below.num_vertices + below.num_edges

    def num_new(self, j: int) -> int:
        """Vertices appended by refinement ``j -> j + 1`` (one per level-``j`` edge)."""
        return self.topology(self._check_level(j, self.levels - 1)).num_edges

    def faces(self, j: int | None = None) -> np.ndarray:
        """(F0 * 4**j, 3) int32 triangles of level ``j`` (default: finest)."""
        return self._faces[self._check_level(self.levels if j is None else j, self.levels)]

    def parents(self, j: int) -> np.ndarray:
        """(num_new(j), 2) int32 parent edge ``(a, b)``, ``a < b``, indices into level ``j``, of each
        vertex appended at level ``j + 1``, in the order they are appended (j = 0..n-1)."""
        return self.topology(self._check_level(j, self.levels - 1)).edges

    def __repr__(self) -> str:
        counts = ", ".join(str(self.num_vertices(j)) for j in range(self.levels + 1))
        return f"Hierarchy(levels={self.levels}, faces0={self.faces(0).shape[0]}, vertices=[{counts}])"


def _split_faces(topo: MeshTopology) -> np.ndarray:
    """1-to-4 split of every face (child order and orientation as in the module docstring)."""
    f = topo.faces
    m = topo.face_edges + topo.num_vertices          # new vertex on local edge k
    v0, v1, v2 = f[:, 0], f[:, 1], f[:, 2]
    m0, m1, m2 = m[:, 0], m[:, 1], m[:, 2]
    children = np.stack([
        np.stack([v0, m0, m2], axis=1),
        np.stack([m0, v1, m1], axis=1),
        np.stack([m2, m1, v2], axis=1),
        np.stack([m0, m1, m2], axis=1),
    ], axis=1)
    return children.reshape(-1, 3).astype(np.int32)
