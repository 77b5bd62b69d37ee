"""Probe: target vertices that the correspondence puts on the other sheet (lip) from their ground truth.

    python tools/probe_corner_sheets.py [--identities 0,1,2,3] [--variants open,closed] [--pose jaw_open] [--lids]

On issue 13's ground truth (tests/conftest_correspond.py, 2x each identity, 0.5 cm edges) for each
target: among the vertices whose error at ``--pose`` is over a tenth of the worst, those whose
corresponded point (``source_map`` on the generic neutral) lies on an ICT face ``RINGS`` or more vertex
rings from the ground truth's face. Per such vertex it prints the error, the rings, its valence and how
many of its neighbours' ground truths lie within ``RINGS`` rings of its own (the rest are on the other
side), the distance of its corresponded point from the truth's on the neutral, and on the identity
itself the distance from the target vertex to the faces within and beyond ``RINGS`` rings of its
truth's face (how far away the other sheet is: what decided the truth's side), and how far the
reference's displacement and warpwave's at the vertex are from their mean over its ring (a vertex
whose ring spans both lips is far from it either way).

``--lids``: instead, per target, how far the corresponded points (on the generic neutral) of the
vertices 0, 1 and 2 edge rings from the target's own holes are from their truth's, over the vertices
that move by over a fifth of the blink's largest displacement (the lid band).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.sparse.csgraph import dijkstra

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

RINGS = 3


def main(argv=None) -> int:
    from bench.quality import pose_frames
    from conftest_correspond import gt_points, retriangulated_identity
    from warpwave import remesh
    from warpwave.correspondence.closest import SurfaceQuery
    from warpwave.data import ict_face
    from warpwave.mesh import MeshTopology, edge_adjacency
    from warpwave.pipeline import FaceRetargeter

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--identities", default="0,1,2,3")
    ap.add_argument("--variants", default="open,closed")
    ap.add_argument("--pose", default="jaw_open")
    ap.add_argument("--lids", action="store_true")
    a = ap.parse_args(argv)
    v, f = ict_face()
    f = f.astype(np.int64)
    names, frames = pose_frames(v)
    p = names.index(a.pose)
    rm = remesh(v, f, levels=3)
    adj = edge_adjacency(MeshTopology.from_faces(f, len(v)).edges, len(v))
    neutral_q = SurfaceQuery(v, f)

    def rings(fa, fb):
        return dijkstra(adj, indices=f[fa], limit=40, unweighted=True, min_only=True)[f[fb]].min()

    for i in (int(x) for x in a.identities.split(",")):
        name = f"identity{i:03d}"
        shapes = {"neutral": v, "faces": f, name: ict_face(name)[0]}
        for variant in a.variants.split(","):
            truth = retriangulated_identity(shapes, closed=variant == "closed", identity=name)
            tv, tf, ok, gface = truth["vertices"], truth["faces"], truth["gt_valid"], truth["gt_face"]
            target = rm.transfer(tv, tf, truth["landmarks"])
            out = FaceRetargeter(rm, target).retarget(frames[p:p + 1])[0]
            ref = gt_points(truth, f, truth["identity"] + frames[p] - v)
            err = np.where(ok, np.linalg.norm(out - ref, axis=1), 0.0)
            # the corresponded point on the neutral (source_map's rows sum to the vertex's reach)
            rows_sum = np.asarray(target.source_map.sum(axis=1)).ravel()
            ours = (target.source_map @ v) / np.where(rows_sum > 0, rows_sum, 1.0)[:, None]
            oface = neutral_q.closest(ours)[0]
            t_topo = MeshTopology.from_faces(tf, len(tv))
            t_adj = edge_adjacency(t_topo.edges, len(tv)).tocsr()
            if a.lids:
                blink = gt_points(truth, f, frames[names.index("blink")] - v)
                moving = ok & (np.linalg.norm(blink, axis=1) > 0.2 * np.linalg.norm(blink, axis=1).max())
                off = np.linalg.norm(ours - gt_points(truth, f, v), axis=1)
                loops = t_topo.inner_loops
                hops = (dijkstra(t_adj, indices=np.concatenate(loops), min_only=True, unweighted=True)
                        if loops else np.full(len(tv), np.inf))
                by_ring = [moving & (hops == k) for k in range(3)]
                line = ", ".join(f"ring {k} ({int(m.sum())}) {10 * off[m].mean():.2f}" for k, m in enumerate(by_ring)
                                 if m.any())
                print(f"{name} {variant}: lid band {int(moving.sum())} vertices, corresponded point off its truth's "
                      f"(mm, mean): all {10 * off[moving].mean():.2f}; {line or 'no holes of its own'}")
                continue
            worst = err.max()
            print(f"{name} {variant} {a.pose}: worst error {worst:.3f} cm, max|d| "
                  f"{np.linalg.norm(ref - tv, axis=1)[ok].max():.3f} cm")
            for w in np.flatnonzero(err > 0.1 * worst):
                r = rings(gface[w], oface[w])
                if r < RINGS:
                    continue
                nb = t_adj.indices[t_adj.indptr[w]:t_adj.indptr[w + 1]]
                own = sum(rings(gface[w], gface[u]) < RINGS for u in nb)
                near = np.isfinite(dijkstra(adj, indices=f[gface[w]], limit=RINGS + 0.5, unweighted=True,
                                            min_only=True)[f]).all(axis=1)
                d_own = SurfaceQuery(truth["identity"], f[near]).closest(tv[w][None])[3][0]
                d_other = SurfaceQuery(truth["identity"], f[~near]).closest(tv[w][None])[3][0]
                off = np.linalg.norm(ours[w] - gt_points(truth, f, v)[w])
                dev_ref, dev_out = (np.linalg.norm((x[w] - tv[w]) - (x[nb] - tv[nb]).mean(axis=0)) for x in (ref, out))
                print(f"  vertex {w}: error {err[w]:.3f} cm, {r:.0f} rings off, valence {len(nb)} ({own} neighbours' "
                      f"truths on its side), point {10 * off:.2f} mm from the truth's; on the identity: its "
                      f"sheet {10 * d_own:.2f} mm, the other {10 * d_other:.2f} mm; from the ring's mean displacement: "
                      f"reference {dev_ref:.3f} cm, warpwave {dev_out:.3f} cm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
