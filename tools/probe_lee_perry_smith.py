"""Probe: the Lee Perry-Smith scan (closed mouth and eyes, not ICT) under the 12 poses of bench/quality.py.

    python tools/probe_lee_perry_smith.py

Retargets ICT's poses from the generic neutral onto the scan (``Remesh.retargeter``, local details, as
the suite and the demo do) and prints, per pose, the faces flipped against the scan's neutral (of its
17,672) and the gaps at the source's lid and lip margins put on the scan (``warpwave.contacts``:
``contour_gap`` of the source's margins two rings out, as tests/test_any_topology.py measures them) as
a fraction of their neutral gap. No ground truth: this is the real face the suite checks by its
bounds (under 1% flipped, the lips part at jaw open).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> int:
    from scipy.spatial import cKDTree

    from bench.any_topology import flipped
    from bench.quality import pose_frames
    from warpwave import remesh
    from warpwave.contacts import contour_gap, face_holes
    from warpwave.data import ict_face, lee_perry_smith

    v, f = ict_face()
    names, poses = pose_frames(v)
    frames = np.concatenate([v[None], poses])
    tv, tf, lm = lee_perry_smith()
    rt = remesh(v, f.astype(np.int64), levels=3).retargeter(tv, tf, lm, details="local")
    out = rt.retarget(frames)
    flips = flipped(tv, out, tf)
    tree = cKDTree(rt.target.neutral)
    gaps = {}
    for hole, (sa, sb) in face_holes(v, f, ring=2).items():
        ta, tb = (tree.query(rt.source.T[s] @ rt.target.vertices)[1] for s in (sa, sb))
        g = contour_gap(out, ta, tb)
        gaps[hole] = g / g[0]
    print(f"{'pose':<16} {'flipped':>8} " + " ".join(f"{h + ' gap':>14}" for h in gaps))
    for p, name in enumerate(["neutral"] + names):
        print(f"{name:<16} {flips[p]:>8d} " + " ".join(f"{gaps[h][p]:>14.3f}" for h in gaps))
    print(f"of {len(tf)} faces; gaps as a fraction of the neutral's")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
