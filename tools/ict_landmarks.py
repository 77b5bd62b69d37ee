"""Build the bundled ICT landmarks and region masks (warpwave/data/ict_landmarks.json, ict_regions.npz)
and their picture (docs/landmarks_ict.png).

Landmarks: the 68 Multi-PIE points of ICT-FaceKit's README ("Facial Landmarks", MIT; the copy in
shared/data/faces/ict-facekit/landmarks.json), named ``mp68_00`` .. ``mp68_67``, plus the lid and lip
contours: between each pair of consecutive Multi-PIE points of an eye (36-41, 42-47), of the outer lip
(48-59) and of the inner lip (60-67), the middle vertex of the shortest edge path joining them, named
``mp68_AA_BB``. Corner-only landmarks leave lids and lips off after a fit (issue 13); the contours hold them.

Regions (bool masks over the 9409 crop vertices), from the neutral's geometry (cm, +y up, +z front):
ears: |x| > 6.5, z < 3, y > -4.5 (behind the face outline, at ear height);
neck: below the jaw line (y under the line through Multi-PIE 3..13 at the same x, less 0.5 cm) or
behind the jaw (z < 4, y < -4.5); face: the rest; eye_rims / mouth_rim: within 1 cm of the eye / mouth
hole loops.

Run: python tools/ict_landmarks.py SHARED_ICT_DIR   (the folder holding landmarks.json)
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from warpwave.data import ict_face
from warpwave.mesh import MeshTopology

ROOT = Path(__file__).resolve().parents[1]
CONTOURS = [list(range(36, 42)), list(range(42, 48)), list(range(48, 60)), list(range(60, 68))]


def path_middle(graph, a: int, b: int) -> int:
    """Middle vertex (by length) of the shortest edge path a -> b."""
    dist, pred = dijkstra(graph, indices=a, return_predecessors=True)
    path = [b]
    while path[-1] != a:
        path.append(int(pred[path[-1]]))
    path = path[::-1]
    d = dist[path]
    return int(path[int(np.argmin(np.abs(d - d[-1] / 2)))])


def landmarks(v, f, mp68: list[int]) -> dict[str, int]:
    topo = MeshTopology.from_faces(f)
    e = topo.edges
    w = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    graph = sp.coo_matrix((np.r_[w, w], (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(len(v),) * 2).tocsr()
    out = {f"mp68_{i:02d}": int(k) for i, k in enumerate(mp68)}
    for loop in CONTOURS:
        for a, b in zip(loop, loop[1:] + loop[:1]):
            out[f"mp68_{a:02d}_{b:02d}"] = path_middle(graph, mp68[a], mp68[b])
    if len(set(out.values())) != len(out):
        raise SystemExit("two landmarks share a vertex")
    return out


def regions(v, f, mp68) -> dict[str, np.ndarray]:
    topo = MeshTopology.from_faces(f)
    loops = sorted(topo.boundary_loops, key=len)          # two eyes (42), mouth (74), rim (204)
    jaw = np.array(mp68[3:14])
    jx, jy = v[jaw, 0], v[jaw, 1]
    order = np.argsort(jx)
    y_jaw = np.interp(v[:, 0], jx[order], jy[order])
    ears = (np.abs(v[:, 0]) > 6.5) & (v[:, 2] < 3.0) & (v[:, 1] > -4.5)
    neck = ((v[:, 1] < y_jaw - 0.5) | ((v[:, 2] < 4.0) & (v[:, 1] < -4.5))) & ~ears

    def near(loop_ids):
        pts = v[np.concatenate([loops[i] for i in loop_ids])]
        d = np.min(np.linalg.norm(v[:, None, :] - pts[None], axis=-1), axis=1)
        return d < 1.0

    return dict(face=~ears & ~neck, ears=ears, neck=neck, eye_rims=near([0, 1]), mouth_rim=near([2]))


def picture(v, f, lm: dict[str, int], reg: dict[str, np.ndarray], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 2, figsize=(10, 6.2))
    colour = np.full(len(v), 0.85)
    colour[reg["ears"]] = 0.55
    colour[reg["neck"]] = 0.35
    for ax, (i, j), title in ((axs[0], (0, 1), "front"), (axs[1], (2, 1), "side")):
        ax.tripcolor(v[:, i], v[:, j], f, facecolors=colour[f].mean(axis=1), cmap="gray", vmin=0, vmax=1,
                     edgecolors="none")
        ids = np.array(list(lm.values()))
        main = np.array([len(k) == 7 for k in lm])
        ax.scatter(v[ids[main], i], v[ids[main], j], s=9, c="tab:red", label="Multi-PIE 68")
        ax.scatter(v[ids[~main], i], v[ids[~main], j], s=9, c="tab:blue", label="lid / lip contour")
        ax.set_aspect("equal")
        ax.set_title(title)
        ax.axis("off")
    for k, idx in lm.items():
        if len(k) == 7 and int(k[5:]) % 4 == 0:
            axs[0].annotate(k[5:], v[idx, :2], fontsize=6, xytext=(2, 2), textcoords="offset points")
    axs[0].legend(loc="lower left", fontsize=7)
    fig.suptitle("Bundled ICT landmarks (warpwave.data.ict_landmarks); grey: ears, dark: neck (ict_regions)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=80)


def main(shared: str) -> None:
    mp68 = json.loads((Path(shared) / "landmarks.json").read_text())["multi_pie_68"]
    v, f = ict_face()
    lm = landmarks(v, f, mp68)
    reg = regions(v, f, mp68)
    data = ROOT / "warpwave" / "data"
    (data / "ict_landmarks.json").write_text(json.dumps(lm, indent=0) + "\n")
    np.savez_compressed(data / "ict_regions.npz", **{k: np.packbits(m) for k, m in reg.items()})
    picture(v, f, lm, reg, ROOT / "docs" / "landmarks_ict.png")
    print(len(lm), "landmarks;", {k: int(m.sum()) for k, m in reg.items()})


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else str(ROOT.parent / "shared" / "data" / "faces" / "ict-facekit"))
