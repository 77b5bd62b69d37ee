"""Where example motion concentrates on the boundary loops, to put more of the base there.

The base triangles beside a hole are as large as the hole's boundary samples are far apart (Triangle's
quality bound), and a hole side always gets at least 3 base edges, whatever the base size. On the ICT
face that is what limits the lids and lips: 600 base faces instead of 295 leave the blink round trip at
the same maximum (0.130 of the largest displacement, 3 levels), because the extra faces go elsewhere.
Given example frames, each inner loop is sampled more densely where its displacements vary fast along
it, relative to how fast they vary over the surface as a whole.
"""
from __future__ import annotations

import numpy as np

__all__ = ["loop_refinement"]

MAX_FACTOR = 4.0          # at most 4x the samples (12 base edges per hole side instead of 3)


def _face_gradient_norms(v: np.ndarray, f: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(F,) Frobenius norm of the gradient of the piecewise-linear displacement d (V, 3) on each face."""
    e1, e2 = v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]
    d1, d2 = d[f[:, 1]] - d[f[:, 0]], d[f[:, 2]] - d[f[:, 0]]
    a, b, c = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    # |G|^2 = sum over x, y, z of [d1 d2] M^-1 [d1 d2]^T with M the edge Gram matrix [[a, b], [b, c]].
    g2 = (c * (d1 * d1).sum(1) - 2 * b * (d1 * d2).sum(1) + a * (d2 * d2).sum(1)) / (a * c - b * b)
    return np.sqrt(np.maximum(g2, 0.0))


def loop_refinement(v: np.ndarray, f: np.ndarray, loops: list[np.ndarray], outer: int, examples: np.ndarray,
                    area: np.ndarray) -> np.ndarray:
    """(L,) sampling factor per boundary loop, 1 for the rim and in [1, MAX_FACTOR] for inner loops.

    examples: (E, V, 3) frames of the mesh's topology (displacements taken from ``v``); area: (F,) face
    areas. With g the displacement gradient norm per face (largest over the frames), an inner loop's
    factor is the area-weighted mean of g over the faces touching the loop (the lid or lip band) over
    its mean over the whole surface, clipped to [1, MAX_FACTOR] and rounded to quarters so that float
    noise in the examples does not move the sampling.
    """
    g = np.zeros(len(f))
    for x in examples:
        g = np.maximum(g, _face_gradient_norms(v, f, x - v))
    mean = float(np.sum(g * area) / area.sum())
    out = np.ones(len(loops))
    if mean <= 0:
        return out
    for l, lp in enumerate(loops):
        if l != outer:
            band = np.isin(f, lp).any(axis=1)
            ratio = float(np.sum(g[band] * area[band]) / area[band].sum()) / mean
            out[l] = np.clip(np.round(4 * ratio) / 4, 1.0, MAX_FACTOR)
    return out
