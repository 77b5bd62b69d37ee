"""Ground truth for the correspondence between faces of different topology (issue 13).

``retriangulated_identity(ict, closed=False, identity="identity000", factor=2.0)`` builds an ICT identity
(``neutral + factor (identity - neutral)``; the suite's fixtures use 2x identity000, bench/any_topology.py
all four) re-triangulated by gpytoolbox's isotropic remesher (Botsch & Kobbelt; MIT) to about 3,400
vertices (``closed=True``: the mouth and eye holes filled first by fans; ``closed="bag"``: by bags folding
inwards, as a whole head's mouth bag and eye pockets do), and returns a dict:

- ``vertices`` (V_t, 3), ``faces`` (F_t, 3) int64: the target;
- ``gt_face`` (V_t,) int64, ``gt_bary`` (V_t, 3): each target vertex's point on the identity, in ICT
  topology (face of ICT's ``faces``, barycentric), so ``gt_points(shape)`` gives it on any ICT shape
  (identity + expression delta: the reference of a retargeted frame);
- ``gt_valid`` (V_t,) bool: False for vertices on a hole fill (no ICT surface there);
- ``landmarks``: dict name -> (triangle, barycentric) of the bundled ICT landmarks on the target;
- ``identity`` (9409, 3): the identity in ICT topology.

The session fixtures ``retri_identity`` / ``retri_identity_closed`` in tests/conftest.py cache them,
and ``retri_transfer`` / ``retri_transfer_closed`` the ICT remesh's correspondence onto them.
"""
from __future__ import annotations

import numpy as np

GT_SIDE_TOL = 0.1        # cm
GT_AGAINST_COS = -0.5
EDGE = 0.5      # target edge length (cm): ~2x ICT's median edge of the 2x identity, ~3,400 vertices


def _fill_holes(v: np.ndarray, f: np.ndarray, loops: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Close each loop by a fan around its centroid (the remesher then spreads it evenly)."""
    vs, fs = [v], [f]
    n = len(v)
    for lp in loops:
        c = n
        vs.append(v[lp].mean(axis=0)[None])
        n += 1
        # The loop runs with the surface on its left, so the fan (b, a, c) keeps the orientation.
        fs.append(np.column_stack([np.roll(lp, -1), lp, np.full(len(lp), c)]))
    return np.vstack(vs), np.vstack(fs)


def _bag_holes(v: np.ndarray, f: np.ndarray, loops: list[np.ndarray], depth: float = 0.35, rings: int = 4):
    """Close each loop by a bag folding inwards (-z, into the head), widening behind the rim, capped by a fan: a whole
    head's mouth bag and eye pockets."""
    vs, fs = [v], [f]
    n = len(v)
    for lp in loops:
        c = v[lp].mean(axis=0)
        prev = lp
        for k in range(1, rings + 1):
            ring = np.arange(n, n + len(lp))
            vs.append(c + (v[lp] - c) * (1 + 0.25 * k) - [0, 0, depth * k])      # widening: a cavity behind the lips
            n += len(lp)
            a, b, a2, b2 = prev, np.roll(prev, -1), ring, np.roll(ring, -1)
            fs += [np.column_stack([b, a, a2]), np.column_stack([b, a2, b2])]
            prev = ring
        vs.append((c - [0, 0, depth * (rings + 0.5)])[None])
        fs.append(np.column_stack([np.roll(prev, -1), prev, np.full(len(prev), n)]))
        n += 1
    return np.vstack(vs), np.vstack(fs)


def retriangulated_identity(ict: dict, closed: bool | str = False, identity: str = "identity000",
                            factor: float = 2.0, edge: float | None = None) -> dict:
    """``ict``: the bundled shapes by name ("neutral", "faces", ``identity``); the target is
    ``neutral + factor (identity - neutral)`` re-triangulated to ``edge`` cm edges (default ``EDGE``)."""
    import gpytoolbox as gp

    from warpwave.correspondence.closest import SurfaceQuery, vertex_normals
    from warpwave.data import ict_landmarks
    from warpwave.mesh import MeshTopology

    edge = EDGE if edge is None else edge
    v, f = ict["neutral"], ict["faces"].astype(np.int64)
    x = v + factor * (ict[identity] - v)
    src_v, src_f = x, f
    if closed:
        loops = sorted(MeshTopology.from_faces(f).boundary_loops, key=len)[:-1]     # not the outer rim
        src_v, src_f = (_bag_holes if closed == "bag" else _fill_holes)(x, f, loops)
    tv, tf = gp.remesh_botsch(src_v, src_f.astype(np.int32), i=10, h=edge, project=True)
    tf = tf.astype(np.int64)
    # Each target vertex's point on the identity: the closest one, unless that faces against the
    # vertex's own surface and one that does not lies within GT_SIDE_TOL. Where 2x an identity presses its
    # lips into each other the remesher can put a lower-lip vertex onto the upper lip's face (2x
    # identity001: cosine -0.62 between the two normals, the lower lip 0.35 mm away, 2.5 cm apart at jaw
    # open). Only such clear cases: at the lid margins and the filled seams the vertex normals of 0.5 cm
    # facets tilt by up to 100 degrees from the surface under them (cosine down to -0.3) with no other
    # sheet there.
    sq = SurfaceQuery(src_v, src_f)
    face, _, bary, _ = sq.closest(tv)
    vn = vertex_normals(tv, tf)
    nface, _, nbary, ndist = sq.closest(tv, vn, min_cos=0.0)
    against = np.einsum("ij,ij->i", sq.normals[face], vn) < GT_AGAINST_COS
    take = against & (nface >= 0) & (ndist < GT_SIDE_TOL)
    face[take], bary[take] = nface[take], nbary[take]
    valid = (face >= 0) & (face < len(f))
    face = np.where(valid, face, 0)
    tq = SurfaceQuery(tv, tf)
    lm = {}
    for name, s in ict_landmarks().items():
        t, _, b, _ = tq.closest(x[s][None])
        lm[name] = (int(t[0]), [float(c) for c in b[0]])
    return dict(vertices=tv, faces=tf, gt_face=face, gt_bary=bary, gt_valid=valid, landmarks=lm, identity=x)


def gt_points(truth: dict, faces: np.ndarray, shape: np.ndarray) -> np.ndarray:
    """(V_t, 3) each target vertex's ground-truth point on an ICT-topology shape (9409, 3).

    The reference of a retargeted frame is ``gt_points(truth, faces, identity + (frame - neutral))``.
    A fair same-topology baseline for the error ratios is ``gt_points(truth, faces, same)`` with
    ``same`` the retarget onto the identity in ICT's own topology: plain error means over the two
    meshes' vertices are not comparable (ICT is dense at the lids, the re-triangulation is uniform;
    measured blink: mean|e|/mean|d| 0.095 at ICT's vertices, 0.140 for the same result at the
    target's vertices)."""
    return np.einsum("nk,nkd->nd", truth["gt_bary"], shape[faces[truth["gt_face"]]])
