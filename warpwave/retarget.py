"""Multiresolution facial motion retargeting (Min & Jung §3.3), reference path.

The paper's four steps, for source frames ``S_j``, source neutral ``S_0`` and target neutral ``T_0``
(all finest-level positions on one shared :class:`~warpwave.Hierarchy`):

1. decompose ``S_j`` and ``S_0`` into base mesh and wavelet coefficients and subtract:
   ``M^0 = S_j^0 - S_0^0`` (base displacements ``d_i``), ``m^i = s_j^i - s_0^i`` (detail displacements);
2. express each ``d_i`` in the source frame ``(N_i, J_i, K_i)`` at base vertex ``i`` (eq. 4) and rebuild
   it in the target frame, times ``s`` (eq. 5); details are copied (``details="global"``, the paper,
   ``m_hat = m``) or re-expressed from per-coefficient source frames into target frames, times ``s``
   (``details="local"``, docs/design.md §5);
3. add to the decomposed target neutral ``T_0 = (T_0^0, t_0^0, ...)``;
4. synthesize (eq. 2).

Analysis and synthesis are linear, so steps 1-4 equal, exactly in real arithmetic,

    T_j = T_0 + synthesize(Map(analyze(S_j - S_0))),

where ``Map`` multiplies every coefficient ``c_i`` (the coarse vertices ``i < V0`` and the details, in
the vertex order of the finest level: coefficient ``i`` of level ``j`` details sits at vertex
``num_vertices(j) + i``) by a fixed 3x3 matrix ``M_i = s * R_T,i @ R_S,i^T`` (``R`` a frame with columns
``(N, J, K)``), or by the identity for global details. This is the form computed here: it keeps every
intermediate at displacement scale (which the float32 Warp path needs for precision), a zero
displacement returns ``T_0`` bit for bit, and the whole map is one fixed linear operator per
(source, target) pair. :class:`RetargetPlan` holds that operator's pieces for the Warp backend.

Where frames are evaluated. Base frames are computed on the base (level-0) meshes that analysis of
each neutral yields, at the base vertices ``p_0^i`` (the paper's wording); local detail frames for a
level-``j`` coefficient (vertex ``m`` of level ``j + 1``) on the level-``(j + 1)`` neutral mesh rebuilt
from the neutral's own coefficients, at vertex ``m``. Frames are made consistent between source and
target by :func:`warpwave.frames.consistent_frames`, with the first one-ring neighbour of each vertex
(shared connectivity, so the same index on both faces) as the canonical reference.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Iterator

import numpy as np

from .checks import check_int, first_bad_row, first_bad_value, location
from .frames import DEFAULT_MAX_TWIST, LocalFrames, paired_frames
from .hierarchy import Hierarchy
from .mesh import check_vertex_shape, face_areas, validate_vertices
from .wavelets import WaveletTransform

__all__ = ["Retargeter", "RetargetPlan", "build_plan", "base_area", "support_rotations", "FRAME_MODES"]

#: Accepted ``frames`` modes; the first is the default (see :class:`Retargeter`).
FRAME_MODES = ("region", "principal", "edge")

# Frames per chunk in retarget(): the reference path holds about 6 arrays of (chunk, Vn, 3) float64
# at once, each at most DEFAULT_CHUNK_BYTES, so its working memory beyond the caller's input and
# output is bounded by about 6 * 64 MiB = 384 MiB for any frame count and mesh size (one frame per
# chunk when a single frame exceeds 64 MiB, i.e. beyond 2.8M vertices). Measured with tracemalloc at
# 10,242 vertices: 256 MiB beyond input and output for both 500 and 2,000 frames.
DEFAULT_CHUNK_BYTES = 64 << 20


@dataclass(frozen=True)
class RetargetPlan:
    """Everything the retargeting map needs, independent of the frame (float64, NumPy / SciPy).

    prediction[j] : CSR (n_j, V_j), the Butterfly block N^j; ``n_j = num_new(j)``.
    update[j]     : CSR (V_j, n_j), the lifting update alpha^j (all zero for lazy wavelets).
    coefficient_maps : (Vn, 3, 3) per-coefficient 3x3 maps ``M_i`` in finest-level vertex order.
    identity_from : coefficients ``i >= identity_from`` have ``M_i = I`` (V0 for global details, Vn
        for local), so a backend may skip them.
    source_neutral, target_neutral : (Vn, 3).
    scale : the factor ``s`` in the maps (float; 1.0 for a plan assembled by hand).
    source_frames0, target_frames0 : (V0, 3, 3) base frames, columns (N, J, K), or None.
    fallback0 : (V0,) bool, base vertices that use the edge frame on both faces, or None.
    transform : the :class:`~warpwave.WaveletTransform` whose filters ``prediction`` / ``update`` are
        (the reference path runs its column-layout lifting), or None.
    fine_rotations : (Vn, 3, 3) the frame change of ``frames="region"`` at every finest-level vertex
        (:func:`support_rotations`), or None for point frames.
    """

    prediction: list
    update: list
    coefficient_maps: np.ndarray
    identity_from: int
    source_neutral: np.ndarray
    target_neutral: np.ndarray
    scale: float = 1.0
    source_frames0: np.ndarray | None = None
    target_frames0: np.ndarray | None = None
    fallback0: np.ndarray | None = None
    transform: WaveletTransform | None = field(default=None, repr=False, compare=False)
    fine_rotations: np.ndarray | None = field(default=None, repr=False, compare=False)


def base_area(vertices0: np.ndarray, faces0: np.ndarray) -> float:
    """Total area of a triangle mesh ((V, 3) float positions, (F, 3) int faces)."""
    return float(face_areas(vertices0, faces0).sum())


def build_plan(hierarchy: Hierarchy, source_neutral, target_neutral, *, scale="length", frames="region",
               details="global", lifting="lounsbery", disk=1, max_twist: float = DEFAULT_MAX_TWIST,
               transform: WaveletTransform | None = None) -> RetargetPlan:
    """The retargeting map of one (source, target) pair as a :class:`RetargetPlan` (float64).

    hierarchy : Hierarchy shared by source and target; source_neutral, target_neutral : (Vn, 3) float.
    scale, frames, details, lifting, disk, max_twist : as for :class:`Retargeter`.
    transform : a :class:`~warpwave.WaveletTransform` of ``hierarchy`` to reuse (its ``lifting`` and
        ``disk`` then win), or None to build one.

    Steps: analyse both neutrals and rebuild each level from their own coefficients; the scale from the
    two base meshes' areas; paired frames on the base meshes (and, for local details, on every level's
    new vertices); the maps ``M_i = s R_T,i R_S,i^T``. Raises ValueError naming the bad argument before
    any long work.
    """
    if not isinstance(hierarchy, Hierarchy):
        raise ValueError(f"h must be a warpwave.Hierarchy, got {type(hierarchy).__name__}")
    if frames not in FRAME_MODES:
        raise ValueError(f"frames must be one of {', '.join(map(repr, FRAME_MODES))}, got {frames!r}")
    if details not in ("global", "local"):
        raise ValueError(f"details must be 'global' or 'local', got {details!r}")
    h = hierarchy
    vn = h.num_vertices()
    s0 = validate_vertices(source_neutral, vn, "source_neutral", batch=False)
    t0 = validate_vertices(target_neutral, vn, "target_neutral", batch=False)
    twist = float(max_twist)
    if not (0 <= twist <= 180):
        raise ValueError(f"max_twist must be an angle in degrees within [0, 180], got {max_twist!r}")
    if transform is None:
        transform = WaveletTransform(h, lifting=lifting, disk=disk)

    src_levels = neutral_levels(transform, s0)
    tgt_levels = neutral_levels(transform, t0)
    faces0 = h.faces(0)
    s = _scale_factor(scale, base_area(src_levels[0], faces0), base_area(tgt_levels[0], faces0))

    maps = np.broadcast_to(np.eye(3), (vn, 3, 3)).copy()
    v0 = h.num_vertices(0)
    # Point frames ("principal", "edge"; the region mode reports edge frames at the base vertices).
    point_mode = "edge" if frames == "region" else frames
    src0, tgt0 = level_frames(h, src_levels[0], tgt_levels[0], 0, point_mode, max_twist=twist)
    fine_rotations = None
    if frames == "region":
        # The frame change of each base vertex is the rotation of the region its displacement moves
        # (its scaling function's support), not of two point frames; the target frame is reported as
        # that rotation of the source frame, so maps stay s R_T R_S^T.
        rotation, fine_rotations = support_rotations(transform, s0, t0, field=True)
        tgt0 = tgt0._replace(frames=np.einsum("vab,vbc->vac", rotation, src0.frames))
    maps[:v0] = s * np.einsum("vab,vcb->vac", tgt0.frames, src0.frames)
    identity_from = v0
    if details == "local":
        if fine_rotations is not None:
            # Details turn with the rotation field of the regions they sit in.
            maps[v0:] = s * fine_rotations[v0:]
        else:
            for j in range(h.levels):
                lo, hi = h.num_vertices(j), h.num_vertices(j + 1)
                fs, ft = level_frames(h, src_levels[j + 1], tgt_levels[j + 1], j + 1, point_mode, lo,
                                      max_twist=twist)
                maps[lo:hi] = s * np.einsum("vab,vcb->vac", ft.frames, fs.frames)
        identity_from = vn
    return RetargetPlan(
        prediction=[transform.prediction(j) for j in range(h.levels)],
        update=[transform.update(j) for j in range(h.levels)],
        coefficient_maps=maps, identity_from=identity_from, source_neutral=s0, target_neutral=t0,
        scale=s, source_frames0=src0.frames, target_frames0=tgt0.frames, fallback0=src0.fallback.copy(),
        transform=transform, fine_rotations=fine_rotations)


def support_rotations(transform: WaveletTransform, source: np.ndarray, target: np.ndarray, *,
                      block: int = 64, field: bool = False):
    """(V0, 3, 3) float64 rotations ``R_i`` that best carry each base vertex's region of the source
    onto the target's (``frames="region"``).

    transform : the :class:`~warpwave.WaveletTransform` of the shared hierarchy.
    source, target : (Vn, 3) float64 finest-level neutrals.

    The region of base vertex ``i`` is the support of its scaling function ``phi_i`` (a unit coarse
    coefficient synthesized to the finest level: what its base displacement moves), weighted by
    ``|phi_i|``; ``R_i`` is the weighted least-squares rotation (Kabsch: the polar factor of the
    weighted cross-covariance, a reflection excluded) between the centred source and target points of
    that region. Why: the paper's frame change ``R_T R_S^T`` at a base vertex (eq. 4-5) is meant to
    turn the displacement with the surface; measured from two point frames (curvature axes or an edge
    tangent) it follows local features that differ between faces (on ICT identities up to 9.7-18
    degrees at 1x/2x), and turns the whole region's motion with them, which the region's own fit does
    not (2.4-10.5 degrees; docs/design.md §4). Equal faces give the identity exactly (to rounding).
    ``block`` scaling functions are synthesized at a time (memory ``Vn * block`` floats).

    field : also return the (Vn, 3, 3) rotation field at every finest-level vertex: the nearest
        rotation (polar factor) to ``sum_i |phi_i(v)| R_i / sum_i |phi_i(v)|``, the base rotations
        blended by the same weights. Local details and the residual turn with it: a per-vertex frame
        of a fitted fine mesh turns by up to 175 degrees where that mesh is crumpled (the Lee Perry-Smith
        scan's closed mouth: 290 of its contact-band vertices over 45 degrees), the field does not."""
    h = transform.hierarchy
    v0, vn = h.num_vertices(0), h.num_vertices()
    x = np.asarray(source, dtype=np.float64)
    y = np.asarray(target, dtype=np.float64)
    outer = (x[:, :, None] * y[:, None, :]).reshape(vn, 9)           # x_v y_v^T per vertex
    out = np.empty((v0, 3, 3))
    blend = np.zeros((vn, 9)) if field else None
    for a in range(0, v0, block):
        b = min(v0, a + block)
        w = np.zeros((vn, b - a))
        w[np.arange(a, b), np.arange(b - a)] = 1.0
        transform.synthesize_columns(w, out=w)
        np.abs(w, out=w)
        total = w.sum(axis=0)
        cx, cy = (w.T @ x) / total[:, None], (w.T @ y) / total[:, None]
        cov = (w.T @ outer).reshape(-1, 3, 3) - total[:, None, None] * cx[:, :, None] * cy[:, None, :]
        u, _, vt = np.linalg.svd(cov)
        d = np.sign(np.linalg.det(np.einsum("kba,kcb->kac", vt, u)))  # det(V U^T)
        d[d == 0] = 1.0
        vt[:, 2, :] *= d[:, None]
        out[a:b] = np.einsum("kba,kcb->kac", vt, u)                   # V diag(1, 1, d) U^T
        if field:
            blend += w @ out[a:b].reshape(-1, 9)
    if not field:
        return out
    return out, _nearest_rotations(blend.reshape(vn, 3, 3))


def _nearest_rotations(m: np.ndarray) -> np.ndarray:
    """(n, 3, 3) the nearest rotation to each matrix (its polar factor, a reflection excluded)."""
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    d[d == 0] = 1.0
    u[:, :, 2] *= d[:, None]
    return u @ vt


def _scale_factor(scale, area_s: float, area_t: float) -> float:
    """The factor ``s`` from the ``scale`` argument and the two base areas (see :class:`Retargeter`)."""
    if not (area_s > 0 and area_t > 0):
        raise ValueError(f"base mesh area must be positive (source {area_s}, target {area_t})")
    if isinstance(scale, str):
        if scale == "length":
            return float(np.sqrt(area_t / area_s))
        if scale == "area":
            return float(area_t / area_s)
        raise ValueError(f"scale must be 'length', 'area' or a positive number, got {scale!r}")
    s = float(scale)
    if not (np.isfinite(s) and s > 0):
        raise ValueError(f"scale must be a positive finite number, got {scale!r}")
    return s


def neutral_levels(transform: WaveletTransform, x: np.ndarray) -> list[np.ndarray]:
    """Positions of every level j = 0..n, each (V_j, 3) float64, rebuilt from the (Vn, 3) neutral's own
    coefficients.

    One synthesis step per level, ``old = V^j - alpha d``, ``new = N old + d`` (``P V^j + Q d``
    without assembling the filters)."""
    coarse, details = transform.analyze(x)
    levels = [coarse]
    for j in range(transform.hierarchy.levels):
        old = levels[-1] - transform.update(j) @ details[j]
        levels.append(np.vstack([old, transform.prediction(j) @ old + details[j]]))
    return levels


def level_frames(h: Hierarchy, source, target, j: int, mode: str, first: int = 0, *,
                 max_twist: float = DEFAULT_MAX_TWIST) -> tuple[LocalFrames, LocalFrames]:
    """Paired consistent frames of level j ((V_j, 3) source and target positions) at vertices
    ``first..V_j-1``; the canonical reference of each vertex is its first one-ring neighbour
    (connectivity only, so the same on both faces). In principal mode the ``max_twist`` test of
    :func:`~warpwave.frames.paired_frames` applies (:data:`~warpwave.frames.DEFAULT_MAX_TWIST` says
    why 10 degrees)."""
    topo = h.topology(j)
    ids = np.arange(first, topo.num_vertices)
    reference = topo.ring[topo.ring_ptr[ids]].astype(np.int64)
    return paired_frames(source, target, topo.faces, reference, mode=mode, vertex_ids=ids,
                         max_twist=None if mode == "edge" else max_twist)


_FLOAT32_MAX = float(np.finfo(np.float32).max)


def _check_host_frames(x, name: str = "source_frames"):
    """Host (NumPy, list) frames bound for the float32 Warp path: ValueError naming frame and vertex
    for NaN/inf or a value beyond float32's range (it would round to inf), which the kernels would
    otherwise spread silently over the frame. Device arrays (warp, torch, DLPack) pass unchecked;
    shape and dtype errors are left to the bridge. Checked in blocks of about 1M values
    (:func:`warpwave.checks.first_bad_row`)."""
    if not isinstance(x, (np.ndarray, list, tuple)):
        return x
    a = np.asarray(x)
    if a.dtype.kind != "f" or a.ndim not in (2, 3) or a.shape[-1] != 3:
        return a
    index = first_bad_row(a, _outside_float32)
    if index is not None:
        value = first_bad_value(a, index, _outside_float32)
        what = "a non-finite value" if not np.isfinite(value) else "a value beyond the float32 range"
        raise ValueError(f"{name} holds {what} ({value}) at {location(index)} (backend='warp' computes in float32)")
    return a


def _outside_float32(values: np.ndarray) -> np.ndarray:
    """True for NaN, inf and values that would round to inf in float32."""
    return ~(np.abs(values) <= _FLOAT32_MAX)


class Retargeter:
    """Retarget animation frames from a source face onto a target face (paper §3.3, docs/design.md §5).

    Parameters
    ----------
    h : Hierarchy shared by source and target (same semi-regular connectivity).
    source_neutral, target_neutral : (Vn, 3) float finest-level neutral positions.
    scale : "length" (default) ``s = sqrt(area_T / area_S)`` of the two base meshes — displacements are
        lengths, so they scale with the square root of the paper's area ratio; "area" the literal
        ratio ``area_T / area_S``; or a positive float used as given.
    frames : how the frame change ``R_T R_S^T`` of eq. 4-5 is measured. "region" (default): at each
        base vertex, the rotation that best carries the support of its scaling function from source to
        target (:func:`support_rotations`), local details turned by the blend of those rotations at
        each vertex; "principal" (the paper:
        normal and Taubin principal directions, made consistent, edge-tangent fallback near umbilics);
        "edge" (normal and the tangent toward the canonical neighbour).
    details : "global" (the paper: detail displacements copied unchanged, in world axes) or "local"
        (re-expressed from source to target frames and scaled; a rotated, rescaled target then gets a
        rotated, rescaled expression).
    lifting, disk : passed to :class:`~warpwave.WaveletTransform`.
    backend : "scipy" (float64 reference) or "warp" (float32 kernels on ``device``).
    device : for backend="warp": "cpu", "cuda", "cuda:N" or None (the GPU when present, else cpu).
    chunk_frames : None or an integer >= 1, frames per chunk in :meth:`retarget` for backend="scipy"
        (default: about 64 MB of float64 per array); the Warp backend chunks by its own staging-buffer
        bound (:class:`warpwave.warp_backend.WarpRetargetPipeline`, ``max_chunk_bytes``).
    max_twist : degrees; in principal mode, where the principal axes chosen on source and target turn
        by more than this relative to the shared edge tangent, both use the edge frame (default 10).

    With backend="warp" one Retargeter must not be called from several threads at once: the Warp
    bridge reuses its staging and preview buffers (build one Retargeter per thread). On the cpu
    device the bridge already runs a NumPy batch on one thread per core.

    Attributes
    ----------
    scale : float, the factor s.
    source_frames0, target_frames0 : (V0, 3, 3) base frames, columns (N, J, K).
    fallback0 : (V0,) bool, base vertices that use the edge frame (on both faces: where either neutral
        needs the fallback, both take it, see :func:`warpwave.frames.paired_frames`).
    plan : :class:`RetargetPlan`.
    """

    def __init__(self, h: Hierarchy, source_neutral, target_neutral, *, scale="length", frames="region",
                 details="global", lifting="lounsbery", disk=1, backend="scipy", device=None,
                 chunk_frames: int | None = None, max_twist: float = DEFAULT_MAX_TWIST):
        if backend not in ("scipy", "warp"):
            raise ValueError(f"backend must be 'scipy' or 'warp', got {backend!r}")
        # A step < 1 would leave retarget()'s output uninitialised (range(0, F, -1) is empty).
        chunk_frames = check_int("chunk_frames", chunk_frames, 1, none_ok=True)
        self.plan = build_plan(h, source_neutral, target_neutral, scale=scale, frames=frames,
                               details=details, lifting=lifting, disk=disk, max_twist=max_twist)
        self.hierarchy = h
        self.frames_mode = frames
        self.details_mode = details
        self.backend = backend
        self.max_twist = float(max_twist)
        self.transform = self.plan.transform
        self.scale = self.plan.scale
        self.source_frames0, self.target_frames0 = self.plan.source_frames0, self.plan.target_frames0
        self.fallback0 = self.plan.fallback0
        self.chunk_frames = int(chunk_frames) if chunk_frames is not None else \
            max(1, DEFAULT_CHUNK_BYTES // (24 * h.num_vertices()))
        self._warp = None
        if backend == "warp":
            from .warp_backend import WarpRetargetPipeline
            self._warp = WarpRetargetPipeline.from_plan(self.plan, device=device)

    # -- application ----------------------------------------------------------------------------
    def retarget(self, source_frames):
        """Retarget source frames, (Vn, 3) or (F, Vn, 3) float -> the same shape, float64 (scipy).

        For backend="warp" the array kind follows the input (NumPy in, NumPy out; warp or torch arrays
        stay on their device). Frames are processed ``chunk_frames`` at a time, so the working memory
        beyond input and output is bounded (see :data:`DEFAULT_CHUNK_BYTES`).
        """
        if self._warp is not None:
            return self._warp.retarget(_check_host_frames(source_frames))
        vn = self.hierarchy.num_vertices()
        x = check_vertex_shape(source_frames, vn, "source_frames")
        if x.ndim == 2:
            return self._retarget_chunk(validate_vertices(x, vn, "source_frames")[None])[0]
        out = np.empty(x.shape, dtype=np.float64)
        # Converted and checked a chunk at a time: a float32 batch never exists as a whole float64 copy.
        for a in range(0, x.shape[0], self.chunk_frames):
            chunk = validate_vertices(x[a:a + self.chunk_frames], vn, "source_frames", first_frame=a)
            self._retarget_chunk(chunk, out=out[a:a + self.chunk_frames])
        return out

    def retarget_chunks(self, chunks: Iterable) -> Iterator:
        """Retarget a stream of (k, Vn, 3) chunks (e.g. from :func:`warpwave.io.open_animation`),
        yielding one retargeted chunk per input chunk; memory stays bounded for any frame count."""
        for chunk in chunks:
            yield self.retarget(chunk)

    def preview(self, frame):
        """One (Vn, 3) frame with minimal latency (Warp: reused buffers, a CUDA graph on GPUs)."""
        if self._warp is not None:
            return self._warp.preview(_check_host_frames(frame, "frame"))
        return self.retarget(frame)

    def linear_operator(self):
        """The whole retargeting map as one sparse affine operator.

        Returns ``(L, offset)`` with ``L`` a SciPy CSR matrix (3 Vn, 3 Vn) and ``offset`` (3 Vn,) float64
        such that ``retarget(x).reshape(-1) == L @ x.reshape(-1) + offset`` for one (Vn, 3) frame
        (flattened row-major: entry ``3 v + c`` is coordinate ``c`` of vertex ``v``). Built by composing
        the level filters; it is much denser than the filters themselves (each output vertex depends
        on every input vertex in the support of the coarse basis functions), which is why the lifted
        per-level path is the fast one.
        """
        import scipy.sparse as sp

        h = self.hierarchy
        vn = h.num_vertices()
        analysis = sp.identity(vn, format="csr")
        synthesis = sp.identity(vn, format="csr")
        for j in range(h.levels):
            a, b, p, q = self.transform.filters(j)
            rest = vn - h.num_vertices(j + 1)
            step_a = sp.block_diag([sp.vstack([a, b]), sp.identity(rest)], format="csr")
            step_s = sp.block_diag([sp.hstack([p, q]), sp.identity(rest)], format="csr")
            analysis = analysis @ step_a          # finest level acts first: W = E_0 ... E_{n-1}
            synthesis = step_s @ synthesis        # coarsest acts first:     S = S_{n-1} ... S_0
        maps = sp.block_diag(list(self.plan.coefficient_maps), format="csr")
        eye3 = sp.identity(3, format="csr")
        op = (sp.kron(synthesis, eye3) @ maps @ sp.kron(analysis, eye3)).tocsr()
        offset = self.plan.target_neutral.reshape(-1) - op @ self.plan.source_neutral.reshape(-1)
        return op, offset

    def _retarget_chunk(self, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """(k, Vn, 3) float64 frames -> (k, Vn, 3) float64 (into ``out`` if given). The lifting runs in
        the transform's column layout (Vn, 3k): one transpose in, one out, and the maps act on its
        (Vn, k, 3) view."""
        plan = self.plan
        k_frames, vn = x.shape[0], x.shape[1]
        cols = np.empty((vn, k_frames, 3))
        np.subtract(x.transpose(1, 0, 2), plan.source_neutral[:, None, :], out=cols)
        flat = cols.reshape(vn, -1)                                    # a view: all steps in place
        self.transform.analyze_columns(flat, out=flat)
        k = plan.identity_from
        cols[:k] = np.einsum("vab,vfb->vfa", plan.coefficient_maps[:k], cols[:k])
        self.transform.synthesize_columns(flat, out=flat)
        cols += plan.target_neutral[:, None, :]
        if out is None:
            return np.ascontiguousarray(cols.transpose(1, 0, 2))
        out[...] = cols.transpose(1, 0, 2)
        return out
