"""Bundled real data: the ICT-FaceKit face crop (MIT licence, see ``README.md`` in this folder)."""
from __future__ import annotations

from functools import lru_cache
from importlib import resources

import numpy as np

__all__ = ["ict_face", "ict_shape_names", "ict_landmarks", "ict_regions", "ICT_VERTEX_COUNT", "LID_LANDMARK_PAIRS",
           "LIP_CONTOURS", "LID_CONTOURS", "lee_perry_smith"]


@lru_cache(maxsize=1)
def _load():
    with resources.files(__name__).joinpath("ict_face.npz").open("rb") as fh:
        with np.load(fh) as npz:
            return {k: npz[k] for k in npz.files}


def ict_shape_names() -> list[str]:
    """Names of the bundled ICT shapes (neutral, identities, expressions)."""
    return [str(n) for n in _load()["names"]]


def ict_face(shape: str = "generic_neutral_mesh") -> tuple[np.ndarray, np.ndarray]:
    """Return ``(vertices, faces)`` of one bundled ICT shape.

    vertices: (9409, 3) float64 positions in centimetres (stored as float32).
    faces:    (18460, 3) int32 triangles, counter-clockwise seen from the front (+z), the same for all
              shapes. The crop is open with 4 boundary loops (outer rim, mouth, two eyes).
    """
    data = _load()
    if shape not in data or shape in ("faces", "names"):
        raise KeyError(f"unknown ICT shape {shape!r}; bundled: {', '.join(ict_shape_names())}")
    return data[shape].astype(np.float64), data["faces"].copy()


ICT_VERTEX_COUNT = 9409

# The lid landmarks of :func:`ict_landmarks` facing each other across each eye, (upper, lower) by name,
# corner to corner: Multi-PIE 36-41 (the subject's right eye, at negative x) and 42-47, and the
# midpoints between them. Keyed by the hole names of :func:`warpwave.contacts.face_holes`.
LID_LANDMARK_PAIRS = {
    "eye_right": (("mp68_36_37", "mp68_41_36"), ("mp68_37", "mp68_41"), ("mp68_37_38", "mp68_40_41"),
                  ("mp68_38", "mp68_40"), ("mp68_38_39", "mp68_39_40")),
    "eye_left": (("mp68_42_43", "mp68_47_42"), ("mp68_43", "mp68_47"), ("mp68_43_44", "mp68_46_47"),
                 ("mp68_44", "mp68_46"), ("mp68_44_45", "mp68_45_46")),
}


def _cycle(first: int, last: int) -> tuple[str, ...]:
    """Multi-PIE points first..last and the midpoints between them, in contour order, closed."""
    out = []
    for k in range(first, last + 1):
        out += [f"mp68_{k:02d}", f"mp68_{k:02d}_{k + 1 if k < last else first:02d}"]
    return tuple(out)


# The lip contours of :func:`ict_landmarks` as closed cycles of names, which the correspondence densifies
# (correspondence/contours.py): Multi-PIE 48-59 (outer) and 60-67 (inner) with the midpoints between
# them. The lids are not densified: measured on the re-triangulated 2x identity000 (0.5 cm edges), one
# point per segment of the lid contours raised the blink's worst error from 7.8x to 9.4x the
# same-topology result's (its lids are one or two triangles wide, so a curve point's projection says
# little about where the lid margin lies).
LIP_CONTOURS = {"outer_lip": _cycle(48, 59), "inner_lip": _cycle(60, 67)}
# The lid contours as closed cycles, Multi-PIE 36-41 (the subject's right eye) and 42-47 with the
# midpoints: where both faces have an eye hole beside them, the correspondence matches the two rims along
# their length between the landmarks' projections (correspondence/contours.py, rim_points). Not the
# mouth's: measured on the re-triangulated 2x identity000, matching the mouth holes' rims as well
# took jaw open's worst vertex from 0.99x to 1.10x the same-topology result's and smile's 1.09x to 1.48x.
LID_CONTOURS = {"eye_right": _cycle(36, 41), "eye_left": _cycle(42, 47)}


@lru_cache(maxsize=1)
def _landmarks() -> dict:
    import json

    return json.loads(resources.files(__name__).joinpath("ict_landmarks.json").read_text())


def ict_landmarks() -> dict[str, int]:
    """Named landmarks of the bundled ICT crop: name -> vertex index (0-based, < 9409).

    ``mp68_00`` .. ``mp68_67``: the 68 Multi-PIE points (ICT-FaceKit README, MIT); ``mp68_AA_BB``: the
    lid and lip contour vertex midway (along the surface) between Multi-PIE points AA and BB (eyes
    36-41 and 42-47, outer lip 48-59, inner lip 60-67). Picture: docs/landmarks_ict.png; built by
    tools/ict_landmarks.py.
    """
    return dict(_landmarks())


@lru_cache(maxsize=1)
def _regions() -> dict:
    with resources.files(__name__).joinpath("ict_regions.npz").open("rb") as fh:
        with np.load(fh) as npz:
            return {k: np.unpackbits(npz[k])[:ICT_VERTEX_COUNT].astype(bool) for k in npz.files}


def ict_regions() -> dict[str, np.ndarray]:
    """Region masks of the bundled ICT crop: name -> (9409,) bool.

    ``face`` (not ears, not neck), ``ears``, ``neck``, ``eye_rims`` and ``mouth_rim`` (within 1 cm of the
    eye / mouth holes). Pass ``exclude=("ears", "neck")`` to :func:`warpwave.correspondence.transfer`
    for a target that lacks them. Built by tools/ict_landmarks.py (the rules are in its docstring).
    """
    return {k: m.copy() for k, m in _regions().items()}


def lee_perry_smith() -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """The Lee Perry-Smith head scan, a face of another topology than ICT's (CC BY 3.0, Infinite Realities;
    see README.md): ``(vertices (8838, 3) float64, faces (17672, 3) int32, landmarks name -> vertex)``.

    A closed bust (head and shoulders, mouth and eyes closed), +y up, facing +z, in the model's own
    units (about 8.6 wide). The landmarks carry the names of :func:`ict_landmarks` (derived by
    tools/lee_perry_smith_landmarks.py; picture docs/landmarks_lee_perry_smith.png).
    """
    import json

    with resources.files(__name__).joinpath("lee_perry_smith.npz").open("rb") as fh:
        with np.load(fh) as npz:
            v, f = npz["vertices"].astype(np.float64), npz["faces"].copy()
    lm = json.loads(resources.files(__name__).joinpath("lee_perry_smith_landmarks.json").read_text())
    return v, f, lm
