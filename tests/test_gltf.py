"""Tests of the glTF binary (.glb) writer and reader (warpwave.io.gltf): one morph target per frame.

The round trip uses the bundled ICT face; frames come back as frame 0 + a float32 displacement, so
frame 0 is bit exact and the others within 1 float32 ulp of max(|frame|, |frame 0|) per coordinate.
trimesh (a parser independent of ours) checks that the file is a valid glTF mesh.
"""
from __future__ import annotations

import json
import os
import struct

import numpy as np
import pytest

from warpwave.data import ict_face
from warpwave.io import (ANIMATION_FORMATS, AnimationFileError, AnimationWriter, OutputExistsError, detect_format,
                         open_animation, read_animation, write_animation)
from warpwave.io.gltf import MAX_FRAMES

TINY_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=np.float32)
TINY_F = np.array([[0, 1, 2]], dtype=np.int32)


@pytest.fixture(scope="module")
def ict():
    """(frames (5, V, 3) float32, faces) of the ICT face: neutral, smile, jaw open, and two in between."""
    v, f = ict_face()
    smile, jaw = ict_face("mouthSmile_L")[0], ict_face("jawOpen")[0]
    frames = np.stack([v, smile, jaw, 0.5 * (smile + jaw), v + 0.25 * (jaw - v)]).astype(np.float32)
    return frames, f


@pytest.fixture(scope="module")
def ict_glb(ict, tmp_path_factory):
    frames, f = ict
    path = tmp_path_factory.mktemp("glb") / "x.glb"
    write_animation(path, frames, faces=f, frame_rate=30.0)
    return path


def leftovers(folder) -> list[str]:
    return [n for n in os.listdir(folder) if n.startswith(".")]


def glb_json(path) -> dict:
    data = open(path, "rb").read()
    magic, version, length = struct.unpack_from("<4sII", data)
    assert (magic, version, length) == (b"glTF", 2, len(data))
    jlen, jtype = struct.unpack_from("<II", data, 12)
    assert jtype == 0x4E4F534A and jlen % 4 == 0
    blen, btype = struct.unpack_from("<II", data, 20 + jlen)
    assert btype == 0x004E4942 and blen % 4 == 0 and 28 + jlen + blen == len(data)
    return json.loads(data[20:20 + jlen])


def test_round_trip_frame0_exact_others_within_one_ulp(ict, ict_glb):
    frames, f = ict
    got = read_animation(ict_glb)
    assert got.dtype == np.float32 and got.shape == frames.shape
    assert np.array_equal(got[0].view(np.uint32), frames[0].view(np.uint32))  # bit exact, signs of zeros too
    err = np.abs(got.astype(np.float64) - frames)
    ulp = np.spacing(np.maximum(np.abs(frames), np.abs(frames[0])))
    assert (err <= ulp).all(), float((err / ulp).max())
    # not zero error by construction: the displacements really are rounded somewhere ...
    assert (got[1:] != frames[1:]).any()
    # ... and the frames do move (up to centimetres on the ICT face)
    assert np.abs(frames[1:] - frames[0]).max() > 0.5
    assert np.allclose(got, frames, rtol=0, atol=1e-5)


def test_streaming_in_chunks_equals_one_write(ict, ict_glb, tmp_path):
    frames, f = ict
    with AnimationWriter(tmp_path / "s.glb", frames.shape[1], faces=f, frame_rate=30.0) as w:
        for i in range(0, len(frames), 2):
            w.write(frames[i:i + 2].astype(np.float64))  # float64 chunks are cast to float32
    assert (tmp_path / "s.glb").read_bytes() == ict_glb.read_bytes()
    with open_animation(tmp_path / "s.glb") as r:
        assert np.array_equal(np.concatenate(list(r.iter_chunks(2))), r.read())
    assert leftovers(tmp_path) == []


def test_trimesh_opens_it_with_the_base_shape_and_faces(ict, ict_glb):
    trimesh = pytest.importorskip("trimesh")
    frames, f = ict
    mesh = trimesh.load(ict_glb, force="mesh")
    assert np.array_equal(np.asarray(mesh.vertices), frames[0].astype(np.float64))
    assert np.array_equal(np.asarray(mesh.faces), f)
    assert mesh.visual.material.metallicFactor == 0.0  # not glTF's default 1 (black without an environment)
    assert mesh.metadata["targetNames"][:2] == ["frame_0000", "frame_0001"]


def test_material_is_skin_like_and_not_metallic(ict_glb):
    doc = glb_json(ict_glb)
    (prim,) = doc["meshes"][0]["primitives"]
    mat = doc["materials"][prim["material"]]
    pbr = mat["pbrMetallicRoughness"]
    assert pbr["metallicFactor"] == 0.0 and pbr["roughnessFactor"] == 0.6
    r, g, b, a = pbr["baseColorFactor"]
    assert a == 1.0 and r > g > b > 0.2
    assert mat["doubleSided"] is True  # open face crops are seen through their holes


def test_rig_options_base_names_and_no_animation(tmp_path):
    """base= is the rest shape (every frame a target, weights 0), target_names name them, animation=None
    writes none (the reader then refuses it as an animation) and 'linear' a one-hot clip it reads."""
    frames = np.stack([TINY_V * 2, TINY_V + 1])
    write_animation(tmp_path / "r.glb", frames, faces=TINY_F, base=TINY_V, target_names=["a", "b"], animation=None)
    doc = glb_json(tmp_path / "r.glb")
    mesh = doc["meshes"][0]
    assert mesh["extras"]["targetNames"] == ["a", "b"] and mesh["weights"] == [0.0, 0.0]
    assert "animations" not in doc and len(doc["accessors"]) == 2 + 2
    with pytest.raises(AnimationFileError, match=r"r\.glb: the mesh has 2 morph targets but no animation"):
        read_animation(tmp_path / "r.glb")
    write_animation(tmp_path / "l.glb", frames, faces=TINY_F, base=TINY_V, target_names=["a", "b"],
                    animation="linear")
    assert glb_json(tmp_path / "l.glb")["animations"][0]["samplers"][0]["interpolation"] == "LINEAR"
    assert np.array_equal(read_animation(tmp_path / "l.glb"), frames)  # small integers: exact
    for kwargs, msg in (({"target_names": ["a"]}, r"1 target_names for 2 frames"),
                        ({"target_names": ["a", ""]}, r"target_names must be non-empty strings"),
                        ({"animation": "cubic"}, r"animation must be 'step', 'linear' or None"),
                        ({"base": TINY_V[:2]}, r"base must be a \(3, 3\) real array"),
                        ({"base": TINY_V + np.inf}, r"base vertex 0 is not finite")):
        with pytest.raises(AnimationFileError, match=r"bad\.glb: " + msg):
            write_animation(tmp_path / "bad.glb", frames, faces=TINY_F, **kwargs)
    assert sorted(os.listdir(tmp_path)) == ["l.glb", "r.glb"]


def test_json_structure_and_accessor_min_max(ict, ict_glb):
    frames, f = ict
    doc = glb_json(ict_glb)
    acc = doc["accessors"]
    (mesh,) = doc["meshes"]
    (prim,) = mesh["primitives"]
    assert prim["mode"] == 4 and doc["asset"]["version"] == "2.0"
    assert acc[prim["indices"]]["componentType"] == 5125 and acc[prim["indices"]]["count"] == f.size
    pos = acc[prim["attributes"]["POSITION"]]
    assert pos["min"] == frames[0].min(axis=0).tolist() and pos["max"] == frames[0].max(axis=0).tolist()
    deltas = frames - frames[0]
    assert len(prim["targets"]) == len(frames)
    for k, t in enumerate(prim["targets"]):
        a = acc[t["POSITION"]]
        assert a["componentType"] == 5126 and a["type"] == "VEC3" and a["count"] == frames.shape[1]
        assert a["min"] == deltas[k].min(axis=0).tolist() and a["max"] == deltas[k].max(axis=0).tolist()
    assert mesh["weights"] == [1.0, 0.0, 0.0, 0.0, 0.0]
    assert mesh["extras"]["targetNames"] == [f"frame_{k:04d}" for k in range(5)]
    assert doc["nodes"][doc["scenes"][doc["scene"]]["nodes"][0]]["mesh"] == 0
    (anim,) = doc["animations"]
    (ch,) = anim["channels"]
    assert ch["target"] == {"node": 0, "path": "weights"}
    sampler = anim["samplers"][ch["sampler"]]
    assert sampler["interpolation"] == "STEP"
    times = acc[sampler["input"]]
    assert times["min"] == [0.0] and times["max"] == [float(np.float32(4 / 30))]
    assert acc[sampler["output"]]["count"] == 25


def test_frame_rate_round_trip_and_default(ict, ict_glb, tmp_path):
    with open_animation(ict_glb) as r:
        assert r.frame_rate == 30.0 and np.allclose(r.times, np.arange(5) / 30)
        assert np.array_equal(r.read_faces(), ict[1])
    frames = np.stack([TINY_V, TINY_V * 2, TINY_V * 3])
    write_animation(tmp_path / "d.glb", frames, faces=TINY_F)
    assert open_animation(tmp_path / "d.glb").frame_rate == 24.0
    write_animation(tmp_path / "e.glb", frames, faces=TINY_F, frame_rate=29.97)
    with open_animation(tmp_path / "e.glb") as r:
        assert r.frame_rate == 29.97 and r.num_frames == 3
        assert np.array_equal(r.read(), frames)  # small integers: exact


def test_more_than_2000_frames_refused_leaving_nothing(tmp_path):
    frames = np.broadcast_to(TINY_V, (MAX_FRAMES + 1, 3, 3))
    with pytest.raises(AnimationFileError,
                       match=r"long\.glb: a \.glb stores at most 2000 frames.*\.pc2, \.mdd or \.usd"):
        write_animation(tmp_path / "long.glb", frames, faces=TINY_F)
    assert os.listdir(tmp_path) == []
    # streamed: the chunk that passes the limit is refused, before the file is finished
    with pytest.raises(AnimationFileError, match="at most 2000 frames"):
        with AnimationWriter(tmp_path / "long.glb", 3, faces=TINY_F) as w:
            w.write(frames[:MAX_FRAMES])
            assert w.num_frames == MAX_FRAMES
            w.write(frames[:1])
    assert os.listdir(tmp_path) == []


def test_faces_required_and_checked(tmp_path):
    with pytest.raises(AnimationFileError, match=r"nf\.glb: a \.glb animation needs the mesh's faces"):
        write_animation(tmp_path / "nf.glb", TINY_V[None])
    with pytest.raises(AnimationFileError, match=r"bad\.glb: faces must be"):
        write_animation(tmp_path / "bad.glb", TINY_V[None], faces=[[0, 1, 3]])
    with pytest.raises(AnimationFileError, match=r"empty\.glb: no frames written"):
        write_animation(tmp_path / "empty.glb", np.zeros((0, 3, 3), np.float32), faces=TINY_F)
    assert os.listdir(tmp_path) == []


def test_existing_output_refused_without_overwrite(tmp_path):
    write_animation(tmp_path / "a.glb", TINY_V[None], faces=TINY_F)
    before = (tmp_path / "a.glb").read_bytes()
    with pytest.raises(OutputExistsError, match=r"a\.glb: already exists"):
        write_animation(tmp_path / "a.glb", TINY_V[None] * 2, faces=TINY_F)
    assert (tmp_path / "a.glb").read_bytes() == before
    write_animation(tmp_path / "a.glb", TINY_V[None] * 2, faces=TINY_F, overwrite=True)
    assert np.array_equal(read_animation(tmp_path / "a.glb")[0], TINY_V * 2)
    assert leftovers(tmp_path) == []


def test_truncated_and_corrupt_files_name_the_file(tmp_path):
    frames = np.stack([TINY_V, TINY_V + 0.5])
    write_animation(tmp_path / "ok.glb", frames, faces=TINY_F)
    data = (tmp_path / "ok.glb").read_bytes()
    for n in sorted({0, 5, 12, 19, 20, 100, len(data) // 2, len(data) - 4, len(data) - 1}):
        (tmp_path / "cut.glb").write_bytes(data[:n])
        with pytest.raises(AnimationFileError, match=r"cut\.glb: "):
            read_animation(tmp_path / "cut.glb")
    (tmp_path / "magic.glb").write_bytes(b"glTx" + data[4:])
    with pytest.raises(AnimationFileError, match=r"magic\.glb: not a binary glTF file"):
        read_animation(tmp_path / "magic.glb")
    (tmp_path / "v1.glb").write_bytes(data[:4] + struct.pack("<I", 1) + data[8:])
    with pytest.raises(AnimationFileError, match=r"v1\.glb: glTF version 1"):
        read_animation(tmp_path / "v1.glb")
    # a consistent file whose accessor points past the binary chunk
    doc = glb_json(tmp_path / "ok.glb")
    doc["accessors"][doc["meshes"][0]["primitives"][0]["targets"][1]["POSITION"]]["byteOffset"] = 10**9
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    jlen = struct.unpack_from("<I", data, 12)[0]
    rest = data[20 + jlen:]
    (tmp_path / "acc.glb").write_bytes(struct.pack("<4sII", b"glTF", 2, 20 + len(js) + len(rest))
                                       + struct.pack("<II", len(js), 0x4E4F534A) + js + rest)
    with pytest.raises(AnimationFileError, match=r"acc\.glb: accessors\[\d+\] \(morph target 1\).*buffer view holds"):
        read_animation(tmp_path / "acc.glb")
    # weights that are not one-hot
    w = bytearray(data)
    ones = data.rfind(struct.pack("<f", 1.0))
    w[ones:ones + 4] = struct.pack("<f", 0.5)
    (tmp_path / "w.glb").write_bytes(bytes(w))
    with pytest.raises(AnimationFileError, match=r"w\.glb: keyframe 1 .* one-hot"):
        read_animation(tmp_path / "w.glb")


def test_gltf_text_gives_a_clear_error(tmp_path):
    for call in (lambda: write_animation(tmp_path / "a.gltf", TINY_V[None], faces=TINY_F),
                 lambda: read_animation(tmp_path / "a.gltf"),
                 lambda: write_animation(tmp_path / "a.bin", TINY_V[None], faces=TINY_F, format="gltf")):
        with pytest.raises(AnimationFileError, match=r"\.(gltf|bin): text glTF \(\.gltf\) is not supported: only "
                                                     r"binary glTF \(\.glb"):
            call()
    assert "glb" in ANIMATION_FORMATS and detect_format("x.GLB") == "glb"
    assert os.listdir(tmp_path) == []


def _glb(doc: dict, bin_: bytes) -> bytes:
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    bin_ += b"\0" * (-len(bin_) % 4)
    return (struct.pack("<4sII", b"glTF", 2, 28 + len(js) + len(bin_)) + struct.pack("<II", len(js), 0x4E4F534A) + js
            + struct.pack("<II", len(bin_), 0x004E4942) + bin_)


def test_reader_takes_other_one_hot_glbs_sparse_targets_and_keyframe_order(tmp_path):
    """A hand-made glb: a sparse morph target (no buffer view: zeros + 1 entry), a strided one, LINEAR
    keyframes in a different order than the targets; frame k = base + the target weighted 1 at k."""
    base = TINY_V
    dense = np.zeros((3, 4), np.float32)        # stride 16: xyz + one unused float per vertex
    dense[:, :3] = [[0, 0, 1], [0, 0, 2], [0, 0, 3]]
    sp_idx, sp_val = np.array([2], "<u2"), np.array([[5, 6, 7]], "<f4")
    times = np.array([0, 0.5, 1.0], "<f4")
    weights = np.array([[0, 1], [1, 0], [0, 1]], "<f4")   # keyframes: target 1, target 0, target 1
    parts = [base.tobytes(), dense.tobytes(), sp_idx.tobytes() + b"\0\0", sp_val.tobytes(), times.tobytes(),
             weights.tobytes()]
    offs = np.cumsum([0] + [len(p) for p in parts]).tolist()
    views = [{"buffer": 0, "byteOffset": o, "byteLength": len(p)} for o, p in zip(offs, parts)]
    views[1]["byteStride"] = 16
    doc = {"asset": {"version": "2.0"}, "buffers": [{"byteLength": offs[-1]}], "bufferViews": views,
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"},
                         {"componentType": 5126, "count": 3, "type": "VEC3",
                          "sparse": {"count": 1, "indices": {"bufferView": 2, "componentType": 5123},
                                     "values": {"bufferView": 3}}},
                         {"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC3"},
                         {"bufferView": 4, "componentType": 5126, "count": 3, "type": "SCALAR"},
                         {"bufferView": 5, "componentType": 5126, "count": 6, "type": "SCALAR"}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "targets": [{"POSITION": 1}, {"POSITION": 2}]}]}],
           "nodes": [{"name": "other"}, {"mesh": 0}],
           "animations": [{"channels": [{"sampler": 0, "target": {"node": 1, "path": "weights"}}],
                           "samplers": [{"input": 3, "output": 4}]}]}
    (tmp_path / "h.glb").write_bytes(_glb(doc, b"".join(parts)))
    with open_animation(tmp_path / "h.glb") as r:
        got = r.read()
        assert r.frame_rate == 2.0 and list(r.targets) == [1, 0, 1]
    sparse = np.zeros((3, 3), np.float32)
    sparse[2] = [5, 6, 7]
    assert np.array_equal(got, np.stack([base + dense[:, :3], base + sparse, base + dense[:, :3]]))
    # a static mesh (no targets, no animation) is one frame
    doc1 = dict(doc, animations=[], meshes=[{"primitives": [{"attributes": {"POSITION": 0}}]}])
    (tmp_path / "s.glb").write_bytes(_glb(doc1, b"".join(parts)))
    assert np.array_equal(read_animation(tmp_path / "s.glb"), base[None])
    # refused: a target without POSITION, CUBICSPLINE, two meshes, an external buffer
    bad = {"nopos": dict(doc, meshes=[{"primitives": [{"attributes": {"POSITION": 0}, "targets": [{"NORMAL": 1}]}]}]),
           "cubic": dict(doc, animations=[dict(doc["animations"][0], samplers=[{"input": 3, "output": 4,
                                                                                "interpolation": "CUBICSPLINE"}])]),
           "two": dict(doc, meshes=doc["meshes"] * 2),
           "ext": dict(doc, buffers=[{"byteLength": offs[-1], "uri": "x.bin"}])}
    msgs = {"nopos": "morph target 0 has no POSITION", "cubic": "'CUBICSPLINE' interpolation",
            "two": "holds 2 meshes", "ext": "not the glb's BIN chunk"}
    for name, d in bad.items():
        (tmp_path / f"{name}.glb").write_bytes(_glb(d, b"".join(parts)))
        with pytest.raises(AnimationFileError, match=rf"{name}\.glb: .*{msgs[name]}"):
            read_animation(tmp_path / f"{name}.glb")
