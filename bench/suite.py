"""The benchmark suite behind :mod:`bench.run`: sections, budget rules, results, table and plot.

Results are plain dicts (JSON-ready) collected in ``Suite.results``:

- ``meta``: machine, versions, settings, load average;
- ``workloads``: sizes and remesh times;
- ``precompute``: Retargeter construction (SciPy), Warp pipelines, deformation-transfer factorisation,
  composed-operator build (nnz, density);
- ``batch``: one row per (workload, path, frames): median seconds, frames/s, us/frame, and for the
  device paths the bandwidth floor and achieved / floor;
- ``preview``: one-frame latency per path;
- ``stages``: analysis and synthesis alone;
- ``scaling_vertices``: us/frame against the vertex count (prefix levels of the production remesh);
- ``roofline``: measured copy bandwidth per device;
- ``cpu_threads``: whether a Warp cpu launch uses more than one core, and the 2-thread speed-up;
- ``peer``: Butterfly subdivision, PyMeshLab vs warpwave;
- ``long_animation``: optional streamed run with peak RSS;
- ``not_available``: every path that could not run, with the reason.
"""
from __future__ import annotations

import datetime as _dt
import gc
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from . import paths as P
from .timing import NotAvailable, command_line, cpu_ratio, measure

_ROOT = Path(__file__).resolve().parents[1]


def _kernels_shim():
    """Make ``warpwave.kernels`` importable from a plain checkout on PYTHONPATH (the wheel maps the
    top-level ``kernels/`` folder to it; an editable install does too)."""
    try:
        import warpwave.kernels  # noqa: F401
    except ImportError:
        import kernels
        sys.modules["warpwave.kernels"] = kernels


def settings(args) -> SimpleNamespace:
    """Frame counts, caps and budgets from the command line (see :func:`bench.run.parse_args`)."""
    devices = {"cpu": ["cpu"], "cuda": ["cuda"], "all": ["cpu", "cuda"]}[args.device]
    cuda = "cuda" in devices
    if args.quick:
        c = dict(paper=dict(levels=2, base_faces=90), production=dict(levels=3, base_faces=90),
                 frames={"paper": [1, 10], "production": [1, 4]}, scale_frames=4, scale_levels=[1, 2, 3],
                 stage_frames={"paper": 10, "production": 4}, budget=0.05, min_repeats=1, max_repeats=3,
                 preview_repeats=20, cap_s=5.0, host_cap_s=5.0, host_frames_cap=10, host_stage_frames={'paper': 10, 'production': 4}, host_max_frames=10, dt_frames=2, operator_max_vertices=2000,
                 operator_frames=4, peer_frames=4, dt_max_vertices=2000, copy_bytes=16 << 20)
    else:
        full = args.full
        if cuda:
            paper_f = [1, 100, 1000, 10000, 100000] if full else [1, 100, 1000, 10000]
            prod_f = [1, 100, 1000, 10000] if full else [1, 100, 1000]
            stage = {"paper": 10000, "production": 1000}
            scale_frames = 1000
        else:
            paper_f = [1, 100, 1000, 10000] if full else [1, 100, 1000]
            prod_f = [1, 100, 1000] if full else [1, 100]
            stage = {"paper": 1000, "production": 100}
            scale_frames = 100
        c = dict(paper=dict(levels=3, base_faces=90), production=dict(levels=5, base_faces=90),
                 frames={"paper": paper_f, "production": prod_f}, scale_frames=scale_frames,
                 scale_levels=[1, 2, 3, 4, 5], stage_frames=stage, budget=1.0, min_repeats=3, max_repeats=30,
                 preview_repeats=2000, cap_s=30.0 if cuda else 20.0,
                 host_cap_s=10.0 if cuda else 20.0, host_frames_cap=100 if cuda else 1000,
                 host_stage_frames={'paper': 1000, 'production': 100},
                 host_max_frames=1000 if not full or not cuda else 1000, dt_frames=32,
                 operator_max_vertices=10000, operator_frames=100, dt_max_vertices=25000, peer_frames=100, copy_bytes=1 << 30)
    if args.budget is not None:
        c["budget"] = float(args.budget)
    if args.no_operator:
        c["operator_max_vertices"] = 0
    return SimpleNamespace(devices=devices, quick=args.quick, full=args.full, device_arg=args.device,
                           long_frames=int(args.long), **c)


def _versions() -> dict:
    out = {"python": platform.python_version()}
    for name in ("numpy", "scipy", "warp", "cupy", "torch", "pymeshlab", "matplotlib"):
        mod = sys.modules.get(name)
        if mod is None:
            try:
                mod = __import__(name)
            except Exception:  # noqa: BLE001 - optional packages may fail to import in many ways
                continue
        out[name] = str(getattr(mod, "__version__", "?"))
    return out


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=_ROOT, capture_output=True, text=True,
                             timeout=10).stdout.strip()
        return out if len(out) == 40 else None
    except (OSError, subprocess.SubprocessError):
        return None


class Suite:
    """Runs every section for the settings ``cfg``; ``log`` receives progress lines."""

    def __init__(self, cfg: SimpleNamespace, log=print, checkpoint: Path | None = None):
        self.cfg = cfg
        self.log = log
        self.checkpoint = checkpoint            # JSON rewritten after every section (partial runs keep data)
        self.results = {k: [] for k in ("precompute", "batch", "preview", "stages", "scaling_vertices",
                                        "not_available")}
        self.results.update(meta={}, workloads={}, roofline={}, cpu_threads={}, peer={}, long_animation={})
        self.w = {}
        self.rt = {}

    # -- bookkeeping --------------------------------------------------------------------------------
    def _missing(self, section: str, what: str, exc) -> None:
        self.results["not_available"].append({"section": section, "path": what, "reason": str(exc)})
        self.log(f"  not available: {section} / {what}: {exc}")

    def _measure(self, fn, sync=None, warmup=1, **kw):
        c = self.cfg
        kw.setdefault("budget_s", c.budget)
        kw.setdefault("min_repeats", c.min_repeats)
        kw.setdefault("max_repeats", c.max_repeats)
        return measure(fn, sync=sync, warmup=warmup, **kw)

    # -- sections -----------------------------------------------------------------------------------
    def run(self) -> None:
        _kernels_shim()
        t0 = time.perf_counter()
        steps = [self._meta, self._workloads]
        steps += [lambda n=n: self._precompute(n) for n in ("paper", "production")]
        steps += [lambda n=n: self._batch(n) for n in ("paper", "production")]
        for n in ("paper", "production"):
            steps += [lambda n=n: self._preview(n), lambda n=n: self._stages(n)]
        steps += [self._scaling, self._roofline, self._cpu_threads, self._peer]
        if self.cfg.long_frames:
            steps.append(self._long)
        for step in steps:
            step()
            if self.checkpoint is not None:
                self.results["meta"]["total_s"] = time.perf_counter() - t0
                self.write_json(self.checkpoint)
        self.results["meta"]["total_s"] = time.perf_counter() - t0
        self.results["meta"]["loadavg_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None

    def _meta(self) -> None:
        c = self.cfg
        meta = dict(date=_dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                    command=command_line("python -m bench.run"), cpu=_cpu_name(),
                    cpu_count=os.cpu_count(), platform=platform.platform(), git_commit=_git_commit(),
                    loadavg_start=list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
                    devices=c.devices, settings={k: v for k, v in vars(c).items()})
        meta["versions"] = _versions()
        if "cuda" in c.devices:
            if P.cuda_available():
                import warp as wp
                d = wp.get_device("cuda")
                meta["gpu"] = d.name
                meta["gpu_memory_gib"] = round(d.total_memory / 2**30, 1)
            else:
                meta["gpu"] = None
                self._missing("meta", "cuda", "no CUDA device visible to Warp")
        self.results["meta"] = meta
        self.log(f"bench on {meta['cpu']} ({meta['cpu_count']} cpus), gpu {meta.get('gpu')}, devices {c.devices}")

    def _workloads(self) -> None:
        from .workloads import remeshed_workload
        for name in ("paper", "production"):
            spec = getattr(self.cfg, name)
            w, _ = remeshed_workload(name, spec["levels"], spec["base_faces"])
            self.w[name] = w
            self.results["workloads"][name] = w.info
            self.log(f"workload {name}: {w.info['vertices']} vertices, {w.info['faces']} faces, "
                     f"{w.info['levels']} levels on {w.info['base_faces']} base faces; remesh {w.info['remesh_s']:.1f} s")

    def _precompute(self, name: str) -> None:
        import warpwave as ww
        w = self.w[name]
        t = time.perf_counter()
        rt = ww.Retargeter(w.hierarchy, w.source_neutral, w.target_neutral)
        ctor = time.perf_counter() - t
        rec = dict(workload=name, vertices=w.num_vertices, remesh_s=w.info["remesh_s"], retargeter_scipy_s=ctor)
        self.rt[name] = {"scipy": rt, "pipes": {}}
        for dev in self.cfg.devices:
            for threads in ((1, 2) if dev == "cpu" else (1,)):
                try:
                    t = time.perf_counter()
                    pipe = P.pipeline(rt.plan, dev, threads)
                    P.warp_sync(dev)()
                    rec[f"warp_pipeline_{dev}_{threads}t_s"] = time.perf_counter() - t
                    self.rt[name]["pipes"][(dev, threads)] = pipe
                except NotAvailable as exc:
                    self._missing("precompute", f"warp {dev} pipeline ({threads} threads)", exc)
        if w.num_vertices > self.cfg.dt_max_vertices:
            self._missing("precompute", "deformation transfer",
                          f"not run: Vn={w.num_vertices} > {self.cfg.dt_max_vertices} (its sparse factorisation "
                          "took 132 s at Vn=81534 on the 2-core CPU, and 1.2 s per frame)")
        else:
            try:
                t = time.perf_counter()
                dt = P.DeformationTransferPath(w, rt.scale, max_frames=self.cfg.dt_frames)
                rec["deformation_transfer_setup_s"] = time.perf_counter() - t
                self.rt[name]["dt"] = dt
            except Exception as exc:  # noqa: BLE001 - a baseline failing must not stop the bench
                self._missing("precompute", "deformation transfer", exc)
        if w.num_vertices <= self.cfg.operator_max_vertices:
            t = time.perf_counter()
            L, offset = rt.linear_operator()
            rec.update(operator_build_s=time.perf_counter() - t, operator_nnz=int(L.nnz),
                       operator_density=float(L.nnz) / (L.shape[0] * L.shape[1]))
            self.rt[name]["operator"] = (L.astype(np.float32), offset)      # float32 like the Warp path
            del L
        else:
            self._missing("precompute", "composed operator",
                          f"not built: Vn={w.num_vertices} > {self.cfg.operator_max_vertices} "
                          "(the composed map is nearly dense; see the paper-scale density)")
        self.results["precompute"].append(rec)
        self.log(f"precompute {name}: " + ", ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}"
                                                     for k, v in rec.items() if k != "workload"))

    def _paths(self, name: str) -> list:
        """Batch paths for workload ``name`` (each may be missing)."""
        c, w, r = self.cfg, self.w[name], self.rt[name]
        host_cap = c.host_max_frames if "cuda" in c.devices else None
        out = []

        def add(label, make):
            try:
                out.append(make())
            except NotAvailable as exc:
                self._missing("batch", label, exc)

        add("scipy reference", lambda: P.ScipyReference(r["scipy"], max_frames=host_cap))
        for (dev, threads), pipe in r["pipes"].items():
            if dev == "cpu":
                add(f"warp cpu {threads}t", lambda pipe=pipe, t=threads: P.WarpBatch(pipe, "cpu", t))
            else:
                add(f"warp {dev} numpy", lambda pipe=pipe, dev=dev: P.WarpBatch(pipe, dev))
                add(f"warp {dev} device", lambda pipe=pipe, dev=dev: P.WarpDeviceBatch(pipe, dev))
                add("copy h2d", lambda dev=dev: P.CopyOnly(dev, "h2d"))
                add("copy d2h", lambda dev=dev: P.CopyOnly(dev, "d2h"))
        if "cuda" in c.devices and not any(d != "cpu" for d, _ in r["pipes"]):
            self._missing("batch", "warp cuda", "no CUDA pipeline (see precompute)")
        add("numpy delta transfer", lambda: P.DeltaTransfer(w, r["scipy"].scale, max_frames=host_cap or None))
        if "dt" in r:
            out.append(r["dt"])
        if "operator" in r:
            L, off = r["operator"]
            add("composed operator scipy", lambda: P.ScipyOperator(L, off, max_frames=c.operator_frames))
            add("composed operator numpy dense", lambda: P.NumpyDenseOperator(L, off, max_frames=c.operator_frames))
            if "cuda" in c.devices:
                add("composed operator cupy", lambda: P.CupyOperator(L, off))
                add("composed operator cupy dense", lambda: P.CupyDenseOperator(L, off))
        return out

    def _batch(self, name: str) -> None:
        c, w = self.cfg, self.w[name]
        counts = c.frames[name]
        X = w.frames(max(counts))
        self.log(f"batch {name}: frames {counts}")
        for path in self._paths(name):
            last = None
            for F in counts:
                row = dict(workload=name, vertices=w.num_vertices, path=path.name, device=path.device, frames=F)
                if path.max_frames is not None and F > path.max_frames:
                    continue
                projected = None if last is None else last[1] * F / last[0]
                cap = c.host_cap_s if path.device == "host" else c.cap_s
                if projected is not None and projected > cap:
                    row.update(status="skipped", note=f"projected {projected:.1f} s per call > cap {cap} s")
                    self.results["batch"].append(row)
                    continue
                try:
                    fn = path.bind(X[:F])
                except NotAvailable as exc:
                    self._missing("batch", path.name, exc)
                    break
                warm = 0 if (projected is not None and projected > 2.0) else 1
                extra = dict(min_repeats=1) if (projected is not None and projected > 5.0) else {}
                m = self._measure(fn, sync=path.sync, warmup=warm, **extra)
                last = (F, m["median_s"])
                row.update(status="ok", **m, frames_per_s=F / m["median_s"], us_per_frame=1e6 * m["median_s"] / F)
                self.results["batch"].append(row)
                self.log(f"  {path.name:55s} F={F:>6d}  {m['median_s'] * 1e3:10.2f} ms  "
                         f"{row['frames_per_s']:12.0f} frames/s")
            path._hold = None
            gc.collect()
        del X
        gc.collect()

    def _preview(self, name: str) -> None:
        c, w, r = self.cfg, self.w[name], self.rt[name]
        one = np.ascontiguousarray(w.frames(1, start=17)[0])
        kw = dict(budget_s=max(c.budget, 0.05), max_repeats=c.preview_repeats, min_repeats=c.min_repeats)

        def rec(path, device, fn, sync=None):
            m = self._measure(fn, sync=sync, warmup=3, **kw)
            self.results["preview"].append(dict(workload=name, vertices=w.num_vertices, path=path, device=device,
                                                **m, median_us=1e6 * m["median_s"], p90_us=1e6 * m["p90_s"]))
            self.log(f"  preview {name:10s} {path:45s} {1e6 * m['median_s']:10.1f} us (p90 {1e6 * m['p90_s']:.1f})")

        rec("scipy reference, numpy in/out", "host", lambda: r["scipy"].retarget(one))
        for (dev, threads), pipe in r["pipes"].items():
            if threads != 1:
                continue
            rec(f"warp {dev} preview, numpy in/out", dev, lambda pipe=pipe: pipe.preview(one))
            if dev != "cpu":
                import warp as wp
                d_one = wp.array(one, dtype=wp.vec3, device=dev)
                rec(f"warp {dev} preview, device in/out", dev, lambda pipe=pipe, d=d_one: pipe.preview(d),
                    sync=P.warp_sync(dev))
        rec("numpy delta transfer", "host",
            lambda: P.DeltaTransfer(w, r["scipy"].scale).bind(one)())

    def _stages(self, name: str) -> None:
        c, w = self.cfg, self.w[name]
        F = c.stage_frames[name]
        X = w.frames(F)
        rt = self.rt[name]["scipy"]
        tr = rt.transform

        def rec(path, device, stage, fn, sync=None, F=F):
            m = self._measure(fn, sync=sync)
            self.results["stages"].append(dict(workload=name, vertices=w.num_vertices, path=path, device=device,
                                               stage=stage, frames=F, **m,
                                               us_per_frame=1e6 * m["median_s"] / F))
            self.log(f"  stage {name:10s} {stage:10s} {path:40s} F={F}  {1e3 * m['median_s']:9.2f} ms")

        Fh = min(F, c.host_stage_frames[name])          # bounded host time on GPU runs
        Xh = X[:Fh]
        coarse, details = tr.analyze(Xh)
        rec("scipy (f64)", "host", "analysis", lambda: tr.analyze(Xh), F=Fh)
        rec("scipy (f64)", "host", "synthesis", lambda: tr.synthesize(coarse, details), F=Fh)
        for dev in c.devices:
            try:
                ww = _warp_wavelets(rt, dev)
            except NotAvailable as exc:
                self._missing("stages", f"warp {dev} wavelets", exc)
                continue
            if dev == "cpu":
                flat = ww.analyze_flat(X)
                rec(f"warp {dev}", dev, "analysis", lambda: ww.analyze_flat(X), P.warp_sync(dev))
                rec(f"warp {dev}", dev, "synthesis", lambda: ww.synthesize_flat(flat), P.warp_sync(dev))
            else:
                import warp as wp
                xd = wp.array(X, dtype=wp.vec3, device=dev)
                cd = ww.analyze_flat(xd)
                rec(f"warp {dev}, device in/out", dev, "analysis", lambda: ww.analyze_flat(xd), P.warp_sync(dev))
                rec(f"warp {dev}, device in/out", dev, "synthesis", lambda: ww.synthesize_flat(cd), P.warp_sync(dev))
                del xd, cd
        gc.collect()

    def _scaling(self) -> None:
        """us/frame against Vn: prefix levels of the production remesh, one frame count."""
        import warpwave as ww

        from .workloads import prefix_workload
        c = self.cfg
        F = c.scale_frames
        base = self.w["production"]
        for lv in c.scale_levels:
            if lv > base.hierarchy.levels:
                continue
            wl = prefix_workload(base, lv)
            rt = self.rt["production"]["scipy"] if lv == base.hierarchy.levels else \
                ww.Retargeter(wl.hierarchy, wl.source_neutral, wl.target_neutral)
            X = wl.frames(F)
            Fh = min(F, c.host_frames_cap)
            paths = [("scipy reference (f64)", "host", lambda: rt.retarget(X[:Fh]), None, Fh)]
            for dev in c.devices:
                try:
                    if dev == "cpu":
                        pipe = P.pipeline(rt.plan, "cpu", 2)
                        paths.append(("warp cpu batch, 2 threads", "cpu", lambda p=pipe: p.retarget(X),
                                      P.warp_sync("cpu"), F))
                    else:
                        dp = P.WarpDeviceBatch(P.pipeline(rt.plan, dev, 1), dev)
                        paths.append((dp.name, dev, dp.bind(X), dp.sync, F))
                except NotAvailable as exc:
                    self._missing("scaling_vertices", f"warp {dev}", exc)
            for label, dev, fn, sync, n in paths:
                m = self._measure(fn, sync=sync)
                self.results["scaling_vertices"].append(dict(levels=lv, vertices=wl.num_vertices, path=label,
                                                             device=dev, frames=n, **m,
                                                             us_per_frame=1e6 * m["median_s"] / n))
                self.log(f"  scaling L{lv} Vn={wl.num_vertices:>6d} {label:40s} {1e6 * m['median_s'] / n:10.2f} us/frame")
            del X, paths
            gc.collect()

    def _roofline(self) -> None:
        c = self.cfg
        n = c.copy_bytes
        roof = {}
        a, b = np.ones(n // 4, np.float32), np.empty(n // 4, np.float32)
        m = self._measure(lambda: np.copyto(b, a))
        roof["host"] = dict(copy_bytes=n, copy_s=m["median_s"], bandwidth_gbs=2 * n / m["median_s"] / 1e9,
                            how="np.copyto of one buffer, read + write bytes counted")
        roof["cpu"] = dict(roof["host"])
        del a, b
        for dev in c.devices:
            if dev == "cpu" or not P.cuda_available():
                continue
            import warp as wp
            a = wp.zeros(n // 4, dtype=wp.float32, device=dev)
            b = wp.empty(n // 4, dtype=wp.float32, device=dev)
            m = self._measure(lambda: wp.copy(b, a), sync=P.warp_sync(dev))
            roof[dev] = dict(copy_bytes=n, copy_s=m["median_s"], bandwidth_gbs=2 * n / m["median_s"] / 1e9,
                             how="device-to-device wp.copy, read + write bytes counted")
            del a, b
        self.results["roofline"] = roof
        for row in self.results["batch"]:
            bw = roof.get(row["device"])
            if row.get("status") != "ok" or bw is None or row["path"].startswith("copy"):
                continue
            floor_bytes = row["frames"] * row["vertices"] * 3 * 4 * 2
            floor_s = floor_bytes / (bw["bandwidth_gbs"] * 1e9)
            row.update(floor_bytes=floor_bytes, floor_s=floor_s, fraction_of_floor=floor_s / row["median_s"])
        self.log("roofline: " + ", ".join(f"{k} {v['bandwidth_gbs']:.1f} GB/s" for k, v in roof.items()))

    def _cpu_threads(self) -> None:
        if "cpu" not in self.cfg.devices:
            return
        pipes = self.rt["paper"]["pipes"]
        X = self.w["paper"].frames(self.cfg.frames["paper"][-1])
        res = {}
        for threads in (1, 2):
            pipe = pipes.get(("cpu", threads))
            if pipe is not None:
                res[f"cpu_time_over_wall_{threads}t"] = cpu_ratio(lambda p=pipe: p.retarget(X))
        t1 = t2 = None
        if ("cpu", 1) in pipes and ("cpu", 2) in pipes:
            # 1 and 2 threads interleaved, so that load from other processes hits both alike
            times = {1: [], 2: []}
            for _ in range(max(3, self.cfg.min_repeats)):
                for k in (1, 2):
                    t = time.perf_counter()
                    pipes[("cpu", k)].retarget(X)
                    times[k].append(time.perf_counter() - t)
            t1 = {"median_s": float(np.median(times[1]))}
            t2 = {"median_s": float(np.median(times[2]))}
            res.update(interleaved_1t_s=t1["median_s"], interleaved_2t_s=t2["median_s"],
                       speedup_2t_over_1t=t1["median_s"] / t2["median_s"])
        res["loadavg"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
        res["frames"] = int(X.shape[0])
        res["cpu_count"] = os.cpu_count()
        # Why the cpu path is as fast as it is: ns per (frame x vertex) of the whole retarget against a
        # bare copy kernel of the same launch shape (per-thread overhead of a Warp cpu launch).
        from .overhead import bare_launch
        bare = bare_launch(X.shape[0], X.shape[1], "cpu", self._measure)
        res["bare_copy_kernel_ns_per_thread"] = bare["ns_per_thread"]
        if t1:
            res["retarget_1t_ns_per_vertex_frame"] = 1e9 * t1["median_s"] / (X.shape[0] * X.shape[1])
        res["note"] = ("cpu_time_over_wall ~1 with one thread means a Warp cpu launch runs on one core; "
                       "cpu_threads=k runs k frame ranges on k Python threads (the launch releases the GIL)")
        self.results["cpu_threads"] = res
        self.log(f"cpu threads: {res}")

    def _peer(self) -> None:
        """Butterfly subdivision of the paper workload's base mesh, 3 (= its levels) times."""
        import warpwave as ww
        c, w = self.cfg, self.w["paper"]
        h = w.hierarchy
        v0n = h.num_vertices(0)
        base = np.ascontiguousarray(w.source_neutral[:v0n])
        faces0 = np.asarray(h.faces(0), dtype=np.int32)
        B = np.ascontiguousarray(w.frames(c.peer_frames)[:, :v0n])
        res = dict(levels=h.levels, base_vertices=v0n, base_faces=int(len(faces0)), frames=c.peer_frames,
                   warpwave_vertices=h.num_vertices())

        def rec(key, fn, frames, sync=None):
            m = self._measure(fn, sync=sync)
            res[key] = dict(**m, frames=frames, us_per_frame=1e6 * m["median_s"] / frames)
            self.log(f"  peer {key:45s} {1e6 * m['median_s'] / frames:10.1f} us/frame")

        ref = ww.subdivide(h, base)
        rec("warpwave scipy, one frame", lambda: ww.subdivide(h, base), 1)
        rec("warpwave scipy, batch", lambda: ww.subdivide(h, B), c.peer_frames)
        for dev in c.devices:
            try:
                sub = _warp_subdivision(h, dev)
            except NotAvailable as exc:
                self._missing("peer", f"warpwave warp {dev} subdivide", exc)
                continue
            if dev == "cpu":
                rec("warpwave warp cpu, batch", lambda: sub(B), c.peer_frames, P.warp_sync(dev))
            else:
                import warp as wp
                bd = wp.array(B, dtype=wp.vec3, device=dev)
                rec(f"warpwave warp {dev}, batch device in/out", lambda: sub(bd), c.peer_frames, P.warp_sync(dev))
        try:
            import pymeshlab as ml
        except ImportError as exc:
            self._missing("peer", "pymeshlab butterfly", f"pymeshlab not importable: {exc}")
            res["pymeshlab"] = "not available"
        else:
            def meshlab():
                ms = ml.MeshSet()
                ms.add_mesh(ml.Mesh(base, faces0))
                ms.meshing_surface_subdivision_butterfly(iterations=h.levels, threshold=ml.PercentageValue(0.0))
                return ms

            ms = meshlab()                  # keep the MeshSet alive: its meshes are views into it
            mesh = ms.current_mesh()
            mesh.compact()                  # the filter leaves deleted elements behind
            pv = mesh.vertex_matrix()
            rec("pymeshlab butterfly (one mesh per call)", meshlab, 1)
            res["pymeshlab_vertices"] = int(pv.shape[0])
            res["pymeshlab_faces"] = int(mesh.face_matrix().shape[0])
            try:
                from scipy.spatial import cKDTree
                dist, _ = cKDTree(pv).query(ref)
                diag = float(np.linalg.norm(ref.max(0) - ref.min(0)))
                res["nearest_distance_rel_diag"] = dict(median=float(np.median(dist)) / diag,
                                                        max=float(dist.max()) / diag)
            except Exception as exc:  # noqa: BLE001 - the comparison is informative only
                res["nearest_distance_rel_diag"] = f"not computed: {exc}"
        self.results["peer"] = res

    def _long(self) -> None:
        dev = "cuda" if "cuda" in self.cfg.devices and P.cuda_available() else "cpu"
        cmd = [sys.executable, "-m", "bench.long_animation", "--frames", str(self.cfg.long_frames),
               "--device", dev]
        self.log(f"long animation: {' '.join(cmd[1:])}")
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(_ROOT), os.environ.get("PYTHONPATH", "")]))
        proc = subprocess.run(cmd, cwd=_ROOT, capture_output=True, text=True, env=env)
        lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
        if proc.returncode != 0 or not lines:
            self._missing("long_animation", dev, f"exit {proc.returncode}: {proc.stderr[-500:]}")
            return
        self.results["long_animation"] = json.loads(lines[-1])
        self.log(f"  {self.results['long_animation']}")

    # -- output ---------------------------------------------------------------------------------------
    def ratios(self) -> dict:
        """Headline ratios at the paper scale (largest frame count each pair shares)."""
        out = {}
        rows = [r for r in self.results["batch"] if r.get("status") == "ok"]

        def best(workload, path):
            cand = [r for r in rows if r["workload"] == workload and r["path"] == path]
            return {r["frames"]: r for r in cand}

        for wl in ("paper", "production"):
            ref = best(wl, "scipy reference (f64)")
            for other in ("warp cpu batch, 1 threads", "warp cpu batch, 2 threads", "warp cuda batch, numpy in/out",
                          "warp cuda batch, device in/out", "composed operator scipy (f32)",
                          "composed operator numpy dense (f32)",
                          "composed operator cupy/cuSPARSE (f32), device in/out",
                          "composed operator cupy dense/cuBLAS (f32), device in/out"):
                o = best(wl, other)
                common = sorted(set(ref) & set(o))
                if common:
                    F = common[-1]
                    out[f"{wl}: {other} / scipy reference (frames/s, F={F})"] = \
                        o[F]["frames_per_s"] / ref[F]["frames_per_s"]
            dev = best(wl, "warp cuda batch, device in/out")
            for op in ("composed operator cupy/cuSPARSE (f32), device in/out",
                       "composed operator cupy dense/cuBLAS (f32), device in/out"):
                o = best(wl, op)
                common = sorted(set(dev) & set(o))
                if common:
                    F = common[-1]
                    out[f"{wl}: warp cuda device / {op.split(' (')[0]} (frames/s, F={F})"] = \
                        dev[F]["frames_per_s"] / o[F]["frames_per_s"]
        return out

    def write_json(self, path: Path) -> None:
        self.results["ratios"] = self.ratios()
        path.write_text(json.dumps(self.results, indent=1, default=_json_default) + "\n")

    def table(self) -> str:
        lines = ["", f"{'workload':10s} {'Vn':>6s} {'path':55s} {'F':>7s} {'median ms':>11s} {'frames/s':>12s} "
                 f"{'us/frame':>10s} {'of floor':>8s}"]
        for r in self.results["batch"]:
            if r.get("status") != "ok":
                lines.append(f"{r['workload']:10s} {r['vertices']:>6d} {r['path']:55s} {r['frames']:>7d}  {r['note']}")
                continue
            frac = f"{100 * r['fraction_of_floor']:7.1f}%" if "fraction_of_floor" in r else ""
            lines.append(f"{r['workload']:10s} {r['vertices']:>6d} {r['path']:55s} {r['frames']:>7d} "
                         f"{1e3 * r['median_s']:11.3f} {r['frames_per_s']:12.0f} {r['us_per_frame']:10.2f} {frac:>8s}")
        lines += ["", "preview (one frame):"]
        for r in self.results["preview"]:
            lines.append(f"  {r['workload']:10s} {r['vertices']:>6d} {r['path']:50s} {r['median_us']:10.1f} us "
                         f"(p90 {r['p90_us']:.1f})")
        lines += ["", "ratios:"] + [f"  {k}: {v:.2f}x" for k, v in self.ratios().items()]
        if self.results["not_available"]:
            lines += ["", "not available:"] + [f"  {r['section']} / {r['path']}: {r['reason']}"
                                               for r in self.results["not_available"]]
        return "\n".join(lines)

    def plot(self, path: Path):
        from .plot import plot_results
        return plot_results(self.results, path)


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, Path):
        return str(o)
    return str(o)


def _warp_wavelets(rt, dev):
    """A Warp analysis/synthesis object with ``analyze_flat``/``synthesize_flat`` for ``rt``'s transform."""
    if dev != "cpu" and not P.cuda_available():
        raise NotAvailable("no CUDA device")
    try:
        from warpwave.warp_backend import WarpWavelets
    except ImportError as exc:
        raise NotAvailable(f"Warp backend: {exc}") from None
    h = rt.hierarchy
    return WarpWavelets([rt.transform.prediction(j) for j in range(h.levels)],
                        [rt.transform.update(j) for j in range(h.levels)], device=dev)


def _warp_subdivision(h, dev):
    """Callable base (F, V0, 3) -> finest on Warp ``dev`` (:class:`warpwave.warp_backend.WarpSubdivision`,
    the kernels behind ``subdivide(backend="warp")``; it keeps device-resident arrays on the device)."""
    import warpwave as ww
    if dev != "cpu" and not P.cuda_available():
        raise NotAvailable("no CUDA device")
    try:
        from warpwave.warp_backend import WarpSubdivision
    except ImportError as exc:
        raise NotAvailable(f"Warp backend: {exc}") from None
    sub = WarpSubdivision([ww.prediction_matrix(h, j) for j in range(h.levels)], device=dev)
    return sub.subdivide
