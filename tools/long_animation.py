"""Retarget a long generated animation through the streaming CLI path and report peak memory and time.

The pipeline measured is exactly ``warpwave retarget`` (PC2 in, PC2 out): the source animation is read
chunk by chunk (:func:`warpwave.io.open_animation`), retargeted (:class:`warpwave.Retargeter`) and
written chunk by chunk to a temporary file renamed at the end (:class:`warpwave.io.AnimationWriter`).

Input. By default the paper-scale face: the bundled ICT face crop remeshed to subdivision connectivity
(``remesh(v, f, levels=3, base_faces=90)``; the remesher refines the base where needed: 200 base
faces and 6,574 vertices when last run, about twice the paper's scale), written as semi-regular OBJ meshes (so
the CLI uses them as they are), and a PC2 of ``--frames`` frames generated as a stream: the neutral
plus smoothly varying weights of a few ICT expression shapes (smile, frown, blink, jaw open, brows).
The target is ICT identity000 on the same semi-regular mesh. ``--small`` uses a generated
semi-regular disk instead (no remeshing, a few hundred vertices) for quick runs and the tests.

Measurement. The CLI runs in a child process; this process samples the child's ``/proc/<pid>/status``
every 10 ms (RssAnon: heap and arrays; RssFile: pages of mapped files, e.g. the memory-mapped input,
which the kernel may drop at any time) and reads its ``VmHWM`` (peak resident set) at exit through a
wrapper. Disk: two PC2 files of frames x vertices x 12 bytes (15.8 GB each for 200k x 6,574); ``--keep``
keeps them, otherwise they are deleted.

Usage::

    python tools/long_animation.py --frames 200000 --workdir SCRATCH_DIR      # paper scale, 32 GB of disk
    python tools/long_animation.py --small --frames 4000                        # seconds
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

# Run in the child: the CLI, then its own peak RSS from the kernel.
_CHILD = (
    "import json, sys\n"
    "from warpwave.cli import main\n"
    "rc = main(sys.argv[1:])\n"
    "status = dict(l.split(':', 1) for l in open('/proc/self/status') if ':' in l)\n"
    "print('@@' + json.dumps({'rc': rc, 'VmHWM_kB': int(status['VmHWM'].split()[0])}), flush=True)\n"
    "sys.exit(rc)\n"
)

EXPRESSIONS = ("mouthSmile_L", "mouthSmile_R", "mouthFrown_L", "eyeBlink_L", "eyeBlink_R", "jawOpen",
               "browInnerUp_L")


def small_face(seed: int = 0, levels: int = 2):
    """A semi-regular open disk (generated, no remeshing): (hierarchy, source neutral, target neutral,
    expression deltas (k, Vn, 3)); a few hundred vertices at 2 levels."""
    from scipy.spatial import Delaunay

    from warpwave import Hierarchy, subdivide

    rng = np.random.default_rng(seed)
    r = np.sqrt(np.linspace(0.05, 1, 40))
    a = np.arange(40) * 2.399963
    xy = np.vstack([[0, 0], np.column_stack([r * np.cos(a), r * np.sin(a)])])
    tri = Delaunay(xy).simplices
    p = xy[tri]
    cross = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0])
    tri[cross < 0] = tri[cross < 0][:, [0, 2, 1]]
    base = np.column_stack([xy, 0.3 * np.exp(-2 * (xy ** 2).sum(1))])
    h = Hierarchy.from_base(tri, levels)
    s0 = subdivide(h, base)
    t0 = subdivide(h, base * [1.2, 0.9, 1.5] + rng.normal(scale=0.01, size=base.shape))
    deltas = np.stack([subdivide(h, rng.normal(scale=0.05, size=base.shape)) for _ in range(4)])
    return h, s0, t0, deltas


def paper_face(levels: int = 3, base_faces: int = 90):
    """The ICT face crop remeshed: (hierarchy, source neutral, target neutral (identity000), deltas)."""
    from warpwave import remesh
    from warpwave.data import ict_face

    v, f = ict_face()
    rm = remesh(v, f, levels=levels, base_faces=base_faces)
    s0 = rm.sample(v)
    t0 = rm.sample(ict_face("identity000")[0])
    deltas = np.stack([rm.sample(ict_face(n)[0]) - s0 for n in EXPRESSIONS])
    return rm.hierarchy, s0, t0, deltas


def weights(frames: np.ndarray, k: int) -> np.ndarray:
    """(len(frames), k) smooth expression weights in [0, 1] (incommensurate sine periods)."""
    periods = 37.0 + 23.0 * np.arange(k) ** 1.3
    return 0.5 - 0.5 * np.cos(2 * np.pi * frames[:, None] / periods[None, :])


def write_inputs(workdir: str, h, s0, t0, deltas, num_frames: int, chunk: int = 2048) -> dict:
    """Write s.obj, t.obj (semi-regular, warpwave order) and a.pc2 (streamed); return the paths."""
    from warpwave.io import AnimationWriter, write_mesh

    paths = {k: os.path.join(workdir, n) for k, n in (("s", "s.obj"), ("t", "t.obj"), ("a", "a.pc2"),
                                                      ("o", "o.pc2"))}
    write_mesh(paths["s"], s0, h.faces(), overwrite=True)
    write_mesh(paths["t"], t0, h.faces(), overwrite=True)
    flat = deltas.reshape(len(deltas), -1)
    with AnimationWriter(paths["a"], len(s0), overwrite=True) as w:
        for a in range(0, num_frames, chunk):
            idx = np.arange(a, min(a + chunk, num_frames))
            w.write((s0.reshape(-1) + weights(idx, len(deltas)) @ flat).reshape(len(idx), -1, 3).astype(np.float32))
    return paths


def _status(pid: int) -> dict:
    try:
        with open(f"/proc/{pid}/status") as fh:
            return {k: int(v.split()[0]) for k, v in (l.split(":", 1) for l in fh if l.startswith(("Rss", "VmHWM")))}
    except (OSError, ValueError):
        return {}


def run_cli(paths: dict, chunk: int = 256, backend: str = "scipy", extra=()) -> dict:
    """Run ``warpwave retarget`` on ``paths`` in a child process; return peak memory (MB) and seconds."""
    if os.path.exists(paths["o"]):
        os.remove(paths["o"])
    args = ["retarget", "--source-neutral", paths["s"], "--source-anim", paths["a"], "--target-neutral", paths["t"],
            "--out", paths["o"], "--chunk", str(chunk), "--backend", backend, "--quiet", *extra]
    t = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    peak = {"RssAnon": 0, "RssFile": 0}
    done = threading.Event()

    def sample():
        while not done.is_set():
            st = _status(proc.pid)
            for k in peak:
                peak[k] = max(peak[k], st.get(k, 0))
            done.wait(0.01)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    out, err = proc.communicate()
    done.set()
    th.join()
    seconds = time.perf_counter() - t
    line = [l for l in out.splitlines() if l.startswith("@@")]
    if proc.returncode != 0 or not line:
        raise RuntimeError(f"warpwave retarget failed (rc {proc.returncode}): {err[-2000:]}")
    info = json.loads(line[-1][2:])
    return {"seconds": seconds, "peak_rss_MB": info["VmHWM_kB"] / 1024, "peak_anon_MB": peak["RssAnon"] / 1024,
            "peak_file_MB": peak["RssFile"] / 1024}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=200_000)
    p.add_argument("--small", action="store_true", help="a generated few-hundred-vertex face instead of ICT")
    p.add_argument("--levels", type=int, default=3)
    p.add_argument("--base-faces", type=int, default=90)
    p.add_argument("--chunk", type=int, default=256, help="--chunk of warpwave retarget")
    p.add_argument("--backend", default="scipy", choices=("scipy", "warp"))
    p.add_argument("--workdir", default=None, help="folder for the PC2 files (default: a temporary folder)")
    p.add_argument("--keep", action="store_true", help="keep the PC2 files")
    args = p.parse_args(argv)

    workdir = args.workdir or tempfile.mkdtemp(prefix="warpwave_long_")
    os.makedirs(workdir, exist_ok=True)
    try:
        t = time.perf_counter()
        h, s0, t0, deltas = small_face() if args.small else paper_face(args.levels, args.base_faces)
        print(f"mesh: {h.faces(0).shape[0]} base faces, {h.levels} levels, {h.num_vertices()} vertices "
              f"({time.perf_counter() - t:.1f} s)", flush=True)
        need = 2 * args.frames * 12 * h.num_vertices()
        free = shutil.disk_usage(workdir).free
        if free < need * 1.05:
            print(f"not enough disk in {workdir}: need about {need / 1e9:.1f} GB, {free / 1e9:.1f} GB free",
                  file=sys.stderr)
            return 1
        t = time.perf_counter()
        paths = write_inputs(workdir, h, s0, t0, deltas, args.frames)
        size = os.path.getsize(paths["a"])
        print(f"input: {args.frames} frames, {size / 1e9:.2f} GB PC2 ({time.perf_counter() - t:.1f} s to write)",
              flush=True)
        r = run_cli(paths, chunk=args.chunk, backend=args.backend)
        out = os.path.getsize(paths["o"])
        print(f"retarget ({args.backend}, chunk {args.chunk}): {r['seconds']:.1f} s, "
              f"{args.frames / r['seconds']:.0f} frames/s; peak RSS {r['peak_rss_MB']:.0f} MB "
              f"(sampled peaks: anonymous {r['peak_anon_MB']:.0f} MB, file-backed {r['peak_file_MB']:.0f} MB); "
              f"output {out / 1e9:.2f} GB", flush=True)
        print(json.dumps({"frames": args.frames, "vertices": h.num_vertices(), **r}))
    finally:
        if not args.keep:
            for n in ("a.pc2", "o.pc2", "s.obj", "t.obj"):
                try:
                    os.remove(os.path.join(workdir, n))
                except OSError:
                    pass
            if args.workdir is None:
                shutil.rmtree(workdir, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
