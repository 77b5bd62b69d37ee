"""A stand-in for the CUDA calls of warp_bridge/pinned.py and graphs.py, so their ordering runs on a
machine without a GPU: streams are queues of deferred work, an event is a position in a stream, a
captured graph is a list of work put on a stream at launch; device buffers are warp cpu arrays.

``mode="lazy"``: device work runs only when the host waits for it (an event, a stream), so a host read
of a pinned buffer before its DMA was waited for sees the old data. ``mode="eager"``: device work runs
the moment it is enqueued (after the work it waits for), and the host copies on pool threads each take
a random few ms, so a DMA issued before the host finished with its buffer lands in the middle of that
copy. Either way a missing wait changes the result; the real order is somewhere in between.
"""
from __future__ import annotations

import random
import threading
import time
import types

import numpy as np
import warp as wp


class FakeCuda:
    """The fakes of one run: ``device`` (is_cuda, its stream), ``wp`` (warp with the CUDA calls
    replaced) and ``np`` (NumPy with a slow copyto in eager mode), to patch into the modules."""

    def __init__(self, mode: str):
        self.mode, self.lock, self.capture = mode, threading.RLock(), None
        self.rand = random.Random(0)
        fake = self

        class Stream:
            def __init__(self, device=None):
                self.ops, self.done = [], 0

            def push(self, op):
                with fake.lock:
                    self.ops.append(op)
                    if fake.mode == "eager":
                        self.run_to(len(self.ops))

            def run_to(self, n):
                """Run this stream's work up to position n (and what it waits for)."""
                with fake.lock:
                    while self.done < n:
                        kind, arg = self.ops[self.done]
                        self.done += 1
                        if kind == "run":
                            arg()
                        elif kind == "wait" and arg[0] is not None:
                            arg[0].run_to(arg[1])

            def record_event(self, ev=None, external=False):
                ev = ev or Event()
                if fake.capture is not None:
                    fake.capture.append(("record", ev))
                else:
                    ev.pos = (self, len(self.ops))
                return ev

            def wait_event(self, ev):
                self.push(("wait", ev.pos))

        class Event:
            def __init__(self, device=None):
                self.pos = (None, 0)

        class Device:
            is_cuda, is_cpu = True, False

            def __init__(self):
                self.stream = Stream()

        class Capture:
            def __init__(self, device=None):
                self.graph = None

            def __enter__(self):
                fake.capture = []
                return self

            def __exit__(self, *exc):
                self.graph, fake.capture = fake.capture, None

        self.Stream, self.device = Stream, Device()
        w = types.SimpleNamespace(**{k: getattr(wp, k) for k in dir(wp) if not k.startswith("__")})
        w.Stream, w.Event, w.ScopedCapture = Stream, Event, Capture
        w.ScopedDevice = lambda d: _NoScope()
        w.get_stream = lambda d=None: self.device.stream
        w.copy, w.capture_launch = self.copy, self.capture_launch
        w.synchronize_event = lambda ev: ev.pos[0] is not None and ev.pos[0].run_to(ev.pos[1])
        w.synchronize_stream = lambda s: s.run_to(len(s.ops))
        w.empty = lambda *a, **kw: wp.empty(*a, **_on_cpu(kw))
        w.zeros = lambda *a, **kw: wp.zeros(*a, **_on_cpu(kw))
        self.wp = w
        n = types.SimpleNamespace(**{k: getattr(np, k) for k in dir(np) if not k.startswith("__")})
        n.copyto = self.copyto
        self.np = n

    def enqueue(self, op):
        """Device work ``op()`` on the current stream, or into the graph being captured."""
        if self.capture is not None:
            self.capture.append(("run", op))
        else:
            self.device.stream.push(("run", op))

    def copy(self, dst, src, dest_offset=0, src_offset=0, count=0, stream=None):
        def run():
            wp.copy(dst, src, dest_offset, src_offset, count)
        if self.capture is not None:
            self.capture.append(("run", run))
        else:
            (stream or self.device.stream).push(("run", run))

    def capture_launch(self, graph, stream=None):
        stream = stream or self.device.stream
        for kind, arg in graph:
            if kind == "record":
                stream.record_event(arg)
            else:
                stream.push((kind, arg))

    def copyto(self, dst, src, **kw):
        if self.mode == "eager" and threading.current_thread() is not threading.main_thread():
            time.sleep(self.rand.uniform(0, 0.004))       # a pool copy still running when the DMA lands
        np.copyto(dst, src, **kw)

    def finish(self, *streams):
        for s in (self.device.stream, *streams):
            s.run_to(len(s.ops))


class _NoScope:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def _on_cpu(kw: dict) -> dict:
    kw = dict(kw)
    kw.pop("pinned", None)
    kw["device"] = "cpu"
    return kw
