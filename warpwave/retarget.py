"""Multiresolution facial motion retargeting (Min & Jung §3.3), reference path.

The paper's four steps, for source frames ``S_j``, source neutral ``S_0`` and target neutral ``T_0``
(all finest-level positions on one shared :class:`~warpwave.Hierarchy`):

1. decompose ``S_j`` and ``S_0`` into base mesh and wavelet coefficients and subtract:
   ``M^0 = S_j^0 - S_0^0`` (base displacements ``d_i``), ``m^i = s_j^i - s_0^i`` (detail displacements);
2. express each ``d_i`` in the source frame ``(N_i, J_i, K_i)`` at base vertex ``i`` (eq. 4) and rebuild
   it in the target frame, times ``s`` (eq. 5); details are copied (``details="global"``, the paper,
   ``m_hat = m``) or re-expressed from per-coefficient source frames into target frames, times ``s``
   (``details="local"``, DESIGN.md §5);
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

from dataclasses import dataclass
from typing import Iterable, Iterator

import numpy as np

from .frames import REASON_FORCED, LocalFrames, paired_frames, paired_frames_and_edge_frames
from .hierarchy import Hierarchy
from .mesh import check_vertex_shape, face_areas, validate_vertices
from .wavelets import WaveletTransform

__all__ = ["Retargeter", "RetargetPlan", "base_area"]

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
    """

    prediction: list
    update: list
    coefficient_maps: np.ndarray
    identity_from: int
    source_neutral: np.ndarray
    target_neutral: np.ndarray


def _twist(frames: np.ndarray, edge_frames: np.ndarray) -> np.ndarray:
    """Signed angle (radians) about the normal from the edge tangent J_e to the frame's J, (n,)."""
    n, j, je = edge_frames[:, :, 0], frames[:, :, 1], edge_frames[:, :, 1]
    return np.arctan2(np.einsum("ij,ij->i", np.cross(je, j), n), np.einsum("ij,ij->i", je, j))


def base_area(vertices0: np.ndarray, faces0: np.ndarray) -> float:
    """Total area of a triangle mesh ((V, 3) float positions, (F, 3) int faces)."""
    return float(face_areas(vertices0, faces0).sum())


def _edge_where(principal: LocalFrames, edge_frames: np.ndarray, mask: np.ndarray) -> LocalFrames:
    """``principal`` with the edge frame (n, 3, 3) also at ``mask`` vertices (reason REASON_FORCED there),
    as :func:`~warpwave.frames.paired_frames` with ``force_edge`` gives; both from one mesh and one call."""
    extra = mask & ~principal.fallback
    return LocalFrames(np.where(extra[:, None, None], edge_frames, principal.frames),
                       principal.fallback | mask,
                       np.where(extra, REASON_FORCED, principal.reason).astype(np.int8))


_FLOAT32_MAX = float(np.finfo(np.float32).max)


def _check_host_frames(x, name: str = "source_frames"):
    """Host (NumPy, list) frames bound for the float32 Warp path: ValueError naming frame and vertex
    for NaN/inf or a value beyond float32's range (it would round to inf), which the kernels would
    otherwise spread silently over the frame. Device arrays (warp, torch, DLPack) pass unchecked;
    shape and dtype errors are left to the bridge. Checked in blocks of about 1M values."""
    if not isinstance(x, (np.ndarray, list, tuple)):
        return x
    a = np.asarray(x)
    if a.dtype.kind != "f" or a.ndim not in (2, 3) or a.shape[-1] != 3:
        return a
    frames = a[None] if a.ndim == 2 else a
    step = max(1, (1 << 20) // max(1, frames[0].size))
    for s in range(0, len(frames), step):
        ok = np.abs(frames[s:s + step]) <= _FLOAT32_MAX          # False for NaN, inf and too large
        if not ok.all():
            f, v = (int(i) for i in np.argwhere(~ok.all(axis=-1))[0])
            value = frames[s + f, v][~ok[f, v]][0]
            where = f"vertex {v}" if a.ndim == 2 else f"frame {s + f}, vertex {v}"
            what = "a non-finite value" if not np.isfinite(value) else "a value beyond the float32 range"
            raise ValueError(f"{name} holds {what} ({value}) at {where} (backend='warp' computes in float32)")
    return a


class Retargeter:
    """Retarget animation frames from a source face onto a target face (paper §3.3, DESIGN.md §5).

    Parameters
    ----------
    h : Hierarchy shared by source and target (same semi-regular connectivity).
    source_neutral, target_neutral : (Vn, 3) float finest-level neutral positions.
    scale : "length" (default) ``s = sqrt(area_T / area_S)`` of the two base meshes — displacements are
        lengths, so they scale with the square root of the paper's area ratio; "area" the literal
        ratio ``area_T / area_S``; or a positive float used as given.
    frames : "principal" (normal and Taubin principal directions, made consistent, edge-tangent
        fallback near umbilics) or "edge" (normal and the tangent toward the canonical neighbour).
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

    def __init__(self, h: Hierarchy, source_neutral, target_neutral, *, scale="length", frames="principal",
                 details="global", lifting="lounsbery", disk=1, backend="scipy", device=None,
                 chunk_frames: int | None = None, max_twist: float = 10.0):
        if not isinstance(h, Hierarchy):
            raise ValueError(f"h must be a warpwave.Hierarchy, got {type(h).__name__}")
        if frames not in ("principal", "edge"):
            raise ValueError(f"frames must be 'principal' or 'edge', got {frames!r}")
        if details not in ("global", "local"):
            raise ValueError(f"details must be 'global' or 'local', got {details!r}")
        if backend not in ("scipy", "warp"):
            raise ValueError(f"backend must be 'scipy' or 'warp', got {backend!r}")
        vn = h.num_vertices()
        s0 = validate_vertices(source_neutral, vn, "source_neutral", batch=False)
        t0 = validate_vertices(target_neutral, vn, "target_neutral", batch=False)
        self.hierarchy = h
        self.frames_mode = frames
        self.details_mode = details
        self.backend = backend
        self.max_twist = float(max_twist)
        if not (0 <= self.max_twist <= 180):
            raise ValueError(f"max_twist must be an angle in degrees within [0, 180], got {max_twist!r}")
        self.transform = WaveletTransform(h, lifting=lifting, disk=disk)
        if chunk_frames is not None and (isinstance(chunk_frames, bool) or not isinstance(
                chunk_frames, (int, np.integer)) or chunk_frames < 1):
            # A step < 1 would leave retarget()'s output uninitialised (range(0, F, -1) is empty).
            raise ValueError(f"chunk_frames must be None or an integer >= 1, got {chunk_frames!r}")
        self.chunk_frames = int(chunk_frames) if chunk_frames is not None else \
            max(1, DEFAULT_CHUNK_BYTES // (24 * vn))

        src_levels = self._neutral_levels(s0)
        tgt_levels = self._neutral_levels(t0)
        faces0 = h.faces(0)
        area_s, area_t = base_area(src_levels[0], faces0), base_area(tgt_levels[0], faces0)
        if not (area_s > 0 and area_t > 0):
            raise ValueError(f"base mesh area must be positive (source {area_s}, target {area_t})")
        if isinstance(scale, str):
            if scale == "length":
                self.scale = float(np.sqrt(area_t / area_s))
            elif scale == "area":
                self.scale = float(area_t / area_s)
            else:
                raise ValueError(f"scale must be 'length', 'area' or a positive number, got {scale!r}")
        else:
            self.scale = float(scale)
            if not (np.isfinite(self.scale) and self.scale > 0):
                raise ValueError(f"scale must be a positive finite number, got {scale!r}")

        # Base frames on the two level-0 meshes.
        src0, tgt0 = self._frames(src_levels[0], tgt_levels[0], 0, frames)
        self.source_frames0, self.target_frames0 = src0.frames, tgt0.frames
        self.fallback0 = src0.fallback.copy()
        maps = np.broadcast_to(np.eye(3), (vn, 3, 3)).copy()
        v0 = h.num_vertices(0)
        maps[:v0] = self.scale * np.einsum("vab,vcb->vac", self.target_frames0, self.source_frames0)
        identity_from = v0
        if details == "local":
            for j in range(h.levels):
                lo, hi = h.num_vertices(j), h.num_vertices(j + 1)
                fs, ft = self._frames(src_levels[j + 1], tgt_levels[j + 1], j + 1, frames, lo)
                maps[lo:hi] = self.scale * np.einsum("vab,vcb->vac", ft.frames, fs.frames)
            identity_from = vn
        self.plan = RetargetPlan(
            prediction=[self.transform.prediction(j) for j in range(h.levels)],
            update=[self.transform.update(j) for j in range(h.levels)],
            coefficient_maps=maps, identity_from=identity_from, source_neutral=s0, target_neutral=t0)
        self._warp = None
        if backend == "warp":
            from .warp_backend import WarpRetargetPipeline
            self._warp = WarpRetargetPipeline.from_plan(self.plan, device=device)

    # -- precomputation -------------------------------------------------------------------------
    def _neutral_levels(self, x: np.ndarray) -> list[np.ndarray]:
        """Positions of every level j = 0..n rebuilt from the neutral's own coefficients.

        One synthesis step per level, ``old = V^j - alpha d``, ``new = N old + d`` (``P V^j + Q d``
        without assembling the filters)."""
        coarse, details = self.transform.analyze(x)
        levels = [coarse]
        for j in range(self.hierarchy.levels):
            old = levels[-1] - self.transform.update(j) @ details[j]
            levels.append(np.vstack([old, self.transform.prediction(j) @ old + details[j]]))
        return levels

    def _frames(self, source, target, j, mode, first=0):
        """Paired consistent frames of level j at vertices ``first..V_j-1``; the canonical reference of
        each vertex is its first one-ring neighbour (connectivity only, so the same on both faces).

        In principal mode a vertex also falls back to the edge frame on both faces where the principal
        axis picked on the source and on the target sit at angles to the edge tangent that differ by
        more than ``max_twist``: the axes then follow different features of the two faces. Measured on
        the ICT face (157 base vertices) against 2.5x identity modes 0 and 1: without this check a few
        mouth-corner vertices twisted by 35-75 degrees and rotated the smile there by as much (max error
        105% of the largest displacement against ICT's linear transfer); with 30 or 15 degrees 39% / 32%
        remained on mode 1; with 10 (the default) the max was 15% for smile, frown and jaw open."""
        topo = self.hierarchy.topology(j)
        ids = np.arange(first, topo.num_vertices)
        reference = topo.ring[topo.ring_ptr[ids]].astype(np.int64)
        kw = dict(vertex_ids=ids)
        if mode == "edge":
            return paired_frames(source, target, topo.faces, reference, mode="edge", **kw)
        ps, pt, es, et = paired_frames_and_edge_frames(source, target, topo.faces, reference, **kw)
        twist = _twist(ps.frames, es) - _twist(pt.frames, et)
        disagree = np.abs(np.angle(np.exp(1j * twist))) > np.radians(self.max_twist)
        if not disagree.any():
            return ps, pt
        # The edge frames are already at hand (same normals and reference tangents as the principal
        # ones), so the forced fallback needs no second principal-curvature pass.
        return _edge_where(ps, es, disagree), _edge_where(pt, et, disagree)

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
