"""The preview's one-frame buffers and, on CUDA, its captured graphs (made on first use, then reused).

A preview frame on CUDA replays one CUDA graph: for host frames the copy into the device, the whole
launch sequence and the copy back through pinned buffers; for device frames the launch sequence
between two captured device buffers (the frame is copied in and the result out around the replay, so
the graph's buffer addresses never change). On cpu the launches are recorded once (``Launch``
commands) and replayed, which skips the per-launch argument packing.
"""
from __future__ import annotations

import numpy as np
import warp as wp


class PreviewGraphs:
    """Preview state of one pipeline of ``v`` vertices; ``enqueue(src (1, v), dst (1, v), record)``
    enqueues (``record`` None) or records (``record`` a list) the launches of one frame."""

    def __init__(self, device, v: int, enqueue):
        self.device, self.v, self.enqueue = device, v, enqueue
        self._cache = {}

    def run_host(self, x: np.ndarray) -> np.ndarray:
        """One checked (v, 3) real host frame -> a new (v, 3) float32 array (waits for the result)."""
        p = self.host()
        np.copyto(p["h_in"], x, casting="unsafe")
        if self.device.is_cpu:
            for cmd in p["cmds"]:
                cmd.launch()
        else:
            wp.capture_launch(p["graph"])
            wp.synchronize_stream(wp.get_stream(self.device))
        return p["h_out"].copy()

    def host(self) -> dict:
        """Host buffers (pinned on CUDA) with (v, 3) NumPy views; cpu: the recorded launches; CUDA: the
        device buffers and the graph of copy in, launches, copy out."""
        p = self._cache.get("host")
        if p is not None:
            return p
        v = self.v
        pinned = self.device.is_cuda
        h_in = wp.zeros((1, v), dtype=wp.vec3, device="cpu", pinned=pinned)
        h_out = wp.zeros((1, v), dtype=wp.vec3, device="cpu", pinned=pinned)
        p = {"h_in_wp": h_in, "h_out_wp": h_out, "h_in": h_in.numpy()[0], "h_out": h_out.numpy()[0]}
        if self.device.is_cpu:
            p["cmds"] = []
            self.enqueue(h_in, h_out, p["cmds"])
        else:
            d_in = wp.zeros((1, v), dtype=wp.vec3, device=self.device)
            d_out = wp.zeros((1, v), dtype=wp.vec3, device=self.device)
            with wp.ScopedDevice(self.device), wp.ScopedCapture(device=self.device) as cap:
                wp.copy(d_in, h_in)
                self.enqueue(d_in, d_out, None)
                wp.copy(h_out, d_out)
            p.update(d_in=d_in, d_out=d_out, graph=cap.graph)
        self._cache["host"] = p
        return p

    def device_step(self):
        """(CUDA) An enqueue-style ``run(src (1, v), dst (1, v), *_)`` for a device-resident frame: copy
        into the captured input buffer, replay the captured graph, copy out (all on the device)."""
        p = self._cache.get("device")
        v = self.v
        if p is None:
            d_in = wp.zeros((1, v), dtype=wp.vec3, device=self.device)
            d_out = wp.zeros((1, v), dtype=wp.vec3, device=self.device)
            with wp.ScopedDevice(self.device), wp.ScopedCapture(device=self.device) as cap:
                self.enqueue(d_in, d_out, None)
            p = self._cache["device"] = {"d_in": d_in, "d_out": d_out, "graph": cap.graph}

        def run(src, dst, *_):      # src (1, v), dst (1, v) on the device, one frame
            wp.copy(p["d_in"], src)
            wp.capture_launch(p["graph"])
            wp.copy(dst, p["d_out"])

        return run
