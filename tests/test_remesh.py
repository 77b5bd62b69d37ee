"""Remeshing real faces to subdivision connectivity (issue 6), asserted on the ICT face crop.

The ICT face is remeshed once per level count (module fixtures, a few seconds each on 2 cores); every
figure is printed (run pytest with -s to see them).
"""
import numpy as np
import pytest

from warpwave.data import ict_face
from warpwave.remesher import Remesh, remesh

HAUSDORFF_MAX = 0.005        # fraction of the bounding-box diagonal (issue 6)
P99_MAX = 0.15               # smile / frown round trip p99, fraction of the median original edge
MIN_ANGLE = 2.0              # degrees
SECONDS_MAX = 10.0           # face crop on 2 cores


def _pair(a, b):
    n = ict_face()[0]
    return ict_face(a)[0] + ict_face(b)[0] - n


@pytest.fixture(scope="module")
def face():
    return ict_face()


@pytest.fixture(scope="module")
def expressions():
    return {"smile": _pair("mouthSmile_L", "mouthSmile_R"), "frown": _pair("mouthFrown_L", "mouthFrown_R"),
            "blink": _pair("eyeBlink_L", "eyeBlink_R"), "jaw_open": ict_face("jawOpen")[0]}


@pytest.fixture(scope="module", params=[3, 4], ids=["L3", "L4"])
def result(request, face):
    v, f = face
    r = remesh(v, f, levels=request.param)
    print(f"\n[ICT face, {request.param} levels]\n{r.quality.summary()}")
    return r


@pytest.fixture(scope="module")
def result3(face):
    v, f = face
    return remesh(v, f, levels=3)


def _boundary_distance(p, v, loops):
    """Distance of points p to the original boundary polyline, computed independently of the library."""
    a = np.vstack([v[lp] for lp in loops])
    b = np.vstack([v[np.roll(lp, -1)] for lp in loops])
    ab = b - a
    t = np.clip(np.einsum("nkd,kd->nk", p[:, None] - a[None], ab) / (ab * ab).sum(1), 0, 1)
    return np.linalg.norm(p[:, None] - (a[None] + t[..., None] * ab[None]), axis=-1).min(axis=1)


# ---------------------------------------------------------------------------------------- ICT face crop

def test_structure(result, face):
    v, _ = face
    h = result.hierarchy
    n = h.levels
    assert isinstance(result, Remesh)
    assert result.vertices.shape == (h.num_vertices(n), 3)
    assert result.S.shape == (h.num_vertices(n), v.shape[0])
    assert result.T.shape == (v.shape[0], h.num_vertices(n))
    # Both maps are barycentric: non-negative rows summing to 1 (float64 rounding).
    for m in (result.S, result.T):
        assert m.min() >= 0
        np.testing.assert_allclose(np.asarray(m.sum(axis=1)).ravel(), 1.0, atol=1e-12)
    np.testing.assert_allclose(result.sample(v), result.vertices, atol=1e-12)


def test_base_face_count_default(result):
    nb = result.hierarchy.faces(0).shape[0]
    print(f"base faces {nb}, vertices {result.hierarchy.num_vertices(0)}")
    assert 150 <= nb <= 300
    assert result.quality.fit_p99 < 0.5          # positions alone, for reference (docs/design.md §9: ~28%)
    assert result.quality.base_faces == nb


def test_boundary_loops_survive(result, face):
    v, f = face
    from warpwave.mesh import MeshTopology

    orig = MeshTopology.from_faces(f).boundary_loops
    fine = result.hierarchy.topology(result.hierarchy.levels).boundary_loops
    q = result.quality
    print(f"loops original {len(orig)} fine {len(fine)}, faces spanning a hole {q.faces_in_holes}")
    assert len(orig) == 4 and len(fine) == 4
    assert q.loops_kept and q.faces_in_holes == 0
    # Each fine loop lies along one original loop, about as long (chords of the original polyline).
    lengths = lambda x, lp: np.linalg.norm(np.roll(x[lp], -1, axis=0) - x[lp], axis=1).sum()
    lo = sorted(lengths(v, lp) for lp in orig)
    lf = sorted(lengths(result.vertices, lp) for lp in fine)
    print("loop lengths original", np.round(lo, 3), "fine", np.round(lf, 3))
    np.testing.assert_allclose(lf, lo, rtol=0.02)


def test_fine_boundary_on_original_boundary(result, face):
    v, f = face
    from warpwave.mesh import MeshTopology

    loops = MeshTopology.from_faces(f).boundary_loops
    top = result.hierarchy.topology(result.hierarchy.levels)
    d = _boundary_distance(result.vertices[top.vertex_boundary], v, loops)
    print(f"fine boundary vertices {int(top.vertex_boundary.sum())}, max distance to original boundary {d.max():.2e}")
    assert d.max() < 1e-9                       # they are interpolations along one boundary edge
    assert result.quality.boundary_offset < 1e-9


def test_no_flips_no_degenerate_faces(result):
    q = result.quality
    print(f"flipped through the map {q.flipped_param}, normal vs original triangle {q.flipped_normals}, "
          f"min angle {q.min_angle_deg:.2f} deg")
    assert q.flipped_param == 0
    assert q.flipped_normals == 0
    assert q.min_angle_deg >= MIN_ANGLE and q.faces_below_2deg == 0


def test_hausdorff(result, face):
    import igl

    v, f = face
    q = result.quality
    fine_f = result.hierarchy.faces(result.hierarchy.levels)
    diag = np.linalg.norm(v.max(0) - v.min(0))
    # Independent check of the original -> fine side with libigl.
    d2, _, _ = igl.point_mesh_squared_distance(v, result.vertices, fine_f.astype(np.int64))
    print(f"Hausdorff fine->orig {100 * q.hausdorff_fine_to_orig / diag:.3f}%, orig->fine "
          f"{100 * q.hausdorff_orig_to_fine / diag:.3f}% of the diagonal")
    assert np.sqrt(d2.max()) == pytest.approx(q.hausdorff_orig_to_fine, rel=1e-9)
    assert q.hausdorff_fine_to_orig < HAUSDORFF_MAX * diag
    assert q.hausdorff_orig_to_fine < HAUSDORFF_MAX * diag


def test_round_trip(result, face, expressions):
    v, _ = face
    back = result.to_original(result.sample(v))
    err = np.abs(back - v).max()
    frames = np.stack(list(expressions.values()))
    p99 = result.round_trip_p99(frames)
    figures = ", ".join(f"{k} {100 * x:.1f}%" for k, x in zip(expressions, p99))
    print(f"neutral round trip {err:.1e}; p99 / median edge: {figures}")
    assert err < 1e-9
    assert p99[0] < P99_MAX and p99[1] < P99_MAX


def test_batches_match_single_frames(result, face, expressions):
    v, _ = face
    frames = np.stack([v, expressions["smile"], expressions["jaw_open"]])
    fine = result.sample(frames)
    assert fine.shape == (3, result.vertices.shape[0], 3)
    for i in range(3):
        np.testing.assert_array_equal(result.sample(frames[i]), fine[i])
    back = result.to_original(fine)
    assert back.shape == frames.shape
    np.testing.assert_allclose(result.to_original(fine[1]), back[1], atol=1e-12)
    # A user-given neutral: mapping displacements from it returns it exactly.
    other = expressions["smile"]
    np.testing.assert_allclose(result.to_original(result.sample(other), neutral=other), other, atol=1e-9)
    with pytest.raises(ValueError, match="frames"):
        result.sample(np.zeros((5, 3)))
    with pytest.raises(ValueError, match="frames"):
        result.to_original(np.zeros((2, 7, 3)))


def test_one_remesh_serves_identities_and_expressions(result, face, expressions):
    """S built on the neutral carries every ICT identity to the fine mesh without flipped faces or
    slivers (through the map, against that shape's own triangles). Expressions fold the lip corners
    further; a handful of fine faces there may flip (measured: 0-2 of 17k / 56k), bounded here at
    0.1% of the faces."""
    _, f = face
    nf = result.hierarchy.faces(result.hierarchy.levels).shape[0]
    shapes = {s: ict_face(s)[0] for s in ("identity000", "identity001", "identity002", "identity003")}
    shapes.update(expressions)
    for name, x in shapes.items():
        c = result.frame_checks(x, f)
        print(f"{name}: flipped {c['flipped_normals']}, min angle {c['min_angle_deg']:.2f} deg")
        if name.startswith("identity"):
            assert c["flipped_normals"] == 0 and c["min_angle_deg"] >= MIN_ANGLE
        else:
            assert c["flipped_normals"] <= 1e-3 * nf and c["min_angle_deg"] >= MIN_ANGLE
        # Mapping displacements from this shape as neutral returns it exactly.
        np.testing.assert_allclose(result.to_original(result.sample(x), neutral=x), x, atol=1e-9)


def test_time(result):
    q = result.quality
    print(f"remesh time {q.seconds:.2f} s wall, {q.cpu_seconds:.2f} s CPU ({q.levels} levels)")
    # CPU time, not wall time: the suite shares its 2 cores with other jobs, which stretches wall time
    # without saying anything about the remesher; with 2 cores wall time is at most about CPU time.
    if q.levels == 3:
        assert q.cpu_seconds < SECONDS_MAX


def test_deterministic(result3, face):
    v, f = face
    again = remesh(v, f, levels=3)
    np.testing.assert_array_equal(again.hierarchy.faces(0), result3.hierarchy.faces(0))
    np.testing.assert_array_equal(again.base.uv, result3.base.uv)
    np.testing.assert_array_equal(again.vertices, result3.vertices)
    assert (again.S != result3.S).nnz == 0
    assert (again.T != result3.T).nnz == 0


# ------------------------------------------------------------------------- synthetic mesh with two holes

def _two_hole_sheet():
    """A curved 4 x 3 sheet with a round and a slit-shaped hole, meshed by Triangle (deterministic)."""
    import triangle

    def ring(c, rx, ry, n):
        t = 2 * np.pi * np.arange(n) / n
        return np.c_[c[0] + rx * np.cos(t), c[1] + ry * np.sin(t)]

    outer = np.array([[0, 0], [4, 0], [4, 3], [0, 3.0]])
    h1 = ring((1.1, 1.5), 0.5, 0.5, 24)
    h2 = ring((2.9, 1.4), 0.6, 0.12, 30)
    pts = np.vstack([outer, h1, h2])
    seg, off = [], 0
    for n in (4, 24, 30):
        i = off + np.arange(n)
        seg.append(np.c_[i, np.roll(i, -1)])
        off += n
    out = triangle.triangulate(dict(vertices=pts, segments=np.vstack(seg), holes=[[1.1, 1.5], [2.9, 1.4]]),
                               "Qpq30a0.01")
    uv = out["vertices"]
    z = 0.4 * np.sin(1.3 * uv[:, 0]) * np.cos(0.9 * uv[:, 1])
    return np.c_[uv, z], out["triangles"].astype(np.int32)


@pytest.fixture(scope="module")
def sheet():
    return _two_hole_sheet()


def test_synthetic_two_holes(sheet):
    v, f = sheet
    r = remesh(v, f, levels=3, base_faces=80)
    q = r.quality
    print(f"\n[synthetic sheet, {len(v)} vertices, {len(f)} faces]\n{q.summary()}")
    assert q.loops_original == 3 and q.loops_fine == 3 and q.loops_kept
    assert q.faces_in_holes == 0 and q.boundary_offset < 1e-9
    assert q.flipped_param == 0 and q.flipped_normals == 0 and q.min_angle_deg >= MIN_ANGLE
    assert q.hausdorff_rel < HAUSDORFF_MAX
    np.testing.assert_allclose(r.to_original(r.sample(v)), v, atol=1e-9)
    # A smooth deformation comes back to within a small fraction of an edge.
    bend = v + np.c_[np.zeros((len(v), 2)), 0.1 * v[:, 0] ** 2]
    p99 = r.round_trip_p99(bend)[0]
    print(f"bend round trip p99 {100 * p99:.2f}% of the median edge")
    assert p99 < 0.05


def test_base_faces_chooses(sheet):
    v, f = sheet
    counts = {}
    for target in (80, 200):
        # No refinement rounds: this checks the count control alone (refinement only adds faces).
        counts[target] = remesh(v, f, levels=1, base_faces=target, max_refinements=0).hierarchy.faces(0).shape[0]
    print("base face targets -> counts", counts)
    for target, n in counts.items():
        assert 0.7 * target <= n <= 1.5 * target


# ------------------------------------------------------------------------------------------- bad input

def _grid(n=4):
    x, y = np.meshgrid(np.arange(n + 1.0), np.arange(n + 1.0), indexing="ij")
    v = np.c_[x.ravel(), y.ravel(), np.zeros(x.size)]
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    f = np.r_[np.c_[a, b, c], np.c_[a, c, d]].astype(np.int32)
    return v, f


def test_bad_input_non_manifold():
    v, f = _grid()
    v = np.vstack([v, [[0.5, 0.5, 1.0]]])
    f = np.vstack([f, [[0, 6, len(v) - 1]]])     # edge (0, 6) now has three faces
    with pytest.raises(ValueError, match="non-manifold"):
        remesh(v, f)


def test_bad_input_closed():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    with pytest.raises(ValueError, match="closed"):
        remesh(v, f)


def test_bad_input_degenerate_face():
    v, f = _grid()
    with pytest.raises(ValueError, match="degenerate"):
        remesh(v, np.vstack([f, [[3, 3, 4]]]))
    v2 = v.copy()
    v2[6] = 0.5 * (v[0] + v[5])                  # face (0, 5, 6) becomes collinear: zero area
    bad = int(np.flatnonzero((f == 0).any(1) & (f == 5).any(1) & (f == 6).any(1))[0])
    with pytest.raises(ValueError, match=rf"face {bad} .*degenerate \(zero area\)"):
        remesh(v2, f)


def test_bad_input_disconnected():
    v, f = _grid()
    v2 = np.vstack([v, v + [10, 0, 0]])
    f2 = np.vstack([f, f + len(v)])
    with pytest.raises(ValueError, match="disconnected"):
        remesh(v2, f2)


def test_bad_input_genus_and_arguments():
    # A torus grid with one face removed: open, one boundary loop, but genus 1.
    n, m = 8, 6
    i, j = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    u, w = 2 * np.pi * i.ravel() / n, 2 * np.pi * j.ravel() / m
    vt = np.c_[(2 + np.cos(w)) * np.cos(u), (2 + np.cos(w)) * np.sin(u), np.sin(w)]
    idx = lambda a, b: (a % n) * m + (b % m)
    ft = np.array([t for a in range(n) for b in range(m)
                   for t in ((idx(a, b), idx(a + 1, b), idx(a + 1, b + 1)),
                             (idx(a, b), idx(a + 1, b + 1), idx(a, b + 1)))])
    with pytest.raises(ValueError, match="genus 1"):
        remesh(vt, ft[1:])
    v, f = _grid()
    with pytest.raises(ValueError, match="levels"):
        remesh(v, f, levels=0)
    with pytest.raises(ValueError, match="base_faces"):
        remesh(v, f, base_faces=1)
    with pytest.raises(ValueError, match="vertices"):
        remesh(v[:, :2], f)
