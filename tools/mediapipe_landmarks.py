"""Named landmarks (the names of warpwave.data.ict_landmarks) on MediaPipe's canonical face model.

The face: tests/data/faces/mediapipe/canonical_face_model.obj (Apache-2.0; source, commit and licence
in tests/data/faces/mediapipe/README.md). 468 vertices, no inner holes (the eyes and the mouth are
covered by triangles), eyes open: a target of another topology with closed holes whose lids and lips
must still part and close.

How the landmarks are placed, reproducibly, no hand-picking:

1. Lid and lip contours (the 64 names of ICT's eye 36-47 and lip 48-67 contours with their midpoints):
   MediaPipe publishes its own contours as vertex chains (``FACEMESH_LEFT_EYE``, ``FACEMESH_RIGHT_EYE``
   and ``FACEMESH_LIPS`` in mediapipe/python/solutions/face_mesh_connections.py, same repository and
   licence; the chains below are those edge lists put in order, corner to corner). Each ICT contour
   landmark goes to the point at the same arc-length fraction along the matching MediaPipe chain (a
   point on a chain edge, written as a triangle point), the fraction measured along ICT's own landmark
   polyline on the ICT neutral. Both faces share the convention (+y up, facing +z, the subject's right
   eye at negative x, centimetres), so the chains pair with ICT's contours by side.
2. The other 36 (jaw line, brows, nose): the ICT remesh is fitted onto the face with the contour
   landmarks alone (``exclude=("ears", "neck")``: a face mask has neither), and each of these
   landmarks goes to the MediaPipe vertex nearest to where the fit put it (a vertex already taken goes
   to the next nearest); one that lands farther than two median edges from its fitted point is left out.

Run: python tools/mediapipe_landmarks.py   (writes tests/data/faces/mediapipe/landmarks.json)
     python tools/mediapipe_landmarks.py --picture   (also docs/mediapipe_retarget.png: the ICT neutral,
     jaw open and blink, and the same retargeted onto the MediaPipe face, front view)
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FACE = ROOT / "tests" / "data" / "faces" / "mediapipe"
sys.path.insert(0, str(ROOT))

# MediaPipe's contours (face_mesh_connections.py), each chain from one corner to the other.
CHAINS = {
    "right_eye_upper": [33, 246, 161, 160, 159, 158, 157, 173, 133],
    "right_eye_lower": [33, 7, 163, 144, 145, 153, 154, 155, 133],
    "left_eye_upper": [362, 398, 384, 385, 386, 387, 388, 466, 263],
    "left_eye_lower": [362, 382, 381, 380, 374, 373, 390, 249, 263],
    "outer_lip_upper": [61, 185, 40, 39, 37, 0, 267, 269, 270, 409, 291],
    "outer_lip_lower": [61, 146, 91, 181, 84, 17, 314, 405, 321, 375, 291],
    "inner_lip_upper": [78, 191, 80, 81, 82, 13, 312, 311, 310, 415, 308],
    "inner_lip_lower": [78, 95, 88, 178, 87, 14, 317, 402, 318, 324, 308],
}
# ICT's contours as Multi-PIE points (a, b): the point a, or the midpoint between a and b; in the
# direction of the chain of the same name.
ICT_CONTOURS = {
    "right_eye_upper": [36, (36, 37), 37, (37, 38), 38, (38, 39), 39],
    "right_eye_lower": [36, (41, 36), 41, (40, 41), 40, (39, 40), 39],
    "left_eye_upper": [42, (42, 43), 43, (43, 44), 44, (44, 45), 45],
    "left_eye_lower": [42, (47, 42), 47, (46, 47), 46, (45, 46), 45],
    "outer_lip_upper": [48, (48, 49), 49, (49, 50), 50, (50, 51), 51, (51, 52), 52, (52, 53), 53, (53, 54), 54],
    "outer_lip_lower": [48, (59, 48), 59, (58, 59), 58, (57, 58), 57, (56, 57), 56, (55, 56), 55, (54, 55), 54],
    "inner_lip_upper": [60, (60, 61), 61, (61, 62), 62, (62, 63), 63, (63, 64), 64],
    "inner_lip_lower": [60, (67, 60), 67, (66, 67), 66, (65, 66), 65, (64, 65), 64],
}


def landmark_name(p) -> str:
    return f"mp68_{p:02d}" if isinstance(p, int) else f"mp68_{p[0]:02d}_{p[1]:02d}"


def _fractions(points: np.ndarray) -> np.ndarray:
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    return s / s[-1]


def _edge_face(f: np.ndarray, a: int, b: int) -> tuple[int, list[float]]:
    """A triangle holding edge (a, b) and the slot order of a and b in it."""
    for t, tri in enumerate(f):
        tri = [int(x) for x in tri]
        if a in tri and b in tri:
            return t, tri
    raise ValueError(f"no triangle holds the edge ({a}, {b})")


def contour_landmarks(v: np.ndarray, f: np.ndarray) -> dict:
    """The 64 lid and lip contour landmarks as vertex indices (at a chain vertex) or triangle points."""
    from warpwave.data import ict_face, ict_landmarks

    iv, _ = ict_face()
    ilm = ict_landmarks()
    out = {}
    for chain_name, chain in CHAINS.items():
        names = [landmark_name(p) for p in ICT_CONTOURS[chain_name]]
        t_ict = _fractions(iv[[ilm[n] for n in names]])
        t_mp = _fractions(v[chain])
        for n, t in zip(names, t_ict):
            if n in out:                       # a corner, shared by the two chains of a contour
                continue
            k = int(np.clip(np.searchsorted(t_mp, t) - 1, 0, len(chain) - 2))
            lam = (t - t_mp[k]) / (t_mp[k + 1] - t_mp[k])
            if lam < 1e-6 or lam > 1 - 1e-6:
                out[n] = int(chain[k] if lam < 0.5 else chain[k + 1])
                continue
            tri_id, tri = _edge_face(f, chain[k], chain[k + 1])
            bary = [0.0, 0.0, 0.0]
            bary[tri.index(chain[k])] = float(1 - lam)
            bary[tri.index(chain[k + 1])] = float(lam)
            out[n] = {"triangle": tri_id, "barycentric": bary}
    return out


def derive_landmarks(v: np.ndarray, f: np.ndarray) -> dict:
    from warpwave import remesh
    from warpwave.correspondence import transfer
    from warpwave.correspondence.closest import SurfaceQuery
    from warpwave.correspondence.maps import bary_rows
    from warpwave.data import ict_face, ict_landmarks

    iv, iff = ict_face()
    contour = contour_landmarks(v, f)
    rm = remesh(iv, iff, levels=3)
    out = transfer(rm, v, f, contour, exclude=("ears", "neck"))
    h = rm.hierarchy
    ff = np.asarray(h.faces(h.levels), dtype=np.int64)
    rest = {n: i for n, i in ict_landmarks().items() if n not in contour}
    face, _, bary, _ = SurfaceQuery(rm.vertices, ff).closest(iv[list(rest.values())])
    placed = bary_rows(face, bary, ff, len(rm.vertices)) @ out.vertices
    e = np.r_[f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]
    limit = 2 * float(np.median(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)))
    taken = {x for x in contour.values() if isinstance(x, int)}
    lm = dict(contour)
    for n, p in zip(rest, placed):
        for i in np.argsort(np.linalg.norm(v - p, axis=1))[:20]:
            if int(i) not in taken:
                if np.linalg.norm(v[i] - p) <= limit:
                    taken.add(int(i))
                    lm[n] = int(i)
                break
    return dict(sorted(lm.items()))


def picture(v: np.ndarray, f: np.ndarray, lm: dict, path: Path) -> None:
    """ICT's neutral, jaw open and blink (top row) and their retarget onto the face (bottom row)."""
    from warpwave import remesh
    from warpwave.data import ict_face
    from warpwave.render import contact_sheet

    iv, iff = ict_face()
    blink = ict_face("eyeBlink_L")[0] + ict_face("eyeBlink_R")[0] - iv
    frames = np.stack([iv, ict_face("jawOpen")[0], blink])
    out = remesh(iv, iff, levels=3).retargeter(v, f, lm).retarget(frames)
    names = ("neutral", "jaw open", "blink")
    contact_sheet(path, [(x, iff) for x in frames] + [(x, f) for x in out],
                  [f"ICT {n}" for n in names] + [f"MediaPipe {n}" for n in names], cols=3, limits="column")


def main() -> None:
    from warpwave.io import read_obj

    v, f = read_obj(FACE / "canonical_face_model.obj")
    v, f = np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)
    lm = derive_landmarks(v, f)
    (FACE / "landmarks.json").write_text(json.dumps(lm, indent=1) + "\n")
    print(f"{len(lm)} landmarks -> {FACE / 'landmarks.json'}")
    if "--picture" in sys.argv[1:]:
        path = ROOT / "docs" / "mediapipe_retarget.png"
        picture(v, f, lm, path)
        print(f"picture -> {path}")


if __name__ == "__main__":
    main()
