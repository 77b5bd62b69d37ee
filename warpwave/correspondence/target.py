"""The target face: checks (before any long work) and the skin component the source is fitted to."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..mesh import MeshTopology, face_areas, validate_vertices

__all__ = ["TargetMesh", "check_target"]


@dataclass(frozen=True)
class TargetMesh:
    """The target's skin component, in the target's own vertex indexing.

    vertices: (V_t, 3) float64, all target vertices. faces: (F_t, 3) int64, all target faces.
    skin_faces: (F_s,) int64 ids of the faces of the skin component; skin_vertices: (V_t,) bool.
    components: number of connected pieces; dropped_vertices: vertices outside the skin component
    (other parts such as eyes or teeth, and unused vertices). topology: MeshTopology of the skin faces
    (compact numbering, see ``skin_index``); skin_index: (V_s,) int64 target vertex of each compact one.
    face_normals: (F_t, 3) unit normals; median_edge, diagonal: of the skin component.
    """

    vertices: np.ndarray
    faces: np.ndarray
    skin_faces: np.ndarray
    skin_vertices: np.ndarray
    components: int
    dropped_vertices: int
    topology: MeshTopology
    skin_index: np.ndarray
    face_normals: np.ndarray
    median_edge: float
    diagonal: float

    @property
    def skin(self) -> np.ndarray:
        """(F_s, 3) int64 faces of the skin component (target vertex ids)."""
        return self.faces[self.skin_faces]


def check_target(vertices, faces, landmark_vertices: np.ndarray) -> TargetMesh:
    """Validate the target mesh and pick its skin component.

    vertices: (V, 3) real; faces: (F, 3) integer; landmark_vertices: target vertex ids the landmark
    points use. The skin component is the connected piece holding most landmark vertices (ties: the
    largest by area). ValueError names a non-manifold edge or vertex, inconsistent orientation, a
    degenerate face or landmarks off the skin.
    """
    v = validate_vertices(vertices, np.shape(vertices)[0] if np.ndim(vertices) == 2 else -1, name="target vertices",
                          batch=False)
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0:
        raise ValueError(f"target faces must have shape (F, 3) with F >= 1 (triangles), got {f.shape}")
    if not np.issubdtype(f.dtype, np.integer):
        raise ValueError(f"target faces must hold integer vertex indices, got dtype {f.dtype}")
    f = f.astype(np.int64)
    if f.min() < 0 or f.max() >= len(v):
        bad = int(np.flatnonzero((f < 0).any(axis=1) | (f >= len(v)).any(axis=1))[0])
        raise ValueError(f"target faces[{bad}] = {f[bad].tolist()} indexes a vertex outside [0, {len(v)})")
    n, labels = _components(f, len(v))
    score = np.bincount(labels[landmark_vertices], minlength=n).astype(np.float64)
    area = np.bincount(labels[f[:, 0]], weights=face_areas(v, f), minlength=n)
    best = int(np.lexsort((area, score))[-1])
    skin_faces = np.flatnonzero(labels[f[:, 0]] == best)
    off = landmark_vertices[labels[landmark_vertices] != best]
    if off.size:
        raise ValueError(f"target landmark vertex {int(off[0])} is not on the skin component (the piece with most "
                         f"landmarks); {off.size} landmark vertices lie on other pieces")
    skin_index, compact = np.unique(f[skin_faces], return_inverse=True)
    try:
        topo = MeshTopology.from_faces(compact.reshape(-1, 3), len(skin_index), name="target faces")
    except ValueError as err:            # name the target's own vertex / face ids
        raise ValueError(f"the target skin component is not a manifold, consistently oriented surface: {err} "
                         f"(vertex ids there are of the skin component; target vertex = skin_index[id])") from None
    skin_vertices = np.zeros(len(v), dtype=bool)
    skin_vertices[skin_index] = True
    e = topo.edges
    sv = v[skin_index]
    edge_len = np.linalg.norm(sv[e[:, 0]] - sv[e[:, 1]], axis=1)
    zero = face_areas(v, f[skin_faces]) <= 0
    if zero.any():
        bad = int(skin_faces[np.flatnonzero(zero)[0]])
        raise ValueError(f"target face {bad} = {f[bad].tolist()} has zero area")
    nrm = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
    return TargetMesh(vertices=v, faces=f, skin_faces=skin_faces, skin_vertices=skin_vertices, components=n,
                      dropped_vertices=int(len(v) - skin_index.size), topology=topo, skin_index=skin_index,
                      face_normals=nrm, median_edge=float(np.median(edge_len)),
                      diagonal=float(np.linalg.norm(sv.max(axis=0) - sv.min(axis=0))))


def _components(f: np.ndarray, nv: int) -> tuple[int, np.ndarray]:
    """Connected pieces through shared vertices: (count, (V,) label); unused vertices are pieces of their own."""
    rows = np.concatenate([f[:, 0], f[:, 1]])
    cols = np.concatenate([f[:, 1], f[:, 2]])
    adj = sp.coo_matrix((np.ones(rows.size), (rows, cols)), shape=(nv, nv))
    return connected_components(adj, directed=False)
