"""The warpwave demo on the bundled ICT face crop: one source performance retargeted onto two faces.

What :func:`run_demo` does, stage by stage (each stage is timed in the report):

1. load     the ICT neutral, two identities and eight expression shapes (shared topology, 9409 vertices);
            build a source performance of ``num_frames`` frames (default 240) that blends four
            expressions with smooth, overlapping weight curves (:func:`expression_weights`);
2. remesh   the neutral once to a semi-regular mesh (every ICT shape shares the topology, so one
            remesh serves source and targets);
3. precompute one pipeline per target, ``rm.retargeter(target_neutral, ...)`` (frames, scale, wavelet
            filters, the residual level: :class:`~warpwave.pipeline.FaceRetargeter`);
4. retarget the source frames, original topology in and out (sampled onto the semi-regular mesh,
            retargeted there, mapped back, plus the residual level the semi-regular mesh cannot hold);
5. write    ``source.pc2`` and ``<target>.pc2`` point caches with ``<name>_neutral.obj`` meshes (and
            ``.usd`` when usd-core is installed);
6. sheet    ``sheet.png`` (rows: the frames where each expression peaks; columns: source | targets);
            then ``report.json`` / ``report.md``.

Targets: ``scan`` = the Lee Perry-Smith head scan (another topology, corresponded by its landmarks; no
linear reference exists for it, so it has no error table); ``exaggerated`` = neutral + 2.5 (identity000 - neutral); ``rotated`` = 0.85 R_y(25 deg)
identity001 + (4, -2, 1) cm, retargeted with local details (global details keep world axes and do not
turn with the face; the report gives both). Each target is retargeted with several options (see
:func:`make_targets`) and the report lists them all; the first is written. The written runs use the
library's default region frames (docs/design.md §4); the report also gives the paper's principal frames
and edge frames. Principal axes
can turn between two faces at a base vertex where the curvatures are close (seen once on a 266-face
base of the exaggerated face: 55 degrees at one vertex, doubling the mean error) — the Retargeter's
``max_twist`` check now sends such vertices to the edge frame on both faces, and the two modes come
out within about a point of each other.

Errors are measured against ICT's own linear transfer: the blend-shape deltas of the ICT model are
identity independent, so the reference target frame is ``T_0 + delta`` for the exaggerated face and
``T_0 + 0.85 R delta`` for the rotated one (delta = source frame - source neutral on the original
topology). They include the remesher's map back, the change of frames between faces and the scale
factor, i.e. everything the method does differently from adding the same delta.

Nothing here prints: progress goes to the ``progress`` callback, results to the returned report.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .checks import check_int

__all__ = ["EXPRESSIONS", "expression_weights", "source_animation", "rotation_y", "make_targets",
           "linear_transfer_error", "run_demo", "DEFAULT_FRAMES"]

DEFAULT_FRAMES = 240
FRAME_RATE = 24.0

# Expression name -> ICT shapes whose deltas are summed.
EXPRESSIONS = {
    "smile": ("mouthSmile_L", "mouthSmile_R"),
    "crying": ("mouthFrown_L", "mouthFrown_R", "browInnerUp_L", "browInnerUp_R"),
    "jaw open": ("jawOpen",),
    "blink": ("eyeBlink_L", "eyeBlink_R"),
}

# Weight curves on normalised time t in [0, 1]: (start, end, peak weight) of raised-cosine bumps.
# Neighbouring bumps overlap so that one expression melts into the next, as in a performance.
# The strongest bump of each expression peaks where the others are low, so the key frames of the
# contact sheet (one per expression, at its peak) show each expression clearly.
_BUMPS = {
    "smile": [(0.02, 0.34, 1.0)],
    "crying": [(0.30, 0.62, 1.0)],
    "jaw open": [(0.58, 0.90, 0.9), (0.10, 0.26, 0.25)],   # a small opening while smiling
    "blink": [(0.91, 0.99, 1.0), (0.07, 0.13, 0.9), (0.50, 0.56, 0.9)],
}

ProgressFn = Callable[[str, int, int], None]


def _bump(t: np.ndarray, start: float, end: float, width_floor: float) -> np.ndarray:
    """cos^2 bump (C1), 0 outside [start, end], 1 at the centre; widened to ``width_floor`` (same
    units as ``t``) if narrower."""
    centre, half = (start + end) / 2, max((end - start) / 2, width_floor / 2)
    x = np.clip((t - centre) / half, -1.0, 1.0)
    return np.cos(0.5 * np.pi * x) ** 2


def expression_weights(num_frames: int) -> dict[str, np.ndarray]:
    """Weight curve of each expression of :data:`EXPRESSIONS`: name -> (num_frames,) float64 in [0, 1].

    The highest bump of every expression lies on a frame (its centre is rounded to the frame grid),
    so each expression reaches its full peak weight at least once for any ``num_frames >= 2``.
    """
    if num_frames < 2:
        raise ValueError(f"the demo needs at least 2 frames, got {num_frames}")
    t = np.arange(num_frames, dtype=np.float64)
    floor = 3.0  # bumps at least 3 frames wide, so a short animation still shows each blink
    out = {}
    for name, bumps in _BUMPS.items():
        w = np.zeros(num_frames)
        for start, end, peak in bumps:
            a, b = start * (num_frames - 1), end * (num_frames - 1)
            c = np.round((a + b) / 2)              # centre on a frame: the peak is sampled exactly
            half = (b - a) / 2
            w = np.maximum(w, peak * _bump(t, c - half, c + half, floor))
        out[name] = w
    return out


def _delta(names, neutral: np.ndarray) -> np.ndarray:
    from .data import ict_face

    return sum(ict_face(n)[0] - neutral for n in names)


def source_animation(num_frames: int = DEFAULT_FRAMES):
    """The source performance on the original ICT topology.

    Returns ``(frames (F, 9409, 3) float64, neutral (9409, 3), faces (18460, 3) int32, weights)``
    with ``weights`` as from :func:`expression_weights`; ``frames[i] = neutral + sum_k w_k[i] delta_k``.
    """
    from .data import ict_face

    neutral, faces = ict_face("generic_neutral_mesh")
    weights = expression_weights(num_frames)
    frames = np.repeat(neutral[None], num_frames, axis=0)
    for name, w in weights.items():
        frames += w[:, None, None] * _delta(EXPRESSIONS[name], neutral)[None]
    return frames, neutral, faces, weights


def rotation_y(degrees: float) -> np.ndarray:
    """(3, 3) rotation about +y by ``degrees`` (right-handed)."""
    a = np.radians(degrees)
    return np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])


@dataclass(frozen=True)
class Target:
    """One demo target: its neutral on the original topology and the linear map of ICT deltas that
    gives the reference (``reference = neutral + delta @ linear.T``)."""

    name: str
    description: str
    neutral: np.ndarray        # (9409, 3)
    linear: np.ndarray         # (3, 3)
    runs: tuple[tuple[str, str], ...]   # (frames, details) options to run; the first one is written


def make_targets(neutral: np.ndarray) -> list[Target]:
    """The two demo targets (module docstring)."""
    from .data import ict_face

    id0, _ = ict_face("identity000")
    id1, _ = ict_face("identity001")
    r, s = rotation_y(25.0), 0.85
    shift = np.array([4.0, -2.0, 1.0])
    return [
        Target("exaggerated", "neutral + 2.5 * (identity000 - neutral)", neutral + 2.5 * (id0 - neutral),
               np.eye(3), (("region", "global"), ("principal", "global"), ("edge", "global"))),
        Target("rotated", "0.85 * R_y(25 deg) * identity001 + (4, -2, 1) cm", s * id1 @ r.T + shift,
               s * r, (("region", "local"), ("principal", "local"), ("edge", "local"), ("principal", "global"))),
    ]


def linear_transfer_error(out: np.ndarray, reference: np.ndarray, target_neutral: np.ndarray,
                          key_frames: dict[str, int]) -> dict:
    """Errors of retargeted frames against a reference, relative to the reference's displacement.

    out, reference : (F, V, 3); target_neutral : (V, 3). For each frame, ``e_v = |out - ref|`` and
    ``d_v = |ref - T_0|`` per vertex; the frame's relative mean error is ``mean e / mean d`` and its
    relative max error ``max e / max d``. Returned: those two at each key frame, their mean and max
    over all frames that move (``max d`` above 1e-6 of the largest), the Frobenius ratio
    ``||out - ref|| / ||ref - T_0||`` over the whole animation, and the largest absolute error (cm).
    """
    e = np.linalg.norm(out - reference, axis=2)
    d = np.linalg.norm(reference - target_neutral[None], axis=2)
    dmax = d.max(axis=1)
    moving = dmax > 1e-6 * max(float(dmax.max()), 1e-300)
    rel_mean = e.mean(axis=1)[moving] / d.mean(axis=1)[moving]
    rel_max = e.max(axis=1)[moving] / dmax[moving]
    per_key = {}
    for name, f in key_frames.items():
        per_key[name] = {"frame": int(f), "rel_mean": float(e[f].mean() / d[f].mean()),
                         "rel_max": float(e[f].max() / d[f].max()), "max_displacement_cm": float(d[f].max())}
    return {
        "rel_mean": float(rel_mean.mean()) if rel_mean.size else 0.0,
        "rel_max": float(rel_max.max()) if rel_max.size else 0.0,
        "rel_frobenius": float(np.linalg.norm(out - reference) / max(np.linalg.norm(d), 1e-300)),
        "abs_max_cm": float(e.max()),
        "key_frames": per_key,
    }


# Where each hole's gap is read: the lids at the blink peak, the lips at the jaw-open peak.
_CONTACT_FRAMES = {"eye_left": "blink", "eye_right": "blink", "mouth": "jaw open"}


def contact_report(out: np.ndarray, reference: np.ndarray, target_neutral: np.ndarray, faces: np.ndarray,
                   key_frames: dict[str, int]) -> dict:
    """Lid and lip gaps (:func:`warpwave.contacts.contour_gap`, cm) of retargeted frames at the key frame
    where each closes or opens (:data:`_CONTACT_FRAMES`), beside the reference's and the neutral's.

    out, reference : (F, V, 3); target_neutral : (V, 3); faces : (T, 3). Returns ``{hole: {"frame",
    "gap", "reference", "neutral", "excess"}}``, ``excess = (gap - reference) / reference``."""
    from .contacts import contour_gap, face_holes

    report = {}
    for hole, (a, b) in face_holes(target_neutral, faces).items():
        key = _CONTACT_FRAMES.get(hole)
        if key not in key_frames:
            continue
        f = key_frames[key]
        gap, ref = contour_gap(out[f], a, b), contour_gap(reference[f], a, b)
        report[hole] = {"frame": int(f), "gap": gap, "reference": ref, "neutral": contour_gap(target_neutral, a, b),
                        "excess": (gap - ref) / ref if ref > 0 else float("inf")}
    return report


def _face_normals(x: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(T, 3) unnormalised face normals."""
    return np.cross(x[faces[:, 1]] - x[faces[:, 0]], x[faces[:, 2]] - x[faces[:, 0]])


def _deformation_transfer(neutral, target_neutral, faces, frames):
    from .baselines import DeformationTransfer
    return DeformationTransfer(neutral, target_neutral, faces).transfer(frames)


def _usd_available() -> bool:
    try:
        import pxr  # noqa: F401
    except ImportError:
        return False
    return True


# The third target: a face of another topology (the Lee Perry-Smith scan, CC BY 3.0: closed mouth
# and eyes, 8,838 vertices, about a fifth of ICT's size), corresponded by its shipped landmarks and
# retargeted with local details (they scale with the face).
SCAN = "scan"


def _output_names(targets: list[Target], usd: bool) -> list[str]:
    names = ["source.pc2", "source_neutral.obj", "sheet.png", "report.json", "report.md",
             f"{SCAN}.pc2", f"{SCAN}_neutral.obj"]
    for t in targets:
        names += [f"{t.name}.pc2", f"{t.name}_neutral.obj"] + ([f"{t.name}.usd"] if usd else [])
    return names


def _check_outputs(out_dir: str, names: list[str], overwrite: bool) -> None:
    """Fail before any work if an output exists and overwriting was not asked for."""
    if overwrite:
        return
    for n in names:
        p = os.path.join(out_dir, n)
        if os.path.lexists(p):
            raise FileExistsError(f"{p}: already exists; pass --force (overwrite=True) to replace it")


def _write_text(path: str, text: str, overwrite: bool) -> None:
    from .io.atomic import atomic_path

    with atomic_path(path, overwrite=overwrite) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)


def _quality_summary(remeshed) -> dict:
    """The remesher's quality report as plain JSON-able data (whatever form it takes)."""
    q = getattr(remeshed, "quality", None)
    if q is None:
        return {}
    if isinstance(q, dict):
        return _jsonable(q)
    out = {}
    as_dict = getattr(q, "as_dict", None)
    if callable(as_dict):
        out.update(_jsonable(as_dict()))
    summary = getattr(q, "summary", None)
    summary = summary() if callable(summary) else summary
    out["summary"] = str(summary if summary is not None else q)
    return out


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist() if x.size <= 64 else f"array{x.shape}"
    if isinstance(x, (str, int, float, bool)) or x is None:
        return x
    return str(x)


class _Stages:
    """Wall time per stage (seconds), reported to ``progress`` as each stage starts and ends."""

    def __init__(self, progress: ProgressFn | None):
        self.progress = progress or (lambda stage, done, total: None)
        self.seconds: dict[str, float] = {}

    def run(self, name: str, fn, *args, **kwargs):
        self.progress(name, 0, 1)
        t = time.perf_counter()
        value = fn(*args, **kwargs)
        self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - t
        self.progress(name, 1, 1)
        return value

    def add(self, name: str, seconds: float) -> None:
        self.seconds[name] = self.seconds.get(name, 0.0) + seconds


def run_demo(out_dir, *, num_frames: int = DEFAULT_FRAMES, levels: int = 3, base_faces: int | None = None,
             backend: str = "scipy", device: str | None = None, overwrite: bool = False,
             chunk_frames: int = 60, progress: ProgressFn | None = None) -> dict:
    """Build the demo into ``out_dir`` (created if missing) and return its report (a dict, also
    written as ``report.json``).

    backend, device : passed to :meth:`warpwave.Remesh.retargeter` ("scipy" float64 reference on the CPU, or
        "warp" on device "cpu" / "cuda").
    progress : ``progress(stage, done, total)``; called with ``(stage, 0, 1)`` and ``(stage, 1, 1)``
        around each stage, and per retargeted chunk with ``(label, frames_done, num_frames)``, where
        ``label`` starts with "retarget" and names the target and its options.
    Raises FileExistsError if an output exists and not ``overwrite`` (checked before any work).
    """
    from .remesher import remesh
    from .io import write_animation, write_mesh
    from .render import contact_sheet

    num_frames = int(num_frames)
    if num_frames < 2:
        raise ValueError(f"the demo needs at least 2 frames, got {num_frames}")
    # range(0, F, step < 1) would skip the retarget loop and leave the outputs uninitialised
    chunk_frames = check_int("chunk_frames", chunk_frames, 1)
    out_dir = os.fspath(out_dir)
    usd = _usd_available()
    os.makedirs(out_dir, exist_ok=True)
    st = _Stages(progress)
    t_total = time.perf_counter()

    # Targets depend on the neutral only; the output list must be known before the existence check.
    def load():
        frames, neutral, faces, weights = source_animation(num_frames)
        return frames, neutral, faces, weights, make_targets(neutral)

    src, neutral, faces, weights, targets = st.run("load", load)
    _check_outputs(out_dir, _output_names(targets, usd), overwrite)
    key_frames = {name: int(np.argmax(w)) for name, w in weights.items()}

    rm = st.run("remesh", remesh, neutral, faces, levels=levels, base_faces=base_faces)
    h = rm.hierarchy
    delta = src - neutral[None]

    results, outputs = {}, {}
    for tgt in targets:
        reference = tgt.neutral[None] + delta @ tgt.linear.T
        runs = {}
        for frames_mode, details in tgt.runs:
            rt = st.run("precompute", rm.retargeter, tgt.neutral, frames=frames_mode, details=details,
                        backend=backend, device=device)
            run = f"{frames_mode}/{details}"
            label = f"retarget {tgt.name} ({run} frames/details)"
            out = np.empty((num_frames, rt.num_target_vertices, 3))
            t = time.perf_counter()
            for a in range(0, num_frames, chunk_frames):
                b = min(a + chunk_frames, num_frames)
                out[a:b] = np.asarray(rt.retarget(src[a:b]))
                st.progress(label, b, num_frames)
            dt = time.perf_counter() - t
            st.add("retarget", dt)
            runs[run] = {
                "frames": frames_mode,
                "details": details,
                "scale": float(rt.scale),
                "retarget_seconds": dt,
                "frames_per_second": num_frames / dt if dt > 0 else float("inf"),
                "errors": linear_transfer_error(out, reference, tgt.neutral, key_frames),
            }
            if (frames_mode, details) == tgt.runs[0]:
                outputs[tgt.name] = out
                runs[run]["contacts"] = st.run("contacts", contact_report, out, reference, tgt.neutral, faces,
                                               key_frames)
        dt_out = st.run("deformation transfer", _deformation_transfer, neutral, tgt.neutral, faces, src)
        baseline = {"errors": linear_transfer_error(dt_out, reference, tgt.neutral, key_frames),
                    "contacts": contact_report(dt_out, reference, tgt.neutral, faces, key_frames)}
        results[tgt.name] = {"description": tgt.description, "written": "/".join(tgt.runs[0]), "runs": runs,
                             "deformation_transfer": baseline}

    # A face of another topology: correspondence (one-off per target), then the same pipeline.
    from .data import lee_perry_smith
    scan_v, scan_f, scan_lm = lee_perry_smith()
    rt = st.run("correspond", rm.retargeter, scan_v, scan_f, scan_lm, details="local", backend=backend,
                device=device)
    t = time.perf_counter()
    scan_out = np.empty((num_frames, len(scan_v), 3))
    for a in range(0, num_frames, chunk_frames):
        b = min(a + chunk_frames, num_frames)
        scan_out[a:b] = np.asarray(rt.retarget(src[a:b]))
        st.progress(f"retarget {SCAN} (another topology)", b, num_frames)
    st.add("retarget", time.perf_counter() - t)
    n0 = _face_normals(scan_v, scan_f)
    scan_report = {
        "description": "Lee Perry-Smith head scan (CC BY 3.0), another topology: closed mouth and eyes",
        "vertices": int(len(scan_v)), "faces": int(len(scan_f)), "details": "local", "scale": float(rt.scale),
        "correspondence": rt.target.quality.summary(),
        "flipped_faces_at_key_frames": {k: int(((_face_normals(scan_out[f], scan_f) * n0).sum(axis=1) < 0).sum())
                                        for k, f in key_frames.items()},
    }

    def j(name: str) -> str:
        return os.path.join(out_dir, name)

    def write():
        write_animation(j("source.pc2"), src.astype(np.float32), overwrite=overwrite,
                        frame_rate=FRAME_RATE)
        write_mesh(j("source_neutral.obj"), neutral, faces, overwrite=overwrite)
        for tgt in targets:
            write_animation(j(f"{tgt.name}.pc2"), outputs[tgt.name].astype(np.float32), overwrite=overwrite,
                            frame_rate=FRAME_RATE)
            write_mesh(j(f"{tgt.name}_neutral.obj"), tgt.neutral, faces, overwrite=overwrite)
            if usd:
                write_animation(j(f"{tgt.name}.usd"), outputs[tgt.name], faces=faces, overwrite=overwrite,
                                frame_rate=FRAME_RATE)
        write_animation(j(f"{SCAN}.pc2"), scan_out.astype(np.float32), overwrite=overwrite, frame_rate=FRAME_RATE)
        write_mesh(j(f"{SCAN}_neutral.obj"), scan_v, scan_f, overwrite=overwrite)

    def sheet():
        panels, titles = [], []
        for name, f in key_frames.items():
            panels.append((src[f], faces))
            titles.append(f"source: {name} (frame {f})")
            for tgt in targets:
                panels.append((outputs[tgt.name][f], faces))
                titles.append(f"{tgt.name}: {name}")
            panels.append((scan_out[f], scan_f))
            titles.append(f"{SCAN} (other topology): {name}")
        contact_sheet(j("sheet.png"), panels, titles, cols=2 + len(targets), limits="column")

    st.run("write", write)
    st.run("sheet", sheet)

    report = {
        "frames": num_frames,
        "frame_rate": FRAME_RATE,
        "vertices_original": int(neutral.shape[0]),
        "faces_original": int(faces.shape[0]),
        "levels": int(h.levels),
        "base_faces": int(h.faces(0).shape[0]),
        "vertices_semi_regular": int(h.num_vertices()),
        "backend": backend,
        "device": device,
        "key_frames": key_frames,
        "remesh_quality": _quality_summary(rm),
        "stages_seconds": st.seconds,
        "total_seconds": time.perf_counter() - t_total,
        "targets": results,
        "other_topology": scan_report,
        "outputs": sorted(_output_names(targets, usd)),
    }
    _write_text(j("report.md"), report_markdown(report), overwrite)
    _write_text(j("report.json"), json.dumps(_jsonable(report), indent=2) + "\n", overwrite)
    return report


def report_markdown(report: dict) -> str:
    """A short human-readable version of the demo report."""
    lines = [
        "# warpwave demo report", "",
        f"Source: ICT face crop ({report['vertices_original']} vertices, {report['faces_original']} faces), "
        f"{report['frames']} frames at {report['frame_rate']:g} fps; key frames "
        + ", ".join(f"{k} {v}" for k, v in report["key_frames"].items()) + ".",
        f"Semi-regular mesh: {report['base_faces']} base faces, {report['levels']} levels, "
        f"{report['vertices_semi_regular']} vertices. Backend: {report['backend']}"
        + (f" on {report['device']}" if report["device"] else "") + ".", "",
        "## Timings (s)", "", "| stage | seconds |", "|---|---:|",
    ]
    lines += [f"| {k} | {v:.2f} |" for k, v in report["stages_seconds"].items()]
    lines += [f"| **total** | {report['total_seconds']:.2f} |", ""]
    q = report.get("remesh_quality") or {}
    if q:
        lines += ["## Remesh quality", ""]
        lines += [f"- {k}: {v}" for k, v in q.items()]
        lines += [""]
    lines += ["## Errors against ICT's linear transfer", "",
              "Relative to the reference displacement: per frame mean|e| / mean|d| and max|e| / max|d|.", "",
              "| target | frames/details | scale | mean (all frames) | max (all frames) | max abs (cm) | frames/s |",
              "|---|---|---:|---:|---:|---:|---:|"]
    for name, t in report["targets"].items():
        for details, r in t["runs"].items():
            e = r["errors"]
            lines.append(f"| {name} | {details} | {r['scale']:.4f} | {e['rel_mean']:.4f} | {e['rel_max']:.4f} | "
                         f"{e['abs_max_cm']:.4f} | {r['frames_per_second']:.1f} |")
    lines += ["", "Deformation transfer (Sumner & Popovic, the baseline) on the same frames:", "",
              "| target | mean (all frames) | max (all frames) | max abs (cm) |", "|---|---:|---:|---:|"]
    for name, t in report["targets"].items():
        e = t["deformation_transfer"]["errors"]
        lines.append(f"| {name} | {e['rel_mean']:.4f} | {e['rel_max']:.4f} | {e['abs_max_cm']:.4f} |")
    lines += ["", "Lid and lip gaps (median distance between the two sides of each hole, cm; lids at the blink "
              "peak, lips at the jaw-open peak), written runs and deformation transfer against the reference:", "",
              "| target | hole | frame | neutral | reference | warpwave | vs ref | DT | vs ref |",
              "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name, t in report["targets"].items():
        ours = t["runs"][t["written"]].get("contacts", {})
        theirs = t["deformation_transfer"]["contacts"]
        for hole, c in ours.items():
            d = theirs.get(hole, {})
            lines.append(f"| {name} | {hole} | {c['frame']} | {c['neutral']:.3f} | {c['reference']:.3f} | "
                         f"{c['gap']:.3f} | {100 * c['excess']:+.1f}% | {d.get('gap', float('nan')):.3f} | "
                         f"{100 * d.get('excess', float('nan')):+.1f}% |")
    lines += ["", "Per key frame (written runs):", "",
              "| target | expression | frame | mean | max |", "|---|---|---:|---:|---:|"]
    for name, t in report["targets"].items():
        e = t["runs"][t["written"]]["errors"]
        for expr, k in e["key_frames"].items():
            lines.append(f"| {name} | {expr} | {k['frame']} | {k['rel_mean']:.4f} | {k['rel_max']:.4f} |")
    lines += ["", "Targets:", ""] + [f"- {n}: {t['description']} (written: {t['written']} frames/details)"
                                       for n, t in report["targets"].items()]
    o = report.get("other_topology")
    if o:
        lines += [f"- {SCAN}: {o['description']}; {o['vertices']} vertices, {o['faces']} faces, {o['details']} "
                  f"details, s = {o['scale']:.4f}; flipped faces at the key frames: "
                  + ", ".join(f"{k} {v}" for k, v in o["flipped_faces_at_key_frames"].items()), "",
                  "Correspondence of the scan:", "", "```", o["correspondence"], "```"]
    lines += ["", "The reference adds the source delta unscaled (rotated and scaled by 0.85 for the rotated "
              "face), so a scale s != 1 alone gives a relative error of |1 - s|."]
    return "\n".join(lines) + "\n"
