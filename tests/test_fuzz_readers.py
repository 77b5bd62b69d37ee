"""Fuzzing every reader of :mod:`warpwave.io`: PC2, MDD, npy, npz, OBJ, PLY (ASCII, binary LE/BE), OBJ/PLY
sequences and USD (when ``pxr`` is importable).

The contract checked on every case (:func:`attempt`): reading either returns an array of the shape the
reader announced, finite, of a float dtype (meshes: finite (V, 3) vertices and (F, 3) faces indexing
them), or raises :class:`warpwave.io.AnimationFileError` whose message names the file. Any other
exception type, an error that does not name the file, or a wrong-shaped / non-finite result fails.

Cases: every truncation of each valid file (binary formats with a header must then fail), wrong
headers, huge declared counts (must fail fast without allocating: traced Python/NumPy allocations
below 16 MB and RSS growth below 64 MB), NaN/inf values, mixed vertex counts across a sequence, and
random byte mutations of valid files (hypothesis: flips, deletions, insertions, duplications; USD in
a child process so a crash of the C++ library would be reported rather than kill the run). A summary
line with the number of cases per format and outcome is printed at the end of the module.
"""
from __future__ import annotations

import json
import os
import resource
import struct
import subprocess
import sys
import textwrap
import time
import tracemalloc
import zipfile

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from strategies import profile, report_line
from warpwave.io import AnimationFileError, open_animation, read_mesh, write_animation, write_mesh

try:
    import pxr  # noqa: F401
    HAVE_USD = True
except ImportError:  # pragma: no cover - usd-core is an optional extra
    HAVE_USD = False

F, V = 4, 5
FACES = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4]], dtype=np.int32)

COUNTS: dict[str, dict[str, int]] = {}


def _tally(fmt: str, outcome: str, n: int = 1) -> None:
    d = COUNTS.setdefault(fmt, {})
    d[outcome] = d.get(outcome, 0) + n


@pytest.fixture(scope="module", autouse=True)
def _summary(request):
    yield
    total = sum(sum(d.values()) for d in COUNTS.values())
    parts = [f"{fmt} " + "/".join(f"{k} {v}" for k, v in sorted(d.items())) for fmt, d in sorted(COUNTS.items())]
    line = f"reader fuzz cases (test_fuzz_readers): {total} in all; " + "; ".join(parts)
    report_line(request.config, line)
    out = os.environ.get("WARPWAVE_FUZZ_SUMMARY")
    if out:
        with open(out, "w") as fh:
            json.dump(COUNTS, fh, indent=1)


# -------------------------------------------------------------------------------------------------
# valid files


def _frames(seed=0):
    return np.random.default_rng(seed).normal(size=(F, V, 3)).astype(np.float32)


def _ply_text(v, faces, fmt="ascii"):
    head = ["ply", f"format {fmt} 1.0", f"element vertex {len(v)}", "property float x", "property float y",
            "property float z", f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header"]
    if fmt == "ascii":
        body = "".join(f"{a!r} {b!r} {c!r}\n" for a, b, c in v.tolist()) + "".join(f"3 {a} {b} {c}\n" for a, b, c in faces.tolist())
        return ("\n".join(head) + "\n" + body).encode("ascii")
    o = "<" if fmt == "binary_little_endian" else ">"
    body = np.asarray(v, dtype=o + "f4").tobytes()
    rows = np.empty(len(faces), dtype=[("n", "u1"), ("i", o + "i4", (3,))])
    rows["n"], rows["i"] = 3, faces
    return ("\n".join(head) + "\n").encode("ascii") + body + rows.tobytes()


@pytest.fixture(scope="module")
def valid(tmp_path_factory):
    """{name: (extension, bytes, kind)} of small valid files; kind 'anim' or 'mesh'."""
    d = tmp_path_factory.mktemp("valid")
    fr = _frames()
    out = {}
    for name, ext, kw in (("pc2", ".pc2", {}), ("mdd", ".mdd", {}), ("npy32", ".npy", {}),
                          ("npy64", ".npy", {"frames": fr.astype(np.float64)}),
                          ("npz", ".npz", {"frame_rate": 24.0}), ("npz_deflate", ".npz", {"compress": True})):
        p = d / (name + ext)
        write_animation(p, kw.pop("frames", fr), **kw)
        out[name] = (ext, p.read_bytes(), "anim")
    v64 = fr[0].astype(np.float64)
    write_mesh(d / "m.obj", v64, FACES)
    out["obj"] = (".obj", (d / "m.obj").read_bytes(), "mesh")
    write_mesh(d / "m.ply", v64, FACES)
    out["ply_double_le"] = (".ply", (d / "m.ply").read_bytes(), "mesh")
    out["ply_ascii"] = (".ply", _ply_text(fr[0], FACES), "mesh")
    out["ply_le"] = (".ply", _ply_text(fr[0], FACES, "binary_little_endian"), "mesh")
    out["ply_be"] = (".ply", _ply_text(fr[0], FACES, "binary_big_endian"), "mesh")
    write_animation(d / "anim.glb", fr, faces=FACES, frame_rate=30.0)
    out["glb"] = (".glb", (d / "anim.glb").read_bytes(), "anim")
    if HAVE_USD:
        for ext in (".usda", ".usdc"):
            p = d / ("anim" + ext)
            write_animation(p, fr, faces=FACES, frame_rate=30.0)
            out[ext[1:]] = (ext, p.read_bytes(), "anim")
    return out


# -------------------------------------------------------------------------------------------------
# the contract


def attempt(path, kind: str) -> str:
    """Read ``path`` and check the contract; return 'ok' or 'error' (AnimationFileError naming the file).
    Raises AssertionError (with the file and the problem) for anything else."""
    path = os.fspath(path)
    try:
        if kind == "mesh":
            v, f = read_mesh(path)
            assert v.ndim == 2 and v.shape[1] == 3 and v.dtype.kind == "f" and np.isfinite(v).all(), v
            assert f.ndim == 2 and f.shape[1] == 3 and f.dtype.kind == "i", f
            assert f.size == 0 or (f.min() >= 0 and f.max() < len(v)), f
            # the same file as a one-frame animation
            with open_animation(path) as r:
                a = r.read()
            assert a.shape == (1, len(v), 3) and np.isfinite(a).all()
            return "ok"
        with open_animation(path) as r:
            a = r.read()
            assert a.shape == (r.num_frames, r.num_vertices, 3), (a.shape, r.shape)
            assert a.dtype in (np.float32, np.float64) and a.dtype == r.dtype
            assert np.isfinite(a).all()
            if r.num_frames:  # streaming in chunks gives the same frames
                b = np.concatenate(list(r.iter_chunks(3)))
                assert np.array_equal(a, b)
        return "ok"
    except AnimationFileError as e:
        assert path in str(e) or (e.path and os.path.abspath(e.path).startswith(os.path.abspath(path))), \
            f"{path}: the error does not name the file: {e}"
        assert str(e).strip() != path.strip(), f"{path}: error without a problem description"
        return "error"
    except AssertionError as e:
        raise AssertionError(f"{path}: reader returned a bad result: {e}") from None
    except Exception as e:
        raise AssertionError(f"{path}: reader raised {type(e).__name__} (not AnimationFileError): {e}") from e


def _write(d, name: str, ext: str, data: bytes):
    p = os.path.join(d, name + ext)
    with open(p, "wb") as fh:
        fh.write(data)
    return p


# -------------------------------------------------------------------------------------------------
# truncation


BINARY_WITH_HEADER = ("pc2", "mdd", "npy32", "npy64", "npz", "npz_deflate", "ply_le", "ply_be", "ply_double_le",
                      "ply_ascii", "glb")


@pytest.mark.parametrize("name", BINARY_WITH_HEADER + ("obj",))
def test_every_truncation(valid, name, tmp_path):
    ext, data, kind = valid[name]
    assert attempt(_write(tmp_path, "full", ext, data), kind) == "ok"
    ok_prefixes = []
    for n in range(len(data)):
        p = _write(tmp_path, f"cut{n}", ext, data[:n])
        outcome = attempt(p, kind)
        _tally(name, f"truncated-{outcome}")
        if outcome == "ok":
            ok_prefixes.append(n)
        os.remove(p)
    if name in BINARY_WITH_HEADER:
        # a header-declared size makes every strict prefix detectable
        assert not ok_prefixes, f"{name}: truncations to {ok_prefixes[:10]} bytes were read without an error"


@pytest.mark.skipif(not HAVE_USD, reason="usd-core (pxr) is not installed")
@pytest.mark.parametrize("name", ["usda", "usdc"])
def test_every_truncation_usd(valid, name, tmp_path):
    ext, data, kind = valid[name]
    # .usdc files that pass the crate table check are parsed in a child process by the reader (about
    # 0.3 s each), so truncations are sampled, not exhaustive
    step = max(1, len(data) // (150 if name == "usda" else 40))
    res = _child_attempts(tmp_path, ext, [data[:n] for n in range(0, len(data), step)])
    for k, v in res.items():
        _tally(name, f"truncated-{k}", v)
    assert set(res) <= {"ok", "error"}, res


# -------------------------------------------------------------------------------------------------
# wrong headers


def _pc2(points=V, frames=F, version=1, sig=b"POINTCACHE2\0", start=0.0, rate=1.0, data=None):
    body = data if data is not None else _frames().tobytes()
    return struct.pack("<12siiffi", sig, version, points, start, rate, frames) + body


def _mdd(frames=F, points=V, times=None, data=None):
    t = np.arange(frames, dtype=">f4") / 30 if times is None else np.asarray(times, ">f4")
    body = data if data is not None else _frames().astype(">f4").tobytes()
    return struct.pack(">ii", frames, points) + t.tobytes() + body


def _npy(header: str, body: bytes = None, version=(1, 0)):
    text = header.encode("latin1")
    text += b" " * ((64 - (len(text) + 11) % 64) % 64) + b"\n"
    lenfield = struct.pack("<H", len(text)) if version[0] == 1 else struct.pack("<I", len(text))
    body = _frames().tobytes() if body is None else body
    return b"\x93NUMPY" + bytes(version) + lenfield + text + body


def _case_id(x):
    """A case's label and extension name its test; its bytes do not."""
    return "bytes" if isinstance(x, bytes) else None


def _npz(members: dict, compress=False):
    import io
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED) as z:
        for k, v in members.items():
            # a fixed date: the archive's bytes (and so the test ids pytest-xdist's workers compare)
            # must not depend on the second the case was built in
            info = zipfile.ZipInfo(k, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = z.compression
            z.writestr(info, v)
    return buf.getvalue()


NPY_OK = "{'descr': '<f4', 'fortran_order': False, 'shape': (4, 5, 3), }"


def bad_headers():
    """(label, extension, bytes, kind): each must be refused with an AnimationFileError."""
    fr = _frames()
    cases = [
        ("pc2 signature", ".pc2", _pc2(sig=b"POINTCACHE3\0")),
        ("pc2 version", ".pc2", _pc2(version=2)),
        ("pc2 zero points", ".pc2", _pc2(points=0, data=b"")),
        ("pc2 negative points", ".pc2", _pc2(points=-5)),
        ("pc2 negative frames", ".pc2", _pc2(frames=-1)),
        ("pc2 nan rate", ".pc2", _pc2(rate=float("nan"))),
        ("pc2 zero rate", ".pc2", _pc2(rate=0.0)),
        ("pc2 inf start", ".pc2", _pc2(start=float("inf"))),
        ("pc2 one frame too many", ".pc2", _pc2(frames=F + 1)),
        ("pc2 extra bytes", ".pc2", _pc2(data=fr.tobytes() + b"\0\0\0\0")),
        ("pc2 empty", ".pc2", b""),
        ("pc2 points mismatch", ".pc2", _pc2(points=V + 1)),
        ("mdd negative frames", ".mdd", _mdd(frames=-1, times=[])),
        ("mdd zero points", ".mdd", _mdd(points=0, data=b"")),
        ("mdd swapped endianness", ".mdd", struct.pack("<ii", F, V) + np.zeros(F, "<f4").tobytes() + fr.tobytes()),
        ("mdd nan time", ".mdd", _mdd(times=[0, float("nan"), 2, 3])),
        ("mdd short", ".mdd", b"\0\0\0"),
        ("npy magic", ".npy", b"\x93NUMPX" + _npy(NPY_OK)[6:]),
        ("npy version 9", ".npy", _npy(NPY_OK, version=(9, 0))),
        ("npy int dtype", ".npy", _npy(NPY_OK.replace("<f4", "<i4"))),
        ("npy complex dtype", ".npy", _npy(NPY_OK.replace("<f4", "<c8"), body=fr.tobytes() * 2)),
        ("npy object dtype", ".npy", _npy(NPY_OK.replace("'<f4'", "'|O'"))),
        ("npy structured dtype", ".npy", _npy(NPY_OK.replace("'<f4'", "[('a', '<f4')]"))),
        ("npy shape 2d", ".npy", _npy(NPY_OK.replace("(4, 5, 3)", "(20, 3)"))),
        ("npy shape xy", ".npy", _npy(NPY_OK.replace("(4, 5, 3)", "(6, 5, 2)"))),
        ("npy shape negative", ".npy", _npy(NPY_OK.replace("(4, 5, 3)", "(-4, -5, 3)"))),
        ("npy shape float", ".npy", _npy(NPY_OK.replace("(4, 5, 3)", "(4.0, 5, 3)"))),
        ("npy shape bool", ".npy", _npy(NPY_OK.replace("(4, 5, 3)", "(True, 20, 3)"), body=fr.tobytes()[:240])),
        ("npy zero vertices", ".npy", _npy(NPY_OK.replace("(4, 5, 3)", "(4, 0, 3)"), body=b"")),
        ("npy garbage dict", ".npy", _npy("{'descr': '<f4', 'fortran_order': False, 'shape': (4, 5, 3), ")),
        ("npy not a dict", ".npy", _npy("[1, 2, 3]")),
        ("npy code", ".npy", _npy("__import__('os').system('true')")),
        ("npy missing key", ".npy", _npy("{'descr': '<f4', 'shape': (4, 5, 3)}")),
        ("npy header too long", ".npy", b"\x93NUMPY\x02\x00" + struct.pack("<I", 2**31) + b"{}"),
        ("npy truncated header", ".npy", b"\x93NUMPY\x01\x00\xff"),
        ("npz not a zip", ".npz", b"PK\x03\x04garbage"),
        ("npz empty zip", ".npz", _npz({})),
        ("npz wrong member", ".npz", _npz({"a.npy": _npy(NPY_OK), "b.npy": _npy(NPY_OK)})),
        ("npz member garbage", ".npz", _npz({"frames.npy": b"not an npy"})),
        ("npz member truncated", ".npz", _npz({"frames.npy": _npy(NPY_OK)[:-7]})),
        ("npz member int", ".npz", _npz({"frames.npy": _npy(NPY_OK.replace("<f4", "<i4"))})),
        ("npz bad frame_rate", ".npz", _npz({"frames.npy": _npy(NPY_OK), "frame_rate.npy": _npy(NPY_OK)})),
        ("npz negative frame_rate", ".npz", _npz({"frames.npy": _npy(NPY_OK),
                                                   "frame_rate.npy": _npy("{'descr': '<f8', 'fortran_order': False, 'shape': (), }",
                                                                          body=struct.pack("<d", -24.0))})),
        ("ply no magic", ".ply", b"plx\nformat ascii 1.0\nend_header\n"),
        ("ply no end_header", ".ply", b"ply\nformat ascii 1.0\nelement vertex 1\n"),
        ("ply bad format", ".ply", b"ply\nformat binary_middle_endian 1.0\nelement vertex 0\nend_header\n"),
        ("ply version 2", ".ply", b"ply\nformat ascii 2.0\nelement vertex 0\nend_header\n"),
        ("ply no format", ".ply", b"ply\nelement vertex 1\nproperty float x\nend_header\n1\n"),
        ("ply negative count", ".ply", b"ply\nformat ascii 1.0\nelement vertex -1\nproperty float x\nend_header\n"),
        ("ply unknown type", ".ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n1\n"),
        ("ply float list count", ".ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                                        b"property float z\nelement face 1\nproperty list float int vertex_indices\n"
                                        b"end_header\n0 0 0\n3 0 0 0\n"),
        ("ply no z", ".ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n"),
        ("ply repeated property", ".ply", b"ply\nformat binary_big_endian 1.0\nelement vertex 1\nproperty float x\n"
                                          b"property float y\nproperty float z\nproperty float x\nend_header\n"
                                          + b"\0" * 16),
        ("ply no vertex element", ".ply", b"ply\nformat ascii 1.0\nelement point 1\nproperty float x\nend_header\n1\n"),
        ("ply non-ascii header", ".ply", b"ply\nformat ascii 1.0\ncomment \xff\xfe\nelement vertex 0\nend_header\n"),
        ("ply face index out of range", ".ply", _ply_text(fr[0], np.array([[0, 1, 9]]))),
        ("ply face negative index", ".ply", _ply_text(fr[0], np.array([[0, 1, -2]]))),
        ("ply two-corner face", ".ply", _ply_text(fr[0], FACES).replace(b"3 0 1 2\n", b"2 0 1\n")),
        ("ply list longer than file", ".ply", _ply_text(fr[0], FACES, "binary_little_endian")[:-12] + b"\xff" + b"\0" * 11),
        ("ply trailing garbage", ".ply", _ply_text(fr[0], FACES, "binary_little_endian") + b"xyz"),
        ("ply ascii text number", ".ply", _ply_text(fr[0], FACES).replace(b"3 0 1 2", b"3 0 one 2")),
        ("obj unknown statement", ".obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvx 1 2 3\nf 1 2 3\n"),
        ("obj bad number", ".obj", b"v 0 0 0\nv 1 0 zero\nv 0 1 0\nf 1 2 3\n"),
        ("obj index zero", ".obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n"),
        ("obj index out of range", ".obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n"),
        ("obj relative index too far", ".obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -4\n"),
        ("obj two corners", ".obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n"),
        ("obj no vertices", ".obj", b"# nothing\ng group\n"),
        ("obj two coordinates", ".obj", b"v 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"),
        ("obj nine values", ".obj", b"v 0 0 0 1 1 1 1 1 1\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"),
        ("obj NUL byte", ".obj", b"v 0 0 0\nv 1 0 0\0\nv 0 1 0\nf 1 2 3\n"),
        ("obj binary", ".obj", bytes(range(256)) * 4),
        ("obj utf16", ".obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n".encode("utf-16")),
        ("obj face corner text", ".obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf a/1 2 3\n"),
        ("obj ends inside v", ".obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0.5"),
    ]
    return cases


@pytest.mark.parametrize("label,ext,data", bad_headers(), ids=_case_id)
def test_wrong_headers_are_refused(label, ext, data, tmp_path):
    kind = "mesh" if ext in (".obj", ".ply") else "anim"
    p = _write(tmp_path, "bad", ext, data)
    outcome = attempt(p, kind)
    _tally("headers", outcome)
    assert outcome == "error", f"{label}: {p} was read without an error"


# -------------------------------------------------------------------------------------------------
# huge declared counts: fail fast, small memory


BIG = 2**31 - 1


def huge_cases():
    return [
        ("pc2 2^31 points", ".pc2", _pc2(points=BIG)),
        ("pc2 2^31 frames", ".pc2", _pc2(frames=BIG)),
        ("pc2 both huge", ".pc2", _pc2(points=BIG, frames=BIG)),
        ("mdd 2^31 frames", ".mdd", struct.pack(">ii", BIG, V) + b"\0" * 64),
        ("mdd 2^31 points", ".mdd", _mdd(points=BIG)),
        ("npy 2^40 frames", ".npy", _npy(NPY_OK.replace("(4, 5, 3)", f"({2**40}, 5, 3)"))),
        ("npy 2^31 x 2^31", ".npy", _npy(NPY_OK.replace("(4, 5, 3)", f"({BIG}, {BIG}, 3)"))),
        ("npy 10^30 frames", ".npy", _npy(NPY_OK.replace("(4, 5, 3)", f"({10**30}, 5, 3)"))),
        ("npz 2^40 frames", ".npz", _npz({"frames.npy": _npy(NPY_OK.replace("(4, 5, 3)", f"({2**40}, 5, 3)"))})),
        ("ply ascii 2^31 vertices", ".ply", _ply_text(_frames()[0], FACES).replace(b"element vertex 5", f"element vertex {BIG}".encode())),
        ("ply binary 2^31 vertices", ".ply", _ply_text(_frames()[0], FACES, "binary_little_endian")
         .replace(b"element vertex 5", f"element vertex {BIG}".encode())),
        ("ply binary 2^31 faces", ".ply", _ply_text(_frames()[0], FACES, "binary_little_endian")
         .replace(b"element face 3", f"element face {BIG}".encode())),
        ("ply ascii 2^31 faces", ".ply", _ply_text(_frames()[0], FACES).replace(b"element face 3", f"element face {BIG}".encode())),
        ("ply binary 10^20 vertices", ".ply", _ply_text(_frames()[0], FACES, "binary_big_endian")
         .replace(b"element vertex 5", f"element vertex {10**20}".encode())),
        ("ply list of 255 in every row", ".ply", _ply_text(_frames()[0], FACES, "binary_little_endian")
         .replace(b"element face 3", f"element face {BIG}".encode()).replace(b"uchar int", b"uint int")),
    ]


@pytest.mark.parametrize("label,ext,data", huge_cases(), ids=_case_id)
def test_huge_declared_counts_fail_fast(label, ext, data, tmp_path):
    kind = "mesh" if ext == ".ply" else "anim"
    p = _write(tmp_path, "huge", ext, data)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    tracemalloc.start()
    t = time.perf_counter()
    try:
        outcome = attempt(p, kind)
    finally:
        elapsed = time.perf_counter() - t
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    _tally("huge", outcome)
    assert outcome == "error", f"{label}: read without an error"
    assert peak < 16 << 20, f"{label}: {peak / 2**20:.1f} MB allocated before failing"
    assert (rss1 - rss0) * 1024 < 64 << 20, f"{label}: peak RSS grew by {(rss1 - rss0) / 1024:.0f} MB"
    assert elapsed < 2.0, f"{label}: took {elapsed:.2f} s to fail"


# -------------------------------------------------------------------------------------------------
# NaN / inf


NONFINITE = (float("nan"), float("inf"), float("-inf"))


@pytest.mark.parametrize("bad", NONFINITE, ids=("nan", "inf", "-inf"))
@pytest.mark.parametrize("fmt", ["pc2", "mdd", "npy", "npz", "usda", "obj", "ply", "ply_ascii", "sequence"])
def test_nonfinite_values_are_refused(fmt, bad, tmp_path):
    if fmt == "usda" and not HAVE_USD:
        pytest.skip("usd-core (pxr) is not installed")
    rng = np.random.default_rng(abs(hash((fmt, str(bad)))) % 2**32)
    fr = _frames()
    f, v, c = int(rng.integers(F)), int(rng.integers(V)), int(rng.integers(3))
    kind = "anim"
    if fmt in ("pc2", "mdd", "npy", "npz"):
        p = tmp_path / f"ok.{fmt}"
        write_animation(p, fr)
        arr = np.array(fr)
        arr[f, v, c] = bad
        raw = p.read_bytes()
        if fmt == "pc2":
            data = raw[:32] + arr.astype("<f4").tobytes()
        elif fmt == "mdd":
            data = raw[:8 + 4 * F] + arr.astype(">f4").tobytes()
        elif fmt == "npy":
            data = raw[:len(raw) - arr.nbytes] + arr.astype("<f4").tobytes()
        else:
            data = _npz({"frames.npy": _npy(NPY_OK, arr.astype("<f4").tobytes())})
        path = _write(tmp_path, "bad", "." + fmt, data)
    elif fmt == "usda":
        p = tmp_path / "ok.usda"
        write_animation(p, fr, faces=FACES)
        text = p.read_text()
        # replace the first coordinate of one sample
        key = f"{f}: ["
        i = text.index(key, text.index("points.timeSamples")) + len(key) + 1
        j = text.index(",", i)
        path = _write(tmp_path, "bad", ".usda", (text[:i] + ("nan" if bad != bad else "inf" if bad > 0 else "-inf") + text[j:]).encode())
    elif fmt == "sequence":
        d = tmp_path / "seq"
        d.mkdir()
        for k in range(F):
            x = fr[k].astype(np.float64)
            if k == f:
                x[v, c] = 0.0
                write_mesh(d / f"f{k}.obj", x, FACES)
                t = (d / f"f{k}.obj").read_bytes().splitlines(keepends=True)
                vline = [i for i, line in enumerate(t) if line.startswith(b"v ")][v]
                vals = t[vline].split()
                vals[1 + c] = repr(bad).encode()
                t[vline] = b" ".join(vals) + b"\n"
                (d / f"f{k}.obj").write_bytes(b"".join(t))
            else:
                write_mesh(d / f"f{k}.obj", x, FACES)
        path = os.fspath(d)
    else:
        kind = "mesh"
        x = fr[0].astype(np.float64 if fmt == "obj" else np.float32)
        if fmt == "ply_ascii":
            x = x.astype(np.float64)
            x[v, c] = bad
            path = _write(tmp_path, "bad", ".ply", _ply_text(x, FACES))
        else:
            x[v, c] = 0.0
            p = tmp_path / f"ok.{fmt}"
            write_mesh(p, x, FACES)
            raw = p.read_bytes()
            if fmt == "obj":
                lines = raw.splitlines(keepends=True)
                vline = [i for i, line in enumerate(lines) if line.startswith(b"v ")][v]
                vals = lines[vline].split()
                vals[1 + c] = repr(bad).encode()
                lines[vline] = b" ".join(vals) + b"\n"
                raw = b"".join(lines)
            else:
                x[v, c] = bad
                off = raw.index(b"end_header\n") + len(b"end_header\n")
                raw = raw[:off] + x.astype("<f4").tobytes() + raw[off + x.nbytes:]
            path = _write(tmp_path, "bad", "." + fmt, raw)
    outcome = attempt(path, kind)
    _tally("nonfinite", outcome)
    assert outcome == "error", f"{fmt}: a {bad} value was read without an error"


# -------------------------------------------------------------------------------------------------
# mixed vertex counts across a sequence


@pytest.mark.parametrize("ext", [".obj", ".ply"])
@pytest.mark.parametrize("odd", [0, 1, 3])
def test_sequence_with_mixed_vertex_counts(tmp_path, ext, odd):
    d = tmp_path / "seq"
    d.mkdir()
    fr = _frames()
    for k in range(F):
        x = fr[k]
        if k == odd:
            x = np.vstack([x, [[9, 9, 9]]]) if k % 2 else x[:-1]
        write_mesh(d / f"face_{k:03d}{ext}", x, None)
    try:
        with open_animation(d) as r:
            r.read()
    except AnimationFileError as e:
        _tally("mixed-counts", "error")
        assert os.fspath(d) in str(e)
        assert "vertices" in e.problem
        if odd:  # the first file sets the count; the odd one out is named
            assert f"face_{odd:03d}{ext}" in str(e)
    else:
        _tally("mixed-counts", "ok")
        raise AssertionError("a sequence with mixed vertex counts was read")
    # a glob and a pattern-free streaming read fail the same way
    with pytest.raises(AnimationFileError):
        with open_animation(os.path.join(d, "*" + ext)) as r:
            list(r.iter_chunks(1))


@pytest.mark.skipif(not HAVE_USD, reason="usd-core (pxr) is not installed")
def test_usd_with_mixed_point_counts(tmp_path):
    from pxr import Usd, UsdGeom, Vt
    p = os.fspath(tmp_path / "mixed.usda")
    stage = Usd.Stage.CreateNew(p)
    mesh = UsdGeom.Mesh.Define(stage, "/Face")
    pts = mesh.CreatePointsAttr()
    fr = _frames()
    for k in range(F):
        x = fr[k] if k != 2 else fr[k][:-1]
        pts.Set(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(x)), float(k))
    stage.GetRootLayer().Save()
    with pytest.raises(AnimationFileError, match="points"):
        with open_animation(p) as r:
            r.read()
    _tally("mixed-counts", "error")


def test_cli_refuses_animation_of_other_vertex_count(tmp_path):
    """The CLI reports an animation whose vertex count differs from the source neutral's."""
    from warpwave.cli import main
    from strategies import make_mesh
    from warpwave import Hierarchy, subdivide

    v0, f0 = make_mesh("icosahedron", 0, 0)
    h = Hierarchy.from_base(f0, 1)
    v = subdivide(h, v0)
    write_mesh(tmp_path / "s.obj", v, h.faces())
    write_animation(tmp_path / "a.pc2", np.zeros((3, len(v) + 1, 3), np.float32))
    rc = main(["retarget", "--source-neutral", str(tmp_path / "s.obj"), "--source-anim", str(tmp_path / "a.pc2"),
               "--target-neutral", str(tmp_path / "s.obj"), "--out", str(tmp_path / "o.pc2"), "--quiet"])
    assert rc != 0 and not (tmp_path / "o.pc2").exists()
    _tally("mixed-counts", "error")


# -------------------------------------------------------------------------------------------------
# random mutations (hypothesis)


@st.composite
def mutations(draw, size: int):
    """A list of edits of a byte string of length ``size``: ('flip', pos, byte), ('del', pos, n),
    ('ins', pos, bytes), ('dup', pos, n)."""
    edits = []
    for _ in range(draw(st.integers(1, 6))):
        kind = draw(st.sampled_from(["flip", "flip", "flip", "bit", "del", "ins", "dup"]))
        pos = draw(st.integers(0, max(size - 1, 0)))
        if kind == "flip":
            edits.append((kind, pos, draw(st.integers(0, 255))))
        elif kind == "bit":
            edits.append((kind, pos, 1 << draw(st.integers(0, 7))))
        elif kind == "ins":
            edits.append((kind, pos, draw(st.binary(min_size=1, max_size=16))))
        else:
            edits.append((kind, pos, draw(st.integers(1, 32))))
    return edits


def mutate(data: bytes, edits) -> bytes:
    b = bytearray(data)
    for kind, pos, arg in edits:
        pos = min(pos, max(len(b) - 1, 0))
        if not b:
            b = bytearray(b"\0")
        if kind == "flip":
            b[pos] = arg
        elif kind == "bit":
            b[pos] ^= arg
        elif kind == "del":
            del b[pos:pos + arg]
        elif kind == "ins":
            b[pos:pos] = arg
        else:
            b[pos:pos] = b[pos:pos + arg]
    return bytes(b)


_SEQ = [0]


def _mutation_test(name):
    @profile(8.0)
    @given(data=st.data())
    def run(valid, tmp_path_factory, data):
        ext, raw, kind = valid[name]
        edits = data.draw(mutations(len(raw)))
        _SEQ[0] += 1
        d = tmp_path_factory.getbasetemp() / "mutants"
        d.mkdir(exist_ok=True)
        p = _write(d, f"{name}_{_SEQ[0]}", ext, mutate(raw, edits))
        try:
            _tally(name, f"mutated-{attempt(p, kind)}")
        finally:
            os.remove(p)
    run.__name__ = f"test_random_mutations_{name}"
    return run


for _name in ("pc2", "mdd", "npy32", "npy64", "npz", "npz_deflate", "obj", "ply_ascii", "ply_le", "ply_be", "glb"):
    globals()[f"test_random_mutations_{_name}"] = _mutation_test(_name)


def test_random_mutations_sequence(valid, tmp_path):
    """Byte mutations of one frame file inside an OBJ sequence: the error names that file."""
    rng = np.random.default_rng(7)
    ext, raw, _ = valid["obj"]
    d = tmp_path / "seq"
    d.mkdir()
    for k in range(3):
        (d / f"f{k}.obj").write_bytes(raw)
    n = max(20, profile(4.0).max_examples)
    for i in range(n):
        edits = [("flip", int(rng.integers(len(raw))), int(rng.integers(256))) for _ in range(int(rng.integers(1, 4)))]
        (d / "f1.obj").write_bytes(mutate(raw, edits))
        _tally("sequence", f"mutated-{attempt(d, 'anim')}")


# USD: mutations run in a child process so that a crash in the C++ library is reported, not fatal.
_CHILD = textwrap.dedent("""
    import json, os, sys
    import numpy as np
    from warpwave.io import AnimationFileError, open_animation
    paths = json.load(open(sys.argv[1]))
    out = {}
    for p in paths:
        open(sys.argv[2], "w").write(p)          # the file being read, in case we crash
        try:
            with open_animation(p) as r:
                a = r.read()
            assert a.shape == (r.num_frames, r.num_vertices, 3) and np.isfinite(a).all(), a.shape
            k = "ok"
        except AnimationFileError as e:
            k = "error" if p in str(e) else "error-without-path: " + str(e)[:200]
        except Exception as e:
            k = f"{type(e).__name__}: {str(e)[:200]}"
        out[k] = out.get(k, 0) + 1
    json.dump(out, open(sys.argv[3], "w"))
""")


def _child_attempts(tmp_path, ext, blobs) -> dict:
    d = tmp_path / "usd_cases"
    d.mkdir(exist_ok=True)
    paths = []
    for i, b in enumerate(blobs):
        p = os.fspath(d / f"case{i}{ext}")
        with open(p, "wb") as fh:
            fh.write(b)
        paths.append(p)
    lst, cur, res = d / "paths.json", d / "current.txt", d / "result.json"
    lst.write_text(json.dumps(paths))
    proc = subprocess.run([sys.executable, "-c", _CHILD, str(lst), str(cur), str(res)],
                          capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        crashed = cur.read_text() if cur.exists() else "?"
        raise AssertionError(f"USD reader process died (rc {proc.returncode}) on {crashed}: {proc.stderr[-2000:]}")
    return json.loads(res.read_text())


@pytest.mark.skipif(not HAVE_USD, reason="usd-core (pxr) is not installed")
@pytest.mark.parametrize("name", ["usda", "usdc"])
def test_random_mutations_usd(valid, name, tmp_path):
    ext, raw, _ = valid[name]
    rng = np.random.default_rng(11 if name == "usda" else 13)
    n = max(20, profile(1.5 if name == "usdc" else 8.0).max_examples)  # usdc: a probe process per file
    blobs = []
    for _ in range(n):
        edits = []
        for _ in range(int(rng.integers(1, 5))):
            kind = rng.choice(["flip", "bit", "del", "ins", "dup"])
            pos = int(rng.integers(len(raw)))
            arg = (int(rng.integers(256)) if kind == "flip" else 1 << int(rng.integers(8)) if kind == "bit"
                   else bytes(rng.integers(0, 256, size=int(rng.integers(1, 9))).astype(np.uint8)) if kind == "ins"
                   else int(rng.integers(1, 33)))
            edits.append((kind, pos, arg))
        blobs.append(mutate(raw, edits))
    res = _child_attempts(tmp_path, ext, blobs)
    for k, v in res.items():
        _tally(name, f"mutated-{k if k in ('ok', 'error') else 'BAD'}", v)
    assert set(res) <= {"ok", "error"}, res


# -------------------------------------------------------------------------------------------------
# write -> read round trips of random data (never a silently different animation)


_F32MAX = float(np.finfo(np.float32).max)
_special = st.sampled_from([0.0, -0.0, 1e-42, -1e-42, 1e30, -1e30, _F32MAX, -_F32MAX, 1e-300, 123456.789])


@st.composite
def animations(draw):
    f = draw(st.integers(0, 4))
    v = draw(st.integers(1, 12))
    dtype = draw(st.sampled_from([np.float32, np.float64]))
    seed = draw(st.integers(0, 2**32 - 1))
    x = np.random.default_rng(seed).normal(scale=draw(st.sampled_from([1e-3, 1.0, 1e4])), size=(f, v, 3))
    for _ in range(draw(st.integers(0, 3))):
        if x.size:
            x.flat[draw(st.integers(0, x.size - 1))] = draw(_special)
    return x.astype(dtype)


@profile(3.0)
@given(frames=animations(), fmt=st.sampled_from(["pc2", "mdd", "npy", "npz", "usda", "seq_obj", "seq_ply"]))
def test_write_read_round_trip(tmp_path_factory, frames, fmt):
    if fmt == "usda" and not HAVE_USD:
        return
    if (fmt.startswith("seq") or fmt == "usda") and len(frames) == 0:  # see the zero-frame test below
        frames = np.zeros((1,) + frames.shape[1:], frames.dtype)
    _SEQ[0] += 1
    d = tmp_path_factory.getbasetemp() / "roundtrip"
    d.mkdir(exist_ok=True)
    target = d / (f"r{_SEQ[0]}.{fmt}" if not fmt.startswith("seq") else f"r{_SEQ[0]}/f_###.{fmt[4:]}")
    if fmt.startswith("seq"):
        target.parent.mkdir()
    write_animation(target, frames)
    back = np.concatenate(list(open_animation(target if not fmt.startswith("seq") else target.parent)
                               .iter_chunks(2))) if len(frames) else open_animation(target).read()
    assert back.shape == frames.shape
    if fmt in ("pc2", "mdd", "usda"):      # float32 formats
        assert back.dtype == np.float32
        want, got = frames.astype(np.float32), back
    elif fmt == "seq_obj":                 # text: %.9g of float32 / %.17g of float64, read as float64
        assert back.dtype == np.float64
        want, got = frames, back.astype(frames.dtype)
    else:                                  # npy, npz, PLY keep the dtype
        assert back.dtype == frames.dtype
        want, got = frames, back
    assert np.array_equal(got, want), f"{fmt}: round trip changed values"
    _tally("roundtrip", fmt)


@pytest.mark.skipif(not HAVE_USD, reason="usd-core (pxr) is not installed")
@pytest.mark.parametrize("ext", ["usda", "usdc"])
def test_usd_zero_frame_round_trip(tmp_path, ext):
    """A 0-frame animation round-trips as PC2/MDD/npy/npz do: its vertex count is declared in the points
    attribute's customData (the points have no value)."""
    write_animation(tmp_path / f"empty.{ext}", np.zeros((0, 5, 3), np.float32))
    with open_animation(tmp_path / f"empty.{ext}") as r:
        assert (r.num_frames, r.num_vertices) == (0, 5)
        assert r.read().shape == (0, 5, 3)
