"""The remesher is deterministic, honest and bounded (issue 15).

- Float noise: the same face written to OBJ with 6 decimals (a change of up to 5e-7, ~1e-8 of the
  diagonal) or moved by a random 1e-7 of the diagonal gives the same base mesh, face for face.
- Honest: ``quality.ok`` with reasons; a remesh that is not ok warns (RemeshQualityWarning).
- Bounded: the base face count and the fine level's size are capped, with a ValueError before the
  memory is spent.
"""
import numpy as np
import pytest

from warpwave.data import ict_face
from warpwave.io.obj import read_obj
from warpwave.remesher import remesh


def _obj_6_decimals(path, v, f):
    """Write (v, f) as an OBJ with '%.6f' coordinates (what many exporters write) and read it back."""
    lines = ["v %.6f %.6f %.6f" % tuple(p) for p in v] + ["f %d %d %d" % tuple(t + 1) for t in f]
    path.write_text("\n".join(lines) + "\n")
    return read_obj(path)


def _same_base(a, b):
    np.testing.assert_array_equal(a.hierarchy.faces(0), b.hierarchy.faces(0))
    assert a.num_fine == b.num_fine
    assert a.quality.refinement_rounds == b.quality.refinement_rounds


@pytest.mark.parametrize("shape", ["generic_neutral_mesh", "identity001"])
def test_same_base_after_obj_round_trip_and_noise(shape, ict, ict_remesh3, tmp_path):
    f = ict["faces"]
    v = ict_face(shape)[0]
    ref = ict_remesh3 if shape == "generic_neutral_mesh" else remesh(v, f, levels=3)
    v6, f6 = _obj_6_decimals(tmp_path / "face.obj", v, f)
    np.testing.assert_array_equal(f6, f)
    assert 0 < np.abs(v6 - v).max() <= 5e-7 + 1e-12
    _same_base(remesh(v6, f6, levels=3), ref)
    if shape == "generic_neutral_mesh":
        diag = np.linalg.norm(v.max(0) - v.min(0))
        noisy = v + np.random.default_rng(7).uniform(-1e-7, 1e-7, v.shape) * diag
        _same_base(remesh(noisy, f, levels=3), ref)
    print(f"{shape}: base {ref.quality.base_faces} faces, fine {ref.num_fine} vertices, the same after "
          f"the 6-decimal round trip")


# ------------------------------------------------------------------------------------- OBJ NUL padding

def test_obj_trailing_nul_padding_is_read(tmp_path):
    """Exporters that pad files to a block size end them in NUL bytes: read as if they were not there."""
    from warpwave.io.errors import AnimationFileError
    from warpwave.io.obj import read_obj_positions

    text = b"v 0 0 0\nv 1 0 0\nv 0 1 0.5\nf 1 2 3\n"
    (tmp_path / "plain.obj").write_bytes(text)
    want = read_obj(tmp_path / "plain.obj")
    for name, data in {"padded": text + b"\0" * 509, "padded, no final line break": text[:-1] + b"\0" * 3}.items():
        p = tmp_path / "padded.obj"
        p.write_bytes(data)
        got = read_obj(p)
        np.testing.assert_array_equal(got[0], want[0], err_msg=name)
        np.testing.assert_array_equal(got[1], want[1], err_msg=name)
        np.testing.assert_array_equal(read_obj_positions(p), want[0], err_msg=name)
    # A NUL inside the text is still binary content, named by its byte offset.
    (tmp_path / "inner.obj").write_bytes(text[:8] + b"\0" + text[8:] + b"\0\0")
    with pytest.raises(AnimationFileError, match="NUL byte at byte 8"):
        read_obj(tmp_path / "inner.obj")


# ---------------------------------------------------------------------------------- the quality verdict

def test_ict_remesh_is_ok(ict_remesh3):
    q = ict_remesh3.quality
    print(q.summary())
    assert q.ok and q.reasons == [] and q.notes == []
    assert q.refinement_stop == "met" and q.hole_fills == ("zipper",) * 3
    d = q.as_dict()
    assert d["ok"] is True and d["reasons"] == []


@pytest.fixture(scope="module")
def mediapipe():
    """MediaPipe's canonical face model (Apache-2.0, tests/data/faces/mediapipe/README.md): 468 vertices,
    898 triangles, one boundary loop (eyes and mouth are closed)."""
    from pathlib import Path
    return read_obj(Path(__file__).parent / "data" / "faces" / "mediapipe" / "canonical_face_model.obj")


def test_mediapipe_three_levels_ok(mediapipe):
    import warnings

    v, f = mediapipe
    with warnings.catch_warnings():
        warnings.simplefilter("error")              # an ok remesh warns nothing
        r = remesh(v, f, levels=3)
    print(r.quality.summary())
    assert r.quality.ok and r.quality.flipped_normals == 0 and r.quality.min_angle_deg >= 2.0


def test_mediapipe_four_levels_reported_not_ok(mediapipe):
    """Issue 15: at 4 levels refinement stops at max_refinements with fine faces flipped against the
    original triangle under them (where the lips fold shut: fine faces cross the crease), which was
    silent. Now either every check holds or the verdict says which fails, with a warning."""
    from warpwave.remesher import RemeshQualityWarning

    v, f = mediapipe
    with pytest.warns(RemeshQualityWarning) as rec:
        r = remesh(v, f, levels=4)
    q = r.quality
    print(q.summary())
    assert not q.ok
    assert q.flipped_normals > 0 and any("flipped against the original triangle" in s for s in q.reasons)
    assert q.refinement_stop == "max_refinements" and q.base_faces_failing > 0
    assert any("max_refinements=6" in s for s in q.reasons)
    assert "; ".join(q.reasons) in str(rec[0].message)
    assert q.base_faces <= 4 * 180                   # the default max_base_faces


# ------------------------------------------------------------------------------------------- the bounds

def test_fine_level_bound_raises_before_building(mediapipe):
    v, f = mediapipe
    with pytest.raises(ValueError, match=r"levels=4 on a base of \d+ faces gives [\d,]+ fine vertices .* "
                                         r"over max_fine_vertices=10,000; lower levels or base_faces"):
        remesh(v, f, levels=4, max_fine_vertices=10_000)
    with pytest.raises(ValueError, match="exceeds max_base_faces=100"):
        remesh(v, f, base_faces=200, max_base_faces=100)
    with pytest.raises(ValueError, match="max_fine_vertices must be (an integer )?>= 3"):
        remesh(v, f, max_fine_vertices=0)


def test_fine_vertex_count_matches_the_hierarchy(ict_remesh3):
    from warpwave.remesher import fine_vertex_count

    h = ict_remesh3.hierarchy
    for levels in range(h.levels + 1):
        assert fine_vertex_count(h.faces(0), levels) == h.num_vertices(levels)


def test_refinement_stops_at_max_base_faces(mediapipe):
    v, f = mediapipe
    with pytest.warns(UserWarning, match="max_base_faces=220"):
        r = remesh(v, f, levels=3, max_base_faces=220)
    q = r.quality
    assert q.base_faces <= 220 and q.refinement_stop == "max_base_faces" and not q.ok
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        quiet = remesh(v, f, levels=3, max_base_faces=220, warn=False)   # the same result, no warning
    assert quiet.quality.reasons == q.reasons


# ---------------------------------------------------------------------------------- hole fill fallback

def _spike_sheet(n=8):
    """A wavy grid with a 2 x 1 cell hole and a spike: one triangle on a hole edge, its apex 2 units
    above the hole. A valid disk with one hole; the apex is a hole corner, and the zipper's first
    triangle there repeats the spike (its diagonal is a mesh edge), which folded the flattening."""
    x, y = np.meshgrid(np.arange(n + 1.0), np.arange(n + 1.0), indexing="ij")
    v = np.c_[x.ravel(), y.ravel(), 0.1 * np.sin(x.ravel()) * np.cos(y.ravel())]
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    f = []
    for i in range(n):
        for j in range(n):
            if 3 <= i < 5 and j == 3:
                continue
            a, b, c, d = idx[i, j], idx[i + 1, j], idx[i + 1, j + 1], idx[i, j + 1]
            f += [(a, b, c), (a, c, d)]
    p, q = idx[4, 3], idx[5, 3]                     # a hole edge; the face below uses it as q -> p
    v = np.vstack([v, [4.5, 3.5, 2.0]])
    f.append((p, q, len(v) - 1))
    return v, np.array(f, dtype=np.int32)


def test_zipper_fold_falls_back_to_a_fan():
    from warpwave.mesh import MeshTopology
    from warpwave.remeshing.flatten import parameterize, zipper_fill

    v, f = _spike_sheet()
    rim, hole = MeshTopology.from_faces(f).boundary_loops
    # The zipper alone folds this valid disk (what raised "may not be a disk with holes" before).
    with pytest.raises(ValueError, match="folded"):
        parameterize(v, np.vstack([f, zipper_fill(v, hole)]), rim)
    r = remesh(v, f, levels=2, base_faces=40)
    q = r.quality
    print(q.summary())
    assert q.hole_fills == ("fan",) and len(q.notes) == 1 and "fan" in q.notes[0]
    assert q.loops_kept and q.faces_in_holes == 0
    np.testing.assert_allclose(r.to_original(r.sample(v)), v, atol=1e-9)


# ------------------------------------------------------------------ density where the motion concentrates

def _round_trip(rm, x, v):
    e = np.linalg.norm(rm.to_original(rm.sample(x)) - x, axis=1)
    d = np.linalg.norm(x - v, axis=1)
    return e.mean() / d.mean(), e.max() / d.max()


def test_examples_put_the_mesh_where_the_motion_is(ict, ict_remesh3):
    """Example frames (blink, jaw open) sample the lid and lip loops 4x denser: the round trip of the
    blink drops (measured, 3 levels: mean 0.058 -> 0.018, max 0.130 -> 0.062 of the largest
    displacement, 22,778 fine vertices; 680 base faces without examples give 25,214 and leave it at
    0.057 / 0.130), and held-out expressions (smile) do not get worse."""
    v, f = ict["neutral"], ict["faces"]
    with pytest.raises(ValueError, match="examples"):
        remesh(v, f, examples=np.zeros((2, 10, 3)))
    rm = remesh(v, f, levels=3, examples=np.stack([ict["blink"], ict["jawOpen"]]))
    q = rm.quality
    print(q.summary())
    assert q.ok
    rows = {}
    for name in ("blink", "jawOpen", "smile"):
        rows[name] = (_round_trip(ict_remesh3, ict[name], v), _round_trip(rm, ict[name], v))
        print(f"{name}: mean / max of the largest displacement, default {rows[name][0][0]:.4f} / "
              f"{rows[name][0][1]:.4f}, with examples {rows[name][1][0]:.4f} / {rows[name][1][1]:.4f}")
    (dm, dx), (em, ex) = rows["blink"]
    assert em < 0.5 * dm and ex < 0.7 * dx
    (dm, dx), (em, ex) = rows["jawOpen"]
    assert em < 0.8 * dm and ex < 0.9 * dx
    (dm, dx), (em, ex) = rows["smile"]
    assert em <= dm and ex <= dx
    # The same face and examples at 6 decimals give the same base (12 samples per mouth side put one on
    # the loop's start, at 0 or the perimeter by its last bits, which reordered the base vertices).
    again = remesh(np.round(v, 6), f, levels=3, examples=np.round(np.stack([ict["blink"], ict["jawOpen"]]), 6))
    _same_base(again, rm)
