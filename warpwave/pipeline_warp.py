"""Warp bridge of :class:`warpwave.pipeline.FaceRetargeter` (backend="warp", float32).

Tables (S_s, T_s, T_t, C as CSR, the two neutrals, the residual maps) are uploaded once. A chunk of
frames runs four stages on the device (kernels/topology.py and the fine retarget of
:class:`warpwave.warp_backend.WarpRetargetPipeline`, built with zero neutrals so that it works at
displacement scale)::

    sample_displacement  d = S_s (X - X0)          (c, V_n)
    residual             r = (X - X0) - T_s d      (c, V_s)
    fine retarget        e = retarget(d)            (c, V_n)
    compose_output       Y = Y0 + (1 - w)(T_t e + M C r) + w K C D     (c, V_t)

NumPy frames go to the device a chunk at a time (bounded memory); on the cpu device the chunks run on
one Python thread per core (a Warp cpu launch uses one core and releases the GIL). ``warp.array``
inputs on the pipeline's device stay there; torch tensors go through ``wp.from_torch``.
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import warp as wp

from .kernels import topology as K
from .warp_backend import WarpRetargetPipeline, _available_cores, _csr, _upload_csr, resolve_device

__all__ = ["WarpFacePipeline"]

DEFAULT_CHUNK_BYTES = 64 << 20


def _table(m, device) -> tuple:
    """A sparse map as the kernels' CSR table on ``device``: the bridge's canonical CSR (sorted, zeros
    dropped, finite) uploaded as (indptr int32, indices int32, weights float32)."""
    return _upload_csr(_csr(m, m.shape, "map"), device)


class WarpFacePipeline:
    """Device tables and launches of one :class:`~warpwave.pipeline.FaceRetargeter`."""

    def __init__(self, pipeline, device=None, cpu_threads: int | None = None,
                 max_chunk_bytes: int = DEFAULT_CHUNK_BYTES):
        self.device = resolve_device(device)
        dev = self.device
        src, tgt = pipeline.source, pipeline.target
        plan = pipeline.retargeter.plan
        self.vs, self.vt, self.vn = pipeline.num_source_vertices, pipeline.num_target_vertices, src.num_fine
        zeros = np.zeros((self.vn, 3))
        self.fine = WarpRetargetPipeline(plan.prediction, plan.update, plan.coefficient_maps, zeros, zeros,
                                         device=dev, details_identity_from=plan.identity_from,
                                         cpu_threads=1)
        self.S_s, self.T_s, self.T_t = _table(src.S, dev), _table(src.T, dev), _table(tgt.T, dev)
        self.C = _table(pipeline.source_map, dev)
        self.x0 = wp.array(pipeline._x0.astype(np.float32), dtype=wp.vec3, device=dev)
        self.y0 = wp.array(pipeline._y0.astype(np.float32), dtype=wp.vec3, device=dev)
        self.add_residual = int(pipeline.residual)
        maps = pipeline.residual_maps
        if maps is None:
            maps = np.broadcast_to(np.eye(3), (self.vt, 3, 3))
        self.maps = wp.array(np.ascontiguousarray(maps, dtype=np.float32), dtype=wp.mat33, device=dev)
        w = pipeline.contact_weights
        self.add_contact = int(w is not None)
        self.contact = wp.array((w if w is not None else np.zeros(1)).astype(np.float32), dtype=wp.float32,
                                device=dev)
        k = pipeline.contact_maps if w is not None else np.eye(3)[None]
        self.contact_maps = wp.array(np.ascontiguousarray(k, dtype=np.float32), dtype=wp.mat33, device=dev)
        if cpu_threads is None:
            cpu_threads = _available_cores()
        self.cpu_threads = max(1, int(cpu_threads))
        self.chunk = max(1, max_chunk_bytes // (12 * max(self.vs, self.vt, self.vn) * 4))
        self._pool = None
        self._preview = None
        wp.load_module(K, device=dev)

    # -- one chunk on the device ------------------------------------------------------------------
    def _run(self, x: wp.array, out: wp.array) -> None:
        """x (c, V_s) vec3 -> out (c, V_t) vec3, both on the device."""
        c, dev = x.shape[0], self.device
        if c == 0:
            return
        d = wp.empty((c, self.vn), dtype=wp.vec3, device=dev)
        wp.launch(K.sample_displacement, dim=(c, self.vn), inputs=[x, self.x0, *self.S_s, d], device=dev)
        r = wp.empty((c, self.vs), dtype=wp.vec3, device=dev)
        if self.add_residual:
            wp.launch(K.residual, dim=(c, self.vs), inputs=[x, self.x0, *self.T_s, d, r], device=dev)
        e = self.fine.retarget(d)
        wp.launch(K.compose_output, dim=(c, self.vt),
                  inputs=[self.y0, *self.T_t, e, *self.C, r, self.add_residual, self.maps, x, self.x0, self.contact,
                          self.contact_maps, self.add_contact, out],
                  device=dev)

    # -- array kinds ------------------------------------------------------------------------------
    def retarget(self, frames):
        """(V_s, 3) / (F, V_s, 3) -> (V_t, 3) / (F, V_t, 3) float32, in the input's kind."""
        if isinstance(frames, wp.array):
            return self._retarget_warp(frames)
        torch = _torch_module(frames)
        if torch is not None:
            single = frames.ndim == 2
            t = frames.detach().to(dtype=torch.float32).contiguous().reshape(-1, self.vs, 3)
            y = self._retarget_warp(wp.from_torch(t.to(wp.device_to_torch(self.device)), dtype=wp.vec3))
            out = wp.to_torch(y).to(frames.device)
            return out[0] if single else out
        x = np.asarray(frames)
        if not (np.issubdtype(x.dtype, np.floating) or np.issubdtype(x.dtype, np.integer)):
            raise ValueError(f"frames must be a real array, got dtype {x.dtype}")
        single = x.ndim == 2
        if x.shape[-2:] != (self.vs, 3) or x.ndim not in (2, 3):
            raise ValueError(f"frames must have shape ({self.vs}, 3) or (F, {self.vs}, 3), got {x.shape}")
        x = x.reshape(-1, self.vs, 3)
        out = np.empty((x.shape[0], self.vt, 3), dtype=np.float32)
        spans = [(a, min(a + self.chunk, len(x))) for a in range(0, len(x), self.chunk)]
        if self.device.is_cpu and len(x) > 1 and self.cpu_threads > 1:
            # At least one span per thread, so both cores work on a batch of any size.
            n = max(len(spans), min(self.cpu_threads, len(x)))
            bounds = np.linspace(0, len(x), n + 1).round().astype(int)
            spans = [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
            if self._pool is None:
                self._pool = ThreadPoolExecutor(max_workers=self.cpu_threads)
            for fut in [self._pool.submit(self._numpy_span, x, out, a, b) for a, b in spans]:
                fut.result()
        else:
            for a, b in spans:
                self._numpy_span(x, out, a, b)
        return out[0] if single else out

    def _numpy_span(self, x, out, a, b):
        xin = wp.array(np.ascontiguousarray(x[a:b], dtype=np.float32), dtype=wp.vec3, device=self.device)
        if self.device.is_cpu:
            self._run(xin, wp.array(out[a:b], dtype=wp.vec3, device="cpu", copy=False))
        else:
            y = wp.empty((b - a, self.vt), dtype=wp.vec3, device=self.device)
            self._run(xin, y)
            out[a:b] = y.numpy()

    def _retarget_warp(self, a: wp.array):
        if a.device != self.device:
            raise ValueError(f"frames are on device {a.device}, this pipeline runs on {self.device}")
        vec_style = a.dtype == wp.vec3
        if not vec_style:
            if a.dtype != wp.float32 or a.shape[-2:] != (self.vs, 3):
                raise ValueError(f"frames must be a warp vec3 array (F, {self.vs}) or float32 (F, {self.vs}, 3), "
                                 f"got dtype {a.dtype} shape {a.shape}")
            a = a.reshape((-1, self.vs, 3)).view(wp.vec3) if a.ndim == 3 else a.reshape((1, self.vs, 3)).view(wp.vec3)
        single = a.ndim == 1
        if single:
            a = a.reshape((1, self.vs))
        if a.shape[1] != self.vs:
            raise ValueError(f"frames must have {self.vs} vertices, got shape {a.shape}")
        out = wp.empty((a.shape[0], self.vt), dtype=wp.vec3, device=self.device)
        for s in range(0, a.shape[0], self.chunk):
            self._run(a[s:s + self.chunk], out[s:s + self.chunk])
        if vec_style:
            return out[0] if single else out
        res = out.view(wp.float32)
        return res.reshape((self.vt, 3)) if single else res

    def preview(self, frame):
        """One (V_s, 3) frame -> (V_t, 3): buffers allocated once and reused."""
        if isinstance(frame, wp.array) or _torch_module(frame) is not None:
            return self.retarget(frame)
        x = np.asarray(frame)
        if x.shape != (self.vs, 3) or not (np.issubdtype(x.dtype, np.floating) or np.issubdtype(x.dtype, np.integer)):
            raise ValueError(f"frame must be a real array of shape ({self.vs}, 3), got {x.dtype} {x.shape}")
        p = self._preview
        if p is None:
            pinned = self.device.is_cuda
            p = self._preview = {
                "h_in": wp.zeros((1, self.vs), dtype=wp.vec3, device="cpu", pinned=pinned),
                "h_out": wp.zeros((1, self.vt), dtype=wp.vec3, device="cpu", pinned=pinned),
                "d_in": wp.zeros((1, self.vs), dtype=wp.vec3, device=self.device),
                "d_out": wp.zeros((1, self.vt), dtype=wp.vec3, device=self.device)}
        np.copyto(p["h_in"].numpy()[0], x, casting="unsafe")
        if self.device.is_cpu:
            self._run(p["h_in"], p["h_out"])
        else:
            wp.copy(p["d_in"], p["h_in"])
            self._run(p["d_in"], p["d_out"])
            wp.copy(p["h_out"], p["d_out"])
            wp.synchronize_device(self.device)
        return p["h_out"].numpy()[0].copy()


def _torch_module(x):
    import sys
    torch = sys.modules.get("torch")
    return torch if torch is not None and isinstance(x, torch.Tensor) else None
