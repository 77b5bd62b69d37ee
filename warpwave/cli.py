"""The ``warpwave`` command: ``demo``, ``retarget``, ``render``, ``rig`` and ``view``.

This is the only module of warpwave that prints or draws progress bars (tqdm, from the ``demo``
extra; without it the commands run without a bar). Every failure caused by the input (a missing or
unreadable file, a vertex count mismatch, NaN frames, a non-manifold mesh, an existing output
without ``--force``) ends in one line on stderr, ``warpwave: error: <file>: <problem>``, and exit
code 2; ``--debug`` shows the traceback instead.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import re
import signal
import sys
import threading
import time

import numpy as np

from .retarget import FRAME_MODES

__all__ = ["main", "build_parser", "CliError"]

EXIT_USAGE = 2


class CliError(ValueError):
    """A problem with one input or output file: printed as ``<path>: <problem>``."""

    def __init__(self, path, problem: str):
        self.path = os.fspath(path) if path is not None else None
        self.problem = problem
        super().__init__(f"{self.path}: {problem}" if self.path else problem)


# --- progress bars ------------------------------------------------------------------------------
class _NoBar:
    def update(self, n=1):
        pass

    def close(self):
        pass


def _bar(total: int, desc: str, enabled: bool):
    """A tqdm bar on stderr (only when stderr is a terminal), or a stand-in without output."""
    if not enabled:
        return _NoBar()
    try:
        from tqdm import tqdm
    except ImportError:
        return _NoBar()
    # disable=None: tqdm turns itself off when stderr is not a terminal (logs, pipes, tests).
    return tqdm(total=total, desc=desc, unit="frame", file=sys.stderr, disable=None, leave=False,
                dynamic_ncols=True)


# --- argument parsing -----------------------------------------------------------------------------
def _scale_arg(text: str):
    if text in ("length", "area"):
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'length', 'area' or a positive number, got {text!r}")
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"the scale must be a positive number, got {text!r}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _frame_list(text: str) -> list[int]:
    try:
        frames = [int(t) for t in text.replace(" ", "").split(",") if t]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated frame numbers like 0,10,20, got {text!r}")
    if not frames:
        raise argparse.ArgumentTypeError("no frame numbers given")
    return frames


def _panel_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(t) for t in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels like 320x360, got {text!r}")
    if w < 16 or h < 16:
        raise argparse.ArgumentTypeError(f"panels must be at least 16x16 pixels, got {text!r}")
    return w, h


_DEVICE_HELP = ("where to compute: 'cpu' (default) or 'cuda' (an NVIDIA GPU, 'cuda:N' for GPU N). "
                "With --backend auto, cpu runs the SciPy float64 reference and cuda the Warp float32 "
                "kernels.")
_BACKEND_HELP = ("'auto' (default: scipy on cpu, warp on cuda), 'scipy' (float64 sparse reference, "
                 "CPU only) or 'warp' (NVIDIA Warp float32 kernels on --device, also on cpu)")


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--debug", action="store_true", help="show the full traceback on errors")


def _add_compute(p: argparse.ArgumentParser) -> None:
    p.add_argument("--device", default="cpu", metavar="{cpu,cuda,cuda:N}", help=_DEVICE_HELP)
    p.add_argument("--backend", default="auto", choices=("auto", "scipy", "warp"), help=_BACKEND_HELP)


def _add_method(p: argparse.ArgumentParser, levels_help: str, *, initial: bool = False) -> None:
    """The remesh and retarget options shared by retarget, rig and view (``initial``: the viewer's, which
    the page can change)."""
    first = "initial " if initial else ""
    p.add_argument("--levels", type=_positive_int, default=3, metavar="L", help=levels_help)
    p.add_argument("--base-faces", type=_positive_int, default=None, metavar="N",
                   help="approximate face count of the base mesh when remeshing (default: the remesher's, "
                        "150-300 faces)")
    p.add_argument("--scale", type=_scale_arg, default="length", metavar="{length,area,NUMBER}",
                   help=f"{first}displacement scale s: 'length' (default) sqrt(area_T / area_S) of the base "
                        "meshes, 'area' the paper's literal area ratio area_T / area_S, or a positive number")
    p.add_argument("--frames", dest="frame_mode", choices=FRAME_MODES, default=FRAME_MODES[0],
                   help=f"{first}frame change at base vertices: 'region' (default: the rotation that best "
                        "carries each base vertex's region from source to target), 'principal' (the paper: "
                        "normal and principal curvature directions) or 'edge' (normal and the tangent toward "
                        "a fixed neighbour)")
    p.add_argument("--details", choices=("global", "local"), default="global",
                   help=f"{first}detail coefficients: 'global' (the paper: copied in world axes, default) or "
                        "'local' (re-expressed in per-vertex frames and scaled; use it when the target is "
                        "rotated or rescaled relative to the source)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="warpwave",
        description="Facial motion retargeting with subdivision wavelets (Min & Jung), with NVIDIA Warp "
                    "kernels on CPU and GPU.",
        epilog="Errors in the input end in one line 'warpwave: error: <file>: <problem>' and exit code 2.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    d = sub.add_parser(
        "demo", help="retarget a performance on the bundled ICT faces onto two other faces",
        description="Build a source performance on the bundled ICT-FaceKit face (smile, crying, jaw open, "
                    "blinks), remesh it to subdivision connectivity, retarget it onto an exaggerated "
                    "identity and a rescaled, rotated one, and write point caches (PC2), neutral OBJs "
                    "(USD too when usd-core is installed), sheet.png and report.json / report.md.")
    d.add_argument("--out", default="warpwave_demo", metavar="DIR",
                   help="output folder, created if missing (default: ./warpwave_demo)")
    d.add_argument("--frames", type=_positive_int, default=240, metavar="N",
                   help="frames of the source performance (default 240, at 24 fps)")
    d.add_argument("--levels", type=_positive_int, default=3, metavar="L",
                   help="subdivision levels of the semi-regular mesh (default 3)")
    d.add_argument("--base-faces", type=_positive_int, default=None, metavar="N",
                   help="approximate face count of the remesher's base mesh (default: the remesher's)")
    _add_compute(d)
    d.add_argument("--force", action="store_true", help="replace existing output files")
    d.add_argument("--quiet", action="store_true", help="print nothing but errors")
    _add_common(d)
    d.set_defaults(func=cmd_demo)

    r = sub.add_parser(
        "retarget", help="retarget an animation from a source face onto a target face",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Retarget the source animation A (frames of the source face S) onto the target face T.\n\n"
            "Meshes may be semi-regular (subdivision connectivity in warpwave's vertex order, as warpwave\n"
            "writes them), used as they are, or arbitrary triangle meshes; then S is remeshed to a\n"
            "semi-regular mesh and the result is mapped back to T's own vertices. T may share S's topology\n"
            "or have its own (another vertex count, triangulation or holes): then pass --target-landmarks\n"
            "and warpwave corresponds the two faces. Formats follow the file extension: OBJ, PLY, PC2, MDD,\n"
            ".npy/.npz (F, V, 3), a folder or pattern of OBJ/PLY files, glTF binary .glb (morph targets,\n"
            "at most 2000 frames), USD when usd-core is installed.\n\n"
            "The animation streams through chunk by chunk, so memory stays bounded for any length. The\n"
            "output is written to a temporary file beside O and renamed when complete: an interrupted or\n"
            "killed run leaves no partial file under O (at most a hidden '.O.*.part' file after a hard\n"
            "kill). Runs are not resumable: run the command again to start over."))
    r.add_argument("--source-neutral", required=True, metavar="S", help="source face, neutral expression (mesh)")
    r.add_argument("--source-anim", required=True, metavar="A", help="source animation (frames of S's vertices)")
    r.add_argument("--target-neutral", required=True, metavar="T", help="target face, neutral expression (mesh)")
    r.add_argument("--out", required=True, metavar="O",
                   help="output animation; its extension chooses the format (e.g. .pc2, .mdd, .npy, .glb)")
    _add_method(r, "subdivision levels when remeshing (default 3; ignored for semi-regular input, whose "
                   "levels are read from its connectivity)")
    r.add_argument("--target-landmarks", metavar="TL", default=None,
                   help="landmarks of a target of another topology: JSON {name: vertex index} (or {name: "
                        "{triangle, barycentric}}) matched by name with the source's (the bundled ICT face's "
                        "are built in); needed when T's topology differs from S's")
    r.add_argument("--source-landmarks", metavar="SL", default=None,
                   help="landmarks of the source, same JSON form (default: the built-in ICT landmarks when S "
                        "is the ICT face topology)")
    r.add_argument("--no-residual", dest="residual", action="store_false",
                   help="drop the residual level (the motion the semi-regular mesh cannot hold; docs/design.md "
                        "§10): the paper's map alone")
    r.add_argument("--allow-bad-remesh", action="store_true",
                   help="go on when the remesher's quality check fails (flipped faces, faces in holes, "
                        "slivers, ...) instead of stopping with the reasons")
    _add_compute(r)
    r.add_argument("--chunk", type=_positive_int, default=64, metavar="N",
                   help="frames read, retargeted and written at a time (default 64)")
    r.add_argument("--force", action="store_true", help="replace O if it exists")
    r.add_argument("--quiet", action="store_true", help="no progress bar and no summary line")
    _add_common(r)
    r.set_defaults(func=cmd_retarget)

    v = sub.add_parser(
        "render", help="PNG contact sheet of chosen frames of an animation",
        description="Render chosen frames of an animation as a PNG contact sheet: shaded (Lambert, fixed "
                    "light), orthographic camera looking at the face (+z toward the viewer), all panels "
                    "at one scale so motion between frames is visible.")
    v.add_argument("anim", metavar="ANIM", help="animation file or folder, or a single mesh (OBJ/PLY)")
    v.add_argument("--mesh", metavar="MESH",
                   help="mesh whose faces the animation's vertices follow (needed unless ANIM is an "
                        "OBJ/PLY mesh or a sequence of OBJ/PLY files with faces)")
    v.add_argument("--frames", type=_frame_list, default=None, metavar="I,J,...",
                   help="frames to draw, 0-based, comma-separated (default: 6 evenly spaced)")
    v.add_argument("--out", required=True, metavar="PNG",
                   help="output PNG: one contact sheet, or one image per frame when the name holds a run "
                        "of '#' for the frame number (e.g. shot_####.png)")
    v.add_argument("--cols", type=_positive_int, default=None, metavar="N",
                   help="panels per row (default: up to 6)")
    v.add_argument("--size", type=_panel_size, default=(320, 360), metavar="WxH",
                   help="size of one panel in pixels (default 320x360)")
    v.add_argument("--azimuth", type=float, default=0.0, metavar="DEG",
                   help="turn the camera about +y, degrees (positive: toward +x)")
    v.add_argument("--elevation", type=float, default=0.0, metavar="DEG",
                   help="tilt the camera, degrees (positive: from above)")
    v.add_argument("--force", action="store_true", help="replace the PNG if it exists")
    _add_common(v)
    v.set_defaults(func=cmd_render)
    _add_batch_parser(sub)
    _add_rig_parser(sub)
    _add_view_parser(sub)
    return parser


# --- shared helpers -------------------------------------------------------------------------------
def _backend(args) -> tuple[str, str | None]:
    """(backend, device) for the Retargeter from --backend / --device."""
    device = args.device
    if not (device == "cpu" or device == "cuda" or (device.startswith("cuda:") and device[5:].isdigit())):
        raise CliError(None, f"--device must be cpu, cuda or cuda:N, got {device!r}")
    backend = args.backend
    if backend == "auto":
        backend = "scipy" if device == "cpu" else "warp"
    if backend == "scipy":
        if device != "cpu":
            raise CliError(None, f"--backend scipy runs on the CPU only; use --backend warp for --device {device}")
        return "scipy", None
    try:
        import warp
    except ImportError as e:
        raise CliError(None, f"the warp backend is not available ({e})") from e
    if not args.debug:
        # No start-up banner or module-load lines: our own output stays the only output.
        # (Warp >= 1.10 reads config.log_level; older releases config.quiet.)
        if hasattr(warp, "LOG_WARNING"):
            warp.config.log_level = warp.LOG_WARNING
        warp.config.quiet = True
    try:
        from . import warp_backend  # noqa: F401
    except ImportError as e:
        raise CliError(None, f"the warp backend is not available ({e})") from e
    if device != "cpu":
        # Fail before the slow stages (remeshing, precomputation) when there is no such GPU.
        warp.init()
        if not warp.is_cuda_available():
            raise CliError(None, f"--device {device}: no CUDA device is available here (use --device cpu)")
        if ":" in device and int(device[5:]) >= warp.get_cuda_device_count():
            raise CliError(None, f"--device {device}: only {warp.get_cuda_device_count()} CUDA device(s) here")
    return "warp", device


def _check_output(path, force: bool) -> None:
    """Fail before the slow stages when ``path`` cannot be written. A frame pattern (``seq/f_####.ply``)
    may name a missing folder: the sequence writer creates it (one level, like ``mkdir``)."""
    parent = os.path.dirname(os.path.abspath(path))
    if "#" in os.path.basename(path):
        if not os.path.isdir(parent):          # existing frames of the pattern: the writer decides
            parent = os.path.dirname(parent)
    elif os.path.isdir(path) and not os.path.splitext(path)[1]:
        pass  # a sequence folder: the writer decides
    elif os.path.lexists(path) and not force:
        raise FileExistsError(f"{path}: already exists; pass --force to replace it")
    if not os.path.isdir(parent):
        raise CliError(path, f"cannot write: folder {parent} does not exist")


def _read_mesh(path, what: str):
    """(V, F) of a mesh file, checked to be finite and a manifold, consistently oriented mesh."""
    from .checks import first_nonfinite, location
    from .io import read_mesh
    from .mesh import MeshTopology

    vertices, faces = read_mesh(path)
    if faces is None or len(faces) == 0:
        raise CliError(path, f"the {what} has no faces (a mesh with triangles is needed)")
    bad = first_nonfinite(np.asarray(vertices))
    if bad is not None:
        raise CliError(path, f"{location(bad)} is not finite")
    try:
        MeshTopology.from_faces(faces)
    except ValueError as e:
        raise CliError(path, f"not a usable {what}: {e}") from e
    if int(faces.max()) + 1 != len(vertices):
        raise CliError(path, f"faces use {int(faces.max()) + 1} of {len(vertices)} vertices "
                             "(unused vertices are not supported)")
    return np.asarray(vertices, dtype=np.float64), np.asarray(faces)


# --- demo -----------------------------------------------------------------------------------------
def cmd_demo(args) -> int:
    from .demo import run_demo

    backend, device = _backend(args)
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))
    state = {"bar": None, "label": None}

    def progress(stage, done, total):
        if stage.startswith("retarget"):
            if state["label"] != stage:
                if state["bar"] is not None:
                    state["bar"].close()
                state["bar"] = _bar(total, stage, not args.quiet)
                state["label"], state["done"] = stage, 0
            state["bar"].update(done - state["done"])
            state["done"] = done
            if done == total:
                state["bar"].close()
                state["bar"], state["label"] = None, None
        elif done == 0 and stage in ("remesh", "write", "sheet"):
            say(f"{stage} ...")

    say(f"warpwave demo: {args.frames} frames, {args.levels} levels, backend {backend}"
        + (f" on {device}" if device else "") + f", writing to {args.out}")
    try:
        report = run_demo(args.out, num_frames=args.frames, levels=args.levels, base_faces=args.base_faces,
                          backend=backend, device=device, overwrite=args.force, progress=progress)
    finally:
        if state["bar"] is not None:
            state["bar"].close()
    say(_demo_summary(report, args.out))
    return 0


def _demo_summary(report: dict, out_dir: str) -> str:
    lines = [f"semi-regular mesh: {report['base_faces']} base faces, {report['vertices_semi_regular']} "
             f"vertices at level {report['levels']}"]
    lines.append("stages (s): " + ", ".join(f"{k} {v:.2f}" for k, v in report["stages_seconds"].items())
                 + f"; total {report['total_seconds']:.1f}")
    for name, t in report["targets"].items():
        for details, r in t["runs"].items():
            e = r["errors"]
            lines.append(f"{name} ({details} frames/details): scale {r['scale']:.3f}, error vs ICT linear transfer "
                         f"mean {100 * e['rel_mean']:.1f}% / max {100 * e['rel_max']:.1f}% of the displacement, "
                         f"{r['frames_per_second']:.0f} frames/s")
    lines.append(f"wrote {', '.join(report['outputs'])} in {out_dir}")
    return "\n".join(lines)


# --- retarget -------------------------------------------------------------------------------------
def _open_source_animation(path, num_vertices: int, source_path):
    from .io import open_animation

    reader = open_animation(path)
    if reader.num_vertices != num_vertices:
        reader.close()
        raise CliError(path, f"animation has {reader.num_vertices} vertices but the source neutral "
                             f"{source_path} has {num_vertices}")
    if reader.num_frames == 0:
        reader.close()
        raise CliError(path, "animation has no frames")
    return reader


def _landmarks(args, s_v, s_f, t_v, t_f):
    """Landmarks for a target of another topology, from --target-landmarks / --source-landmarks."""
    if args.target_landmarks is None:
        raise CliError(args.target_neutral,
                       f"has another topology than the source neutral {args.source_neutral} ({len(t_v)} vertices "
                       f"and {len(t_f)} faces against {len(s_v)} and {len(s_f)}): pass --target-landmarks "
                       f"T.json, a JSON object {{name: vertex index}} with the names of the source's landmarks "
                       f"(built in for the ICT face; else also --source-landmarks)")
    from .io import read_landmarks

    def read(path):
        try:
            return read_landmarks(path)
        except (OSError, ValueError) as e:
            raise CliError(path, f"cannot read landmarks: {e}") from e

    target = read(args.target_landmarks)
    source = None if args.source_landmarks is None else read(args.source_landmarks)
    return {"target": target, "source": source}


def _check_remesh_quality(rm, args) -> None:
    """Stop with the remesher's reasons when its quality check failed, unless --allow-bad-remesh."""
    q = rm.quality
    if q is None or getattr(q, "ok", True) or args.allow_bad_remesh:
        return
    reasons = "; ".join(getattr(q, "reasons", []) or ["quality check failed"])
    raise CliError(args.source_neutral, f"the remesh is not good enough ({reasons}); try --base-faces or "
                                        f"--levels, or pass --allow-bad-remesh to go on")


def _build_pipeline(args, s_v, s_f, t_v, t_f, landmarks, backend, device, say):
    """The public pipeline (``Remesh.retargeter``) for the command's options; a semi-regular source (as
    warpwave writes it) is used as its own remesh (identity maps), anything else is remeshed.
    ``t_f`` None: the target shares the source's topology."""
    from .hierarchy import Hierarchy
    from .remesher import remesh, semi_regular_remesh

    h = Hierarchy.from_finest(s_f)
    if h is not None:
        say(f"semi-regular input: {h.faces(0).shape[0]} base faces, {h.levels} levels; no remeshing")
        rm = semi_regular_remesh(h, s_v)
    else:
        t = time.perf_counter()
        try:
            rm = remesh(s_v, s_f, levels=args.levels, base_faces=args.base_faces, warn=False)
        except ValueError as e:
            raise CliError(args.source_neutral, f"cannot remesh: {e}") from e
        h = rm.hierarchy
        say(f"remeshed {args.source_neutral}: {h.faces(0).shape[0]} base faces, {h.levels} levels, "
            f"{h.num_vertices()} vertices ({time.perf_counter() - t:.1f} s)")
        _check_remesh_quality(rm, args)
    opts = dict(scale=args.scale, frames=args.frame_mode, details=args.details, residual=args.residual,
                backend=backend, device=device, chunk_frames=args.chunk)
    t = time.perf_counter()
    try:
        if t_f is None:
            return rm.retargeter(t_v, **opts)
        marks = landmarks["target"]
        rt = rm.retargeter(t_v, t_f, marks, transfer_options={"source_landmarks": landmarks["source"]}, **opts)
    except ValueError as e:  # e.g. a degenerate base mesh, bad landmarks: name the files they came from
        raise CliError(args.target_neutral, f"cannot retarget {args.source_neutral} onto it: {e}") from e
    q = rt.target.quality
    say(f"corresponded {args.target_neutral} ({time.perf_counter() - t:.1f} s): "
        + (q.summary() if hasattr(q, "summary") else str(q)))
    return rt


@contextlib.contextmanager
def _terminate_as_interrupt():
    """While active, SIGTERM (``kill PID``) raises KeyboardInterrupt in the main thread, so the output
    writer unwinds and removes its temporary file as it does on Ctrl-C (SIGKILL cannot be caught:
    then only a hidden ``.O.*.part`` file may remain, never a partial ``O``)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def cmd_retarget(args) -> int:
    with _terminate_as_interrupt():
        return _retarget(args)


def _retarget(args) -> int:
    from .io import AnimationWriter

    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))
    backend, device = _backend(args)
    s_v, s_f = _read_mesh(args.source_neutral, "source neutral mesh")
    t_v, t_f = _read_mesh(args.target_neutral, "target neutral mesh")
    same = len(t_v) == len(s_v) and t_f.shape == s_f.shape and np.array_equal(t_f, s_f)
    landmarks = None if same else _landmarks(args, s_v, s_f, t_v, t_f)
    t0 = time.perf_counter()
    with _open_source_animation(args.source_anim, len(s_v), args.source_neutral) as reader:
        _check_output(args.out, args.force)  # inputs first, then the output, then the slow part
        n = reader.num_frames
        if os.path.splitext(args.out)[1].lower() == ".glb":
            from .io.gltf import MAX_FRAMES
            if n > MAX_FRAMES:
                raise CliError(args.out, f"a .glb stores at most {MAX_FRAMES} frames (one morph target each) "
                                         f"and the source has {n}; write .pc2, .mdd or .usd instead")
        pipeline = _build_pipeline(args, s_v, s_f, t_v, None if same else t_f, landmarks, backend, device, say)
        rate = getattr(reader, "frame_rate", None)
        bar = _bar(n, "retarget", not args.quiet)
        t1 = time.perf_counter()
        try:
            with AnimationWriter(args.out, len(t_v), overwrite=args.force, frame_rate=rate, faces=t_f) as w:
                for chunk in reader.iter_chunks(args.chunk):
                    w.write(np.asarray(pipeline.retarget(chunk)))
                    bar.update(len(chunk))
        finally:
            bar.close()
        t2 = time.perf_counter()
    say(f"wrote {args.out}: {n} frames of {len(t_v)} vertices in {t2 - t0:.1f} s "
        f"({n / max(t2 - t1, 1e-9):.1f} frames/s retargeting)")
    return 0


# --- render ---------------------------------------------------------------------------------------
_MESH_EXTS = (".obj", ".ply")


def _faces_for_render(args):
    """(faces, the file they came from): --mesh, else the first file of an OBJ/PLY sequence."""
    if args.mesh is not None:
        return _read_mesh(args.mesh, "mesh")[1], args.mesh
    from .io.sequence import sequence_files

    anim = os.fspath(args.anim)
    if os.path.isdir(anim) or any(c in os.path.basename(anim) for c in "*?[#"):
        first = sequence_files(anim)[0]
        from .io import read_mesh

        if len(read_mesh(first)[1]):
            return _read_mesh(first, "mesh")[1], first
    raise CliError(args.anim, "needs --mesh MESH for the faces (the animation stores positions only)")


def _render_frames(args):
    """(list of (V, 3) frames, faces, frame numbers) for ``warpwave render``."""
    from .io import open_animation

    if args.mesh is None and os.path.splitext(args.anim)[1].lower() in _MESH_EXTS and os.path.isfile(args.anim):
        v, f = _read_mesh(args.anim, "mesh")
        if args.frames not in (None, [0]):
            raise CliError(args.anim, f"a single mesh has only frame 0, asked for {args.frames}")
        return [v], f, [0]
    faces, faces_from = _faces_for_render(args)
    nv = int(faces.max()) + 1
    with open_animation(args.anim) as reader:
        if reader.num_vertices != nv:
            raise CliError(args.anim, f"animation has {reader.num_vertices} vertices but the mesh {faces_from} "
                                      f"has {nv}")
        n = reader.num_frames
        if n == 0:
            raise CliError(args.anim, "animation has no frames")
        frames = args.frames if args.frames is not None else \
            sorted(set(np.linspace(0, n - 1, min(6, n)).round().astype(int).tolist()))
        for i in frames:
            if not 0 <= i < n:
                raise CliError(args.anim, f"frame {i} out of range (the animation has frames 0..{n - 1})")
        data = [reader.read(i, i + 1)[0].astype(np.float64) for i in frames]
    return data, faces, frames


def _png_names(pattern: str, frames: list[int]) -> list[str]:
    """``shot_###.png`` -> one file name per frame (zero-padded to the run of ``#``)."""
    folder, name = os.path.split(pattern)
    run = max(re.findall(r"#+", name), key=len)
    return [os.path.join(folder, name.replace(run, f"{i:0{len(run)}d}", 1)) for i in frames]


def cmd_render(args) -> int:
    from .render import contact_sheet

    data, faces, frames = _render_frames(args)
    opts = dict(panel_size=args.size, azimuth=args.azimuth, elevation=args.elevation)
    if "#" in os.path.basename(args.out):
        names = _png_names(args.out, frames)
        for n in names:
            _check_output(n, args.force)
        for n, v, i in zip(names, data, frames):
            w, h = contact_sheet(n, [(v, faces)], [f"frame {i}"], **opts)
        print(f"wrote {len(names)} images {names[0]} .. {names[-1]} ({w}x{h} pixels each)")
        return 0
    _check_output(args.out, args.force)
    cols = args.cols if args.cols is not None else min(len(data), 6)
    titles = [f"frame {i}" for i in frames]
    w, h = contact_sheet(args.out, [(v, faces) for v in data], titles, cols=cols, **opts)
    print(f"wrote {args.out} ({w}x{h} pixels, {len(data)} frames)")
    return 0


# --- batch ----------------------------------------------------------------------------------------
def _add_batch_parser(sub) -> None:
    b = sub.add_parser(
        "batch", help="retarget many shots onto many targets on a Dask cluster (resumable)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Retarget every shot of MANIFEST onto every target on Dask (needs the 'batch' extra).\n\n"
            "MANIFEST is TOML (or JSON) with [source] neutral, [[targets]] name + neutral, [[shots]] files\n"
            "(a glob or a list) and [output] pattern like \"out/{target}/{shot}.pc2\"; see the README,\n"
            "section 'Batches on a farm'. The remesh and each target's plan are computed once and shared;\n"
            "long shots are split over several workers; outputs are written atomically. A rerun skips\n"
            "outputs that are up to date (a side file O.warpwave.json records what produced O).\n\n"
            "Exit code: 0 when every job is done or skipped, 1 when any failed (the report and the\n"
            "summary name the file and frame), 2 for a bad manifest, source or target."))
    b.add_argument("manifest", metavar="MANIFEST", help="the batch manifest (.toml, or .json)")
    b.add_argument("--workers", type=_positive_int, default=None, metavar="N",
                   help="workers of the local cluster (default: one per core; one per GPU for device cuda)")
    b.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="attach to a running Dask scheduler (e.g. tcp://host:8786) instead of a local cluster")
    b.add_argument("--report", default=None, metavar="FILE",
                   help="report JSON (default: the manifest's, else batch-report.json beside the outputs)")
    b.add_argument("--force", action="store_true", help="redo every job, also those that are up to date")
    b.add_argument("--quiet", action="store_true", help="no progress and no summary, errors only")
    _add_common(b)
    b.set_defaults(func=cmd_batch)


def _batch_progress(quiet: bool):
    """(callback, close): a frames bar in a terminal; one line per finished job in a log."""
    tty = sys.stderr.isatty()
    state = {"bar": None, "jobs": 0}

    def progress(done, total, job):
        if quiet:
            return
        if tty and total:
            if state["bar"] is None:
                state["bar"] = _bar(total, "batch", True)
            bar = state["bar"]
            if getattr(bar, "total", total) != total:
                bar.total = total
            bar.update(done - getattr(bar, "n", done))
        if job is not None:
            state["jobs"] += 1
            if not tty:
                what = job.state + (f": {job.reason}" if job.reason else "")
                count = f" ({done}/{total} frames)" if job.state in ("done", "failed") and total else ""
                print(f"batch: {job.shot} -> {job.target} {what}{count}", file=sys.stderr, flush=True)

    def close():
        if state["bar"] is not None:
            state["bar"].close()
    return progress, close


def cmd_batch(args) -> int:
    if args.workers is not None and args.scheduler is not None:
        raise CliError(None, "--workers sizes a local cluster; it cannot be combined with --scheduler")
    try:
        from .batch import run
        import distributed  # noqa: F401
    except ImportError as e:
        raise CliError(None, f"warpwave batch needs the batch extra: pip install 'warpwave[batch]' ({e})") from e
    progress, close = _batch_progress(args.quiet)
    try:
        with _terminate_as_interrupt():
            report = run(args.manifest, workers=args.workers, scheduler=args.scheduler, report=args.report,
                         force=args.force, progress=progress)
    finally:
        close()
    if not args.quiet:
        n = report.summary()
        print(f"batch: {n['done']} done, {n['skipped']} skipped, {n['failed']} failed in {report.seconds:.1f} s "
              f"on {report.workers} workers; report {report.path}")
        for j in report.failed:
            print(f"failed: {j.shot} -> {j.target}: {j.reason}")
    return 0 if report.ok else 1


# --- rig ------------------------------------------------------------------------------------------
def _add_rig_parser(sub) -> None:
    g = sub.add_parser(
        "rig", help="retarget a blendshape set onto a target face and write it as a rig (.glb / .usd)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Retarget every shape of a blendshape set of the source face S onto the target face T, once per\n"
            "shape (the map is linear in the displacement, so weights x retargeted shapes equal retargeting\n"
            "the weighted source frame), and write T's neutral with one named shape per source shape:\n"
            "  .glb              glTF 2.0: one morph target per shape (mesh.extras.targetNames), weights 0,\n"
            "                    a non-metallic skin material (three.js, Blender, Babylon, engines)\n"
            "  .usd .usda .usdc  UsdSkel: a SkelRoot with the mesh, one BlendShape per shape, a Skeleton and\n"
            "                    a SkelAnimation with the blend shape weights, 0 (usdview, Blender, Houdini;\n"
            "                    needs usd-core)\n\n"
            "SHAPES is a folder of .obj/.ply meshes (name = file stem, e.g. the 52 ARKit names) or an .npz\n"
            "(name = key), each with S's vertices in S's order. T may have another topology; then give its\n"
            "landmarks (--target-landmarks)."))
    g.add_argument("--source-neutral", required=True, metavar="S", help="source face, neutral expression (mesh)")
    g.add_argument("--shapes", required=True, metavar="SHAPES",
                   help="the source's blendshapes: a folder of .obj/.ply files or an .npz, one shape each")
    g.add_argument("--target-neutral", required=True, metavar="T", help="target face, neutral expression (mesh)")
    g.add_argument("--target-landmarks", metavar="T.json", default=None,
                   help="landmarks on T (JSON {name: vertex}) for a target of another topology")
    g.add_argument("--source-landmarks", metavar="S.json", default=None,
                   help="landmarks on S, matched to T's by name (default for the bundled ICT face: its own)")
    g.add_argument("--out", required=True, metavar="RIG", help="output rig: .glb, .usd, .usda or .usdc")
    _add_method(g, "subdivision levels when remeshing S (default 3)")
    _add_compute(g)
    g.add_argument("--allow-bad-remesh", action="store_true",
                   help="go on when the remesher's quality check fails, as for 'warpwave retarget'")
    g.add_argument("--clip", action="store_true",
                   help="also store a clip that plays each shape once (24 fps); default: weights only")
    g.add_argument("--force", action="store_true", help="replace RIG if it exists")
    g.add_argument("--quiet", action="store_true", help="no summary line")
    _add_common(g)
    # chunk: the pipeline's own default; the residual level is always on for rigs (shared _build_pipeline)
    g.set_defaults(func=cmd_rig, chunk=None, residual=True)


def cmd_rig(args) -> int:
    with _terminate_as_interrupt():
        return _rig(args)


def _rig(args) -> int:
    from .io.gltf import MAX_FRAMES
    from .rig import read_shapes, retarget_rig, rig_format, write_rig

    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))
    fmt = rig_format(args.out)
    if fmt == "usd":
        from .io.usd import require_pxr
        require_pxr(args.out)
    backend, device = _backend(args)
    s_v, s_f = _read_mesh(args.source_neutral, "source neutral mesh")
    t_v, t_f = _read_mesh(args.target_neutral, "target neutral mesh")
    shapes = read_shapes(args.shapes, len(s_v))
    if fmt == "glb" and len(shapes) > MAX_FRAMES:
        raise CliError(args.out, f"a .glb rig holds at most {MAX_FRAMES} shapes and {args.shapes} has {len(shapes)}")
    same = len(t_v) == len(s_v) and t_f.shape == s_f.shape and np.array_equal(t_f, s_f)
    landmarks = None if same else _landmarks(args, s_v, s_f, t_v, t_f)
    _check_output(args.out, args.force)  # inputs first, then the output, then the slow part
    t0 = time.perf_counter()
    pipeline = _build_pipeline(args, s_v, s_f, t_v, None if same else t_f, landmarks, backend, device, say)
    t1 = time.perf_counter()
    rig = retarget_rig(pipeline, s_v, shapes)
    t2 = time.perf_counter()
    write_rig(args.out, t_v, t_f, rig, overwrite=args.force, clip=args.clip)
    say(f"wrote {args.out}: {len(rig)} shapes on {len(t_v)} target vertices (precompute {t1 - t0:.1f} s, "
        f"retarget {t2 - t1:.2f} s, write {time.perf_counter() - t2:.2f} s)")
    return 0


# --- view ---------------------------------------------------------------------------------------
def _add_view_parser(sub) -> None:
    w = sub.add_parser(
        "view", help="live browser viewer: the source and its targets, retargeted frame by frame as it plays",
        description="Serve a browser viewer (viser, from the 'view' extra) that plays the source animation "
                    "next to its targets, retargeting every displayed frame live through the preview path "
                    "(Warp on the GPU when present, else on the CPU). Scale, frames and details modes "
                    "switch while it plays; an error overlay colours each target by its distance to "
                    "delta transfer or to --reference. Stop with Ctrl-C.")
    w.add_argument("--demo", action="store_true",
                   help="the bundled ICT face and the demo's performance and targets (no files needed)")
    w.add_argument("--source-neutral", metavar="S", help="source face, neutral expression (mesh)")
    w.add_argument("--source-anim", metavar="A", help="source animation (frames of S's vertices)")
    w.add_argument("--target-neutral", nargs="+", metavar="T", help="one or more target neutral meshes "
                   "(S's topology)")
    w.add_argument("--reference", nargs="+", metavar="R", default=None,
                   help="per target, an animation to measure the error overlay against")
    _add_method(w, "subdivision levels of the source remesh (default 3)", initial=True)
    w.add_argument("--backend", choices=("warp", "scipy"), default="warp",
                   help="'warp' (default, float32 kernels) or 'scipy' (float64 reference, CPU)")
    w.add_argument("--device", default=None, metavar="{cpu,cuda,cuda:N}",
                   help="Warp device (default: cuda:0 when present, else cpu)")
    w.add_argument("--frame-rate", type=float, default=None, metavar="FPS",
                   help="performance frame rate (default: the file's, else 24)")
    w.add_argument("--max-fps", type=float, default=60.0, metavar="FPS",
                   help="cap of displayed frames per second (default 60; in-between frames are exact)")
    w.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1: this machine only). Anything else shares the "
                        "viewer on the network WITHOUT authentication")
    w.add_argument("--port", type=_positive_int, default=8080, help="port (default 8080; the next free one "
                   "if taken)")
    _add_common(w)
    w.set_defaults(func=cmd_view)


def _view_inputs(args) -> dict:
    """The keyword arguments of warpwave.view from --demo or the input files (checked up front)."""
    if args.demo:
        if args.source_neutral or args.source_anim or args.target_neutral or args.reference:
            raise CliError(None, "--demo takes no input files")
        from .viewer import demo_inputs

        return demo_inputs()
    missing = [n for n, v in (("--source-neutral", args.source_neutral), ("--source-anim", args.source_anim),
                              ("--target-neutral", args.target_neutral)) if not v]
    if missing:
        raise CliError(None, f"give --demo or all of --source-neutral, --source-anim, --target-neutral "
                             f"(missing {', '.join(missing)})")
    from .io import open_animation

    s_v, s_f = _read_mesh(args.source_neutral, "source neutral mesh")
    targets = []
    for path in args.target_neutral:
        t_v, t_f = _read_mesh(path, "target neutral mesh")
        if len(t_v) != len(s_v) or t_f.shape != s_f.shape or not np.array_equal(t_f, s_f):
            raise CliError(path, f"target neutral's topology differs from the source neutral {args.source_neutral} "
                                 f"({len(t_v)} vs {len(s_v)} vertices; they must share one topology)")
        targets.append(t_v)
    reader = _open_source_animation(args.source_anim, len(s_v), args.source_neutral)
    references = None
    if args.reference is not None:
        if len(args.reference) != len(targets):
            raise CliError(None, f"{len(args.reference)} --reference files for {len(targets)} targets")
        references = []
        for path in args.reference:
            r = open_animation(path)
            if (r.num_frames, r.num_vertices) != (reader.num_frames, len(s_v)):
                raise CliError(path, f"reference has {r.num_frames} frames of {r.num_vertices} vertices, the source "
                                     f"animation {reader.num_frames} of {len(s_v)}")
            references.append(r)
    names = [os.path.splitext(os.path.basename(p))[0] for p in args.target_neutral]
    return dict(source_neutral=s_v, faces=s_f, source_frames=reader, targets=targets, target_names=names,
                references=references, frame_rate=getattr(reader, "frame_rate", None))


def cmd_view(args) -> int:
    try:
        from .viewer import view, viser_available
    except ImportError as e:
        raise CliError(None, f"the viewer is not available ({e})") from e
    if not viser_available():
        raise CliError(None, "warpwave view needs viser: pip install 'warpwave[view]'")
    device = args.device
    if args.backend == "warp":
        if device is None:
            _backend(argparse.Namespace(device="cpu", backend="warp", debug=args.debug))  # quiet Warp
            import warp

            device = "cuda:0" if warp.is_cuda_available() else "cpu"
        backend, device = _backend(argparse.Namespace(device=device, backend="warp", debug=args.debug))
    else:
        backend, device = _backend(argparse.Namespace(device=device or "cpu", backend="scipy", debug=args.debug))
    kwargs = _view_inputs(args)
    rate = args.frame_rate or kwargs.pop("frame_rate", None) or 24.0
    kwargs.pop("frame_rate", None)
    readers = [r for r in [kwargs["source_frames"], *(kwargs["references"] or [])] if hasattr(r, "close")]
    with contextlib.ExitStack() as stack:
        for r in readers:
            stack.callback(r.close)
        print("remeshing and planning ...", flush=True)
        viewer = view(**kwargs, levels=args.levels, base_faces=args.base_faces, scale=args.scale,
                      frames=args.frame_mode, details=args.details, backend=backend, device=device,
                      frame_rate=rate, host=args.host, port=args.port, max_fps=args.max_fps)
        _serve_view(viewer, args, backend, device)
    return 0


def _serve_view(viewer, args, backend: str, device) -> None:
    with viewer:
        print(f"warpwave view: {viewer.url} ({backend}" + (f" on {device}" if device else "") + "); Ctrl-C to stop",
              flush=True)
        if args.host not in ("127.0.0.1", "localhost", "::1"):
            print(f"warning: the viewer is shared on {args.host}:{viewer.port} with no authentication: anyone "
                  "who can reach it can watch the animation and change its settings", file=sys.stderr, flush=True)
        try:
            with _terminate_as_interrupt():
                viewer.wait()
        except KeyboardInterrupt:
            print("warpwave view: stopped", flush=True)


# --- entry point ----------------------------------------------------------------------------------
def _error_line(e: BaseException) -> str:
    """One line ``<file>: <problem>`` (or just the problem) for an expected failure."""
    if isinstance(e, OSError) and not str(e).startswith(str(getattr(e, "filename", None))) \
            and getattr(e, "filename", None) is not None and getattr(e, "strerror", None):
        text = f"{e.filename}: {e.strerror}"
    else:
        text = str(e)
    return " ".join(text.split()) or type(e).__name__  # one line, whatever the message held


def _expected_errors():
    from .io import AnimationFileError

    return (CliError, AnimationFileError, ValueError, FileNotFoundError, FileExistsError, PermissionError,
            IsADirectoryError, NotADirectoryError)


def main(argv=None) -> int:
    """Run the ``warpwave`` command with ``argv`` (default: ``sys.argv[1:]``); returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        if args.debug:
            raise
        print("warpwave: interrupted (no partially written file was left)", file=sys.stderr)
        return 130
    except Exception as e:
        if args.debug or not isinstance(e, _expected_errors()):
            raise
        print(f"warpwave: error: {_error_line(e)}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
