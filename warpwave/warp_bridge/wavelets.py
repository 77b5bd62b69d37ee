"""Front ends of the plain transform: :class:`WarpWavelets` (analysis, synthesis) and
:class:`WarpSubdivision` (Butterfly subdivision)."""
from __future__ import annotations

import numpy as np
import warp as wp

from ..kernels import lifting as K
from . import schedule
from .arrays import array_kind, torch_module
from .device import warp_view
from .runner import DEFAULT_MAX_CHUNK_BYTES, _Runner


class WarpWavelets(_Runner):
    """Multi-level lifting analysis and synthesis on a Warp device (float32).

    prediction : list of n sparse (n_j, V_j) Butterfly blocks N^j (anything ``scipy.sparse.csr_matrix``
        takes); level sizes follow from the shapes: V_{j+1} = V_j + n_j.
    update : list of n sparse (V_j, n_j) lifting updates alpha^j, or None / all-zero ("lazy").
    device : "cpu" | "cuda" | "cuda:N" | None (GPU if present, else cpu).
    cpu_threads : Python threads running frame ranges at once on the cpu device (default None: one per
        available core).
    max_chunk_bytes : bound of one host/device staging buffer (default 256 MiB).
    device_chunk_frames : for inputs already on the device, run the whole launch sequence on chunks
        of this many frames (e.g. small enough for a chunk to stay in the GPU's L2 cache between
        stages); default None: all frames in one sequence.

    Coefficient layout ("flat"): the analysed positions in place, (…, V_n, 3): coarse positions at
    vertices [0, V_0), level-j details at [V_j, V_{j+1}).
    """

    def __init__(self, prediction, update=None, device=None, *, cpu_threads: int | None = None,
                 max_chunk_bytes: int = DEFAULT_MAX_CHUNK_BYTES, device_chunk_frames: int | None = None):
        super().__init__(prediction, update, device, cpu_threads, max_chunk_bytes, device_chunk_frames)
        self._analysis = schedule.analysis(self._lazy)
        self._synthesis = schedule.synthesis(self._lazy)

    def _enqueue_analyze(self, src, dst, record, slot: int = 0):
        self._run_steps(self._analysis, src, dst, self._plain, record)

    def _enqueue_synthesize(self, src, dst, record, slot: int = 0):
        self._run_steps(self._synthesis, src, dst, self._plain, record)

    def analyze_flat(self, X):
        """Positions (V_n, 3) / (F, V_n, 3) -> coefficients in the flat layout, same shape and kind."""
        v = self.num_vertices()
        return self._apply(X, v, v, "X", self._enqueue_analyze)

    def synthesize_flat(self, C):
        """Inverse of :meth:`analyze_flat`."""
        v = self.num_vertices()
        return self._apply(C, v, v, "coefficients", self._enqueue_synthesize)

    def analyze(self, X):
        """:meth:`warpwave.WaveletTransform.analyze`: X -> (coarse (…, V_0, 3), details list of (…, n_j, 3))."""
        return self.split(self.analyze_flat(X))

    def synthesize(self, coarse, details):
        """:meth:`warpwave.WaveletTransform.synthesize`: (coarse, details) -> X (…, V_n, 3)."""
        return self.synthesize_flat(self.join(coarse, details))

    def split(self, C):
        """Flat coefficients -> (coarse, [details_0, ..., details_{n-1}]) as views of ``C`` (NumPy/torch)
        or new arrays (warp, whose column slices are not contiguous)."""
        s = self.sizes
        blocks = [(0, s[0])] + [(s[j], s[j + 1]) for j in range(self.num_levels)]
        if isinstance(C, wp.array):
            parts = [self._warp_columns(C, lo, hi) for lo, hi in blocks]
        else:
            parts = [C[..., lo:hi, :] for lo, hi in blocks]
        return parts[0], parts[1:]

    def join(self, coarse, details):
        """(coarse, details) -> flat coefficients, in the kind of ``coarse``; shapes are checked."""
        if not isinstance(details, (list, tuple)) or len(details) != self.num_levels:
            got = len(details) if isinstance(details, (list, tuple)) else type(details).__name__
            raise ValueError(f"details must be a list of {self.num_levels} arrays (one per level), got {got}")
        s = self.sizes
        parts = [(coarse, s[0], "coarse")] + [(d, s[j + 1] - s[j], f"details[{j}]") for j, d in enumerate(details)]
        kind = array_kind(coarse)
        if kind == "warp":
            return self._warp_join(parts)
        shapes = [tuple(p.shape) for p, _, _ in parts]
        for (p, v, name), shape in zip(parts, shapes):
            if len(shape) != len(shapes[0]) or tuple(shape[:-2]) != tuple(shapes[0][:-2]) or shape[-2:] != (v, 3):
                lead = "" if len(shapes[0]) == 2 else f"{shapes[0][0]}, "
                raise ValueError(f"{name} must have shape ({lead}{v}, 3), got {shape}")
        if kind == "torch":
            torch = torch_module()
            return torch.cat([torch.as_tensor(p).to(coarse.device, torch.float32) for p, _, _ in parts], dim=-2)
        return np.concatenate([np.asarray(p, dtype=np.float32) for p, _, _ in parts], axis=-2)

    def _warp_columns(self, C: wp.array, lo: int, hi: int) -> wp.array:
        src, frames, single, vec_style = warp_view(C, self.num_vertices(), "coefficients", self.device)
        dst = wp.empty((frames, hi - lo), dtype=wp.vec3, device=self.device)
        self._launch(K.copy_columns, frames, hi - lo, src=src, src_col=lo, dst=dst, dst_col=0)
        if not vec_style:
            dst = dst.view(wp.float32)
        return dst[0] if single else dst

    def _warp_join(self, parts) -> wp.array:
        views = [warp_view(p, v, name, self.device) for p, v, name in parts]
        frames, single, vec_style = views[0][1], views[0][2], views[0][3]
        for (_, f, sg, _), (_, _, name) in zip(views, parts):
            if f != frames or sg != single:
                raise ValueError(f"{name} has {f} frames, coarse has {frames}: all blocks need the same F")
        out = wp.empty((frames, self.num_vertices()), dtype=wp.vec3, device=self.device)
        for (a, _, _, _), lo in zip(views, [0] + self.sizes[:-1]):
            self._launch(K.copy_columns, frames, a.shape[1], src=a, src_col=0, dst=out, dst_col=lo)
        if not vec_style:
            out = out.view(wp.float32)
        return out[0] if single else out


class WarpSubdivision(_Runner):
    """Butterfly subdivision on a Warp device: ``X[V_j:V_{j+1}] = N^j X[:V_j]`` for j = 0..n-1.

    prediction : list of n sparse (n_j, V_j) blocks N^j; other arguments as :class:`WarpWavelets`.
    """

    def __init__(self, prediction, device=None, *, cpu_threads: int | None = None,
                 max_chunk_bytes: int = DEFAULT_MAX_CHUNK_BYTES, device_chunk_frames: int | None = None):
        super().__init__(prediction, None, device, cpu_threads, max_chunk_bytes, device_chunk_frames)

    def _enqueue(self, src, dst, record, slot: int = 0):
        f = src.shape[0]
        self._launch(K.copy_columns, f, self.sizes[0], record, src=src, src_col=0, dst=dst, dst_col=0)
        for lv in self.levels:
            self._launch(K.subdivide_predict, f, lv.n_new, record, dst=dst, lv=lv.table)

    def subdivide(self, coarse):
        """Base positions (V_0, 3) / (F, V_0, 3) -> finest positions (V_n, 3) / (F, V_n, 3), same kind."""
        return self._apply(coarse, self.sizes[0], self.num_vertices(), "coarse", self._enqueue)
