"""Bundle the Lee Perry-Smith head scan (a closed bust of another topology) and derive its landmarks.

Source: three.js example model ``examples/obj/leeperrysmith/LeePerrySmith.js`` (three.js JSON model
format 2, 8,838 vertices, quads and triangles), git blob of commit
1bfb1c2b24e747c6df33f620cf4d9a98329b3fb8 of github.com/alteredq/three.js (a fork of mrdoob/three.js; the
same file is in mrdoob/three.js at 4013a84d97d2a791e2487d9e4d3759c322afca72). Licence of the model:
"Infinite, 3D Head Scan by Lee Perry-Smith is licensed under a Creative Commons Attribution 3.0 Unported
License. Based on a work at www.triplegangers.com." (mrdoob/three.js,
examples/models/gltf/LeePerrySmith/LeePerrySmith_License.txt).

Conversion: positions as stored (float32, the model's units: the head is about 8.6 wide with
shoulders, +y up, facing +z), each quad (a, b, c, d) split into (a, b, c), (a, c, d).

Landmarks (the names of warpwave.data.ict_landmarks), derived reproducibly, no hand-picking:
1. a similarity ICP of the ICT crop's face region onto the scan (started nose tip on nose tip, the
   scale from the two faces' widths at eye height);
2. twice: the ICT remesh fitted onto the scan by warpwave.correspondence.transfer with weak landmarks
   (landmark_weight 0.3: the geometry leads), each landmark then moved to the scan vertex nearest
   to where the fit put the ICT landmark (a vertex already taken goes to the next nearest).
The picture docs/landmarks_lee_perry_smith.png shows the result; docs/landmarks_lee_perry_smith_reach.png
the correspondence made with them (reach and the base edges on the scan).

Run: python tools/lee_perry_smith_landmarks.py PATH/LeePerrySmith.js
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "warpwave" / "data"


def read_threejs_v2(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) float64, faces (F, 3) int64) of a three.js JSON model (format 2)."""
    text = path.read_text()
    model = json.loads(text[text.index("{"): text.rindex("}") + 1])
    v = np.asarray(model["vertices"], dtype=np.float64).reshape(-1, 3)
    data = model["faces"]
    i, tris = 0, []
    while i < len(data):
        kind = data[i]
        i += 1
        n = 4 if kind & 1 else 3
        idx = data[i:i + n]
        i += n
        # Skip the per-face extras the type bits announce: material, face uv, vertex uvs, face normal,
        # vertex normals, face colour, vertex colours.
        i += (1 if kind & 2 else 0) + (1 if kind & 4 else 0) + (n if kind & 8 else 0) + (1 if kind & 16 else 0) \
            + (n if kind & 32 else 0) + (1 if kind & 64 else 0) + (n if kind & 128 else 0)
        tris += [idx[:3], [idx[0], idx[2], idx[3]]] if n == 4 else [idx]
    return v, np.asarray(tris, dtype=np.int64)


def similarity_icp(src: np.ndarray, v: np.ndarray, f: np.ndarray, init_scale: float, init_t: np.ndarray,
                   iterations: int = 30):
    from warpwave.correspondence.closest import SurfaceQuery
    from warpwave.correspondence.fit import similarity

    q = SurfaceQuery(v, f)
    s, r, t = init_scale, np.eye(3), init_t
    for _ in range(iterations):
        x = s * src @ r.T + t
        _, pt, _, d = q.closest(x)
        keep = d <= np.percentile(d, 80)
        s, r, t = similarity(src[keep], pt[keep])
    return s, r, t


def derive_landmarks(v: np.ndarray, f: np.ndarray) -> dict[str, int]:
    from warpwave import remesh
    from warpwave.correspondence import FitOptions, transfer
    from warpwave.data import ict_face, ict_landmarks, ict_regions

    iv, iff = ict_face()
    names = ict_landmarks()
    face = ict_regions()["face"]
    nose_i = iv[names["mp68_30"]]
    nose_t = v[np.argmax(np.where(np.abs(v[:, 0]) < 0.3, v[:, 2], -np.inf))]
    eye_y = iv[names["mp68_36"], 1]
    band_i = face & (np.abs(iv[:, 1] - eye_y) < 0.5)
    band_t = np.abs(v[:, 1] - (nose_t[1] + 0.25 * (eye_y - nose_i[1]))) < 0.1
    scale = np.ptp(v[band_t & (v[:, 2] > nose_t[2] - 2.0), 0]) / np.ptp(iv[band_i, 0])
    s, r, t = similarity_icp(iv[face], v, f, scale, nose_t - scale * nose_i)
    rm = remesh(iv, iff, levels=3)
    placed = s * iv @ r.T + t
    lm = _snap({n: placed[i] for n, i in names.items()}, v)
    for _ in range(2):
        out = transfer(rm, v, f, lm, options=FitOptions(landmark_weight=0.3), exclude=("neck",))
        lm = _snap(dict(zip(out.landmarks.names, _fine_points(out, rm))), v)
    return lm


def _fine_points(out, rm):
    """Where the fit put each ICT landmark: its fine-mesh point on the fitted fine mesh."""
    from warpwave.correspondence.closest import SurfaceQuery
    from warpwave.correspondence.maps import bary_rows

    h = rm.hierarchy
    ff = np.asarray(h.faces(h.levels), dtype=np.int64)
    face, _, bary, _ = SurfaceQuery(rm.vertices, ff).closest(out.landmarks.source @ rm.neutral)
    return bary_rows(face, bary, ff, len(rm.vertices)) @ out.vertices


def _snap(points: dict, v: np.ndarray) -> dict[str, int]:
    """Nearest distinct vertex for each point (in the order given)."""
    taken, out = set(), {}
    for n, p in points.items():
        for i in np.argsort(np.linalg.norm(v - p, axis=1))[:50]:
            if int(i) not in taken:
                taken.add(int(i))
                out[n] = int(i)
                break
    return out


def picture(v, f, lm: dict[str, int], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    keep = (n[:, 2] > 0) & (tri[:, :, 1].mean(axis=1) > -1.0) & (np.abs(tri[:, :, 0].mean(axis=1)) < 1.8)
    order = np.argsort(tri[keep][:, :, 2].mean(axis=1))
    fig, ax = plt.subplots(figsize=(6, 7))
    ax.add_collection(PolyCollection(tri[keep][order][:, :, :2], edgecolors="none",
                                     facecolors=plt.cm.gray(0.25 + 0.75 * np.clip(n[keep][order, 2], 0, 1))))
    ids = np.array(list(lm.values()))
    main = np.array([len(k) == 7 for k in lm])
    ax.scatter(v[ids[main], 0], v[ids[main], 1], s=8, c="tab:red", label="Multi-PIE 68")
    ax.scatter(v[ids[~main], 0], v[ids[~main], 1], s=8, c="tab:blue", label="lid / lip contour")
    ax.autoscale()
    ax.set_aspect("equal")
    ax.axis("off")
    ax.legend(loc="lower left", fontsize=7)
    ax.set_title("Lee Perry-Smith scan (CC BY 3.0, Infinite Realities): derived landmarks", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=80)


def reach_picture(v, f, lm: dict[str, int], path: Path) -> None:
    """The ICT remesh corresponded onto the scan: the target coloured by reach, the fine mesh's base
    edges (level 0) drawn on it."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection, PolyCollection

    from warpwave import remesh
    from warpwave.data import ict_face

    rm = remesh(*ict_face(), levels=3)
    t = rm.transfer(v, f, lm)
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    keep = n[:, 2] > 0
    order = np.argsort(tri[keep][:, :, 2].mean(axis=1))
    shade = 0.35 + 0.65 * np.clip(n[keep][order, 2], 0, 1)
    colour = plt.cm.viridis(t.reach[f[keep][order]].mean(axis=1))
    colour[:, :3] *= shade[:, None]
    fig, ax = plt.subplots(figsize=(6, 6.5))
    ax.add_collection(PolyCollection(tri[keep][order][:, :, :2], facecolors=colour, edgecolors="none"))
    h = rm.hierarchy
    e = h.topology(0).edges
    x = t.vertices
    front = (x[e[:, 0], 2] > np.median(v[:, 2])) & (x[e[:, 1], 2] > np.median(v[:, 2]))
    ax.add_collection(LineCollection(np.stack([x[e[front, 0], :2], x[e[front, 1], :2]], axis=1), colors="w",
                                     linewidths=0.4))
    ax.autoscale()
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title("ICT remesh on the scan: reach (yellow 1, purple 0) and the base edges\n"
                 + t.quality.summary().splitlines()[2].strip(), fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=80)


def main(src: str) -> None:
    v, f = read_threejs_v2(Path(src))
    np.savez_compressed(DATA / "lee_perry_smith.npz", vertices=v.astype(np.float32), faces=f.astype(np.int32))
    v = v.astype(np.float32).astype(np.float64)          # derive on the stored precision
    lm = derive_landmarks(v, f)
    (DATA / "lee_perry_smith_landmarks.json").write_text(json.dumps(lm, indent=0) + "\n")
    picture(v, f, lm, ROOT / "docs" / "landmarks_lee_perry_smith.png")
    reach_picture(v, f, lm, ROOT / "docs" / "landmarks_lee_perry_smith_reach.png")
    print(f"{len(v)} vertices, {len(f)} faces, {len(lm)} landmarks")


if __name__ == "__main__":
    main(sys.argv[1])
