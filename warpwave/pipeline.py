"""The public pipeline: animation of a source face, in its own topology, onto a target face, in its own.

::

    source frames X (F, V_s, 3)                                      target frames Y (F, V_t, 3)
          |  D = X - X0                                                        ^
          |--- S_s ---> d (F, V_n, 3) --- wavelet retarget (Retargeter) ---> e |--- Y0 + T_t e
          |                                                                    |
          '--- r = D - T_s d  (the residual level) --- C, M_v ------------------'   + M_v (C r)

``S_s`` / ``T_s`` are the source remesh's maps (original -> fine semi-regular -> original), ``T_t`` the
target's (the same maps for a target of the source's topology; for another topology the
correspondence of :meth:`warpwave.Remesh.transfer`), ``C`` (V_t, V_s) the point of the source's own
surface that corresponds to each target vertex (the identity for the same topology) and ``M_v`` a 3x3
map per target vertex (identity for global details).

The residual level (docs/design.md §10). ``to_original(sample(.))`` is not the identity: a semi-regular mesh
of a few thousand vertices cannot represent all the motion the original mesh carries (on the ICT face at
3 levels a blink loses 5.9% of its displacement on average and 13% at the worst lid vertex). The paper
(§3.3) carries every wavelet level from source to target as its coefficients, ``m_hat = m``; the
residual ``r = D - T_s S_s D`` is treated as one more level above the finest wavelet level and carried
the same way: copied for ``details="global"`` (the paper's rule), through per-vertex frames of the two
neutral surfaces times the scale ``s`` for ``details="local"`` (as the local details are), and
through ``C`` for a target of another topology. The whole map stays linear in ``D``, a zero
displacement still returns ``Y0`` exactly, and a face retargeted onto itself (or onto any target of its
topology with ``s = 1`` and identical base frames) gets ``D`` back exactly: ``T_s d + r = D``.

Contacts (docs/design.md §10). Near the lid and lip contours (a band along each inner hole's boundary,
weight ``w`` 1 up to :data:`CONTACT_PLATEAU` of the band and 0 at :data:`CONTACT_BAND` hole widths)
the source displacement itself is carried: ``Y = Y0 + (1 - w) (T_t e + M C r) + w K C D``, with ``K``
for a lid the lids' gap on the target over the source's (a blink closes the target's own opening; the
smallest of its ratio at the hole's sides, at the lid margins and at the lid landmarks) and
for the lips the scale ``s``, turned by the local frame change for local details. The wavelet retarget
turns and scales base displacements by the change of frames between the faces, which is right for the
face as a whole but leaves lids open after a blink and can push lips through each other in a press;
in the band the two sides of a gap move as the source's do, so they meet where the source's meet.
The same holds wherever the surface comes close to a part of itself that is far along it (two sheets
facing each other across a gap or a thin wall, such as the nasal septum's walls,
:func:`sheet_weights`): two base regions' rotations can push such sheets through each other, so a band
around them carries ``s`` times the source displacement too. Still linear in ``D``.
``residual=False, contacts=False`` gives the paper's map alone (what ``to_original(retarget(sample(X)))``
computed).
"""
from __future__ import annotations

from typing import Iterable, Iterator, NamedTuple

import numpy as np
import scipy.sparse as sp

from .checks import check_int
from .frames import paired_frames
from .mesh import MeshTopology, check_vertex_shape, validate_faces, validate_vertices
from .retarget import DEFAULT_CHUNK_BYTES, Retargeter, _check_host_frames

__all__ = ["FaceRetargeter", "contact_weights", "sheet_weights", "lid_landmark_gap_ratio", "ContactHole",
           "CONTACT_BAND", "CONTACT_PLATEAU", "CONTACT_SHEET", "CONTACT_DETOUR", "CONTACT_LID_MARGIN_RING"]

# Options passed through to the fine-level Retargeter (its keyword arguments, less the backend's).
_RETARGETER_OPTIONS = ("scale", "frames", "details", "lifting", "disk", "max_twist")


class FaceRetargeter:
    """Retarget frames of a source face's own topology onto a target face's own topology.

    Build it with :meth:`warpwave.Remesh.retargeter` (or :meth:`build`). Linear in the displacement
    ``frames - source neutral``; see the module docstring for the data flow and the residual level.

    Attributes
    ----------
    source, target : :class:`~warpwave.Remesh` of the two faces (one shared ``hierarchy``; for a target
        of the source's topology ``target`` shares the source's ``S`` and ``T``).
    retargeter : the fine-level :class:`~warpwave.Retargeter` (its ``plan``, ``scale``, frames).
    residual : bool, whether the residual level is carried.
    contact_weights : (V_t,) float64 contact-band weights ``w`` in [0, 1], or None (no band).
    contact_maps : (V_t, 3, 3) float64 maps ``K`` of the band (hole size ratio times the local frame
        change), or None.
    residual_maps : (V_t, 3, 3) float64 per-target-vertex maps of the residual (local details), or None
        (global details: the residual is copied).
    source_map : (V_t, V_s) CSR float64, ``C``.
    num_source_vertices, num_target_vertices : V_s, V_t.
    source_faces, target_faces : (F, 3) int32 or None (source faces unknown to the remesh).
    scale : float, the retarget's factor ``s``.
    options : dict, the options it was built with.
    backend, device : as given (device resolved for backend="warp").
    """

    def __init__(self, source, target, *, residual: bool = True, contacts: bool | None = None, backend: str = "scipy",
                 device=None, chunk_frames: int | None = None, **options):
        unknown = sorted(set(options) - set(_RETARGETER_OPTIONS))
        if unknown:
            raise TypeError(f"unknown option(s) {', '.join(unknown)}; accepted: "
                            f"{', '.join(_RETARGETER_OPTIONS + ('residual', 'contacts', 'backend', 'device', 'chunk_frames'))}")
        if contacts is None:
            # On by default, also for another topology: on the re-triangulated 2x identity000 it brings
            # the blink's mean error from 1.98x to 1.23x of the same-topology result's; it costs the
            # Lee Perry-Smith scan's closed mouth some stretch (jaw open: 185 of 17,672 faces flipped
            # with it, 46 without; docs/design.md §10).
            contacts = True
        for name, flag in (("residual", residual), ("contacts", contacts)):
            if not isinstance(flag, (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False, got {flag!r}")
        if backend not in ("scipy", "warp"):
            raise ValueError(f"backend must be 'scipy' or 'warp', got {backend!r}")
        if target.hierarchy is not source.hierarchy:
            raise ValueError("source and target remeshes must share one hierarchy (use Remesh.transfer)")
        self.source, self.target = source, target
        self.residual = bool(residual)
        self.backend = backend
        self.options = dict(options, residual=self.residual, contacts=bool(contacts), backend=backend,
                            device=device, chunk_frames=chunk_frames)
        self.num_source_vertices = source.num_original
        self.num_target_vertices = target.num_original
        self.source_faces = getattr(source, "faces", None)
        self.target_faces = getattr(target, "faces", None)
        self._x0 = np.asarray(source.neutral, dtype=np.float64)
        self._y0 = np.asarray(target.neutral, dtype=np.float64)
        self._fine_x0 = source.S @ self._x0
        self._fine_y0 = np.asarray(target.vertices, dtype=np.float64) if target.S is not source.S \
            else source.S @ self._y0
        # The fine retarget runs at displacement scale: frames are passed as d = S_s D, so its own
        # neutrals only define the frames and the scale (the plan), never an offset to cancel.
        self.retargeter = Retargeter(source.hierarchy, self._fine_x0, self._fine_y0, backend="scipy",
                                     chunk_frames=chunk_frames, **options)
        self.scale = self.retargeter.scale
        self.source_map = getattr(target, "source_map", None)
        if self.source_map is None:
            if self.num_target_vertices != self.num_source_vertices:
                raise ValueError("a target of another topology needs its correspondence (Remesh.transfer)")
            self.source_map = sp.identity(self.num_source_vertices, format="csr")
        self.source_map = sp.csr_matrix(self.source_map, dtype=np.float64)
        self.residual_maps = None
        if self.retargeter.details_mode == "local":
            self.residual_maps = _residual_maps(source.hierarchy, self._fine_x0, self._fine_y0, target.T,
                                                self.scale, self.retargeter.plan.fine_rotations)
        self.contact_weights = self.contact_maps = None
        if contacts and self.source_faces is not None:
            self._contact_band()
        vn = source.num_fine
        check_int("chunk_frames", chunk_frames, 1, none_ok=True)
        self.chunk_frames = int(chunk_frames) if chunk_frames is not None else \
            max(1, DEFAULT_CHUNK_BYTES // (24 * max(vn, self.num_source_vertices, self.num_target_vertices)))
        self._warp = None
        if backend == "warp":
            from .pipeline_warp import WarpFacePipeline
            self._warp = WarpFacePipeline(self, device=device)
        self.device = None if self._warp is None else str(self._warp.device)

    @classmethod
    def build(cls, source, target_vertices, target_faces=None, landmarks=None, *, transfer_options=None,
              **options) -> "FaceRetargeter":
        """A pipeline from the source remesh to a target neutral.

        target_vertices : (V_t, 3) float, the target's neutral.
        target_faces : (F_t, 3) int or None. None, or faces equal to the source's, means the source's
            topology (then V_t == V_s and the target uses the source's maps); other faces mean another
            topology, corresponded by ``source.transfer(target_vertices, target_faces, landmarks,
            **transfer_options)``.
        landmarks : for another topology, see :func:`warpwave.correspondence.transfer`; ignored for the
            source's topology (the vertices correspond by index).
        options : ``residual`` (default True), ``contacts`` (default True), ``backend`` ("scipy" | "warp"),
            ``device``,
            ``chunk_frames`` and the :class:`~warpwave.Retargeter` options (scale, frames, details,
            lifting, disk, max_twist).
        """
        same = target_faces is None
        if not same:
            tf = validate_faces(target_faces, name="target_faces")
            sf = getattr(source, "faces", None)
            same = sf is not None and tf.shape == sf.shape and np.array_equal(tf, sf) and \
                np.asarray(target_vertices).shape[0] == source.num_original
        if same:
            target = _same_topology_target(source, target_vertices)
        else:
            target = source.transfer(target_vertices, target_faces, landmarks, **(transfer_options or {}))
        return cls(source, target, **options)

    # -- application ----------------------------------------------------------------------------------
    def retarget(self, frames):
        """Source frames (V_s, 3) or (F, V_s, 3) -> target frames (V_t, 3) / (F, V_t, 3).

        backend="scipy": float64. backend="warp": float32 NumPy for host input (warp arrays stay on
        their device). Processed ``chunk_frames`` at a time (bounded working memory)."""
        if self._warp is not None:
            return self._warp.retarget(_check_host_frames(frames, "frames"))
        vs, vt = self.num_source_vertices, self.num_target_vertices
        x = check_vertex_shape(frames, vs, "frames")
        if x.ndim == 2:
            return self._chunk(validate_vertices(x, vs, "frames")[None])[0]
        out = np.empty((x.shape[0], vt, 3), dtype=np.float64)
        for a in range(0, x.shape[0], self.chunk_frames):
            chunk = validate_vertices(x[a:a + self.chunk_frames], vs, "frames", first_frame=a)
            out[a:a + len(chunk)] = self._chunk(chunk)
        return out

    def retarget_chunks(self, chunks: Iterable) -> Iterator:
        """Retarget a stream of (k, V_s, 3) chunks (e.g. ``open_animation(path).iter_chunks(64)``),
        yielding (k, V_t, 3) per chunk; memory stays bounded for any frame count."""
        for chunk in chunks:
            yield self.retarget(chunk)

    def preview(self, frame):
        """One (V_s, 3) frame -> (V_t, 3) with minimal latency (Warp: reused buffers)."""
        if self._warp is not None:
            return self._warp.preview(_check_host_frames(frame, "frame"))
        x = check_vertex_shape(frame, self.num_source_vertices, "frame", batch=False)
        return self.retarget(x)

    def _chunk(self, x: np.ndarray) -> np.ndarray:
        """(k, V_s, 3) float64 -> (k, V_t, 3) float64, the reference path of the module docstring."""
        src, tgt = self.source, self.target
        out = np.empty((x.shape[0], self.num_target_vertices, 3))
        d = np.empty((x.shape[0], src.num_fine, 3))
        disp = x - self._x0[None]
        for f in range(x.shape[0]):
            d[f] = src.S @ disp[f]
        # The fine retarget of absolute fine frames S_s X0 + d, less its target neutral: e.
        e = self.retargeter.retarget(d + self._fine_x0[None]) - self._fine_y0[None]
        w = self.contact_weights
        for f in range(x.shape[0]):
            y = tgt.T @ e[f]
            if self.residual:
                y += self._map(self.source_map @ (disp[f] - src.T @ d[f]))
            if w is not None:
                y = (1 - w)[:, None] * y + w[:, None] * np.einsum("vab,vb->va", self.contact_maps,
                                                                  self.source_map @ disp[f])
            out[f] = self._y0 + y
        return out

    def _contact_band(self) -> None:
        """Contact weights ``w`` (V_t,) and maps ``K`` (V_t, 3, 3) of the target (module docstring).

        Each hole's band is built on the source (:func:`contact_weights`) and carried by ``C``. Its
        factor ``c``:

        - a lid (an eye hole): the lids' opening on the target over the source's, so a blink closes the
          target's own opening, however wide it is against the face: the two sides meet where the
          source's meet. It is measured in up to three places and the smallest ratio is taken, since a
          factor too large carries the upper lid through the lower one, while ICT's own blink already
          brings its lids to touching (the generic neutral's 100 self-intersecting faces -> 181):
          (1) the hole's two sides (median distance between them,
          :func:`warpwave.contacts.contour_gap`, put on the two fine neutrals by the source's ``T``);
          (2) the lid margins :data:`CONTACT_LID_MARGIN_RING` ring out from the hole, where the lids
          meet (on the ICT neutral a blink closes the hole's sides to 69% of their gap, the ring one
          out to 16%); (3) for a target of another topology that came with lid landmarks
          (:data:`warpwave.data.LID_LANDMARK_PAIRS` among its landmark names), the landmarks' ratio
          (:func:`lid_landmark_gap_ratio`), since on a target whose eyes are covered (no hole) (1) and
          (2) land on the cover, inside the lids. Measured (docs/design.md §10): 2x identity003, hole
          sides 1.020, margins 1.001: with 1.020 the blink had 164 self-intersecting faces against the
          reference's 147, with 1.001 147; MediaPipe's face, 0.88 / 0.75 / 0.67: with 0.88 the upper
          lid passed the lower by up to 80% of the neutral gap at the outer corners and 20 of its 898
          faces flipped in a blink, with 0.67 8. Where a measure overstates the opening (the coarse
          re-triangulated 2x identity000's landmarks, 1.19 / 1.34, its margins 1.06 / 1.07, against
          the hole sides' 1.00 / 0.97) the smaller one stays;
        - the lips: the retarget's scale ``s``, as the wavelet part around them uses. The mouth hole of
          a cropped face is bounded by the lips' inner surface rolled into the mouth, so its gap does not
          measure how far the lips travel to meet (0.82 cm on the ICT neutral, whose lips touch).

        Then the sheets (:func:`sheet_weights`: where the surface comes within
        :data:`CONTACT_SHEET` base edges of a part of itself that is far along it, such as the two
        walls of the nasal septum) add their weight where the holes' leave any, with the factor ``s``.

        ``K = c R`` with ``R`` the local frame change of the residual maps (``M / s``) for local details,
        the identity for global ones."""
        from .contacts import contour_gap, face_holes

        w_t = np.zeros(self.num_target_vertices)
        cw_t = np.zeros(self.num_target_vertices)
        on_source = self.source.T @ self._fine_x0             # the source's own vertices, and
        on_target = self.source.T @ self._fine_y0             # their points on the target
        x0, faces = self._x0, self.source_faces
        cache = _source_cache(self.source, x0, faces)
        margins = _cached(cache, "lid_margins", lambda: face_holes(x0, faces, ring=CONTACT_LID_MARGIN_RING))
        for hole in _cached(cache, "holes", lambda: contact_weights(x0, faces, per_hole=True)):
            if hole.name == "mouth":
                c = float(self.scale)
            else:
                gap_s = contour_gap(on_source, hole.side_a, hole.side_b)
                gap_t = contour_gap(on_target, hole.side_a, hole.side_b)
                c = float(gap_t / gap_s) if gap_s > 0 else float(self.scale)
                if hole.name in margins:                        # the lid margins, one ring out
                    gap_s = contour_gap(on_source, *margins[hole.name])
                    if gap_s > 0:
                        c = min(c, float(contour_gap(on_target, *margins[hole.name]) / gap_s))
                at_landmarks = lid_landmark_gap_ratio(getattr(self.target, "landmarks", None), self._x0,
                                                      self._y0, hole.name)
                if at_landmarks is not None:
                    c = min(c, at_landmarks)
            w = self.source_map @ hole.weights
            w_t += w
            cw_t += c * w
        h = self.source.hierarchy
        reach = CONTACT_SHEET * float(np.median(_edge_graph(self._fine_x0[:h.num_vertices(0)], h.faces(0))[2]))
        sheets = self.source_map @ _source_sheet_weights(self.source, self._x0, self.source_faces, reach)
        extra = np.maximum(sheets - np.minimum(w_t, 1.0), 0.0)
        w_t += extra
        cw_t += float(self.scale) * extra
        if not np.any(w_t > 0):
            return
        scale = np.where(w_t > 0, cw_t / np.maximum(w_t, 1e-300), 0.0)
        self.contact_weights = np.minimum(w_t, 1.0)
        if self.residual_maps is None:
            self.contact_maps = scale[:, None, None] * np.eye(3)[None]
        else:
            self.contact_maps = (scale / self.scale)[:, None, None] * self.residual_maps

    def _map(self, r: np.ndarray) -> np.ndarray:
        """Per-target-vertex maps of the residual / contact terms (identity for global details)."""
        return r if self.residual_maps is None else np.einsum("vab,vb->va", self.residual_maps, r)

    def __repr__(self) -> str:
        return (f"FaceRetargeter(V_s={self.num_source_vertices}, V_t={self.num_target_vertices}, "
                f"fine={self.source.num_fine}, residual={self.residual}, backend={self.backend!r})")


def lid_landmark_gap_ratio(pairs, source_neutral: np.ndarray, target_neutral: np.ndarray, hole: str,
                           lid_pairs: dict | None = None) -> float | None:
    """The lids' opening on the target over the source's, measured at their landmarks, or None.

    pairs : the target's :class:`warpwave.correspondence.landmarks.LandmarkPairs` (``Remesh.landmarks``
    of a transferred target) or None; source_neutral (V_s, 3), target_neutral (V_t, 3) float64; hole :
    a hole name of :func:`warpwave.contacts.face_holes` ("eye_left", "eye_right"); lid_pairs : hole
    name -> ((upper, lower) landmark names, ...), default :data:`warpwave.data.LID_LANDMARK_PAIRS`.
    Returns the median distance between the paired upper and lower lid landmarks on the target over the
    same on the source, or None where fewer than 3 pairs are among the target's landmarks."""
    if pairs is None:
        return None
    if lid_pairs is None:
        from .data import LID_LANDMARK_PAIRS as lid_pairs
    found = [r for r in (pairs.rows(pair) for pair in lid_pairs.get(hole, ())) if r is not None]
    if len(found) < 3:
        return None
    up, lo = np.array(found).T
    on_source, on_target = pairs.source @ source_neutral, pairs.target @ target_neutral
    gap_s = np.median(np.linalg.norm(on_source[up] - on_source[lo], axis=1))
    gap_t = np.median(np.linalg.norm(on_target[up] - on_target[lo], axis=1))
    return float(gap_t / gap_s) if gap_s > 0 else None


def _same_topology_target(source, target_vertices):
    """A Remesh of a target of the source's topology: the source's maps, the target's neutral."""
    from .remesher import Remesh

    y0 = validate_vertices(target_vertices, source.num_original, name="target_vertices", batch=False)
    return Remesh(source.hierarchy, source.S @ y0, source.params, source.S, source.T, y0, source.base,
                  source.face_under, source.quality, faces=getattr(source, "faces", None))


def _residual_maps(h, fine_source, fine_target, T, scale: float, fine_rotations=None) -> np.ndarray:
    """(V_t, 3, 3) maps ``s R_t R_s^T`` of the residual for local details.

    ``fine_rotations`` (Vn, 3, 3), the region rotation field of ``frames="region"``
    (:func:`warpwave.retarget.support_rotations`), gives the frame change per fine vertex; without it
    ``R`` are edge-tangent frames (normal, tangent toward the first one-ring neighbour) of the two fine
    neutral meshes, which share connectivity, so the frames agree by construction. Each target vertex
    takes the map of the fine vertex that carries the largest weight in its row of ``T_t`` (the
    residual is a per-vertex detail, like the finest wavelet coefficients that local details map
    through per-vertex frames, docs/design.md §5)."""
    if fine_rotations is not None:
        maps = scale * fine_rotations
    else:
        topo = h.topology(h.levels)
        reference = topo.ring[topo.ring_ptr[:-1]].astype(np.int64)
        fs, ft = paired_frames(fine_source, fine_target, topo.faces, reference, mode="edge")
        maps = scale * np.einsum("vab,vcb->vac", ft.frames, fs.frames)
    T = sp.csr_matrix(T)
    rows = np.repeat(np.arange(T.shape[0]), np.diff(T.indptr))
    order = np.lexsort((-np.abs(T.data), rows))           # per row, the largest weight first
    first = np.full(T.shape[0], -1, dtype=np.int64)
    keep = np.ones(order.size, dtype=bool)
    keep[1:] = rows[order][1:] != rows[order][:-1]
    first[rows[order][keep]] = T.indices[order][keep]
    out = np.broadcast_to(scale * np.eye(3), (T.shape[0], 3, 3)).copy()
    has = first >= 0
    out[has] = maps[first[has]]
    return out


# A contour's band reaches this fraction of its hole's width (corner to corner) into the face, and the
# source motion is carried whole (w = 1) over its inner CONTACT_PLATEAU part: the lids' full travel and
# the lips themselves, whose two sides must move relative to each other exactly as the source's do.
# Measured on ICT identities 000-003 at 1x / 2x (bench/quality.py, 12 poses), against the 0.35 band
# with no plateau of the first version: self-intersecting faces over the reference's own count on the
# worst pose +0-257% -> +0-19% (identity002's cheek puff: 100 -> 28 faces, the reference's 28), mean
# error 0.014-0.094 -> 0.008-0.080, worst vertex 0.023-0.140 -> 0.023-0.131; a 0.35 band with the same
# plateau gave the same intersections and a worst vertex up to 0.140. On the Lee Perry-Smith scan (not
# ICT) the closed mouth's seam pays for it: flipped faces at jaw open 184 -> 242 of 17,672.
CONTACT_BAND = 0.6
CONTACT_PLATEAU = 0.5
# Sheets (sheet_weights): a vertex within CONTACT_SHEET base-mesh edges (the median edge of the
# source's base mesh, the scale of the wavelet part's rotation field: 2.2 cm on the ICT face, so 0.55
# cm) of a part of the surface more than CONTACT_DETOUR times that far along it; the band around such
# vertices reaches as far (w = 1 over its inner CONTACT_PLATEAU part). On the ICT neutral it adds
# weight at 1,136 vertices, 948 of them outside the hole bands: the nose's septum and nostrils (690),
# the upper-lid creases, the folds by the crop's sides. Why: the septum's two walls, 0.24 cm apart on
# the ICT neutral and 0.10 cm on 2x identity002, sit in the regions of different base vertices (the
# two nostrils), whose rotations (5 degrees each, mirrored) pushed them 0.005 cm each toward each
# other beyond the source's motion at jaw open + pucker: 50 self-intersecting faces against the
# reference's 42 (+19%) -> 42; pucker 342 -> 326 (the reference's 326). Measured on ICT identities
# 000-003 at 1x / 2x (bench/quality.py): mean error 0.0087-0.0804 -> 0.0083-0.0798 (lower on all 8
# targets), worst vertex and every other pose's intersections unchanged. A sheet gap of 0.3-1.0 cm and
# a detour of 2-4 gave the same intersections on identity002 x2 (42 and 326).
CONTACT_SHEET = 0.25
CONTACT_DETOUR = 2.0
# The lids' margin ring (FaceRetargeter._contact_band): the vertices this many edges out from an eye
# hole's boundary, where the lids meet in a blink (ICT: the boundary closes to 69% of its gap, ring 1 to
# 16%). Ring 2's ratios are 0.2-1.7% lower than ring 1's on ICT's identities (2x identity003: 0.984
# against 1.001); only ring 1 was run through bench/quality.py.
CONTACT_LID_MARGIN_RING = 1


class ContactHole(NamedTuple):
    """One inner hole's contact band on the source: ``name`` ("mouth", "eye_left", "eye_right", from
    :func:`warpwave.contacts.face_holes`), ``weights`` (V,) float64, ``corners`` (2,) int64 vertex
    indices, ``side_a`` / ``side_b`` the two sides' vertex indices (corner to corner)."""

    name: str
    weights: np.ndarray
    corners: np.ndarray
    side_a: np.ndarray
    side_b: np.ndarray


def _edge_graph(v: np.ndarray, faces: np.ndarray):
    """The mesh's edges ``a``, ``b`` (E,) int, their lengths (E,) float64 and the symmetric (V, V) CSR
    graph of edge lengths that the contact bands' edge-path distances run on."""
    edges = MeshTopology.from_faces(faces, v.shape[0]).edges
    a, b = edges[:, 0], edges[:, 1]
    length = np.linalg.norm(v[a] - v[b], axis=1)
    graph = sp.csr_matrix((np.r_[length, length], (np.r_[a, b], np.r_[b, a])), shape=(v.shape[0],) * 2)
    return a, b, length, graph


def contact_weights(vertices: np.ndarray, faces: np.ndarray, band: float = CONTACT_BAND,
                    plateau: float = CONTACT_PLATEAU, per_hole: bool = False):
    """(V,) float64 contact weights: 1 within ``plateau * band`` hole widths (edge-path distance, the
    hole's corner-to-corner width) of each inner hole's boundary (eyes, mouth: the lid and lip
    contours), falling smoothly (C1 smoothstep) to 0 at ``band`` widths; 0 on a face without inner
    holes. The outer rim is not a contact. ``per_hole``: a list of :class:`ContactHole` instead, one
    per hole.

    Why: where the source closes a gap (lids in a blink, lips in a press), the two sides of the gap
    move toward each other by exactly the gap; the wavelet retarget turns the base displacements by
    the change of frames between the faces and scales them by ``s``, which leaves the lids a little
    open or pushes the lips through each other (measured on ICT identities: ``bench/quality.py``).
    Near a contour the pipeline therefore carries the source displacement itself (copied, or through
    the local maps, as the details are), which brings the two sides together where the source's meet."""
    from scipy.sparse.csgraph import dijkstra

    from .contacts import face_holes

    if not (np.isfinite(band) and band > 0):
        raise ValueError(f"band must be a positive number of hole widths, got {band!r}")
    if not (np.isfinite(plateau) and 0 <= plateau < 1):
        raise ValueError(f"plateau must be a fraction of the band in [0, 1), got {plateau!r}")

    v = np.asarray(vertices, dtype=np.float64)
    graph = _edge_graph(v, faces)[3]
    w = np.zeros(v.shape[0])
    holes = []
    for name, (side_a, side_b) in face_holes(v, faces).items():
        loop = np.unique(np.r_[side_a, side_b])
        width = float(np.linalg.norm(v[side_a[0]] - v[side_a[-1]]))
        reach = band * width
        dist = dijkstra(graph, indices=loop, min_only=True, limit=reach)
        t = np.clip((1.0 - dist / reach) / (1.0 - plateau), 0.0, 1.0)
        holes.append(ContactHole(name, t * t * (3 - 2 * t), np.array([side_a[0], side_a[-1]]), side_a, side_b))
        w = np.maximum(w, holes[-1].weights)
    return holes if per_hole else w


def _source_cache(source, vertices: np.ndarray, faces: np.ndarray) -> dict:
    """What the contact band computes from the source face alone (its holes' bands, the lid margins,
    the sheets), kept on the source ``Remesh`` so that the retargeters of one source onto several
    targets compute it once (the sheet search: 27.7 s on a 148,402-vertex source, 2 cores). Emptied
    when the neutral or the faces change (a SHA-1 digest of both)."""
    import hashlib

    digest = hashlib.sha1(np.ascontiguousarray(vertices, dtype=np.float64).tobytes())
    digest.update(np.ascontiguousarray(faces, dtype=np.int64).tobytes())
    held = source.__dict__.get("_source_contacts")
    if held is None or held[0] != digest.hexdigest():
        held = source.__dict__["_source_contacts"] = (digest.hexdigest(), {})
    return held[1]


def _cached(cache: dict, key, compute):
    """``cache[key]``, computed by ``compute()`` the first time."""
    if key not in cache:
        cache[key] = compute()
    return cache[key]


def _source_sheet_weights(source, vertices: np.ndarray, faces: np.ndarray, reach: float) -> np.ndarray:
    """:func:`sheet_weights` of a source face, once per source and reach (:func:`_source_cache`), read-only."""
    def search():
        w = sheet_weights(vertices, faces, reach)
        w.setflags(write=False)
        return w

    return _cached(_source_cache(source, vertices, faces), ("sheets", float(reach)), search)


def sheet_weights(vertices: np.ndarray, faces: np.ndarray, reach: float, plateau: float = CONTACT_PLATEAU,
                  detour: float = CONTACT_DETOUR, block: int = 256) -> np.ndarray:
    """(V,) float64 weights of the surface's sheets: 1 within ``plateau * reach`` (edge-path distance) of
    a vertex that lies within ``reach`` (straight line) of another vertex more than ``detour * reach``
    from it along the surface (edge paths; or ``detour`` times the longer edge at either vertex, where
    that is longer: edge paths do not resolve shorter distances), falling smoothly (C1 smoothstep) to 0
    at ``reach``.

    Such pairs lie on two sheets of the surface that face each other across a gap or a thin wall: the
    two walls of the nasal septum, the sides of a nostril, lids and lips beside their holes. On a convex
    or flat patch two points within ``reach`` are at most ``pi/2 * reach`` apart along it (a half circle
    against its diameter), and edge paths overestimate distances on a fair mesh by about 15%:
    :data:`CONTACT_DETOUR` = 2 sits above both.
    The wavelet retarget turns each base region's motion by that region's rotation; two sheets a few
    millimetres apart that belong to different regions are turned differently and can be pushed
    through each other (the septum of an exaggerated nose under a pucker), so the pipeline carries the
    source motion there, as it does at the holes (:class:`FaceRetargeter`). ``block`` sources are
    searched at a time, each block on the vertices within the search's limit of it (memory ``block``
    times that many floats; the time grows with V times the vertices within ``detour * reach`` of one).
    """
    from scipy.sparse.csgraph import dijkstra
    from scipy.spatial import cKDTree

    if not (np.isfinite(reach) and reach > 0):
        raise ValueError(f"reach must be a positive length, got {reach!r}")
    if not (np.isfinite(plateau) and 0 <= plateau < 1):
        raise ValueError(f"plateau must be a fraction of the reach in [0, 1), got {plateau!r}")
    if not (np.isfinite(detour) and detour >= 1):
        raise ValueError(f"detour must be a ratio of at least 1, got {detour!r}")
    v = np.asarray(vertices, dtype=np.float64)
    a, b, length, graph = _edge_graph(v, faces)
    # Edge paths cannot resolve a distance shorter than the edges they run along: a pair counts as far
    # apart along the surface beyond detour times the reach or the longer incident edge of either.
    longest = np.zeros(v.shape[0])
    np.maximum.at(longest, a, length)
    np.maximum.at(longest, b, length)
    tree = cKDTree(v)
    pairs = tree.query_pairs(reach, output_type="ndarray")
    on_sheet = np.zeros(v.shape[0], dtype=bool)
    if pairs.size:
        need = detour * np.maximum(reach, np.maximum(longest[pairs[:, 0]], longest[pairs[:, 1]]))
        # Sources in a k-d tree's leaf order, so a block of them is one small region of the surface: a
        # path no longer than the limit stays within that straight-line distance of its source, so the
        # block's search runs exactly on the subgraph of the vertices in the block's bounding ball
        # grown by the limit, and its cost (block x that many) does not grow with the whole mesh.
        sources = np.unique(pairs[:, 0])
        sources = sources[cKDTree(v[sources]).indices]
        rank = np.empty(v.shape[0], dtype=np.int64)
        rank[sources] = np.arange(sources.size)
        by_rank = np.argsort(rank[pairs[:, 0]], kind="stable")
        pairs, need = pairs[by_rank], need[by_rank]
        pair_rank = rank[pairs[:, 0]]
        for k in range(0, sources.size, block):
            lo, hi = np.searchsorted(pair_rank, [k, k + block])
            src, limit = sources[k:k + block], float(need[lo:hi].max())
            centre = v[src].mean(axis=0)
            radius = float(np.linalg.norm(v[src] - centre, axis=1).max()) + limit
            near = np.sort(np.asarray(tree.query_ball_point(centre, radius), dtype=np.int64))
            dist = dijkstra(graph[near][:, near], indices=np.searchsorted(near, src), limit=limit)
            row = pair_rank[lo:hi] - k
            far = dist[row, np.searchsorted(near, pairs[lo:hi, 1])] > need[lo:hi]
            on_sheet[pairs[lo:hi][far].ravel()] = True
    if not on_sheet.any():
        return np.zeros(v.shape[0])
    dist = dijkstra(graph, indices=np.flatnonzero(on_sheet), min_only=True, limit=reach)
    t = np.clip((1.0 - dist / reach) / (1.0 - plateau), 0.0, 1.0)
    return t * t * (3 - 2 * t)
