"""Probe: the host-data paths of a CUDA pipeline, old against new, in one process.

    python tools/probe_host_paths.py --plans .plans [--only paper production] [--device cuda] [--preview-only]
                                     [--out FILE]

For each plan exported by ``python -m bench.fused --export DIR`` (bench.fused.Plan, its default pipeline):

- the pinned H2D + D2H copies alone (frames/s, the two copies one after the other): the rate the staged
  paths are held against;
- NumPy in / NumPy out, ``out=`` and a new output per call: ``NumpyCuda.overlap_host_copies`` off (the
  staging copies one after the other) and on, at 8 and, where the host has the cores, 16 copy threads
  (``NumpyCuda.copy_threads``); every round runs each variant once (the order rotated), medians;
- the preview, host in / host out, per form (``--forms``): the graph's own copies or the pinned buffers
  read and written by the kernel in place (``PreviewGraphs.zero_copy``), a new result copied out of the
  pinned result buffer or a lent pinned buffer the kernel wrote (``PreviewGraphs.LEASE_MIN_BYTES``:
  None, as shipped, 0); median of blocks of calls,
  rounds interleaved; device in / device out, copy in, graph, copy out against the grid form's one launch
  relaunched with the frame's addresses (``PreviewGraphs.device_direct``), rounds interleaved, and the
  relaunched form again after bursts of registered NumPy, staged NumPy ``out=``, 16 registered frames,
  pinned-graph and pinned-direct previews on the same pipeline (:func:`direct_after_host`);
- Warp's host-side cost per call of the calls a preview makes, and the host memcpy of a frame;
- every new path against the old one, bit for bit.

Prints a table and writes JSON (default bench/out/probe_host_paths.json).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.fused import Plan  # noqa: E402
from bench.timing import command_line, measure  # noqa: E402


@contextlib.contextmanager
def attrs(cls, values: dict):
    """Set class attributes for the block, then put the old values back."""
    old = {k: getattr(cls, k) for k in values}
    for k, v in values.items():
        setattr(cls, k, v)
    try:
        yield
    finally:
        for k, v in old.items():
            setattr(cls, k, v)


def rounds(variants: dict, run, n: int) -> dict:
    """{name: [seconds]}: ``n`` rounds, each ``run(name)`` once per variant, the order rotated each round
    (slow drift of clocks or memory lands on every variant alike)."""
    names, out = list(variants), {k: [] for k in variants}
    for r in range(n):
        for name in names[r % len(names):] + names[:r % len(names)]:
            out[name].append(run(name))
    return out


def once(fn) -> float:
    """Seconds of one call of ``fn`` (bench.timing.measure, no warm-up)."""
    return measure(fn, warmup=0, min_repeats=1, max_repeats=1, budget_s=0)["median_s"]


def per_call_us(fn, sync, n=200, reps=7) -> float:
    """Host-side us per call of ``fn`` (the device drained before and after each timed loop, not in it)."""
    ts = []
    for _ in range(reps + 1):
        sync()
        t = time.perf_counter()
        for _ in range(n):
            fn()
        ts.append((time.perf_counter() - t) / n)
        sync()
    return 1e6 * statistics.median(ts[1:])


def call_costs(wp, dev, v: int) -> dict:
    """Host us per call of the preview's Warp calls (tiny copies: enqueue cost, not DMA time) and of
    the host memcpy of one frame and one third of it (float32, ``v`` rows)."""
    sync = (lambda: wp.synchronize_device(dev))
    s = dev.stream
    h = wp.zeros(1024, dtype=wp.vec3, device="cpu", pinned=True)
    d, d2 = wp.zeros(1024, dtype=wp.vec3, device=dev), wp.zeros(1024, dtype=wp.vec3, device=dev)
    ev = wp.Event(dev)
    with wp.ScopedCapture(device=dev) as cap:
        wp.copy(d2, d, 0, 0, 16)
    res = {"wp.copy H2D (offsets, count, stream)": per_call_us(lambda: wp.copy(d, h, 16, 16, 16, s), sync),
           "wp.copy D2H (offsets, count, stream)": per_call_us(lambda: wp.copy(h, d, 16, 16, 16, s), sync),
           "stream.record_event(event)": per_call_us(lambda: s.record_event(ev), sync),
           "wp.record_event() (new event)": per_call_us(lambda: wp.record_event(), sync),
           "wp.capture_launch(graph, stream), one copy": per_call_us(lambda: wp.capture_launch(cap.graph, s), sync)}
    s.record_event(ev)
    sync()
    res["wp.synchronize_event(event), complete"] = per_call_us(lambda: wp.synchronize_event(ev), sync)
    res["wp.synchronize_stream(stream), idle"] = per_call_us(lambda: wp.synchronize_stream(s), sync)
    try:                        # Warp's private native call under wp.copy, for reference only
        core = wp._src.context.runtime.core
        res["raw wp_memcpy_h2d (private, reference)"] = per_call_us(
            lambda: core.wp_memcpy_h2d(dev.context, d.ptr, h.ptr, 192, s.cuda_stream), sync)
    except AttributeError:
        pass
    a, b = np.ones((v, 3), np.float32), np.empty((v, 3), np.float32)
    k = v // 3
    res[f"np.copyto one frame ({a.nbytes >> 10} KB)"] = per_call_us(lambda: np.copyto(b, a), sync, n=50)
    res["np.copyto a third of it"] = per_call_us(lambda: np.copyto(b[:k], a[:k]), sync, n=50)
    res["np.ndarray.copy() one frame"] = per_call_us(lambda: a.copy(), sync, n=50)
    return res


def batch(wp, NumpyCuda, p, plan, frames: int, n_rounds: int, dev) -> list[dict]:
    """Pinned copies alone; NumPy in / out (out=, new output) per staging variant; equality rows."""
    from warpwave.warp_bridge.launch import available_cores

    sync = (lambda: wp.synchronize_device(dev))
    base = plan.frames(min(frames, 10000))
    x = np.concatenate([base] * (-(-frames // len(base))))[:frames]
    pin_in, pin_out = p.pinned_frames(frames), p.pinned_frames(frames)
    pin_in.numpy()[...] = x
    dbuf = wp.empty((frames, plan.vertices), dtype=wp.vec3, device=dev)
    h2d = measure(lambda: wp.copy(dbuf, pin_in), sync=sync, min_repeats=3, max_repeats=5, budget_s=0.1)
    d2h = measure(lambda: wp.copy(pin_out, dbuf), sync=sync, min_repeats=3, max_repeats=5, budget_s=0.1)
    del dbuf, pin_in, pin_out
    copies_fps = frames / (h2d["median_s"] + d2h["median_s"])
    rows = [dict(workload=plan.name, path="pinned H2D + D2H copies alone", frames=frames, frames_per_s=copies_fps,
                 h2d_s=h2d["median_s"], d2h_s=d2h["median_s"])]
    variants = {"serial, 8 threads": dict(overlap_host_copies=False, copy_threads=8),
                "overlap, 8 threads": dict(overlap_host_copies=True, copy_threads=8)}
    if available_cores() >= 16:
        variants.update({"serial, 16 threads": dict(overlap_host_copies=False, copy_threads=16),
                         "overlap, 16 threads": dict(overlap_host_copies=True, copy_threads=16)})
    out, ref = np.empty_like(x), np.empty_like(x)
    for case in ("numpy in/out, out=", "numpy in/out, new output"):
        new_output = case.endswith("new output")

        def result(name):
            """One call in variant ``name``; its result (``out`` itself for out=)."""
            with attrs(NumpyCuda, variants[name]):
                return p.retarget(x) if new_output else p.retarget(x, out=out)

        for name in variants:                                    # warm-up: staging buffers, pool threads
            result(name)
        samples = rounds(variants, lambda name: once(lambda: result(name)), n_rounds)
        ref[...] = result("serial, 8 threads")
        old = statistics.median(samples["serial, 8 threads"])
        for name, ts in samples.items():
            m = statistics.median(ts)
            rows.append(dict(workload=plan.name, path=f"{case}, {name}", frames=frames, frames_per_s=frames / m,
                             median_s=m, samples_s=ts, of_pinned_copies=frames / m / copies_fps,
                             speedup_vs_old=old / m, equal_to_old=bool(np.array_equal(result(name), ref))))
    return rows


def preview(wp, PreviewGraphs, p, plan, calls: int, block: int, dev) -> list[dict]:
    """Preview host in / out of ``p``'s form: the graph's own copies against the pinned buffers read and
    written in place (``PreviewGraphs.zero_copy``, where the form allows it); device in / out beside;
    each against the first bit for bit on two frames in turn. A variant's graph is captured when it
    first runs, so each variant gets its own preview state (the form set again)."""
    one, two = plan.frames(2, start=7)
    variants = {"graph copies": dict(zero_copy=False),
                "zero copy, new results copied": dict(LEASE_MIN_BYTES=None),
                "as shipped (zero copy where the form allows, results lent from LEASE_MIN_BYTES)": {},
                "zero copy, every new result lent": dict(LEASE_MIN_BYTES=0)}
    states = {}
    for name, kw in variants.items():
        with attrs(PreviewGraphs, kw):
            p.preview_form = p.preview_form            # a new preview state for this variant
            p.preview(one)
            states[name] = p._preview

    def run(name):
        p._preview = states[name]
        with attrs(PreviewGraphs, variants[name]):
            return measure(lambda: p.preview(one), warmup=3, min_repeats=block, max_repeats=block, budget_s=0)

    def outputs(name):
        p._preview = states[name]
        with attrs(PreviewGraphs, variants[name]):
            return [p.preview(f) for f in (one, two, one)]

    blocks = rounds(variants, run, max(1, -(-calls // block)))
    rows, _ = block_rows(plan, blocks, block, outputs, f"preview host in/out, {p.preview_form}",
                         lambda name: dict(zero_copy=bool(states[name].host().get("zero_copy", False))))
    rows += device_preview(wp, PreviewGraphs, p, plan, (one, two), calls, block, dev)
    return rows


def block_rows(plan, blocks: dict, block: int, outputs, path: str, extra=lambda name: {}) -> tuple[list[dict], list]:
    """(rows, the first variant's outputs): one row per variant of ``blocks`` ({name: [measure() of a block
    of ``block`` calls]}), the median of its blocks' medians, its fastest block, its speed against the
    first variant's, and ``outputs(name)`` (a list of arrays) against the first variant's bit for bit;
    ``extra(name)`` adds to its row."""
    first = next(iter(blocks))
    old = statistics.median(b["median_s"] for b in blocks[first])
    rows, ref = [], None
    for name, bs in blocks.items():
        got = outputs(name)
        ref = got if ref is None else ref
        m = statistics.median(b["median_s"] for b in bs)
        rows.append(dict(workload=plan.name, path=f"{path}, {name}", **extra(name), calls=block * len(bs),
                         median_us=1e6 * m, min_block_us=1e6 * min(b["median_s"] for b in bs),
                         speedup_vs_old=old / m, equal_to_old=all(np.array_equal(g, r) for g, r in zip(got, ref))))
    return rows, ref


def device_preview(wp, PreviewGraphs, p, plan, host, calls: int, block: int, dev) -> list[dict]:
    """Preview device in / out of ``p``'s form on the two ``host`` frames copied to the device: copy into a
    captured buffer, graph, copy out against the form's one launch relaunched with the frame's and result's
    addresses (``PreviewGraphs.device_direct``, where the form allows it), rounds interleaved, each against
    the first bit for bit on the two frames."""
    frames = [wp.array(f, dtype=wp.vec3, device=dev) for f in host]
    variants = {"copies and graph": dict(device_direct=False)}
    if p._preview.direct_host:
        variants["one relaunched launch"] = dict(device_direct=True)

    def sync():
        wp.synchronize_device(dev)

    def run(name):
        with attrs(PreviewGraphs, variants[name]):
            return measure(lambda: p.preview(frames[0]), sync=sync, warmup=3, min_repeats=block,
                           max_repeats=block, budget_s=0)

    def outputs(name):
        with attrs(PreviewGraphs, variants[name]):
            return [p.preview(f).numpy() for f in (frames[0], frames[1], frames[0])]

    blocks = rounds(variants, run, max(1, -(-calls // block)))
    rows, ref = block_rows(plan, blocks, block, outputs, f"preview device in/out, {p.preview_form}")
    if p._preview.direct_host:
        rows += direct_after_host(PreviewGraphs, p, plan, host, frames, ref[0], block, sync)
    return rows


def direct_after_host(PreviewGraphs, p, plan, host, frames, ref, block: int, sync) -> list[dict]:
    """The relaunched device preview after the same pipeline ran host previews (registered NumPy, staged
    NumPy out=, 16 registered frames then freed as bench.fused does, pinned through their graph, pinned
    by the direct launch): bench.fused's auto row at production scale took 188-221 us after its host
    rows on H100s against 115-131 us on pipelines that ran device frames alone (the registered,
    pinned-graph and pinned-direct bursts found nothing on 2026-12-24; the staged and 16-frame ones came
    after). Blocks of device previews after bursts of each kind, each block against the first. ``host``:
    the two frames of ``frames`` on the host."""
    host = np.stack(host).astype(np.float32)
    outs = np.empty_like(host)
    was = p.register_host
    p.register_host = True
    rows = []
    try:
        with attrs(PreviewGraphs, dict(device_direct=True)):
            pin_in, pin_out = p.pinned_frames(1), p.pinned_frames(1)
            pin_in.numpy()[0] = host[0]

            def staged():                   # NumPy out= through the pinned buffers (not registered)
                p.register_host = False
                p.preview(host[1], out=outs[1])
                p.register_host = True

            def animation():                # bench.fused's 16 registered frames in turn, then freed
                anim = np.ascontiguousarray(np.broadcast_to(host[0], (16,) + host[0].shape))
                res = np.empty_like(anim)
                for i in range(16):
                    p.preview(anim[i], out=res[i])

            bursts = {"after registered NumPy previews": lambda: p.preview(host[0], out=outs[0]),
                      "after staged NumPy out= previews": staged,
                      "after 16 registered frames in turn, freed": animation,
                      "after pinned previews (their graph)": lambda: p.preview(pin_in[0], out=pin_out[0]),
                      "after pinned direct launches": lambda: p._preview.run_direct(pin_in[0].ptr, pin_out[0].ptr)}
            for label in ("before", *bursts, "again, no host previews between"):
                for _ in range(20 if label in bursts else 0):
                    bursts[label]()
                m = measure(lambda: p.preview(frames[0]), sync=sync, warmup=3, min_repeats=4 * block,
                            max_repeats=4 * block, budget_s=0)
                got = p.preview(frames[0]).numpy()
                rows.append(dict(workload=plan.name, path=f"preview device in/out, {p.preview_form}, one relaunched "
                                 f"launch, {label}", calls=4 * block, median_us=1e6 * m["median_s"],
                                 equal_to_old=bool(np.array_equal(got, ref))))
                if label == "after registered NumPy previews":
                    rows[-1]["registered_used"] = "direct" in p._preview._cache and bool(np.array_equal(outs[0], ref))
    finally:
        p.register_host = was
    return rows


def table(rows: list[dict]) -> str:
    lines = [f"{'workload':<11} {'path':<74} {'value':>14} {'vs old':>7} {'of copies':>9} {'equal':>6}"]
    for r in rows:
        val = f"{r['median_us']:.1f} us" if "median_us" in r else f"{r['frames_per_s']:.0f} f/s"
        vs = f"{r['speedup_vs_old']:.3f}" if "speedup_vs_old" in r else ""
        of = f"{100 * r['of_pinned_copies']:.1f}%" if "of_pinned_copies" in r else ""
        eq = str(r["equal_to_old"]) if "equal_to_old" in r else ""
        lines.append(f"{r['workload']:<11} {r['path'][:74]:<74} {val:>14} {vs:>7} {of:>9} {eq:>6}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python tools/probe_host_paths.py", description=__doc__.split("\n")[0])
    ap.add_argument("--plans", type=Path, default=Path(".plans"), help="folder with plan-<name>.npz")
    ap.add_argument("--only", nargs="*", default=["paper", "production"])
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--host-frames", type=int, default=50000, help="paper frames; production gets a tenth")
    ap.add_argument("--rounds", type=int, default=7, help="alternating rounds of the batch variants")
    ap.add_argument("--calls", type=int, default=600, help="preview calls per variant (>= 300)")
    ap.add_argument("--block", type=int, default=50, help="preview calls per timed block")
    ap.add_argument("--forms", nargs="*", default=["grid", "split"], help="preview forms to time")
    ap.add_argument("--preview-only", action="store_true", help="time the previews, not the batch paths")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "bench/out/probe_host_paths.json")
    a = ap.parse_args(argv)
    from bench.suite import _kernels_shim

    _kernels_shim()
    import warp as wp

    wp.config.quiet = True
    wp.init()
    from warpwave.warp_bridge.graphs import PreviewGraphs
    from warpwave.warp_bridge.pinned import NumpyCuda

    dev = wp.get_device(a.device)
    if not dev.is_cuda:         # the switches do nothing on cpu: a dry run of the probe itself
        print(f"{dev} is not a CUDA device: a dry run (the old and new paths are the same here)")
    res = dict(meta=dict(date=time.strftime("%Y-%m-%dT%H:%M:%S%z"), command=command_line("python tools/probe_host_paths.py"), gpu=dev.name,
                         warp=wp.__version__, numpy=np.__version__,
                         defaults=dict(copy_threads=NumpyCuda.copy_threads,
                                       overlap_host_copies=NumpyCuda.overlap_host_copies,
                                       zero_copy=PreviewGraphs.zero_copy,
                                       device_direct=PreviewGraphs.device_direct)), rows=[], call_costs_us={})
    a.out.parent.mkdir(parents=True, exist_ok=True)
    for name in a.only:
        plan = Plan(a.plans / f"plan-{name}.npz")
        p = plan.pipeline(a.device)
        frames = a.host_frames if name == "paper" else max(1, a.host_frames // 10)
        print(f"{name}: {plan.vertices} vertices, {frames} host frames", flush=True)
        if dev.is_cuda:
            res["call_costs_us"][name] = call_costs(wp, dev, plan.vertices)
        for form in a.forms:
            p.preview_form = form
            res["rows"] += preview(wp, PreviewGraphs, p, plan, max(300, a.calls), a.block, dev)
        if not a.preview_only:
            res["rows"] += batch(wp, NumpyCuda, p, plan, frames, a.rounds, dev)
        a.out.write_text(json.dumps(res, indent=1))
    print(table(res["rows"]))
    for name, costs in res["call_costs_us"].items():
        print(f"{name} host us per call: " + ", ".join(f"{k} {v:.2f}" for k, v in costs.items()))
    print(a.out)
    return 0 if all(r.get("equal_to_old", True) for r in res["rows"]) else 1


if __name__ == "__main__":
    sys.exit(main())
