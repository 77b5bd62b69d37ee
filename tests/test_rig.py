"""Blendshape rigs (warpwave.rig): 10 bundled ICT expressions retargeted once each onto an ICT identity
through the public pipeline, written as .glb and .usda, reloaded by independent readers (trimesh and a
few lines of struct/NumPy for glTF, usd-core's UsdSkel for USD), and blended.

What must hold: weights x retargeted shapes + neutral = retargeting the same weighted source frame.
In float64 that is the linearity of the map (1e-9 relative to the largest displacement; docs/design.md §5,
§10). The files store float32 (glTF accessors, USD point3f / vector3f), so a blend read back from a
file is within a float32 bound of the float64 retarget; the bound is derived where it is used.
"""
from __future__ import annotations

import json
import os
import struct

import numpy as np
import pytest

from warpwave.data import ict_face, ict_shape_names
from warpwave.io import AnimationFileError, OutputExistsError, read_animation, write_mesh
from warpwave.rig import read_shapes, retarget_rig, write_rig

NUM_SHAPES = 10
# (weights over the 10 shapes): one shape, a two-shape mix, over- and negative weights, all of them
WEIGHTS = [np.eye(NUM_SHAPES)[8],
           0.5 * np.eye(NUM_SHAPES)[0] + 0.5 * np.eye(NUM_SHAPES)[1],
           np.array([0.3, 0.7, 0, 0, 1.2, 0, -0.4, 0, 0.9, 0.25]),
           np.full(NUM_SHAPES, 0.35)]


@pytest.fixture(scope="module")
def expression_names():
    names = [n for n in ict_shape_names() if n != "generic_neutral_mesh" and not n.startswith("identity")]
    assert len(names) >= NUM_SHAPES
    return names[:NUM_SHAPES]


@pytest.fixture(scope="module")
def rig(ict, ict_remesh3, expression_names):
    """(retargeter, source neutral, source shapes, target neutral, faces, retargeted shapes)."""
    target = ict["identity000"]
    rt = ict_remesh3.retargeter(target)
    shapes = {n: ict_face(n)[0] for n in expression_names}
    return rt, ict["neutral"], shapes, target, ict["faces"], retarget_rig(rt, ict["neutral"], shapes)


def blend(neutral, shapes: list, w) -> np.ndarray:
    """neutral + sum_i w_i (shape_i - neutral), float64."""
    return neutral + np.tensordot(w, np.stack(shapes) - neutral, axes=1)


def weighted_source_frames(rig) -> np.ndarray:
    """(len(WEIGHTS), V_s, 3) source frames S0 + sum_i w_i (S_i - S0)."""
    _, s0, shapes, *_ = rig
    return np.stack([blend(s0, list(shapes.values()), w) for w in WEIGHTS])


def float32_bound(values: np.ndarray, w, per_term_ulps: float, base_ulps: float) -> float:
    """Bound for a float64 blend of float32-stored data: ``base_ulps`` ulps for the stored neutral plus
    ``per_term_ulps`` ulps per unit of |weight| for each stored offset, the ulp taken at the largest
    magnitude of ``values`` (positions and offsets are bounded by it)."""
    u = float(np.spacing(np.float32(np.abs(values).max())))
    return (base_ulps + per_term_ulps * float(np.abs(w).sum())) * u


# --- the map itself (float64) -------------------------------------------------------------------------
def test_retargeted_shapes_blend_like_retargeting_the_blended_frames(rig):
    rt, s0, shapes, t0, _, out = rig
    assert list(out) == list(shapes)
    assert all(v.shape == t0.shape and v.dtype == np.float64 for v in out.values())
    frames = weighted_source_frames(rig)
    want = rt.retarget(frames)
    disp = np.abs(want - t0).max()
    assert disp > 0.5  # centimetres: the blends move the face
    for w, ref in zip(WEIGHTS, want):
        got = blend(t0, list(out.values()), w)
        assert np.abs(got - ref).max() <= 1e-9 * disp
    # not a copy of the source's displacements: the identity's face gets its own motion
    d_src = np.stack(list(shapes.values())) - s0
    d_tgt = np.stack(list(out.values())) - t0
    assert np.abs(d_tgt - d_src).max() > 1e-2 * np.abs(d_src).max()
    # zero motion: the target neutral
    assert np.array_equal(rt.retarget(s0[None])[0], t0)


def test_one_batched_call(rig):
    rt, s0, shapes, *_ = rig
    calls = []

    class Counting:
        num_source_vertices = len(s0)

        def retarget(self, frames):
            calls.append(np.shape(frames))
            return rt.retarget(frames)

    retarget_rig(Counting(), s0, shapes)
    assert calls == [(NUM_SHAPES, len(s0), 3)]


# --- glTF ---------------------------------------------------------------------------------------------
_DTYPES = {5126: "<f4", 5125: "<u4"}
_WIDTH = {"SCALAR": 1, "VEC3": 3}


def decode_glb(path) -> tuple[dict, callable]:
    """(JSON document, accessor index -> array): a reader written here from the glTF spec, independent
    of warpwave's GltfReader (plain accessors with optional byteStride; what the writer produces)."""
    data = open(path, "rb").read()
    magic, version, length = struct.unpack_from("<4sII", data)
    assert (magic, version, length) == (b"glTF", 2, len(data))
    jlen, jtype = struct.unpack_from("<II", data, 12)
    assert jtype == 0x4E4F534A
    doc = json.loads(data[20:20 + jlen])
    blen, btype = struct.unpack_from("<II", data, 20 + jlen)
    assert btype == 0x004E4942
    bin_ = data[28 + jlen:28 + jlen + blen]

    def accessor(i):
        a = doc["accessors"][i]
        view = doc["bufferViews"][a["bufferView"]]
        dt, n = np.dtype(_DTYPES[a["componentType"]]), _WIDTH[a["type"]]
        stride = view.get("byteStride", dt.itemsize * n)
        start = view.get("byteOffset", 0) + a.get("byteOffset", 0)
        raw = np.frombuffer(bin_, np.uint8, count=stride * (a["count"] - 1) + dt.itemsize * n, offset=start)
        return np.ndarray((a["count"], n), dt, raw, strides=(stride, dt.itemsize)).copy()

    return doc, accessor


@pytest.fixture(scope="module")
def rig_glb(rig, tmp_path_factory):
    *_, t0, faces, out = rig
    path = tmp_path_factory.mktemp("rig") / "rig.glb"
    write_rig(path, t0, faces, out)
    return path


def test_glb_named_morph_targets_and_blends(rig, rig_glb, expression_names):
    rt, s0, shapes, t0, faces, out = rig
    doc, accessor = decode_glb(rig_glb)
    (mesh,) = doc["meshes"]
    (prim,) = mesh["primitives"]
    assert mesh["extras"]["targetNames"] == expression_names
    assert mesh["weights"] == [0.0] * NUM_SHAPES and "animations" not in doc
    base = accessor(prim["attributes"]["POSITION"]).astype(np.float64)
    assert np.array_equal(base, t0.astype(np.float32))
    assert np.array_equal(accessor(prim["indices"]).reshape(-1, 3), faces)
    targets = [accessor(t["POSITION"]).astype(np.float64) for t in prim["targets"]]
    assert len(targets) == NUM_SHAPES
    # each target = float32(shape) - float32(neutral), rounded: <= 1.5 ulp of the largest coordinate
    u = float(np.spacing(np.float32(np.abs(np.stack(list(out.values()))).max())))
    for name, d in zip(expression_names, targets):
        assert np.abs(d - (out[name] - t0)).max() <= 1.5 * u
    # blends of the stored neutral and targets against retargeting the blended source frames: the neutral
    # carries 0.5 ulp, each target 1.5 ulp (above) per unit of weight
    want = rt.retarget(weighted_source_frames(rig))
    for w, ref in zip(WEIGHTS, want):
        got = blend(base, [base + d for d in targets], w)
        err = np.abs(got - ref).max()
        bound = float32_bound(ref, w, per_term_ulps=1.5, base_ulps=0.5)
        assert err <= bound, (err, bound)
        assert np.abs(got - t0).max() > 100 * bound  # the blend is far from the rest pose


def test_glb_material_is_not_metallic_and_trimesh_reads_it(rig, rig_glb, expression_names):
    trimesh = pytest.importorskip("trimesh")
    *_, t0, faces, _ = rig
    doc, _ = decode_glb(rig_glb)
    (prim,) = doc["meshes"][0]["primitives"]
    mat = doc["materials"][prim["material"]]
    pbr = mat["pbrMetallicRoughness"]
    assert pbr["metallicFactor"] == 0.0 and 0.4 <= pbr["roughnessFactor"] <= 0.8
    r, g, b, a = pbr["baseColorFactor"]
    assert a == 1.0 and r > g > b > 0.2  # a warm, light colour, not black
    mesh = trimesh.load(rig_glb, force="mesh")
    assert np.array_equal(np.asarray(mesh.vertices), t0.astype(np.float32).astype(np.float64))
    assert np.array_equal(np.asarray(mesh.faces), faces)
    assert mesh.metadata["targetNames"] == expression_names  # trimesh keeps mesh.extras as metadata
    assert mesh.visual.material.metallicFactor == 0.0


def test_glb_clip_plays_each_shape_once(rig, tmp_path, expression_names):
    *_, t0, faces, out = rig
    write_rig(tmp_path / "clip.glb", t0, faces, out, clip=True, frame_rate=30)
    doc, accessor = decode_glb(tmp_path / "clip.glb")
    (anim,) = doc["animations"]
    (sampler,) = anim["samplers"]
    assert sampler["interpolation"] == "LINEAR"
    assert np.allclose(accessor(sampler["input"])[:, 0], np.arange(NUM_SHAPES) / 30)
    assert np.array_equal(accessor(sampler["output"]).reshape(NUM_SHAPES, NUM_SHAPES), np.eye(NUM_SHAPES))
    # warpwave's own reader takes the clip's keyframes as frames: the shapes
    frames = read_animation(tmp_path / "clip.glb")
    u = float(np.spacing(np.float32(np.abs(np.stack(list(out.values()))).max())))
    assert np.abs(frames - np.stack([out[n] for n in expression_names])).max() <= 2 * u


# --- USD ----------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def rig_usda(rig, tmp_path_factory):
    pytest.importorskip("pxr")
    *_, t0, faces, out = rig
    path = tmp_path_factory.mktemp("rig") / "rig.usda"
    write_rig(path, t0, faces, out)
    return path


def usd_rig(path):
    """(stage, mesh prim, skinning query, anim query) through usd-core's UsdSkel."""
    from pxr import Usd, UsdSkel

    stage = Usd.Stage.Open(os.fspath(path))
    root = UsdSkel.Root(stage.GetDefaultPrim())
    assert root, "the default prim is a SkelRoot"
    cache = UsdSkel.Cache()
    assert cache.Populate(root, Usd.PrimDefaultPredicate)
    (binding,) = cache.ComputeSkelBindings(root, Usd.PrimDefaultPredicate)
    (skinning,) = binding.GetSkinningTargets()
    anim = cache.GetSkelQuery(binding.GetSkeleton()).GetAnimQuery()
    assert anim, "the skeleton has an animation source"
    return stage, skinning.GetPrim(), skinning, anim


def test_usd_blend_shapes_offsets_and_blends(rig, rig_usda, expression_names):
    from pxr import UsdGeom, UsdSkel, Vt

    rt, s0, shapes, t0, faces, out = rig
    stage, prim, skinning, anim = usd_rig(rig_usda)
    assert skinning.HasBlendShapes() and list(skinning.GetBlendShapeOrder()) == expression_names
    assert np.array_equal(np.asarray(anim.ComputeBlendShapeWeights()), np.zeros(NUM_SHAPES))  # rest pose
    mesh = UsdGeom.Mesh(prim)
    points = np.asarray(mesh.GetPointsAttr().Get(), np.float64)
    assert np.array_equal(points, t0.astype(np.float32))
    assert np.array_equal(np.asarray(mesh.GetFaceVertexIndicesAttr().Get()).reshape(-1, 3), faces)
    # offsets read back, one BlendShape prim per name (pointIndices where the writer made them sparse)
    api = UsdSkel.BindingAPI(prim)
    targets = api.GetBlendShapeTargetsRel().GetTargets()
    assert len(targets) == NUM_SHAPES
    offsets = []
    for name, path in zip(expression_names, targets):
        shape = UsdSkel.BlendShape(stage.GetPrimAtPath(path))
        off = np.zeros_like(t0)
        idx = shape.GetPointIndicesAttr().Get()
        stored = np.asarray(shape.GetOffsetsAttr().Get(), np.float64)
        off[np.arange(len(t0)) if idx is None else np.asarray(idx)] = stored
        # float32(shape - neutral): half an ulp of the largest offset
        assert np.abs(off - (out[name] - t0)).max() <= 0.5 * np.spacing(np.float32(np.abs(out[name] - t0).max()))
        offsets.append(off)
    want = rt.retarget(weighted_source_frames(rig))
    query = UsdSkel.BlendShapeQuery(api)
    for w, ref in zip(WEIGHTS, want):
        # float64 blend of the stored data: 0.5 ulp (neutral) + 0.5 ulp per unit weight (offsets)
        got = points + np.tensordot(w, np.stack(offsets), axes=1)
        assert np.abs(got - ref).max() <= float32_bound(ref, w, per_term_ulps=0.5, base_ulps=0.5)
        # UsdSkel's own deformation (what a DCC tool shows), float32 arithmetic: each of the 10 additions
        # rounds once more, another 0.5 ulp of the largest magnitude each
        sub, ind, sub_ind = query.ComputeSubShapeWeights(Vt.FloatArray.FromNumpy(w.astype(np.float32)))
        pts = Vt.Vec3fArray.FromNumpy(t0.astype(np.float32))
        assert query.ComputeDeformedPoints(sub, ind, sub_ind, query.ComputeBlendShapePointIndices(),
                                           query.ComputeSubShapePointOffsets(), pts)
        deformed = np.asarray(pts, np.float64)
        w32 = w.astype(np.float32).astype(np.float64)  # the weights as USD holds them
        ref32 = rt.retarget(blend(s0, list(shapes.values()), w32)[None])[0]
        bound = float32_bound(np.stack([ref32, got]), w, per_term_ulps=1.0, base_ulps=0.5 + 0.5 * NUM_SHAPES)
        assert np.abs(deformed - ref32).max() <= bound


def test_usd_clip_and_skeleton(rig, tmp_path):
    pytest.importorskip("pxr")
    *_, t0, faces, out = rig
    write_rig(tmp_path / "clip.usdc", t0, faces, out, clip=True, frame_rate=30)
    stage, prim, skinning, anim = usd_rig(tmp_path / "clip.usdc")
    assert stage.GetTimeCodesPerSecond() == 30 and stage.GetEndTimeCode() == NUM_SHAPES - 1
    for k in (0, 4, NUM_SHAPES - 1):
        assert np.array_equal(np.asarray(anim.ComputeBlendShapeWeights(float(k))), np.eye(NUM_SHAPES)[k])
    assert np.allclose(np.asarray(anim.ComputeBlendShapeWeights(4.5)), 0.5 * (np.eye(NUM_SHAPES)[4] + np.eye(NUM_SHAPES)[5]))
    assert skinning.HasJointInfluences() and skinning.IsRigidlyDeformed()


def test_usd_rig_passes_usd_cores_validators(rig_usda):
    """Every validator usd-core registers (UsdSkel binding checks, stage metadata, ...) accepts the rig."""
    UsdValidation = pytest.importorskip("pxr.UsdValidation", reason="usd-core < 24.11 has no validation framework")
    from pxr import Usd

    reg = UsdValidation.ValidationRegistry()
    names = [m.name for m in reg.GetAllValidatorMetadata()]
    assert any("SkelBindingApi" in str(n) for n in names)
    ctx = UsdValidation.ValidationContext([reg.GetOrLoadValidatorByName(n) for n in names])
    errors = ctx.Validate(Usd.Stage.Open(os.fspath(rig_usda)))
    assert not errors, [(str(e.GetName()), e.GetMessage()) for e in errors]
    bare = Usd.Stage.CreateInMemory()  # the validators do find faults: a stage without its unit
    bare.DefinePrim("/Face", "Mesh")
    assert any("MetersPerUnit" in str(e.GetName()) for e in ctx.Validate(bare))


def test_usd_prim_names_made_valid_and_distinct(tmp_path):
    pytest.importorskip("pxr")
    from pxr import Usd, UsdSkel

    v, f = ict_face()
    names = ["jaw-open", "jaw open", "1blink", "Skeleton"]
    shapes = {n: v + 0.1 * (i + 1) for i, n in enumerate(names)}
    write_rig(tmp_path / "n.usda", v, f, shapes)
    stage = Usd.Stage.Open(os.fspath(tmp_path / "n.usda"))
    api = UsdSkel.BindingAPI(stage.GetPrimAtPath("/Rig/Face"))
    assert list(api.GetBlendShapesAttr().Get()) == names   # the names as given
    prims = [p.name for p in api.GetBlendShapeTargetsRel().GetTargets()]
    assert len(set(prims)) == 4 and prims[0] == "jaw_open" and prims[1] == "jaw_open_2"


# --- shapes in ----------------------------------------------------------------------------------------
def test_read_shapes_folder_and_npz(tmp_path, expression_names):
    v, f = ict_face()
    names = expression_names[:3]
    folder = tmp_path / "shapes"
    folder.mkdir()
    for n in names:
        write_mesh(folder / f"{n}.obj", ict_face(n)[0], f)
    (folder / "notes.txt").write_text("not a shape")
    got = read_shapes(folder, len(v))
    assert list(got) == sorted(names)
    for n in names:
        assert np.array_equal(got[n], ict_face(n)[0])  # OBJ text at %.17g: float64 exact
    np.savez(tmp_path / "s.npz", **{n: ict_face(n)[0].astype(np.float32) for n in reversed(names)})
    got = read_shapes(tmp_path / "s.npz", len(v))
    assert list(got) == list(reversed(names)) and got[names[0]].dtype == np.float64
    assert np.array_equal(got[names[0]], ict_face(names[0])[0].astype(np.float32))


def test_bad_shapes_name_the_file_and_the_problem(tmp_path):
    v, f = ict_face()
    folder = tmp_path / "shapes"
    folder.mkdir()
    with pytest.raises(AnimationFileError, match=r"shapes: holds no shape files"):
        read_shapes(folder, len(v))
    write_mesh(folder / "jawOpen.obj", ict_face("jawOpen")[0], f)
    write_mesh(folder / "short.obj", v[:100], None)
    with pytest.raises(AnimationFileError, match=r"short\.obj: shape 'short' has 100 vertices but the source "
                                                 r"neutral has 9409"):
        read_shapes(folder, len(v))
    os.remove(folder / "short.obj")
    write_mesh(folder / "jawOpen.ply", ict_face("jawOpen")[0], f)
    with pytest.raises(AnimationFileError, match=r"jawOpen\.ply: duplicate shape name 'jawOpen'"):
        read_shapes(folder, len(v))
    bad = v.copy()
    bad[7, 1] = np.nan
    np.savez(tmp_path / "nan.npz", smile=v, blink=bad)
    with pytest.raises(AnimationFileError, match=r"nan\.npz: shape 'blink': vertex 7 is not finite"):
        read_shapes(tmp_path / "nan.npz", len(v))
    np.savez(tmp_path / "count.npz", smile=v[:-1])
    with pytest.raises(AnimationFileError, match=r"count\.npz: shape 'smile' has 9408 vertices .* has 9409"):
        read_shapes(tmp_path / "count.npz", len(v))
    np.savez(tmp_path / "empty.npz")
    with pytest.raises(AnimationFileError, match=r"empty\.npz: holds no arrays"):
        read_shapes(tmp_path / "empty.npz", len(v))
    with pytest.raises(AnimationFileError, match=r"x\.pc2: shapes must be a folder"):
        (tmp_path / "x.pc2").write_bytes(b"")
        read_shapes(tmp_path / "x.pc2", len(v))


def test_bad_rig_input_refused_before_work_and_nothing_written(rig, tmp_path):
    rt, s0, shapes, t0, faces, out = rig

    class Never:
        def retarget(self, frames):
            raise AssertionError("retargeted bad input")

    bad = dict(shapes, broken=s0.copy())
    bad["broken"][3, 2] = np.inf
    with pytest.raises(ValueError, match=r"shape 'broken': vertex 3 is not finite"):
        retarget_rig(Never(), s0, bad)
    with pytest.raises(ValueError, match=r"shape 'short' has 9000 vertices but the source neutral has 9409"):
        retarget_rig(Never(), s0, {"short": s0[:9000]})
    with pytest.raises(ValueError, match=r"no shapes given"):
        retarget_rig(Never(), s0, {})
    with pytest.raises(ValueError, match=r"retargeter maps frames of 9409 source vertices but source_neutral has 10"):
        retarget_rig(rt, s0[:10], {"a": s0[:10]})
    with pytest.raises(AnimationFileError, match=r"rig\.fbx: unknown rig format '\.fbx'"):
        write_rig(tmp_path / "rig.fbx", t0, faces, out)
    with pytest.raises(AnimationFileError, match=r"r\.glb: shape 'x' has 5 vertices but the target neutral has"):
        write_rig(tmp_path / "r.glb", t0, faces, {"x": t0[:5]})
    write_rig(tmp_path / "r.usda", t0, faces, {"a": t0 + 1.0})
    before = (tmp_path / "r.usda").read_bytes()
    with pytest.raises(OutputExistsError, match=r"r\.usda: already exists"):
        write_rig(tmp_path / "r.usda", t0, faces, out)
    assert (tmp_path / "r.usda").read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["r.usda"]  # no temporary files left


# --- command line -------------------------------------------------------------------------------------
def run_cli(capsys, *argv):
    """warpwave's main(argv) -> (exit code, stdout, stderr)."""
    from warpwave.cli import main

    capsys.readouterr()
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture(scope="module")
def semi_regular_case(ict, ict_remesh3, expression_names, tmp_path_factory):
    """The remeshed ICT face as semi-regular files (no remeshing in the command): source neutral,
    3 shapes in a folder, an identity as target; and the library's rig of the same inputs."""
    from warpwave.remesher import semi_regular_remesh

    d = tmp_path_factory.mktemp("cli")
    rm = ict_remesh3
    faces = rm.hierarchy.faces(rm.hierarchy.levels)
    s0, t0 = rm.sample(ict["neutral"]), rm.sample(ict["identity000"])
    write_mesh(d / "s.obj", s0, faces)
    write_mesh(d / "t.obj", t0, faces)
    (d / "shapes").mkdir()
    shapes = {n: rm.sample(ict_face(n)[0]) for n in expression_names[:3]}
    for n, v in shapes.items():
        write_mesh(d / "shapes" / f"{n}.obj", v, faces)
    rt = semi_regular_remesh(rm.hierarchy, s0).retargeter(t0)
    return d, t0, faces, retarget_rig(rt, s0, dict(sorted(shapes.items())))


def test_cli_rig_matches_the_library(semi_regular_case, capsys):
    d, t0, faces, want = semi_regular_case
    common = ["rig", "--source-neutral", d / "s.obj", "--shapes", d / "shapes", "--target-neutral", d / "t.obj"]
    rc, out, err = run_cli(capsys, *common, "--out", d / "r.glb")
    assert rc == 0, err
    assert "wrote" in out and "3 shapes" in out
    doc, accessor = decode_glb(d / "r.glb")
    (prim,) = doc["meshes"][0]["primitives"]
    assert doc["meshes"][0]["extras"]["targetNames"] == list(want)
    base = accessor(prim["attributes"]["POSITION"]).astype(np.float64)
    u = float(np.spacing(np.float32(np.abs(np.stack(list(want.values()))).max())))
    for t, shape in zip(prim["targets"], want.values()):
        assert np.abs(base + accessor(t["POSITION"]) - shape).max() <= 2 * u  # float32 neutral + target
    # an existing output: refused before any work without --force, replaced with it
    rc, _, err = run_cli(capsys, *common, "--out", d / "r.glb", "--quiet")
    assert rc == 2 and "already exists" in err and "--force" in err
    rc, out, err = run_cli(capsys, *common, "--out", d / "r.usda", "--clip", "--quiet")
    assert rc == 0 and out == "", err
    _, prim_usd, skinning, anim = usd_rig(d / "r.usda")
    assert list(skinning.GetBlendShapeOrder()) == list(want)
    assert np.array_equal(np.asarray(anim.ComputeBlendShapeWeights(1.0)), [0, 1, 0])


@pytest.mark.parametrize("case", ["count", "empty", "format", "landmarks"])
def test_cli_rig_bad_input_is_one_line_and_exit_code_2(case, semi_regular_case, tmp_path, capsys, monkeypatch):
    import warpwave.cli as cli

    d, *_ = semi_regular_case
    monkeypatch.setattr(cli, "_build_pipeline", lambda *a, **k: pytest.fail("precomputed before refusing"))
    shapes, out, extra = d / "shapes", tmp_path / "r.glb", []
    if case == "count":
        shapes = tmp_path / "shapes"
        shapes.mkdir()
        write_mesh(shapes / "jawOpen.obj", ict_face("jawOpen")[0], ict_face()[1])
        named, says = shapes / "jawOpen.obj", "has 9409 vertices but the source neutral has"
    elif case == "empty":
        shapes = tmp_path / "none"
        shapes.mkdir()
        named, says = shapes, "holds no shape files"
    elif case == "format":
        out = tmp_path / "r.fbx"
        named, says = out, "unknown rig format '.fbx'"
    target = d / "t.obj"
    if case == "landmarks":          # a target of another topology needs its landmarks
        target = tmp_path / "other.obj"
        write_mesh(target, *ict_face())
        named, says = target, "pass --target-landmarks"
    rc, _, err = run_cli(capsys, "rig", "--source-neutral", d / "s.obj", "--shapes", shapes, "--target-neutral",
                         target, "--out", out, *extra)
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("warpwave: error: ") and "Traceback" not in err
    assert str(named) in lines[0] and says in lines[0], lines[0]
    assert os.listdir(tmp_path) in ([], ["shapes"], ["none"], ["other.obj"])
