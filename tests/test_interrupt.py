"""Interrupted ``warpwave retarget`` runs never leave a partial file under the output name.

Documented behaviour (warpwave/io/atomic.py, ``warpwave retarget --help``, docs/robustness.md): the
output is written to a hidden temporary file (``.<name>.<random>.part<ext>``, plus a side file
``...part<ext>.frames`` / ``...part<ext>.npy`` for MDD / npz; a hidden ``.<folder>.<random>.part``
folder for OBJ/PLY sequences) beside the target and renamed onto it only when complete.

- SIGKILL: no file under the output name; only the hidden temporary file(s) may remain. An existing
  output replaced with ``--force`` is untouched.
- SIGINT (Ctrl-C, KeyboardInterrupt) and SIGTERM (``kill PID``; the CLI turns it into the same
  unwinding): the writer is aborted, the temporary files are removed, the command prints one line and
  exits with status 130.
- Runs are not resumable: running the same command again starts over and writes the whole output.

Each run streams a 10,000-frame PC2 through ``--chunk 1`` (about 2 s if not interrupted) and is
signalled once its temporary output holds data.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from warpwave.io import open_animation, write_animation

NUM_FRAMES = 10_000


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    import importlib.util
    tool = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tools", "long_animation.py")
    spec = importlib.util.spec_from_file_location("long_animation", tool)
    la = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(la)
    d = tmp_path_factory.mktemp("interrupt_inputs")
    face = la.small_face()
    paths = la.write_inputs(os.fspath(d), *face, NUM_FRAMES)
    return paths


def _cmd(inputs, out, *extra):
    return [sys.executable, "-m", "warpwave.cli", "retarget", "--source-neutral", inputs["s"], "--source-anim",
            inputs["a"], "--target-neutral", inputs["t"], "--out", os.fspath(out), "--chunk", "1", "--quiet", *extra]


def _temporaries(folder, name):
    """Hidden temporary entries of output ``name`` in ``folder`` and their total size in bytes."""
    found, size = [], 0
    for n in os.listdir(folder):
        if n.startswith("." + name + ".") and ".part" in n:
            found.append(n)
            p = os.path.join(folder, n)
            if os.path.isdir(p):
                size += sum(os.path.getsize(os.path.join(p, f)) for f in os.listdir(p))
            else:
                size += os.path.getsize(p)
    return found, size


def _sigint_default():
    """In the child before exec: SIGINT handled as at a terminal. A test run started as a background job
    of a non-interactive shell inherits SIGINT ignored, and Python then installs no KeyboardInterrupt
    handler, so the CLI would (rightly) ignore the signal the test sends."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _run_and_signal(cmd, folder, name, sig, min_bytes=50_000, timeout=60):
    """Start ``cmd``, wait until its temporary output holds ``min_bytes``, send ``sig``; return (rc, stderr)."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_sigint_default)
    t0 = time.monotonic()
    try:
        while True:
            if proc.poll() is not None:
                raise AssertionError(f"the run ended (rc {proc.returncode}) before it could be interrupted: "
                                     f"{proc.stderr.read()[-1500:]}")
            if time.monotonic() - t0 > timeout:
                raise AssertionError("no temporary output appeared")
            if _temporaries(folder, name)[1] >= min_bytes:
                break
            time.sleep(0.005)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, err


OUTPUTS = ["o.pc2", "o.mdd", "o.npy", "o.npz", "seq/f_####.ply"]


def _target(tmp_path, out):
    """(path to pass, folder holding the temporaries, name they start with, function listing what was
    written under the output name). A sequence goes into an existing (empty) folder: the CLI wants the
    folder to exist, and the writer then keeps its temporary folder inside it."""
    p = tmp_path / out
    if "#" in out:
        p.parent.mkdir()
        return p, p.parent, p.parent.name, lambda: [n for n in os.listdir(p.parent) if n.startswith("f_")]
    return p, tmp_path, p.name, lambda: [p.name] if p.exists() else []


@pytest.mark.parametrize("out", OUTPUTS)
def test_killed_run_leaves_no_output(inputs, tmp_path, out):
    arg, folder, name, written = _target(tmp_path, out)
    rc, _ = _run_and_signal(_cmd(inputs, arg), folder, name, signal.SIGKILL)
    assert rc == -signal.SIGKILL
    assert written() == [], f"{written()} exist(s) after SIGKILL"
    left = sorted(set(os.listdir(folder)))
    tmps, _ = _temporaries(folder, name)
    assert left == sorted(tmps), f"unexpected entries after SIGKILL: {left}"
    assert tmps, "a hard kill cannot clean up; the hidden temporary output is expected to remain"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("out", OUTPUTS)
def test_ctrl_c_and_sigterm_clean_up(inputs, tmp_path, out, sig):
    arg, folder, name, written = _target(tmp_path, out)
    rc, err = _run_and_signal(_cmd(inputs, arg), folder, name, sig)
    assert rc == 130, err
    assert "interrupted" in err and "Traceback" not in err, err
    assert written() == []
    assert os.listdir(folder) == [], f"left behind after Ctrl-C: {os.listdir(folder)}"


def test_killed_overwrite_keeps_the_previous_output(inputs, tmp_path):
    """--force replaces O only when the new file is complete; a kill mid-way keeps the old O."""
    out = tmp_path / "o.pc2"
    old = np.full((3, 569, 3), 7.0, np.float32)
    write_animation(out, old)
    before = out.read_bytes()
    rc, _ = _run_and_signal(_cmd(inputs, out, "--force"), tmp_path, "o.pc2", signal.SIGKILL)
    assert rc == -signal.SIGKILL
    assert out.read_bytes() == before


def test_rerun_after_kill_starts_over_and_completes(inputs, tmp_path):
    """Not resumable: after a kill the same command (no --force needed: O was never created) writes
    the whole output; the stale hidden temporary file of the killed run is left alone."""
    out = tmp_path / "o.pc2"
    _run_and_signal(_cmd(inputs, out), tmp_path, "o.pc2", signal.SIGKILL)
    stale, _ = _temporaries(tmp_path, "o.pc2")
    assert len(stale) == 1
    done = subprocess.run(_cmd(inputs, out), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    with open_animation(out) as r, open_animation(inputs["a"]) as a:
        assert r.num_frames == a.num_frames == NUM_FRAMES
        assert np.isfinite(r[NUM_FRAMES - 1]).all()
    assert _temporaries(tmp_path, "o.pc2")[0] == stale


@pytest.mark.parametrize("out", ["o.pc2", "o.npz"])
def test_bad_frame_mid_stream_leaves_no_output(inputs, tmp_path, out, capsys):
    """A corrupt frame deep in the input (NaN at frame 7,777) stops the run with one line naming the
    file and frame; nothing is left under the output name and no temporary file remains."""
    from warpwave.cli import main

    bad = tmp_path / "in" / "bad.pc2"
    bad.parent.mkdir()
    raw = bytearray(open(inputs["a"], "rb").read())
    off = 32 + (7_777 * 569 + 12) * 12
    raw[off:off + 4] = np.array([np.nan], "<f4").tobytes()
    bad.write_bytes(bytes(raw))
    target = tmp_path / out
    rc = main(["retarget", "--source-neutral", inputs["s"], "--source-anim", str(bad), "--target-neutral",
               inputs["t"], "--out", str(target), "--chunk", "500", "--quiet"])
    err = capsys.readouterr().err
    assert rc != 0
    assert str(bad) in err and "frame 7777" in err and "vertex 12" in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert os.listdir(tmp_path) == ["in"], os.listdir(tmp_path)
