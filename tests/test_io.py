"""Tests of warpwave.io: mesh and animation files, streaming, atomic writes, corrupt-file handling.

Every file is made in ``tmp_path``; float32 round trips are compared bit for bit (``array_equal``),
since every format stores float32 exactly (OBJ text with 9 significant digits, 17 for float64).
"""
from __future__ import annotations

import gc
import os
import struct
import sys
import tracemalloc
import zipfile

import numpy as np
import pytest

import warpwave.io as wio
from warpwave.io import (AnimationFileError, AnimationWriter, OutputExistsError, open_animation, read_animation,
                         read_mesh, read_obj, read_obj_positions, read_ply, write_animation, write_mesh)
from warpwave.io.errors import format_bytes

RNG = np.random.default_rng(7)
FRAMES = (RNG.standard_normal((9, 40, 3)) * [3.0, 1e-3, 250.0]).astype(np.float32)  # varied magnitudes
FACES = np.array([[0, 1, 2], [2, 1, 3], [4, 5, 6]], dtype=np.int32)

# path (relative to tmp_path) written, path read back; sequences are read by glob, folder or pattern
ROUND_TRIPS = {
    "pc2": ("a.pc2", "a.pc2"),
    "mdd": ("a.mdd", "a.mdd"),
    "npy": ("a.npy", "a.npy"),
    "npz": ("a.npz", "a.npz"),
    "obj-seq": ("seq/face_####.obj", "seq/face_*.obj"),
    "ply-seq": ("seq/face_###.ply", "seq/face_###.ply"),
    "obj-folder": ("frames", "frames"),
}


def leftovers(folder) -> list[str]:
    """Hidden temporary files or folders left in ``folder``."""
    return [n for n in os.listdir(folder) if n.startswith(".")]


def write_bytes(path, data: bytes):
    with open(path, "wb") as fh:
        fh.write(data)
    return path


# ------------------------------------------------------------------------------------------------
# round trips


@pytest.mark.parametrize("kind", sorted(ROUND_TRIPS))
def test_round_trip_bit_exact_float32(tmp_path, kind):
    out, back = (str(tmp_path / p) for p in ROUND_TRIPS[kind])
    fmt = "obj" if kind == "obj-folder" else None
    write_animation(out, FRAMES, faces=FACES, format=fmt)
    got = read_animation(back, dtype=np.float32)
    assert got.dtype == np.float32 and got.shape == FRAMES.shape
    assert np.array_equal(got, FRAMES)
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("ext", [".npy", ".npz"])
def test_numpy_formats_keep_float64_exactly(tmp_path, ext):
    frames = RNG.standard_normal((3, 5, 3))
    write_animation(tmp_path / f"a{ext}", frames)
    got = read_animation(tmp_path / f"a{ext}")
    assert got.dtype == np.float64 and np.array_equal(got, frames)


def test_obj_sequence_keeps_float64_exactly(tmp_path):
    frames = RNG.standard_normal((2, 6, 3)) * 1e5
    write_animation(tmp_path / "f_##.obj", frames)
    got = read_animation(tmp_path / "f_##.obj")
    assert got.dtype == np.float64 and np.array_equal(got, frames)


def test_npy_is_numpy_compatible_both_ways(tmp_path):
    write_animation(tmp_path / "ours.npy", FRAMES)
    assert np.array_equal(np.load(tmp_path / "ours.npy"), FRAMES)
    np.save(tmp_path / "theirs.npy", FRAMES.astype(">f8"))  # big-endian double is read too
    assert np.array_equal(read_animation(tmp_path / "theirs.npy"), FRAMES.astype(np.float64))
    np.savez_compressed(tmp_path / "theirs.npz", anim=FRAMES)  # the only array, any name
    assert np.array_equal(read_animation(tmp_path / "theirs.npz"), FRAMES)
    np.savez(tmp_path / "two.npz", a=FRAMES, b=FRAMES[:2])
    assert np.array_equal(read_animation(tmp_path / "two.npz", key="b"), FRAMES[:2])
    with pytest.raises(AnimationFileError, match="two.npz.*2 arrays"):
        read_animation(tmp_path / "two.npz")


def test_npz_stores_frame_rate_and_key(tmp_path):
    write_animation(tmp_path / "a.npz", FRAMES, frame_rate=60, key="take1", compress=True)
    with open_animation(tmp_path / "a.npz") as r:
        assert (r.key, r.frame_rate) == ("take1", 60.0)
        assert np.array_equal(r.read(), FRAMES)
    with np.load(tmp_path / "a.npz") as z:
        assert np.array_equal(z["take1"], FRAMES)


def test_pc2_layout_matches_the_format(tmp_path):
    """Header fields at the documented offsets, and a hand-made file reads back."""
    write_animation(tmp_path / "a.pc2", FRAMES, start_frame=5.0, sample_rate=0.5)
    raw = (tmp_path / "a.pc2").read_bytes()
    assert raw[:12] == b"POINTCACHE2\0"
    assert struct.unpack("<iiffi", raw[12:32]) == (1, 40, 5.0, 0.5, 9)
    assert len(raw) == 32 + FRAMES.nbytes
    assert raw[32:] == FRAMES.astype("<f4").tobytes()

    hand = struct.pack("<12siiffi", b"POINTCACHE2\0", 1, 2, 0.0, 1.0, 3) + np.arange(18, dtype="<f4").tobytes()
    with open_animation(write_bytes(tmp_path / "hand.pc2", hand)) as r:
        assert (r.num_frames, r.num_vertices, r.frame_rate, r.start_frame) == (3, 2, None, 0.0)
        assert np.array_equal(r.read(), np.arange(18, dtype=np.float32).reshape(3, 2, 3))


def test_mdd_layout_matches_the_format(tmp_path):
    write_animation(tmp_path / "a.mdd", FRAMES, frame_rate=25)
    raw = (tmp_path / "a.mdd").read_bytes()
    assert struct.unpack(">ii", raw[:8]) == (9, 40)
    times = np.frombuffer(raw[8:8 + 36], ">f4")
    assert np.allclose(times, np.arange(9) / 25.0, rtol=0, atol=1e-7)  # float32 seconds
    assert raw[44:] == FRAMES.astype(">f4").tobytes()

    hand = struct.pack(">ii", 2, 1) + np.array([0, 1 / 24], ">f4").tobytes() + np.arange(6, dtype=">f4").tobytes()
    with open_animation(write_bytes(tmp_path / "hand.mdd", hand)) as r:
        assert (r.num_frames, r.num_vertices, r.frame_rate) == (2, 1, 24.0)
        assert np.array_equal(r.read(), np.arange(6, dtype=np.float32).reshape(2, 1, 3))


def test_single_obj_or_ply_file_is_one_frame(tmp_path):
    write_animation(tmp_path / "n.obj", FRAMES[0], faces=FACES)
    assert np.array_equal(read_animation(tmp_path / "n.obj", dtype=np.float32), FRAMES[:1])
    assert np.array_equal(read_mesh(tmp_path / "n.obj")[1], FACES)
    with pytest.raises(AnimationFileError, match=r"two\.ply.*one frame"):
        write_animation(tmp_path / "two.ply", FRAMES[:2])
    assert not (tmp_path / "two.ply").exists() and leftovers(tmp_path) == []


# ------------------------------------------------------------------------------------------------
# streaming


@pytest.mark.parametrize("kind", ["pc2", "mdd", "npy", "npz", "obj-seq"])
def test_streaming_read_in_chunks_equals_full_read(tmp_path, kind):
    out, back = (str(tmp_path / p) for p in ROUND_TRIPS[kind])
    write_animation(out, FRAMES)
    full = read_animation(back)
    with open_animation(back) as r:
        assert (len(r), r.num_frames, r.num_vertices, r.shape) == (9, 9, 40, (9, 40, 3))
        chunks = list(r.iter_chunks(4))
        assert [len(c) for c in chunks] == [4, 4, 1]
        assert np.array_equal(np.concatenate(chunks), full)
        assert np.array_equal(r.read(2, 7), full[2:7])
        assert np.array_equal(r.read(-2), full[-2:])
        assert np.array_equal(r[3], full[3]) and np.array_equal(r[-1], full[-1])
        assert r.read(5, 5).shape == (0, 40, 3)
        chunk = r.read(0, 2)
        chunk += 1  # a writable copy, never a view of the memory map or the file
        assert np.array_equal(r.read(0, 2), full[:2])
        with pytest.raises(IndexError):
            r[9]


def test_pc2_mdd_npy_are_memory_mapped(tmp_path):
    for ext in ("pc2", "mdd", "npy"):
        write_animation(tmp_path / f"a.{ext}", FRAMES)
        with open_animation(tmp_path / f"a.{ext}") as r:
            assert isinstance(r._map, np.memmap)
            assert r._map.shape == (9, 40, 3)


@pytest.mark.parametrize("ext", ["pc2", "mdd", "npy"])
def test_streaming_write_of_chunks_equals_one_write(tmp_path, ext):
    write_animation(tmp_path / f"one.{ext}", FRAMES, frame_rate=30)
    with AnimationWriter(tmp_path / f"chunks.{ext}", 40, frame_rate=30) as w:
        w.write(FRAMES[:4])
        w.write(FRAMES[4])        # a single (V, 3) frame
        w.write(FRAMES[5:5])      # an empty chunk
        w.write(FRAMES[5:])
        assert w.num_frames == 9
        assert not (tmp_path / f"chunks.{ext}").exists()  # nothing under the target name until close
    assert (tmp_path / f"chunks.{ext}").read_bytes() == (tmp_path / f"one.{ext}").read_bytes()
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("ext", ["pc2", "mdd", "npy", "npz"])
def test_streaming_memory_is_bounded_by_the_chunk(tmp_path, ext):
    """Write and read 12 MB in 192 kB chunks; Python-heap peak (tracemalloc, which sees NumPy's
    buffers) stays a few chunks, not the animation (memory maps are not heap)."""
    chunk = np.ones((16, 1000, 3), np.float32)
    tracemalloc.start()
    try:
        with AnimationWriter(tmp_path / f"big.{ext}", 1000) as w:
            for k in range(64):
                w.write(chunk * k)
        write_peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.reset_peak()
        with open_animation(tmp_path / f"big.{ext}") as r:
            total = sum(float(c[:, 0, 0].sum()) for c in r.iter_chunks(16))
        read_peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert total == 16 * sum(range(64))
    assert (tmp_path / f"big.{ext}").stat().st_size > 12_000_000
    assert write_peak < 4_000_000 and read_peak < 4_000_000, (write_peak, read_peak)


@pytest.mark.parametrize("target", ["a.npz", "s/f_###.ply"])
def test_streaming_write_zip_and_sequence(tmp_path, target):
    with AnimationWriter(tmp_path / target, 40) as w:
        for k in range(0, 9, 2):
            w.write(FRAMES[k:k + 2])
    assert np.array_equal(read_animation(tmp_path / target, dtype=np.float32), FRAMES)


def test_streaming_write_casts_float64_chunks_to_the_first_dtype(tmp_path):
    with AnimationWriter(tmp_path / "a.npy", 40) as w:
        w.write(FRAMES[:2])
        w.write(FRAMES[2:].astype(np.float64))
    got = read_animation(tmp_path / "a.npy")
    assert got.dtype == np.float32 and np.array_equal(got, FRAMES)


def test_empty_animation_round_trips(tmp_path):
    for ext in ("pc2", "mdd", "npy"):
        with AnimationWriter(tmp_path / f"e.{ext}", 7):
            pass
        assert read_animation(tmp_path / f"e.{ext}").shape == (0, 7, 3)


# ------------------------------------------------------------------------------------------------
# OBJ and PLY meshes

OBJ_WITH_QUADS = b"""# made by hand: quads, uvs split at a seam, normals, groups, materials
mtllib face.mtl
o face
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0   # trailing comment
v 2 0 0
v 2 1 0 1.0
vt 0 0
vt 1 0
vt 1 1
vt 0 1
vt 0.5 0.5
vt 0.2 0.2
vt 0.9 0.1
vn 0 0 1
g front
usemtl skin
s 1
f 1/1/1 2/2/1 3/3/1 4/4/1
f 2/5/1 5/6/1 6/7/1 3/3/1
f -4//1 -2//1 -1//1
\tf 1 3 5
"""


def test_obj_keeps_vertex_order_and_fan_triangulates(tmp_path):
    p = write_bytes(tmp_path / "quads.obj", OBJ_WITH_QUADS)
    v, f = read_obj(p)
    assert v.dtype == np.float64 and f.dtype == np.int32
    assert np.array_equal(v, [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0]])
    # quad (1 2 3 4) -> (1 2 3), (1 3 4); quad (2 5 6 3) -> (2 5 6), (2 6 3); -4 -2 -1 = 3 5 6
    assert f.tolist() == [[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2], [2, 4, 5], [0, 2, 4]]
    assert np.array_equal(read_obj_positions(p), v)
    assert np.array_equal(read_mesh(p)[0], v)


def test_obj_line_endings_and_byte_order_mark(tmp_path):
    text = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"
    for variant in (text.replace(b"\n", b"\r\n"), text.replace(b"\n", b"\r"), b"\xef\xbb\xbf" + text):
        v, f = read_obj(write_bytes(tmp_path / "e.obj", variant))
        assert v.tolist() == [[0, 0, 0], [1, 0, 0], [0, 1, 0]] and f.tolist() == [[0, 1, 2]]
    with pytest.raises(AnimationFileError, match=r"e\.obj: line 4: the file ends inside a 'f' statement"):
        read_obj(write_bytes(tmp_path / "e.obj", text[:-1]))


def test_obj_write_read_exact(tmp_path):
    v32 = FRAMES[0]
    write_mesh(tmp_path / "m.obj", v32, FACES)
    v, f = read_mesh(tmp_path / "m.obj")
    assert np.array_equal(v.astype(np.float32), v32) and np.array_equal(f, FACES)
    v64 = RNG.standard_normal((40, 3))
    write_mesh(tmp_path / "m64.obj", v64, FACES)
    assert np.array_equal(read_mesh(tmp_path / "m64.obj")[0], v64)


def test_ply_binary_write_read_exact(tmp_path):
    for dt in (np.float32, np.float64):
        v = FRAMES[0].astype(dt)
        write_mesh(tmp_path / f"m{dt.__name__}.ply", v, FACES)
        got, f = read_ply(tmp_path / f"m{dt.__name__}.ply")
        assert got.dtype == np.float64 and np.array_equal(got.astype(dt), v) and np.array_equal(f, FACES)


def test_ply_written_file_reads_in_trimesh(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    write_mesh(tmp_path / "m.ply", FRAMES[0], FACES)
    m = trimesh.load(tmp_path / "m.ply", process=False)
    assert np.array_equal(np.asarray(m.vertices, np.float32), FRAMES[0])
    assert np.array_equal(m.faces, FACES)


PLY_ASCII = b"""ply
format ascii 1.0
comment extra properties and a quad
element vertex 4
property float x
property float y
property float z
property uchar red
property float nx
element face 2
property uchar flags
property list uchar int vertex_indices
element edge 1
property int vertex1
property int vertex2
end_header
0 0 0 255 0.5
1 0 0 0 0.5
1 1 0 0 0.5
0 1 0 0 0.5
7 4 0 1 2 3
7 3 2 1 0
0 1
"""


def test_ply_ascii_with_extra_properties_and_polygons(tmp_path):
    v, f = read_ply(write_bytes(tmp_path / "a.ply", PLY_ASCII))
    assert np.array_equal(v, [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    assert f.tolist() == [[0, 1, 2], [0, 2, 3], [2, 1, 0]]


def _binary_ply(order: str, faces: list) -> bytes:
    fmt = {"<": "binary_little_endian", ">": "binary_big_endian"}[order]
    head = (f"ply\r\nformat {fmt} 1.0\r\nelement vertex 4\r\nproperty double x\r\nproperty double y\r\n"
            f"property double z\r\nelement face {len(faces)}\r\nproperty list uchar uint vertex_indices\r\n"
            "end_header\r\n").encode()
    body = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], order + "f8").tobytes()
    for face in faces:
        body += struct.pack(order + "B" + "I" * len(face), len(face), *face)
    return head + body


@pytest.mark.parametrize("order", ["<", ">"])
def test_ply_binary_mixed_polygons_both_byte_orders(tmp_path, order):
    v, f = read_ply(write_bytes(tmp_path / "b.ply", _binary_ply(order, [[0, 1, 2], [0, 1, 2, 3], [3, 2, 1]])))
    assert np.array_equal(v, [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    assert f.tolist() == [[0, 1, 2], [0, 1, 2], [0, 2, 3], [3, 2, 1]]


# ------------------------------------------------------------------------------------------------
# corrupt, truncated and hostile files

OBJ_BAD = {
    b"v 0 0 0\nv 1 0 x\nv 0 1 0\n": r"line 2: 'x' is not a number",
    b"v 0 0 0\nv 1 0\n": r"line 2: 'v' needs 3 coordinates",
    b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n": r"line 4: face refers to vertex 4 but the file has 3 vertices",
    b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n": r"line 4: vertex index 0",
    b"v 0 0 0\nv 1 0 0\nf -3 -2 -1\n": r"line 3: relative index -3 reaches before the first vertex",
    b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n": r"line 4: a face needs at least 3 corners",
    b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/1 2/x a/3\n": r"line 4: face corner 'a/3' has no vertex index",
    b"v 0 0 0\nbogus 1 2\n": r"line 2: unknown OBJ statement",
    b"v 0 0 0\nv nan 0 0\n": r"line 2: vertex 1 is not finite",
    b"v 0 0 0\nv 1e999 0 0\n": r"line 2: vertex 1 is not finite",
    b"# nothing\n": r"holds no vertices",
    b"v 0 0 0\x00\x01\x02": r"NUL byte",
    b"\xff\xfe v 1 2 3\n": r"line 1: unknown OBJ statement",
}


@pytest.mark.parametrize("data", list(OBJ_BAD), ids=range(len(OBJ_BAD)))
def test_obj_errors_name_file_and_line(tmp_path, data):
    p = write_bytes(tmp_path / "broken.obj", data)
    with pytest.raises(AnimationFileError, match=r"broken\.obj: .*" + OBJ_BAD[data].replace("(", r"\(")):
        read_mesh(p)


def test_obj_positions_fast_path_also_validates(tmp_path):
    p = write_bytes(tmp_path / "b.obj", b"v 0 0 0\nv 1 zz 0\n")
    with pytest.raises(AnimationFileError, match=r"b\.obj: line 2"):
        read_obj_positions(p)


def _valid_files(tmp_path) -> dict[str, bytes]:
    out = {}
    for ext in ("pc2", "mdd", "npy", "npz"):
        write_animation(tmp_path / f"valid.{ext}", FRAMES[:3, :5])
        out[ext] = (tmp_path / f"valid.{ext}").read_bytes()
    write_mesh(tmp_path / "valid.ply", FRAMES[0, :5], FACES[:2])
    out["ply"] = (tmp_path / "valid.ply").read_bytes()
    out["aply"] = PLY_ASCII
    write_mesh(tmp_path / "valid.obj", FRAMES[0, :5], FACES[:2])
    out["obj"] = (tmp_path / "valid.obj").read_bytes()
    return out


def _read_any(path):
    return read_mesh(path) if str(path).endswith((".obj", ".ply")) else read_animation(path)


@pytest.mark.parametrize("kind", ["pc2", "mdd", "npy", "npz", "ply", "aply", "obj"])
def test_every_truncation_fails_cleanly_naming_the_file(tmp_path, kind):
    """Cut the file at every byte (OBJ: a clean cut at a line end can be a valid smaller mesh, so
    OBJ cuts must either fail or return a prefix of the vertices)."""
    src = _valid_files(tmp_path)[kind]
    ext = "ply" if kind == "aply" else kind
    full = _read_any(write_bytes(tmp_path / f"whole.{ext}", src))
    cuts = range(len(src)) if len(src) < 2500 else sorted(set(np.linspace(0, len(src) - 1, 2500).astype(int)))
    failed = 0
    for cut in cuts:
        p = write_bytes(tmp_path / f"cut.{ext}", src[:cut])
        try:
            got = _read_any(p)
        except AnimationFileError as e:
            assert str(e).startswith(str(p)), str(e)
            failed += 1
            continue
        assert kind in ("obj", "aply"), f"{kind} cut at {cut} of {len(src)} bytes read without error"
        verts = got[0]
        assert np.array_equal(verts, full[0][:len(verts)])  # never a wrong value, at most fewer lines
    assert failed >= len(cuts) * (0.5 if kind in ("obj", "aply") else 1.0)


def test_wrong_signatures_versions_and_counts(tmp_path):
    good = _valid_files(tmp_path)
    pc2 = bytearray(good["pc2"])
    cases = {
        "sig.pc2": (b"POINTCACHE3\0" + bytes(pc2[12:]), "not a PC2 file"),
        "ver.pc2": (bytes(pc2[:12]) + struct.pack("<i", 2) + bytes(pc2[16:]), "unsupported PC2 version 2"),
        "negv.pc2": (bytes(pc2[:16]) + struct.pack("<i", -5) + bytes(pc2[20:]), "-5 points"),
        "negf.pc2": (bytes(pc2[:28]) + struct.pack("<i", -1) + bytes(pc2[32:]), "-1 frames"),
        "rate.pc2": (bytes(pc2[:24]) + struct.pack("<f", float("nan")) + bytes(pc2[28:]), "sampleRate"),
        "extra.pc2": (bytes(pc2) + b"\0" * 12, "unexplained bytes"),
        "negf.mdd": (struct.pack(">i", -3) + good["mdd"][4:], "-3 frames"),
        "zero.mdd": (good["mdd"][:4] + struct.pack(">i", 0) + good["mdd"][8:], "0 points"),
        "magic.npy": (b"\x93NUMPX" + good["npy"][6:], "not a .npy array"),
        "shape.npy": (good["npy"].replace(b"(3, 5, 3)", b"(3, 15)  "), "not \\(frames, vertices > 0, 3\\)"),
        "dtype.npy": (good["npy"].replace(b"'<f4'", b"'|O' "), "dtype|unparsable"),
        "junk.npz": (b"PK\x03\x04" + bytes(100), "not a readable .npz"),
        "noply.ply": (b"plx\n" + good["ply"][4:], "not a PLY file"),
        "noend.ply": (good["ply"].replace(b"end_header", b"end_headex"), "no 'end_header'"),
        "badtype.ply": (good["ply"].replace(b"property float x", b"property quad  x"), "header line 5"),
        "noverts.ply": (good["ply"].replace(b"vertex", b"vertox"), "no 'vertex' element"),
        "bigface.ply": (PLY_ASCII.replace(b"7 3 2 1 0", b"7 3 2 1 9"), "face 1 refers to vertex 9"),
        "text.pc2": (b"hello world", "too short for a PC2 header"),
    }
    for name, (data, msg) in cases.items():
        p = write_bytes(tmp_path / name, data)
        with pytest.raises(AnimationFileError, match=name.replace(".", r"\.") + ": .*" + msg):
            _read_any(p)


HUGE = 2**31 - 1


def _fails_without_allocating(path, match):
    tracemalloc.start()
    try:
        with pytest.raises(AnimationFileError, match=match):
            _read_any(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 1 << 20, f"{peak} bytes allocated before failing"  # 1 MB: far below any declared size


def test_huge_declared_counts_fail_fast_without_allocating(tmp_path):
    pc2 = struct.pack("<12siiffi", b"POINTCACHE2\0", 1, HUGE, 0.0, 1.0, 4) + bytes(3452 - 32)
    _fails_without_allocating(write_bytes(tmp_path / "face.pc2", pc2),
                              r"face\.pc2: header declares 4 frames of 2147483647 vertices \(103 GB\) "
                              r"but the file holds 3,452 bytes")
    pc2 = struct.pack("<12siiffi", b"POINTCACHE2\0", 1, 9409, 0.0, 1.0, HUGE) + bytes(100)
    _fails_without_allocating(write_bytes(tmp_path / "f2.pc2", pc2), "declares 2147483647 frames of 9409")
    mdd = struct.pack(">ii", HUGE, HUGE) + bytes(100)
    _fails_without_allocating(write_bytes(tmp_path / "a.mdd", mdd), r"a\.mdd: header declares 2147483647 frames")
    hdr = "{'descr': '<f4', 'fortran_order': False, 'shape': (1000000000000, 9409, 3), }".ljust(117) + "\n"
    npy = b"\x93NUMPY\x01\x00" + struct.pack("<H", len(hdr)) + hdr.encode() + bytes(64)
    _fails_without_allocating(write_bytes(tmp_path / "a.npy", npy), r"a\.npy: header declares shape")
    with zipfile.ZipFile(tmp_path / "a.npz", "w") as zf:
        zf.writestr("frames.npy", npy)
    _fails_without_allocating(tmp_path / "a.npz", r"a\.npz: array 'frames' declares shape")
    ply = PLY_ASCII.replace(b"element vertex 4", b"element vertex 1099511627776")
    _fails_without_allocating(write_bytes(tmp_path / "a.ply", ply), r"a\.ply: element 'vertex' declares")
    write_mesh(tmp_path / "b.ply", FRAMES[0], FACES)
    ply = (tmp_path / "b.ply").read_bytes().replace(b"element face 3", b"element face 2147483647")
    _fails_without_allocating(write_bytes(tmp_path / "b.ply", ply), r"b\.ply: element 'face' declares")


def test_nan_in_cache_names_frame_and_vertex_lazily(tmp_path):
    frames = FRAMES.copy()
    frames[6, 11, 1] = np.nan
    raw = struct.pack("<12siiffi", b"POINTCACHE2\0", 1, 40, 0.0, 1.0, 9) + frames.astype("<f4").tobytes()
    p = write_bytes(tmp_path / "nan.pc2", raw)
    with pytest.raises(AnimationFileError, match=r"nan\.pc2: frame 6, vertex 11 is not finite"):
        read_animation(p)
    with open_animation(p) as r:  # memory-mapped: chunks before the bad frame read fine
        assert np.array_equal(r.read(0, 6), FRAMES[:6])
        with pytest.raises(AnimationFileError, match="frame 6, vertex 11"):
            list(r.iter_chunks(4))
    frames[6, 11, 1] = np.inf
    np.save(tmp_path / "inf.npy", frames)
    with pytest.raises(AnimationFileError, match=r"inf\.npy: frame 6, vertex 11 is not finite"):
        read_animation(tmp_path / "inf.npy")


def test_errors_for_missing_files_and_unknown_formats(tmp_path):
    with pytest.raises(AnimationFileError, match=r"nope\.pc2: no such file"):
        read_animation(tmp_path / "nope.pc2")
    with pytest.raises(AnimationFileError, match=r"nope\.obj: no such file"):
        read_mesh(tmp_path / "nope.obj")
    with pytest.raises(AnimationFileError, match=r"a\.fbx: unknown animation format '.fbx'"):
        read_animation(tmp_path / "a.fbx")
    with pytest.raises(AnimationFileError, match=r"a\.stl: unsupported mesh format"):
        read_mesh(tmp_path / "a.stl")
    (tmp_path / "dir.pc2").mkdir()
    with pytest.raises(AnimationFileError, match=r"dir\.pc2: is a folder"):
        read_animation(tmp_path / "dir.pc2")


# ------------------------------------------------------------------------------------------------
# sequences


def test_sequence_sorted_naturally(tmp_path):
    for i in (10, 2, 1):  # written out of order; names sort as f1, f10, f2 lexically
        write_mesh(tmp_path / f"f{i}.obj", np.full((4, 3), i, np.float32), None)
    (tmp_path / ".hidden.obj").write_bytes(b"v 9 9 9\n")
    (tmp_path / "notes.txt").write_text("ignored")
    with open_animation(tmp_path) as r:
        assert [os.path.basename(f) for f in r.files] == ["f1.obj", "f2.obj", "f10.obj"]
        assert r.read()[:, 0, 0].tolist() == [1, 2, 10]


def test_sequence_with_mixed_vertex_counts_names_the_file(tmp_path):
    write_mesh(tmp_path / "f1.obj", FRAMES[0], None)
    write_mesh(tmp_path / "f2.obj", FRAMES[1], None)
    write_mesh(tmp_path / "f3.obj", FRAMES[2, :39], None)
    with open_animation(tmp_path / "f*.obj") as r:
        assert r.read(0, 2).shape == (2, 40, 3)
        with pytest.raises(AnimationFileError, match=r"f3\.obj: frame 2 of the sequence has 39 vertices, but "
                                                     r"f1\.obj has 40"):
            r.read()


def test_sequence_folder_errors(tmp_path):
    with pytest.raises(AnimationFileError, match="no .obj or .ply files"):
        read_animation(tmp_path)
    write_mesh(tmp_path / "a.obj", FRAMES[0], None)
    write_mesh(tmp_path / "b.ply", FRAMES[0], None)
    with pytest.raises(AnimationFileError, match="both .obj and .ply"):
        read_animation(tmp_path)
    with pytest.raises(AnimationFileError, match="no files match"):
        read_animation(tmp_path / "x_*.obj")
    (tmp_path / "c.obj").write_bytes(b"v 1 2\n")
    with pytest.raises(AnimationFileError, match=r"c\.obj: line 1"):
        read_animation(tmp_path / "*.obj")


def test_sequence_overwrite_removes_stale_frames(tmp_path):
    write_animation(tmp_path / "s" / "f_##.obj", FRAMES)
    with pytest.raises(OutputExistsError, match=r"f_00\.obj: already exists"):
        write_animation(tmp_path / "s" / "f_##.obj", FRAMES[:2])
    write_animation(tmp_path / "s" / "f_##.obj", FRAMES[:2], overwrite=True)
    assert sorted(os.listdir(tmp_path / "s")) == ["f_00.obj", "f_01.obj"]
    assert np.array_equal(read_animation(tmp_path / "s", dtype=np.float32), FRAMES[:2])
    assert leftovers(tmp_path) == [] and leftovers(tmp_path / "s") == []


# ------------------------------------------------------------------------------------------------
# atomic writes and overwrite protection


class Boom(RuntimeError):
    pass


@pytest.mark.parametrize("target", ["a.pc2", "a.mdd", "a.npy", "a.npz", "s/f_#.obj", "m.obj"])
def test_exception_inside_writer_leaves_nothing(tmp_path, target):
    with pytest.raises(Boom):
        with AnimationWriter(tmp_path / target, 40) as w:
            w.write(FRAMES[:1])
            raise Boom
    assert not (tmp_path / target).exists() and not (tmp_path / "s").exists()
    assert os.listdir(tmp_path) == []


def test_failed_overwrite_leaves_old_file_untouched(tmp_path):
    write_animation(tmp_path / "a.pc2", FRAMES[:2])
    before = (tmp_path / "a.pc2").read_bytes()
    bad = FRAMES.copy()
    bad[3, 5, 0] = np.nan
    with pytest.raises(AnimationFileError, match=r"a\.pc2: refusing to write: frame 3, vertex 5 is not finite"):
        write_animation(tmp_path / "a.pc2", bad, overwrite=True)
    with pytest.raises(Boom):
        with AnimationWriter(tmp_path / "a.pc2", 40, overwrite=True) as w:
            w.write(FRAMES)
            raise Boom
    assert (tmp_path / "a.pc2").read_bytes() == before and leftovers(tmp_path) == []


def test_unclosed_writer_is_cleaned_up(tmp_path):
    for ext in ("pc2", "mdd", "npz"):
        w = AnimationWriter(tmp_path / f"a.{ext}", 40)
        w.write(FRAMES)
        assert leftovers(tmp_path)  # the temporary file exists while writing
        del w
        gc.collect()
        assert os.listdir(tmp_path) == []


def test_killed_writer_leaves_no_file_under_the_output_name(tmp_path):
    """SIGKILL mid-write (no Python cleanup runs): the target never appears; only a hidden
    ``.a.pc2.*.part.pc2`` temporary file may remain."""
    import signal
    import subprocess
    code = ("import sys, time, numpy as np\n"
            "from warpwave.io import AnimationWriter\n"
            "w = AnimationWriter(sys.argv[1], 100)\n"
            "w.write(np.zeros((5, 100, 3), np.float32))\n"
            "print('written', flush=True)\n"
            "time.sleep(60)\n")
    target = tmp_path / "a.pc2"
    proc = subprocess.Popen([sys.executable, "-c", code, str(target)], stdout=subprocess.PIPE)
    try:
        assert proc.stdout.readline().strip() == b"written"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        proc.kill()
        proc.stdout.close()
    assert not target.exists()
    assert all(n.startswith(".a.pc2.") and n.endswith(".part.pc2") for n in os.listdir(tmp_path))


def test_overwrite_protection(tmp_path):
    write_animation(tmp_path / "a.mdd", FRAMES)
    before = (tmp_path / "a.mdd").read_bytes()
    with pytest.raises(OutputExistsError, match=r"a\.mdd: already exists; pass overwrite=True") as info:
        write_animation(tmp_path / "a.mdd", FRAMES[:1])
    assert isinstance(info.value, FileExistsError) and isinstance(info.value, AnimationFileError)
    assert (tmp_path / "a.mdd").read_bytes() == before
    write_animation(tmp_path / "a.mdd", FRAMES[:1], overwrite=True)
    assert read_animation(tmp_path / "a.mdd").shape == (1, 40, 3)
    write_mesh(tmp_path / "m.ply", FRAMES[0], FACES)
    with pytest.raises(OutputExistsError):
        write_mesh(tmp_path / "m.ply", FRAMES[1], FACES)
    write_mesh(tmp_path / "m.ply", FRAMES[1], FACES, overwrite=True)
    assert np.array_equal(read_mesh(tmp_path / "m.ply")[0].astype(np.float32), FRAMES[1])
    with pytest.raises(AnimationFileError, match="does not exist"):
        write_animation(tmp_path / "no" / "dir" / "a.pc2", FRAMES)


def test_writer_rejects_bad_input(tmp_path):
    with pytest.raises(AnimationFileError, match="40 vertices, expected 41"):
        with AnimationWriter(tmp_path / "a.pc2", 41) as w:
            w.write(FRAMES)
    with pytest.raises(AnimationFileError, match="outside the float32 range"):
        write_animation(tmp_path / "b.pc2", np.full((1, 2, 3), 1e300))
    with pytest.raises(AnimationFileError, match=r"shape \(F, V, 3\)"):
        write_animation(tmp_path / "c.npy", np.zeros((2, 3, 4)))
    with pytest.raises(AnimationFileError, match="face 0"):
        write_mesh(tmp_path / "d.obj", FRAMES[0], [[0, 1, 40]])
    with pytest.raises(TypeError, match="unknown option"):
        AnimationWriter(tmp_path / "e.pc2", 4, key="x")
    assert os.listdir(tmp_path) == []


# ------------------------------------------------------------------------------------------------
# USD (optional extra)


def test_usd_round_trip(tmp_path):
    pytest.importorskip("pxr")
    for ext in ("usda", "usdc", "usd"):
        write_animation(tmp_path / f"a.{ext}", FRAMES, faces=FACES, frame_rate=48)
        with open_animation(tmp_path / f"a.{ext}") as r:
            assert (r.num_frames, r.num_vertices, r.frame_rate, r.prim_path) == (9, 40, 48.0, "/Face")
            assert np.array_equal(np.concatenate(list(r.iter_chunks(4))), FRAMES)
    from pxr import Usd, UsdGeom
    stage = Usd.Stage.Open(str(tmp_path / "a.usda"))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Face"))
    assert np.array_equal(np.asarray(mesh.GetFaceVertexIndicesAttr().Get()).reshape(-1, 3), FACES)
    with pytest.raises(AnimationFileError, match=r"bad\.usda: cannot open as USD"):
        read_animation(write_bytes(tmp_path / "bad.usda", b"#usda 1.0\ndef Mesh \"x\" { point3f[] points = [(1, 2)] }"))


def test_usd_crate_corruption_is_caught_before_usd_core_parses_it(tmp_path):
    pytest.importorskip("pxr")
    write_animation(tmp_path / "a.usdc", FRAMES, faces=FACES)
    raw = (tmp_path / "a.usdc").read_bytes()
    shifted = raw[:600] + b"\x01\x02\x03" + raw[600:]  # every offset after byte 600 now points wrong
    with pytest.raises(AnimationFileError, match=r"shifted\.usdc: USD crate"):
        read_animation(write_bytes(tmp_path / "shifted.usdc", shifted))
    for cut in (10, 100, len(raw) // 2, len(raw) - 1):
        with pytest.raises(AnimationFileError, match=r"cut\.usdc: "):
            read_animation(write_bytes(tmp_path / "cut.usdc", raw[:cut]))


def test_usd_without_pxr_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pxr", None)  # makes "import pxr" raise ImportError
    with pytest.raises(AnimationFileError, match=r"a\.usd: .*warpwave\[usd\]"):
        write_animation(tmp_path / "a.usd", FRAMES)
    assert os.listdir(tmp_path) == []


def test_format_bytes():
    assert format_bytes(3452) == "3,452 bytes"
    assert format_bytes(112_900_000_000) == "113 GB"
    assert format_bytes(1_500_000) == "1.5 MB"
    assert wio.detect_format("x.USDC") == "usd"


# ---------------------------------------------------------------------------------------------- format table
def test_format_table_is_the_union_of_the_modules_declarations():
    """Every format module's declared row is in the table once, every extension names one format, and
    detect_format reads the table (a format added to a module's FORMATS is found by extension)."""
    from warpwave.io import animation, gltf, mdd, npy, pc2, sequence, usd
    declared = [spec for m in (pc2, mdd, npy, usd, gltf, sequence) for spec in m.FORMATS]
    assert [s.name for s in declared] == list(wio.ANIMATION_FORMATS)
    assert all(animation.FORMATS[s.name] is s for s in declared)
    exts = [e for s in declared for e in s.extensions]
    assert len(exts) == len(set(exts))
    for spec in declared:
        for ext in spec.extensions:
            assert wio.detect_format("x" + ext.upper()) == spec.name
            assert ext.islower() and ext.startswith(".")
    assert {s.name for s in declared if s.float32_only} == {"pc2", "mdd", "usd", "glb"}


@pytest.mark.parametrize("name", ["pc2", "mdd", "npy", "npz", "glb", "obj", "ply"])
def test_each_row_decides_the_stored_dtype(tmp_path, name):
    """A float64 animation through every format: float32-only rows store float32 (to float32
    rounding, 1e-6 of the values' scale of 1), keeps_dtype rows keep float64 exactly, and a second
    float32 chunk is cast to the dtype the first chunk fixed."""
    spec = wio.animation.FORMATS[name]
    rng = np.random.default_rng(3)
    frames = rng.standard_normal((3, 4, 3))
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    path = tmp_path / (f"f_####{spec.extensions[0]}" if spec.sequence_writer else "a" + spec.extensions[0])
    with AnimationWriter(path, 4, faces=faces) as w:
        w.write(frames[:2])
        w.write(frames[2:].astype(np.float32))
    back = read_animation(path)
    assert back.shape == frames.shape
    if spec.float32_only:
        assert back.dtype == np.float32 and np.abs(back - frames).max() < 1e-6
    elif spec.keeps_dtype:
        assert back.dtype == np.float64 and np.array_equal(back[:2], frames[:2])
        assert np.array_equal(back[2:], frames[2:].astype(np.float32).astype(np.float64))
    else:
        assert np.abs(back - frames).max() < 1e-6          # OBJ/PLY text or binary at >= float32 precision
