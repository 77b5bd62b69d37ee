"""A live browser viewer: the source performance and its targets side by side, retargeted frame by
frame while it plays (``warpwave view``, :func:`view`).

Two layers, one job each:

* :class:`LivePlayer` (NumPy only, no browser): the source frame at a fractional time (linear
  interpolation between the two nearest frames, so playback can be drawn faster than the
  performance's frame rate), each target retargeted from it through the preview path, the per-vertex
  error against delta transfer or a reference animation, and re-planning the retargeters in a
  background thread when an option changes (the old plan keeps serving frames until the new one is
  ready, then they swap).
* :class:`Viewer`: a `viser <https://viser.studio>`_ server (the ``view`` extra; its web client ships
  inside the Python package, nothing is fetched from a CDN) with the meshes, the controls and a loop
  thread that plays at up to ``max_fps`` displayed frames per second.

Retargeting is linear in the displacement, so interpolating the source and retargeting the result is
the same as interpolating the retargeted frames: the in-between frames are exact, not blended
pictures. Nothing here prints (viser's own start-up banner is swallowed); the URL is
:attr:`Viewer.url`.
"""
from __future__ import annotations

import contextlib
import io
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from .retarget import FRAME_MODES

__all__ = ["view", "demo_inputs", "Viewer", "LivePlayer", "ViewTarget", "PlanOptions", "error_colors",
           "viser_available"]

DETAILS_MODES = ("global", "local")
ERROR_MODES = ("off", "delta transfer", "reference")


def viser_available() -> bool:
    """True when the ``view`` extra (viser) is installed."""
    try:
        import viser  # noqa: F401
    except ImportError:
        return False
    return True


# --- options and inputs -----------------------------------------------------------------------------
@dataclass(frozen=True)
class PlanOptions:
    """Options of one retargeting plan: ``scale`` "length", "area" or a positive number; ``frames``
    "region" / "principal" / "edge"; ``details`` "global" / "local" (see :class:`warpwave.Retargeter`)."""

    scale: str | float = "length"
    frames: str = "region"
    details: str = "global"

    def __post_init__(self):
        if isinstance(self.scale, str):
            if self.scale not in ("length", "area"):
                raise ValueError(f"scale must be 'length', 'area' or a positive number, got {self.scale!r}")
        elif isinstance(self.scale, bool) or not (np.isfinite(float(self.scale)) and float(self.scale) > 0):
            raise ValueError(f"scale must be 'length', 'area' or a positive number, got {self.scale!r}")
        if self.frames not in FRAME_MODES:
            raise ValueError(f"frames must be one of {FRAME_MODES}, got {self.frames!r}")
        if self.details not in DETAILS_MODES:
            raise ValueError(f"details must be one of {DETAILS_MODES}, got {self.details!r}")


@dataclass
class ViewTarget:
    """One target face: ``neutral`` (V, 3) float on the source's topology (same faces), a display
    ``name``, and optionally ``reference`` frames to measure the error against: an (F, V, 3) array or
    anything indexable like one (e.g. a :class:`warpwave.io.AnimationReader`) with the source's F."""

    name: str
    neutral: np.ndarray
    reference: object | None = None


@dataclass
class FrameResult:
    """What :meth:`LivePlayer.evaluate` returns for one time: ``source`` (V, 3) float64, ``targets``
    list of (V, 3) float, ``errors`` list of (V,) float64 (None where the error mode is off or no
    reference exists), ``retarget_seconds`` the wall time of all targets' retargeting."""

    time: float
    source: np.ndarray
    targets: list
    errors: list
    retarget_seconds: float


# --- the retargeting engine -------------------------------------------------------------------------
class LivePlayer:
    """Source frames in, retargeted target frames out, one (fractional) time at a time.

    Parameters
    ----------
    remesh : :class:`warpwave.Remesh` of the source neutral (its ``neutral`` is the source neutral).
    source_frames : (F, V, 3) float array, or an indexable reader of F frames of (V, 3).
    targets : :class:`ViewTarget` list, neutrals on the source's topology.
    options : the initial :class:`PlanOptions`.
    backend, device : as for :class:`warpwave.Retargeter` ("warp" with device None: the GPU when
        present, else Warp's cpu device).

    Thread use: :meth:`evaluate` is called from one thread (the viewer's loop); :meth:`replan` may be
    called from any thread and returns at once.
    """

    def __init__(self, remesh, source_frames, targets: Sequence[ViewTarget], options: PlanOptions = PlanOptions(),
                 *, backend: str = "warp", device: str | None = None):
        from .mesh import validate_vertices

        self.remesh = remesh
        self.source_neutral = np.asarray(remesh.neutral, dtype=np.float64)
        v = self.source_neutral.shape[0]
        if len(source_frames) < 1:
            raise ValueError("source_frames: the animation has no frames")
        first = np.asarray(source_frames[0])
        if first.shape != (v, 3):
            raise ValueError(f"source_frames: frames have shape {first.shape}, the source neutral ({v}, 3)")
        if not targets:
            raise ValueError("targets: at least one target face is needed")
        self.targets = []
        for k, t in enumerate(targets):
            neutral = validate_vertices(t.neutral, v, name=f"target {k} ({t.name}) neutral", batch=False)
            if t.reference is not None:
                if len(t.reference) != len(source_frames):
                    raise ValueError(f"target {k} ({t.name}) reference has {len(t.reference)} frames, the "
                                     f"source animation {len(source_frames)}")
                if np.shape(t.reference[0]) != (v, 3):
                    raise ValueError(f"target {k} ({t.name}) reference frames have shape "
                                     f"{np.shape(t.reference[0])}, expected ({v}, 3)")
            self.targets.append(ViewTarget(t.name, neutral, t.reference))
        self.source_frames = source_frames
        self.num_frames = len(source_frames)
        self.backend, self.device = backend, device
        self.error_mode = "off"
        self._lock = threading.Lock()
        self._generation = 0
        self._planning: threading.Thread | None = None
        self._plan_error: Exception | None = None
        self.options = options
        self._retargeters = self._build(options)       # the first plan is built before anything plays
        self._cache: dict[int, np.ndarray] = {}

    # -- plans --
    def _build(self, options: PlanOptions) -> list:
        """One :class:`warpwave.pipeline.FaceRetargeter` per target (the public pipeline: residual level
        and contact band included)."""
        return [self.remesh.retargeter(t.neutral, scale=options.scale, frames=options.frames,
                                       details=options.details, backend=self.backend, device=self.device)
                for t in self.targets]

    @property
    def planning(self) -> bool:
        """True while a background re-plan is running."""
        t = self._planning
        return t is not None and t.is_alive()

    @property
    def plan_error(self) -> Exception | None:
        """The error of the last failed re-plan (the previous plan stays in use), else None."""
        return self._plan_error

    @property
    def scales(self) -> list[float]:
        """The scale factor s of each target's current plan."""
        return [r.scale for r in self._retargeters]

    def replan(self, options: PlanOptions, on_done: Callable[[PlanOptions], None] | None = None) -> None:
        """Build new retargeters for ``options`` in a background thread; frames keep coming from the
        current plan until the new one is ready. A later call supersedes an earlier one still running
        (only the newest plan is swapped in). ``on_done(options)`` is called after the swap."""
        with self._lock:
            self._generation += 1
            generation = self._generation

        def work():
            try:
                built = self._build(options)
            except Exception as e:      # reported on the page; the running plan stays
                with self._lock:
                    if generation == self._generation:
                        self._plan_error = e
                return
            with self._lock:
                if generation != self._generation:
                    return
                self._retargeters, self.options, self._plan_error = built, options, None
            if on_done is not None:
                on_done(options)

        self._planning = threading.Thread(target=work, name="warpwave-view-replan", daemon=True)
        self._planning.start()

    def wait_for_plan(self, timeout: float | None = None) -> bool:
        """Block until no re-plan is running; False on timeout."""
        t = self._planning
        if t is not None:
            t.join(timeout)
            return not t.is_alive()
        return True

    # -- frames --
    def _frame(self, frames, i: int) -> np.ndarray:
        return np.asarray(frames[i], dtype=np.float64)

    def _at(self, frames, t: float) -> np.ndarray:
        """Frame at fractional time ``t`` (in frames, wrapped into [0, F)), linearly interpolated."""
        n = self.num_frames
        t = float(t) % n
        i = int(np.floor(t))
        w = t - i
        a = self._frame(frames, i)
        if w == 0.0 or n == 1:
            return a
        b = self._frame(frames, (i + 1) % n)
        return a + w * (b - a)

    def source_at(self, t: float) -> np.ndarray:
        """(V, 3) float64 source frame at fractional frame time ``t``."""
        return self._at(self.source_frames, t)

    def evaluate(self, t: float) -> FrameResult:
        """Retarget the source at time ``t`` onto every target (the current plan) and measure errors."""
        x = self.source_at(t)
        retargeters = self._retargeters          # one consistent plan for the whole frame
        t0 = time.perf_counter()
        outs = [np.asarray(r.preview(x)) for r in retargeters]
        dt = time.perf_counter() - t0
        errors = [self._error(k, x, y, t) for k, y in enumerate(outs)]
        return FrameResult(float(t) % self.num_frames, x, outs, errors, dt)

    def _error(self, k: int, x: np.ndarray, y: np.ndarray, t: float) -> np.ndarray | None:
        """(V,) distance of target ``k``'s frame ``y`` to delta transfer ``T_0 + (x - S_0)`` or to the
        reference at time t; None when the error mode is off or target k has no reference."""
        target = self.targets[k]
        if self.error_mode == "delta transfer":
            ref = target.neutral + (x - self.source_neutral)
        elif self.error_mode == "reference" and target.reference is not None:
            ref = self._at(target.reference, t)
        else:
            return None
        return np.linalg.norm(y - ref, axis=1)

    def displacement_scale(self, samples: int = 16) -> float:
        """Largest source vertex displacement over ``samples`` evenly spaced frames (model units)."""
        idx = np.unique(np.linspace(0, self.num_frames - 1, samples).round().astype(int))
        return float(max(np.linalg.norm(self._frame(self.source_frames, i) - self.source_neutral, axis=1).max()
                         for i in idx))


def error_colors(error: np.ndarray, limit: float) -> np.ndarray:
    """(V,) error -> (V, 3) uint8 colours: pale blue at 0, yellow at ``limit`` / 2, red at and beyond
    ``limit``."""
    u = np.clip(np.asarray(error, dtype=np.float64) / max(float(limit), 1e-300), 0.0, 1.0)
    stops = np.array([[190, 210, 235], [250, 215, 60], [215, 30, 30]], dtype=np.float64)
    lo = np.minimum((u * 2).astype(int), 1)
    w = (u * 2 - lo)[:, None]
    return (stops[lo] * (1 - w) + stops[lo + 1] * w).round().astype(np.uint8)


# --- the browser viewer -----------------------------------------------------------------------------
@contextlib.contextmanager
def _quiet():
    """viser prints a banner and "Server stopped" through rich; nothing below cli.py prints."""
    with contextlib.redirect_stdout(io.StringIO()):
        yield


@dataclass
class _Stats:
    """Rolling counters of the play loop (a window of the last second)."""

    stamps: list = field(default_factory=list)
    retarget_ms: list = field(default_factory=list)
    frames_drawn: int = 0

    def add(self, now: float, retarget_seconds: float) -> None:
        self.stamps.append(now)
        self.retarget_ms.append(retarget_seconds * 1e3)
        self.frames_drawn += 1
        while self.stamps and self.stamps[0] < now - 1.0:
            self.stamps.pop(0)
            self.retarget_ms.pop(0)

    def fps(self, now: float) -> float:
        s = [t for t in self.stamps if t >= now - 1.0]
        return (len(s) - 1) / (s[-1] - s[0]) if len(s) > 1 and s[-1] > s[0] else 0.0

    def ms(self) -> float:
        return float(np.median(self.retarget_ms)) if self.retarget_ms else 0.0


SOURCE_COLOR = (215, 190, 170)
TARGET_COLOR = (170, 195, 225)


class Viewer:
    """The running viewer: a viser server with the faces, the controls and the play loop.

    Use :func:`view` to make one. Attributes: ``url`` (``http://host:port``), ``port`` (the one bound:
    viser moves to the next free port when the asked one is taken), ``player`` (:class:`LivePlayer`).
    Methods: :meth:`play`, :meth:`pause`, :meth:`set_options` (re-plan in the background),
    :meth:`stats` (the numbers shown on the page), :meth:`wait` (block until stopped), :meth:`stop`
    (also as a context manager).
    """

    def __init__(self, player: LivePlayer, faces: np.ndarray, *, frame_rate: float = 24.0, host: str = "127.0.0.1",
                 port: int = 8080, max_fps: float = 60.0, playing: bool = True, source_name: str = "source",
                 device_label: str = ""):
        import viser

        if not (np.isfinite(frame_rate) and frame_rate > 0):
            raise ValueError(f"frame_rate must be a positive number of frames per second, got {frame_rate!r}")
        if not (np.isfinite(max_fps) and max_fps > 0):
            raise ValueError(f"max_fps must be positive, got {max_fps!r}")
        self.player = player
        self.frame_rate = float(frame_rate)
        self.max_fps = float(max_fps)
        self.device_label = device_label
        self._faces = np.asarray(faces, dtype=np.uint32)
        self._time = 0.0
        self._playing = playing
        self._speed = 1.0
        self._dirty = True
        self._stop = threading.Event()
        self._stats = _Stats()
        self._error_limit = 0.25 * max(player.displacement_scale(), 1e-12)
        with _quiet():
            self.server = viser.ViserServer(host=host, port=port, label="warpwave view", verbose=False)
        self.host, self.port = host, int(self.server.get_port())
        self.url = f"http://{host}:{self.port}"
        self._build_scene(source_name)
        self._build_gui()
        self._thread = threading.Thread(target=self._loop, name="warpwave-view-loop", daemon=True)
        self._thread.start()

    # -- scene --
    def _build_scene(self, source_name: str) -> None:
        """Panels side by side in +x, each face centred on its neutral's box, all at the source's scale
        (one unit = the source neutral's height), camera on +z looking at the row."""
        p = self.player
        sc = self.server.scene
        sc.set_up_direction("+y")
        # Plain lights, no shadow passes, no environment map: under software WebGL (a browser without a
        # GPU, e.g. on a remote machine) the environment lighting cut the frames the page could draw by
        # 8x (1.7 -> 0.2 frames/s at 1280x560 on a loaded 2-core machine, bench/viewer.py's setup).
        sc.configure_default_lights(enabled=False, cast_shadow=False)
        sc.configure_environment_map(hdri=None)
        sc.add_light_hemisphere("/light/sky", sky_color=(255, 255, 255), ground_color=(120, 110, 100),
                                intensity=1.6)
        sc.add_light_directional("/light/key", intensity=1.8, position=(0.3, 0.6, 1.0))
        lo, hi = p.source_neutral.min(axis=0), p.source_neutral.max(axis=0)
        unit = 1.0 / max(float(hi[1] - lo[1]), 1e-12)
        neutrals = [p.source_neutral] + [t.neutral for t in p.targets]
        names = [source_name] + [t.name for t in p.targets]
        widths = [float(n[:, 0].max() - n[:, 0].min()) * unit for n in neutrals]
        gap = 1.2 * max(widths)
        xs = (np.arange(len(neutrals)) - (len(neutrals) - 1) / 2) * gap
        self._meshes, self._overlays = [], []
        for k, (n, name) in enumerate(zip(neutrals, names)):
            centre = (n.min(axis=0) + n.max(axis=0)) / 2
            position = np.array([xs[k], 0.0, 0.0]) - unit * centre
            mesh = sc.add_mesh_simple(f"/face{k}", n.astype(np.float32), self._faces,
                                      color=SOURCE_COLOR if k == 0 else TARGET_COLOR, scale=unit,
                                      position=tuple(position), cast_shadow=False, receive_shadow=False)
            self._meshes.append(mesh)
            sc.add_label(f"/label{k}", name, position=(float(xs[k]), -0.62, 0.0))
            if k > 0:
                # The error overlay: one point per vertex, coloured, just in front of the face (toward
                # the camera), so it does not fight the surface for depth.
                cloud = sc.add_point_cloud(
                    f"/error{k}", n.astype(np.float32), np.zeros((n.shape[0], 3), np.uint8),
                    point_size=1.6 * self._median_edge(n), point_shape="circle", precision="float32",
                    scale=unit, position=tuple(position + np.array([0.0, 0.0, 0.004])), visible=False)
                self._overlays.append(cloud)
        self.panel_x = [float(x) for x in xs]
        self.panel_unit = unit
        self.panel_centres = [(n.min(axis=0) + n.max(axis=0)) / 2 for n in neutrals]
        # Frame the row for a ~2.2:1 window whose right third holds the control panel (a fixed ~300
        # px): the row spans the left 2/3, so the camera looks at a point right of the row's centre.
        width, free = gap * len(neutrals), 0.66
        fov = np.radians(30.0)
        distance = (width / free) / 2 / (np.tan(fov / 2) * 2.2) + 0.5
        shift = (1 - free) / 2 * width / free
        self.camera = {"fov": fov, "position": (shift, 0.0, distance), "look_at": (shift, 0.0, 0.0)}
        self.server.initial_camera.fov = fov
        self.server.initial_camera.position = self.camera["position"]
        self.server.initial_camera.look_at = self.camera["look_at"]
        self.server.initial_camera.up = (0.0, 1.0, 0.0)

    def _median_edge(self, v: np.ndarray) -> float:
        f = self._faces.astype(np.int64)
        return float(np.median(np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1)))

    # -- controls --
    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.configure_theme(control_width="medium", show_logo=False, show_share_button=False)
        # gui.main_panel.dock_right()
        p = self.player
        self.gui_stats = gui.add_markdown("starting ...")
        with gui.add_folder("Playback"):
            self.gui_play = gui.add_button("Pause" if self._playing else "Play")
            self.gui_frame = gui.add_slider("frame", min=0, max=max(p.num_frames - 1, 1), step=1, initial_value=0)
            self.gui_speed = gui.add_slider("speed", min=0.1, max=4.0, step=0.1, initial_value=1.0)
        with gui.add_folder("Retargeting"):
            o = p.options
            scale_mode = o.scale if isinstance(o.scale, str) else "number"
            self.gui_scale = gui.add_dropdown("scale", ("length", "area", "number"), initial_value=scale_mode)
            self.gui_scale_value = gui.add_number("scale s", initial_value=float(p.scales[0]), min=1e-3,
                                                  max=1e3, step=0.01, disabled=scale_mode != "number")
            self.gui_frames = gui.add_dropdown("frames", FRAME_MODES, initial_value=o.frames)
            self.gui_details = gui.add_dropdown("details", DETAILS_MODES, initial_value=o.details)
        with gui.add_folder("Error overlay"):
            modes = ERROR_MODES if any(t.reference is not None for t in p.targets) else ERROR_MODES[:2]
            self.gui_error = gui.add_dropdown("error vs", modes, initial_value="off")
            self.gui_error_limit = gui.add_number("red at", initial_value=float(self._error_limit), min=0.0,
                                                  step=float(self._error_limit) / 10)

        @self.gui_play.on_click
        def _(_event) -> None:
            self._set_playing(not self._playing)

        @self.gui_frame.on_update
        def _(event) -> None:
            if event.client is None:        # our own update from the play loop
                return
            self._time = float(self.gui_frame.value)
            self._dirty = True

        @self.gui_speed.on_update
        def _(_event) -> None:
            self._speed = float(self.gui_speed.value)

        def options_changed(_event) -> None:
            self.gui_scale_value.disabled = self.gui_scale.value != "number"
            if self.gui_scale.value == "number" and self.gui_scale_value.value <= 0:
                return
            scale = self.gui_scale.value if self.gui_scale.value != "number" else float(self.gui_scale_value.value)
            self.set_options(PlanOptions(scale, self.gui_frames.value, self.gui_details.value))

        for handle in (self.gui_scale, self.gui_frames, self.gui_details):
            handle.on_update(options_changed)

        @self.gui_scale_value.on_update
        def _(event) -> None:
            if event.client is not None and self.gui_scale.value == "number":
                options_changed(event)

        @self.gui_error.on_update
        def _(_event) -> None:
            self.player.error_mode = self.gui_error.value
            for cloud in self._overlays:
                cloud.visible = self.gui_error.value != "off"
            self._dirty = True

        @self.gui_error_limit.on_update
        def _(_event) -> None:
            self._error_limit = max(float(self.gui_error_limit.value), 1e-12)
            self._dirty = True

    def play(self) -> None:
        """Start playing (as the page's Play button)."""
        self._set_playing(True)

    def pause(self) -> None:
        """Stop at the current frame (as the page's Pause button)."""
        self._set_playing(False)

    def _set_playing(self, playing: bool) -> None:
        self._playing = bool(playing)
        self.gui_play.label = "Pause" if self._playing else "Play"
        self._dirty = True

    def set_options(self, options: PlanOptions) -> None:
        """Re-plan with ``options`` in the background; the faces switch when the new plan is ready."""
        def done(o: PlanOptions) -> None:
            if isinstance(o.scale, str):
                self.gui_scale_value.value = float(self.player.scales[0])
            self._dirty = True

        self.player.replan(options, on_done=done)
        self._dirty = True

    # -- the loop --
    def _loop(self) -> None:
        period = 1.0 / self.max_fps
        last = time.perf_counter()
        last_gui = 0.0
        while not self._stop.is_set():
            now = time.perf_counter()
            dt, last = now - last, now
            if self._playing:
                self._time = (self._time + dt * self.frame_rate * self._speed) % self.player.num_frames
            if self._playing or self._dirty:
                self._dirty = False
                try:
                    self._draw()
                except Exception as e:  # keep serving the page; say what went wrong there
                    self.gui_stats.content = f"**error:** {type(e).__name__}: {e}"
                    self._playing = False
            if now - last_gui > 0.25:
                last_gui = now
                self._update_gui(now)
            rest = period - (time.perf_counter() - now)
            self._stop.wait(max(rest, 0.0005))

    def _draw(self) -> None:
        r = self.player.evaluate(self._time)
        with self.server.atomic():
            self._meshes[0].vertices = r.source.astype(np.float32)
            for k, y in enumerate(r.targets):
                y32 = np.asarray(y, dtype=np.float32)
                self._meshes[k + 1].vertices = y32
                if r.errors[k] is not None:
                    self._overlays[k].points = y32
                    self._overlays[k].colors = error_colors(r.errors[k], self._error_limit)
        self._stats.add(time.perf_counter(), r.retarget_seconds)
        self._last = r

    def _update_gui(self, now: float) -> None:
        frame = int(self._time)
        if self.gui_frame.value != frame:
            self.gui_frame.value = frame
        self.gui_stats.content = self._stats_markdown(now)

    def stats(self) -> dict:
        """The numbers the page shows: ``fps`` the frames retargeted and sent to the page per second
        (over the last second; what a browser with a GPU displays), ``retarget_ms`` the median time to
        retarget one frame onto all targets, ``frame`` / ``time`` the current (fractional) frame,
        ``playing``, ``speed``, ``frames_drawn`` (a counter), ``planning`` (a re-plan is running), ``options``
        (:class:`PlanOptions` in use) and ``max_error`` per target (None where the overlay is off)."""
        now = time.perf_counter()
        last = getattr(self, "_last", None)
        errors = [None if e is None else float(e.max()) for e in last.errors] if last is not None else []
        return {"fps": self._stats.fps(now), "retarget_ms": self._stats.ms(), "frame": int(self._time),
                "time": float(self._time), "playing": self._playing, "speed": self._speed, "frames_drawn": self._stats.frames_drawn,
                "planning": self.player.planning, "options": self.player.options, "max_error": errors}

    def _stats_markdown(self, now: float) -> str:
        s = self.stats()
        o = s["options"]
        plan = "re-planning ..." if s["planning"] else f"plan: {o.frames} frames, {o.details} details"
        if self.player.plan_error is not None:
            plan = f"re-plan failed: {self.player.plan_error}"
        scales = ", ".join(f"{v:.3f}" for v in self.player.scales)
        lines = [f"**{s['fps']:.1f} fps** sent &middot; **{s['retarget_ms']:.2f} ms** retarget/frame "
                 f"({len(self.player.targets)} targets{', ' + self.device_label if self.device_label else ''})",
                 f"frame {s['frame']} / {self.player.num_frames} &middot; {plan} &middot; s = {scales}"]
        if any(e is not None for e in s["max_error"]):
            lines.append("max error: " + ", ".join("-" if e is None else f"{e:.3g}" for e in s["max_error"]))
        return "  \n".join(lines)

    # -- lifetime --
    def wait(self) -> None:
        """Block until :meth:`stop` is called (or Ctrl-C: KeyboardInterrupt propagates)."""
        while not self._stop.wait(0.25):
            pass

    def stop(self) -> None:
        """Stop the loop and the server (idempotent)."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=5)
        with _quiet():
            self.server.stop()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
        return False


def _default_device(backend: str, device: str | None) -> str | None:
    """backend "warp" with device None: the first CUDA device when present, else Warp's cpu."""
    if backend != "warp" or device is not None:
        return device
    import warp as wp

    wp.init()
    return "cuda:0" if wp.is_cuda_available() else "cpu"


def view(source_neutral, faces, source_frames, targets, *, target_names: Sequence[str] | None = None,
         references: Sequence | None = None, remesh=None, levels: int = 3, base_faces: int | None = None,
         scale="length", frames: str = "region", details: str = "global", backend: str = "warp",
         device: str | None = None, frame_rate: float = 24.0, host: str = "127.0.0.1", port: int = 8080,
         max_fps: float = 60.0, playing: bool = True, block: bool = False) -> Viewer:
    """Open the live viewer on ``http://host:port`` (returns at once unless ``block``).

    Parameters
    ----------
    source_neutral : (V, 3) float; faces : (F, 3) int, shared by the source and every target.
    source_frames : (N, V, 3) float, or an indexable reader (:func:`warpwave.io.open_animation`).
    targets : list of (V, 3) float target neutrals (the source's topology).
    target_names : display names (default "target 1", ...).
    references : per target, None or (N, V, 3) frames to show the error against.
    remesh : a :class:`warpwave.Remesh` of ``source_neutral`` to reuse (else one is built with
        ``levels`` / ``base_faces``; seconds at ~10k vertices).
    scale, frames, details : the initial plan options (changeable on the page).
    backend, device : "warp" (default; device None: GPU when present, else Warp cpu) or "scipy".
    host : 127.0.0.1 (default) serves this machine only; anything else shares the viewer on the
        network **without authentication**.
    max_fps : cap of the displayed frames per second (frames in between the performance's are
        interpolated exactly, see the module docstring).
    block : serve until Ctrl-C, then stop.

    Raises ValueError on inconsistent inputs before any remeshing; ImportError naming the ``view``
    extra when viser is missing.
    """
    from .mesh import validate_faces, validate_vertices

    if not viser_available():
        raise ImportError("warpwave.view needs viser: pip install 'warpwave[view]'")
    options = PlanOptions(scale, frames, details)
    for name, value in (("frame_rate", frame_rate), ("max_fps", max_fps)):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.number)) or \
                not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number of frames per second, got {value!r}")
    s0 = validate_vertices(source_neutral, np.shape(source_neutral)[0], name="source_neutral", batch=False)
    f = validate_faces(faces, s0.shape[0])
    names = list(target_names) if target_names is not None else [f"target {k + 1}" for k in range(len(targets))]
    refs = list(references) if references is not None else [None] * len(targets)
    if len(names) != len(targets) or len(refs) != len(targets):
        raise ValueError(f"{len(targets)} targets but {len(names)} target_names and {len(refs)} references")
    view_targets = [ViewTarget(n, validate_vertices(t, s0.shape[0], name=f"target {k} ({n}) neutral", batch=False), r)
                    for k, (n, t, r) in enumerate(zip(names, targets, refs))]
    if len(source_frames) < 1 or np.shape(source_frames[0]) != s0.shape:
        raise ValueError(f"source_frames: need frames of shape {s0.shape}, got {len(source_frames)} frames of "
                         f"{np.shape(source_frames[0]) if len(source_frames) else None}")
    if remesh is None:
        from .remesher import remesh as make_remesh

        remesh = make_remesh(s0, f, levels=levels, base_faces=base_faces)
    elif remesh.num_original != s0.shape[0]:
        raise ValueError(f"remesh maps {remesh.num_original} original vertices, the source neutral has {s0.shape[0]}")
    device = _default_device(backend, device)
    player = LivePlayer(remesh, source_frames, view_targets, options, backend=backend, device=device)
    label = f"{backend} on {device}" if backend == "warp" else "scipy (float64)"
    viewer = Viewer(player, f, frame_rate=frame_rate, host=host, port=port, max_fps=max_fps, playing=playing,
                    device_label=label)
    if block:
        try:
            viewer.wait()
        finally:
            viewer.stop()
    return viewer


def demo_inputs(num_frames: int = 240) -> dict:
    """The keyword arguments of :func:`view` for the bundled demo: the ICT performance of
    :func:`warpwave.demo.source_animation`, the targets of :func:`warpwave.demo.make_targets` and, as
    references, ICT's own linear transfer of each (``T_0 + delta @ linear.T``, float32)."""
    from .demo import make_targets, source_animation

    frames, neutral, faces, _ = source_animation(num_frames)
    targets = make_targets(neutral)
    delta = frames - neutral[None]
    return dict(source_neutral=neutral, faces=faces, source_frames=frames,
                targets=[t.neutral for t in targets], target_names=[t.name for t in targets],
                references=[(t.neutral[None] + delta @ t.linear.T).astype(np.float32) for t in targets])
