"""The fused retarget kernel against the multi-launch kernels, in one run on one device (issue 14).

    python -m bench.fused --export DIR            # on any machine: remesh + plan -> DIR/plan-*.npz
    python -m bench.fused --plans DIR [--device cuda] [--out DIR] [--frames 100000]

The export builds the paper (5,214 vertices) and production (81,534) workloads of :mod:`bench.workloads`
and their default :class:`warpwave.Retargeter` plans and saves them (tables, maps, neutrals and the four
expression deltas the frames are blended from), so the timing machine needs neither the remesher nor
the face data. The timing run then measures, each row with the reference timed beside it:

- the copy floor: a device-to-device copy of 1 GiB (bytes read + written per second);
- batch, device-resident: the multi-launch kernels (``kernel="multi"``, the previous baseline),
  the fused kernel for several (frames per block, threads per block) and, for global details, the
  coarse form (``kernel="coarse"``), as frames/s and the fraction of the floor F x Vn x 24 B /
  bandwidth;
- preview, one frame in a CUDA graph, host in / host out (a new output per call, the caller's ``out=``,
  NumPy frames and outs page-locked in place, pinned frames) and device in / device out;
- batch with host data: NumPy in / NumPy out (new output per call, and ``out=``), pinned in / pinned
  out, and the pinned H2D and D2H copies alone;
- agreement: the fused kernel against the multi-launch kernels and against the float64 reference
  (SciPy, on the host) on the first frames, with the test suite's bound.

The JSON follows ``bench/run.py``'s schema: ``batch`` rows (workload, path, device, frames,
frames_per_s, fraction_of_floor), ``preview`` rows (median_us), ``meta.date``, ``meta.gpu``.
"""
from __future__ import annotations

import argparse
import datetime
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.timing import command_line, measure  # noqa: E402

_PERIODS = np.array([97.0, 61.0, 43.0, 29.0])      # bench.workloads' blend periods and phases
_PHASES = np.array([0.0, 1.3, 2.1, 4.0])


# -------------------------------------------------------------------------------------------------
# plans


def export(out: Path, only=("paper", "production")) -> list[Path]:
    """Build the workloads named in ``only`` and their plans; write ``plan-<name>.npz``; return the paths."""
    import warpwave as ww
    from bench.workloads import remeshed_workload

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, levels in (("paper", 3), ("production", 5)):
        if name not in only:
            continue
        w, _ = remeshed_workload(name, levels, 90)
        plan = ww.Retargeter(w.hierarchy, w.source_neutral, w.target_neutral).plan
        arrays = dict(levels=levels, identity_from=plan.identity_from, maps=plan.coefficient_maps,
                      source_neutral=plan.source_neutral, target_neutral=plan.target_neutral, deltas=w.deltas)
        for kind, mats in (("p", plan.prediction), ("u", plan.update)):
            for j, m in enumerate(mats):
                m = m.tocsr()
                arrays.update({f"{kind}{j}_data": m.data, f"{kind}{j}_indices": m.indices,
                               f"{kind}{j}_indptr": m.indptr, f"{kind}{j}_shape": np.array(m.shape)})
        path = out / f"plan-{name}.npz"
        np.savez_compressed(path, **arrays)
        paths.append(path)
    return paths


class Plan:
    """A saved plan: the arguments of :class:`WarpRetargetPipeline` and the frame blends."""

    def __init__(self, path: Path):
        import scipy.sparse as sp

        z = np.load(path)
        self.name = path.stem.removeprefix("plan-")
        n = int(z["levels"])

        def csr(k, j):
            return sp.csr_matrix((z[f"{k}{j}_data"], z[f"{k}{j}_indices"], z[f"{k}{j}_indptr"]),
                                 shape=tuple(z[f"{k}{j}_shape"]))

        self.prediction = [csr("p", j) for j in range(n)]
        self.update = [csr("u", j) for j in range(n)]
        self.maps, self.identity_from = z["maps"], int(z["identity_from"])
        self.source_neutral, self.target_neutral = z["source_neutral"], z["target_neutral"]
        self.deltas = z["deltas"].astype(np.float32)
        self.vertices = self.source_neutral.shape[0]

    def pipeline(self, device, **kw):
        from warpwave.warp_backend import WarpRetargetPipeline

        return WarpRetargetPipeline(self.prediction, self.update, self.maps, self.source_neutral,
                                    self.target_neutral, device=device, details_identity_from=self.identity_from,
                                    **kw)

    def frames(self, count: int, start: int = 0) -> np.ndarray:
        """(count, Vn, 3) float32 frames, as :meth:`bench.workloads.Workload.frames`."""
        f = np.arange(start, start + count, dtype=np.float64)[:, None]
        k = len(self.deltas)
        w = (0.5 * (1.0 - np.cos(2 * np.pi * f / _PERIODS[:k] + _PHASES[:k]))).astype(np.float32)
        x = (w @ self.deltas.reshape(k, -1)).reshape(count, self.vertices, 3)
        x += self.source_neutral.astype(np.float32)
        return x

    def reference(self, frames: np.ndarray) -> np.ndarray:
        """The float64 retarget (the oracle of tests/test_warp_backend.py) of a few frames."""
        s = [self.prediction[0].shape[1]]
        for m in self.prediction:
            s.append(s[-1] + m.shape[0])

        def apply(M, Y):
            F, V, _ = Y.shape
            return (M @ Y.transpose(1, 0, 2).reshape(V, -1)).reshape(M.shape[0], F, 3).transpose(1, 0, 2)

        Y = frames.astype(np.float64) - self.source_neutral
        for j in reversed(range(len(self.prediction))):
            d = Y[:, s[j]:s[j + 1]] - apply(self.prediction[j], Y[:, :s[j]])
            Y[:, s[j]:s[j + 1]] = d
            Y[:, :s[j]] += apply(self.update[j], d)
        Y = np.einsum("vab,fvb->fva", self.maps, Y)
        for j in range(len(self.prediction)):
            d = Y[:, s[j]:s[j + 1]].copy()
            Y[:, :s[j]] -= apply(self.update[j], d)
            Y[:, s[j]:s[j + 1]] = apply(self.prediction[j], Y[:, :s[j]]) + d
        return Y + self.target_neutral


# -------------------------------------------------------------------------------------------------
# timing


def _row(plan, path, device, frames, m, bandwidth):
    floor_bytes = frames * plan.vertices * 24
    r = dict(workload=plan.name, vertices=plan.vertices, path=path, device=device, frames=frames, status="ok", **m,
             frames_per_s=frames / m["median_s"], us_per_frame=1e6 * m["median_s"] / frames, floor_bytes=floor_bytes)
    if bandwidth:
        r["floor_s"] = floor_bytes / bandwidth
        r["fraction_of_floor"] = r["floor_s"] / m["median_s"]
    return r


def copy_bandwidth(device, nbytes=1 << 30) -> float:
    import warp as wp

    a = wp.zeros(nbytes // 4, dtype=wp.float32, device=device)
    b = wp.zeros_like(a)
    m = measure(lambda: wp.copy(b, a), sync=lambda: wp.synchronize_device(device), min_repeats=10, max_repeats=20)
    return 2 * nbytes / m["median_s"]


def variants(device) -> list[dict]:
    if wp_device(device).is_cpu:
        return [dict(frames_per_block=f) for f in (1, 4, 8)]
    # The sliced-ELL tables at every shape, the CSR tables of the earlier runs at the two shapes fastest
    # with them: one run times both layouts on one card.
    shapes = ((1, 128), (1, 256), (1, 512), (1, 1024), (2, 256), (2, 512), (3, 256), (3, 512))
    return ([dict(frames_per_block=f, block_dim=b, layout="slice") for f, b in shapes]
            + [dict(frames_per_block=f, block_dim=b, layout="native") for f, b in ((1, 512), (2, 512), (3, 512))]
            + [dict(frames_per_block=2, block_dim=512, layout="packed")]
            + [dict(frames_per_block=f, block_dim=b, layout="csr") for f, b in ((1, 512), (3, 256))])


def multi_csr_pipeline(plan, device):
    """``plan``'s multi-launch pipeline reading plain CSR tables (``warp_bridge.tables.ROW_SLICE`` 0)."""
    from warpwave.warp_bridge import tables

    kind = "cpu" if wp_device(device).is_cpu else "cuda"
    saved = tables.ROW_SLICE[kind]
    tables.ROW_SLICE[kind] = 0
    try:
        return plan.pipeline(device, kernel="multi")
    finally:
        tables.ROW_SLICE[kind] = saved


def fused_pipeline(plan, device, layout=None, frames_per_block=None, block_dim=None):
    """``plan``'s pipeline with the fused kernel of this form and shape (ValueError where it does not
    fit); the one-frame preview kernel takes the same form."""
    from warpwave.warp_bridge.fused import FusedChoice, choose_fused

    p = plan.pipeline(device, kernel="fused", frames_per_block=frames_per_block)
    fz = choose_fused(p.device, plan.vertices, "fused", frames_per_block, block_dim, layout)
    if fz.capacity != "cpu":
        p.fused = fz
        p._preview_fused = FusedChoice(fz.capacity, 1, p._preview_fused.block_dim, fz.layout)
    return p


def wp_device(device):
    import warp as wp

    return wp.get_device(device)


def run(plans: list[Plan], device: str, frames: int, host_frames: int, log=print, save=None) -> dict:
    """Every section for every plan; ``save(res)`` after each (a later failure keeps earlier rows)."""
    import traceback

    res = None

    def section(fn, name):
        try:
            fn()
        except Exception as exc:             # keep the run going: record why this section stopped
            res["not_available"].append(dict(section=name, reason=f"{type(exc).__name__}: {exc}",
                                              traceback=traceback.format_exc()[-2000:]))
            log(f"  {name} failed: {type(exc).__name__}: {exc}")
        if save:
            save(res)

    def init(r):
        nonlocal res
        res = r
        return r

    return _run(plans, device, frames, host_frames, log, section, init)


def _run(plans, device, frames, host_frames, log, section, init) -> dict:
    import warp as wp

    wp.config.quiet = True
    wp.init()
    dev = wp_device(device)
    sync = (lambda: wp.synchronize_device(device))
    res = init(dict(batch=[], preview=[], agreement=[], not_available=[], meta=dict(
        date=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        command=command_line("python -m bench.fused"), platform=platform.platform(),
        gpu=dev.name if dev.is_cuda else None, device=str(dev),
        versions=dict(python=platform.python_version(), numpy=np.__version__, warp=wp.__version__))))
    bw = copy_bandwidth(device) if dev.is_cuda else None
    res["meta"]["copy_bandwidth_Bps"] = bw
    log(f"copy bandwidth {bw / 1e9:.0f} GB/s" if bw else "cpu device")

    for plan in plans:
        t = time.perf_counter()
        multi = plan.pipeline(device, kernel="multi")
        auto = plan.pipeline(device)
        log(f"{plan.name}: {plan.vertices} vertices, auto -> {auto.fused} ({time.perf_counter() - t:.1f} s)")
        res["meta"][f"{plan.name}_auto"] = repr(auto.fused)
        # agreement on the first frames
        few = plan.frames(16)
        ref = plan.reference(few)
        bound = 1e-5 * float(np.abs(few - plan.source_neutral).max()) + 4 * float(np.finfo(np.float32).eps) * (
            float(np.abs(plan.source_neutral).max()) + float(np.abs(plan.target_neutral).max()))
        got_multi = multi.retarget(few)
        res["agreement"].append(dict(workload=plan.name, path="multi", max_err=float(np.abs(got_multi - ref).max()),
                                     bound=bound))
        pipes = [("multi", {}, multi)]
        if dev.is_cuda:        # the multi-launch kernels on the CSR tables of before 2026-12-21, same run
            multi_csr = multi_csr_pipeline(plan, device)
            got = multi_csr.retarget(few)
            res["agreement"].append(dict(workload=plan.name, path="multi, CSR tables",
                                         max_err=float(np.abs(got - ref).max()), bound=bound,
                                         equal_to_multi=bool(np.array_equal(got, got_multi))))
            pipes.append(("multi, CSR tables", {}, multi_csr))
        # The fused variants wherever they fit, also where "auto" keeps the multi-launch kernels (CUDA),
        # so each run times both kernels on one card.
        for kw in variants(device):
            try:
                p = fused_pipeline(plan, device, **kw)
            except ValueError as exc:                  # does not fit (production scale)
                res["not_available"].append(dict(section=f"{plan.name} fused {kw}", reason=str(exc)))
                continue
            got = p.retarget(few)
            res["agreement"].append(dict(workload=plan.name, path=repr(p.fused),
                                         max_err=float(np.abs(got - ref).max()), bound=bound,
                                         max_vs_multi=float(np.abs(got - got_multi).max())))
            pipes.append((repr(p.fused), kw, p))
        if plan.identity_from == plan.prediction[0].shape[1]:     # global details: the coarse form too
            p = plan.pipeline(device, kernel="coarse")
            got = p.retarget(few)
            res["agreement"].append(dict(workload=plan.name, path="coarse", max_err=float(np.abs(got - ref).max()),
                                         bound=bound, max_vs_multi=float(np.abs(got - got_multi).max())))
            pipes.append(("coarse", {}, p))
        for a in res["agreement"]:
            if a["workload"] == plan.name:
                log(f"  agree {a['path']}: {a['max_err']:.2e} (bound {a['bound']:.2e})")

        ctx = {}

        def batch():
            # batch, device-resident
            nb = frames if plan.name == "paper" else max(1, frames // 10)
            base = ctx["base"] = plan.frames(min(nb, 10000))
            xd = wp.empty((nb, plan.vertices), dtype=wp.vec3, device=device)
            for a in range(0, nb, len(base)):
                b = min(nb, a + len(base))
                wp.copy(xd[a:b], wp.array(base[:b - a], dtype=wp.vec3, device=device))
            yd = wp.empty_like(xd)
            for name, kw, p in pipes:
                for F in sorted({nb, min(nb, 10000), min(nb, 1000)}, reverse=True):
                    src, dst = xd[:F], yd[:F]
                    m = measure(lambda: p._enqueue(src, dst, None), sync=sync, budget_s=0.5, min_repeats=3,
                                max_repeats=20)
                    r = _row(plan, f"warp {dev.alias} batch, device in/out, {name}", str(dev), F, m, bw)
                    res["batch"].append(r)
                    log(f"  batch {name} F={F}: {1e3 * m['median_s']:.2f} ms, {r['frames_per_s']:.0f} frames/s"
                        + (f", {100 * r['fraction_of_floor']:.1f}% of floor" if bw else ""))

        def preview():
            # preview, one frame
            one = plan.frames(1, start=7)[0]
            # Each preview form (WarpRetargetPipeline.preview_form, set before the first preview call):
            # "auto" takes the device's default; the others name theirs.
            prev = [(f"auto {auto.fused}, {auto.preview_form}", auto)]
            forms = ("multi", "split") if dev.is_cuda else ("multi",)
            for form in forms:
                p = plan.pipeline(device, kernel="multi")
                p.preview_form = form
                prev.append((f"multi-launch kernels, preview {form}", p))
            if dev.is_cuda:
                # the grid form (one launch, grid barriers) with its default and two other block sizes
                from warpwave.warp_bridge.grid import GridPreview

                for bd, blocks in ((None, None), (64, None), (96, None), (128, None), (128, dev.sm_count),
                                   (256, None), (512, None)):
                    p = plan.pipeline(device, kernel="multi")
                    p.preview_form = "grid"
                    if bd is not None:
                        p._grid = GridPreview(p._grid_preview().tables, p.sizes, p.device, bd, blocks)
                    g = p._grid_preview()
                    prev.append((f"grid preview, {g.blocks} x {g.block_dim}", p))
                p = multi_csr_pipeline(plan, device)
                p.preview_form = "multi"
                prev.append(("multi-launch kernels, CSR tables, preview multi", p))
                for layout in ("slice", "csr"):     # the fused preview (one block) where it fits
                    try:
                        p = fused_pipeline(plan, device, layout, frames_per_block=1, block_dim=256)
                    except ValueError as exc:
                        res["not_available"].append(dict(section=f"{plan.name} fused preview", reason=str(exc)))
                        break
                    p.preview_form = "fused"
                    prev.append((f"fused {p._preview_fused}", p))

            def timed(fn, path, label, sync=None, warmup=3, extra=None):
                """Time ``fn`` as one preview row (``path``, the log's ``label``); ``extra()`` adds its
                checks after the timing."""
                m = measure(fn, sync=sync, budget_s=0.5, min_repeats=200, max_repeats=3000, warmup=warmup)
                res["preview"].append(dict(workload=plan.name, vertices=plan.vertices, device=str(dev), path=path,
                                           **m, median_us=1e6 * m["median_s"], p90_us=1e6 * m["p90_s"],
                                           **(extra() if extra else {})))
                log(f"  preview {label}: {1e6 * m['median_s']:.1f} us")

            for name, p in prev:
                got, batch = p.preview(one), p.retarget(one)
                timed(lambda: p.preview(one), f"warp preview, numpy in/out, {name}", f"host {name}",
                      extra=lambda: dict(equal_to_batch=bool(np.array_equal(got, batch)),
                                         max_vs_batch=float(np.abs(got - batch).max())))
                if p is auto:                     # NumPy in, into the caller's NumPy out= (reused every call)
                    o_np = np.empty_like(got)
                    timed(lambda: p.preview(one, out=o_np), f"warp preview, numpy in / numpy out=, {name}",
                          f"numpy out= {name}", extra=lambda: dict(equal_to_preview=bool(np.array_equal(o_np, got))))
                if dev.is_cuda and p is auto:     # NumPy frames and outs page-locked in place (register_host)
                    anim = np.ascontiguousarray(np.broadcast_to(one, (16,) + one.shape), dtype=np.float32)
                    outs = np.empty_like(anim)
                    p.register_host = True
                    turn = iter(range(1 << 62))
                    cases = (("one pair", lambda: 0, 1), ("16 frames in turn", lambda: next(turn) % 16, 16))
                    for label, pick, used in cases:
                        def step(pick=pick):
                            i = pick()
                            p.preview(anim[i], out=outs[i])
                        timed(step, f"warp preview, registered numpy in / out=, {label}, {name}",
                              f"registered numpy, {label} {name}", warmup=20,
                              extra=lambda used=used: dict(direct="direct" in p._preview._cache,
                                                           equal_to_preview=bool(all(np.array_equal(o, got)
                                                                                     for o in outs[:used]))))
                    p.register_host = False
                    del anim, outs
                if dev.is_cuda and p is auto:     # pinned host frame into a pinned host result: no host copy
                    pin_in, pin_out = p.pinned_frames(1), p.pinned_frames(1)
                    pin_in.numpy()[0] = one
                    fi, fo = pin_in[0], pin_out[0]

                    def same_as_preview():
                        return dict(equal_to_preview=bool(np.array_equal(fo.numpy(), got)))
                    timed(lambda: p.preview(fi, out=fo), f"warp preview, pinned in / pinned out, {name}",
                          f"pinned {name}", extra=same_as_preview)
                    if p._preview.zero_copy_here():   # the same pinned pair by one relaunched command, no graph
                        timed(lambda: p._preview.run_direct(fi.ptr, fo.ptr),
                              f"warp preview, pinned in / pinned out, direct launch, {name}", f"pinned direct {name}",
                              extra=same_as_preview)
                if dev.is_cuda:
                    od = wp.array(one, dtype=wp.vec3, device=device)

                    def device_equal():
                        return dict(equal_to_preview=bool(np.array_equal(p.preview(od).numpy(), got)))
                    timed(lambda: p.preview(od), f"warp preview, device in/out, {name}", f"device {name}", sync=sync,
                          extra=device_equal)
                    if p._preview.direct_host:    # PreviewGraphs.device_direct the other way than the default
                        default = p._preview.device_direct
                        how = "copies and graph" if default else "one relaunched launch"
                        p._preview.device_direct = not default
                        timed(lambda: p.preview(od), f"warp preview, device in/out, {how}, {name}",
                              f"device, {how} {name}", sync=sync, extra=device_equal)
                        p._preview.device_direct = default

        def host():
            # host data
            if dev.is_cuda:
                hf = host_frames if plan.name == "paper" else max(1, host_frames // 10)
                base = ctx["base"]
                x = np.concatenate([base] * (-(-hf // len(base))))[:hf]
                out = np.empty_like(x)
                pin_in, pin_out = auto.pinned_frames(hf), auto.pinned_frames(hf)
                pin_in.numpy()[...] = x
                pin_out.numpy()[...] = 0.0
                dbuf = wp.empty((hf, plan.vertices), dtype=wp.vec3, device=device)
                h2d = measure(lambda: wp.copy(dbuf, pin_in), sync=sync, min_repeats=3, max_repeats=5, budget_s=0.1)
                d2h = measure(lambda: wp.copy(pin_out, dbuf), sync=sync, min_repeats=3, max_repeats=5, budget_s=0.1)
                del dbuf
                for path, m in (("copy host->device, pinned, alone", h2d), ("copy device->host, pinned, alone", d2h)):
                    res["batch"].append(_row(plan, path, str(dev), hf, m, None))
                copies = h2d["median_s"] + d2h["median_s"]
                res["batch"].append(dict(workload=plan.name, path="pinned H2D + D2H copies alone (sum)",
                                         device=str(dev), frames=hf, frames_per_s=hf / copies))
                log(f"  pinned copies alone: {hf / copies:.0f} frames/s")
                cases = [("numpy in/out, new output", lambda p: p.retarget(x)),
                         ("numpy in/out, out=", lambda p: p.retarget(x, out=out)),
                         ("pinned in/out (warp cpu arrays), out=", lambda p: p.retarget(pin_in, out=pin_out))]
                for pname, p in (("multi", multi), (repr(auto.fused), auto)):
                    for cname, fn in cases:
                        m = measure(lambda: fn(p), min_repeats=2, max_repeats=3, budget_s=0.1)
                        r = _row(plan, f"warp {dev.alias} batch, {cname}, {pname}", str(dev), hf, m, bw)
                        r["of_pinned_copies"] = r["frames_per_s"] / (hf / copies)
                        res["batch"].append(r)
                        log(f"  host {cname} {pname}: {r['frames_per_s']:.0f} frames/s "
                            f"({100 * r['of_pinned_copies']:.0f}% of the pinned copies' rate)")
                # auto's pinned out and NumPy out= (the last two cases run) against its NumPy in / out,
                # before the registered run below writes ``out`` again (with the multi-launch kernels)
                check = auto.retarget(x[:64])
                res["agreement"].append(dict(workload=plan.name, path="pinned in/out and numpy out= equal numpy in/out",
                                             equal=bool(np.array_equal(pin_out.numpy()[:64], check)
                                                        and np.array_equal(out[:64], check))))
                # The caller's arrays page-locked in place (warp_bridge/register.py): registered on the
                # first call (timed alone), then read and written by DMA with no staging copy.
                adapter = multi._arrays.host
                adapter.register_host = True
                t = time.perf_counter()
                multi.retarget(x, out=out)
                first = time.perf_counter() - t
                m = measure(lambda: multi.retarget(x, out=out), min_repeats=2, max_repeats=3, budget_s=0.1)
                adapter.register_host = False
                r = _row(plan, f"warp {dev.alias} batch, numpy in/out, out=, registered in place, multi", str(dev),
                         hf, m, bw)
                r["of_pinned_copies"] = r["frames_per_s"] / (hf / copies)
                r["first_call_s"] = first
                res["batch"].append(r)
                log(f"  host numpy out= registered in place, multi: {r['frames_per_s']:.0f} frames/s "
                    f"({100 * r['of_pinned_copies']:.0f}% of the pinned copies' rate; first call {first:.3f} s)")
                reg_ok = bool(np.array_equal(out[:64], multi.retarget(x[:64])))
                res["agreement"].append(dict(workload=plan.name, path="numpy out= registered equals numpy in/out",
                                             equal=reg_ok))
                del pin_in, pin_out, out, x

        section(batch, f"{plan.name} batch")
        section(preview, f"{plan.name} preview")
        section(host, f"{plan.name} host data")
    return res


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.fused")
    p.add_argument("--export", type=Path, help="write plan-*.npz into this folder and stop")
    p.add_argument("--plans", type=Path, help="folder with plan-*.npz")
    p.add_argument("--only", nargs="*", default=["paper", "production"])
    p.add_argument("--device", default="cuda")
    p.add_argument("--frames", type=int, default=100000)
    p.add_argument("--host-frames", type=int, default=50000)
    p.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "out")
    a = p.parse_args(argv)
    from bench.suite import _kernels_shim
    _kernels_shim()
    if a.export:
        for path in export(a.export, a.only):
            print(path, f"{path.stat().st_size / 1e6:.1f} MB")
        return 0
    plans = [Plan(a.plans / f"plan-{n}.npz") for n in a.only]
    t = time.perf_counter()
    a.out.mkdir(parents=True, exist_ok=True)

    def save(res):
        res["meta"]["total_s"] = time.perf_counter() - t
        path = a.out / f"fused-{res['meta']['device'].replace(':', '')}.json"
        path.write_text(json.dumps(res, indent=1))
        return path

    print(save(run(plans, a.device, a.frames, a.host_frames, save=save)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
