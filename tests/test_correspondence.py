"""Correspondence between faces of different topology (issue 13): ground truth on a re-triangulated ICT
identity (open, and with mouth and eyes closed), a real scan of another topology (Lee Perry-Smith), a
face-mask target with an extra part, and bad input.

Tolerances are measured figures with a margin (transfer runs in float64; the fit is deterministic), in
ICT median edges (0.2687 cm on the neutral) or target median edges as stated."""
import json
import time

import numpy as np
import pytest
import scipy.sparse as sp

import warpwave.correspondence as corr
from conftest_correspond import gt_points
from warpwave.correspondence.closest import SurfaceQuery, shared_query
from warpwave.data import ict_landmarks, ict_regions, lee_perry_smith
from warpwave.io import read_landmarks
from warpwave.remeshing.quality import surface_distances

ICT_EDGE = 0.2687        # median edge of the ICT neutral (cm)


def _maps_contract(rm, source, nt):
    """The shapes, row sums and exact neutral round trip the lead's pipeline relies on."""
    h = source.hierarchy
    assert rm.hierarchy is h
    vn = h.num_vertices(h.levels)
    assert rm.vertices.shape == (vn, 3) and rm.vertices.dtype == np.float64
    assert rm.S.shape == (vn, nt) and rm.T.shape == (nt, vn) and rm.source_map.shape == (nt, source.num_original)
    for m in (rm.S, rm.T, rm.source_map):
        assert sp.isspmatrix_csr(m) and m.dtype == np.float64
    np.testing.assert_allclose(np.asarray(rm.S.sum(axis=1)).ravel(), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(rm.T.sum(axis=1)).ravel(), rm.reach, atol=1e-12)
    np.testing.assert_allclose(np.asarray(rm.source_map.sum(axis=1)).ravel(), rm.reach, atol=1e-12)
    # Barycentric rows (<= 3 entries), except over the source's holes on a closed target, where a row is
    # the harmonic combination of the rows around (correspondence/holes.py).
    plain = ~rm.hole_filled
    assert np.diff(rm.T.indptr)[plain].max() <= 3 and rm.reach.min() >= 0 and rm.reach.max() <= 1 + 1e-12
    assert rm.hole_filled.sum() < 0.05 * nt
    assert rm.face_under.shape == (h.faces(h.levels).shape[0],) and rm.face_under.dtype == np.int64
    # Covered fine vertices are the S points of the target neutral (rounding only).
    cov = rm.covered
    np.testing.assert_allclose((rm.S @ rm.neutral)[cov], rm.vertices[cov], atol=1e-9 * rm.quality.diagonal)
    # Displacement form: zero motion gives the target neutral back exactly.
    back = rm.to_original(rm.sample(rm.neutral))
    np.testing.assert_allclose(back, rm.neutral, rtol=0, atol=1e-12 * rm.quality.diagonal)
    q = rm.quality
    assert isinstance(q.summary(), str) and isinstance(q.ok, bool) and isinstance(q.reasons, list)


def _source_map_errors(rm, truth, ict):
    e = np.linalg.norm(rm.source_map @ ict["neutral"] - gt_points(truth, ict["faces"], ict["neutral"]), axis=1)
    return e[truth["gt_valid"]] / ICT_EDGE


def test_ground_truth_open(retri_transfer, retri_identity, ict_remesh3, ict):
    rm, t = retri_transfer, retri_identity
    _maps_contract(rm, ict_remesh3, len(t["vertices"]))
    q = rm.quality
    d = surface_distances(rm.vertices, t["vertices"], t["faces"]) / q.median_edge
    # Measured: 99.8% covered, the rest (rim) within 0.3 target median edges.
    assert q.covered_fraction > 0.99
    assert np.percentile(d, 99) < 1e-6 and d.max() < 0.5
    assert q.flipped_faces <= 30                    # measured 7 of 17,536 (mouth corners, ear rims)
    assert q.landmark_max_rel < 0.015               # measured 0.67% of the diagonal (1.06% without the lip
                                                    # contours densified)
    assert q.landmark_mean < 0.001 * q.diagonal     # measured 0.04%
    assert q.reached > 0.99 and rm.reach.min() > 0.99     # the source covers the whole target
    err = _source_map_errors(rm, t, ict)
    face = ict_regions()["face"][ict["faces"][t["gt_face"], 0]][t["gt_valid"]]
    # Measured: mean 0.36, p99 1.65, face region mean 0.21 ICT median edges.
    assert err.mean() < 0.5 and np.percentile(err, 99) < 2.5 and err[face].mean() < 0.3
    assert q.ok, q.reasons


def test_ground_truth_closed_mouth_and_eyes(retri_transfer_closed, retri_identity_closed, ict_remesh3, ict):
    rm, t = retri_transfer_closed, retri_identity_closed
    _maps_contract(rm, ict_remesh3, len(t["vertices"]))
    q = rm.quality
    assert q.covered_fraction > 0.98 and q.flipped_faces <= 30 and q.landmark_max_rel < 0.015
    err = _source_map_errors(rm, t, ict)
    assert err.mean() < 0.5 and np.percentile(err, 99) < 2.5
    # The vertices on the closed mouth and eyes are reached (they move with the nearest lip or lid) ...
    fill = ~t["gt_valid"]
    assert fill.sum() > 20 and rm.reach[fill].min() > 0.9
    # ... and a jaw opening parts the lips on the closed surface: the target points under the inner
    # lip middles (Multi-PIE 62 upper, 66 lower) move apart by most of the source's own opening.
    lm = ict_landmarks()
    d_src = ict["jawOpen"] - ict["neutral"]
    d_t = rm.T @ (ict_remesh3.S @ d_src)
    up, lo = (int(np.argmin(np.linalg.norm(t["vertices"] - t["identity"][lm[n]], axis=1))) for n in ("mp68_62", "mp68_66"))
    src_open = d_src[lm["mp68_62"], 1] - d_src[lm["mp68_66"], 1]
    assert src_open > 0.5 and d_t[up, 1] - d_t[lo, 1] > 0.7 * src_open


def test_whole_head_mouth_bag_and_eye_pockets(ict_remesh3, ict):
    """Mouth and eyes closed by bags folding inwards and widening behind the lips and lids (a whole
    head's mouth bag and eye pockets): the fit is as good as on the open face, and the source's lips
    and lids stay on the outer surface (only the rim rows of fine vertices sit on the bags)."""
    from conftest_correspond import retriangulated_identity
    t = retriangulated_identity(ict, closed="bag")
    rm = ict_remesh3.transfer(t["vertices"], t["faces"], t["landmarks"])
    _maps_contract(rm, ict_remesh3, len(t["vertices"]))
    q = rm.quality
    assert q.covered_fraction > 0.98 and q.flipped_faces <= 30 and q.landmark_max_rel < 0.015   # measured 9
    err = _source_map_errors(rm, t, ict)
    assert err.mean() < 0.5 and np.percentile(err, 99) < 2.5                  # measured 0.36, 1.62
    h = ict_remesh3.hierarchy
    rim = h.topology(h.levels).vertex_boundary
    on_bag = (rm.S @ (~t["gt_valid"]).astype(float)) > 0.5
    assert on_bag.sum() < rim.sum()                                           # measured 139 (rim: 400)


def test_normal_compatible_closest_points():
    """Two sheets 0.1 apart facing opposite ways (a lip and the mouth bag behind it): a point nearer the
    back sheet but facing front lands on the front sheet; with no compatible sheet it gets face -1."""
    g = np.linspace(0, 1, 6)
    xx, yy = np.meshgrid(g, g)
    grid = np.column_stack([xx.ravel(), yy.ravel()])
    quads = [(i * 6 + j, i * 6 + j + 1, (i + 1) * 6 + j + 1, (i + 1) * 6 + j) for i in range(5) for j in range(5)]
    tri = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    front = np.column_stack([grid, np.zeros(36)])                 # faces +z
    back = np.column_stack([grid, np.full(36, -0.1)])             # faces -z
    v = np.vstack([front, back])
    f = np.vstack([tri, tri[:, ::-1] + 36])
    q = SurfaceQuery(v, f)
    p = np.array([[0.5, 0.5, -0.07], [0.3, 0.6, -0.09]])
    up = np.tile([0.0, 0.0, 1.0], (2, 1))
    face, pt, bary, dist = q.closest(p)
    assert (face >= len(tri)).all()                                # plain: the nearer, back sheet
    face, pt, bary, dist = q.closest(p, up, 0.5)
    assert (face < len(tri)).all() and np.allclose(pt[:, 2], 0) and np.allclose(dist, -p[:, 2])
    np.testing.assert_allclose(np.einsum("nk,nkd->nd", bary, v[f[face]]), pt, atol=1e-12)
    side = np.tile([1.0, 0.0, 0.0], (2, 1))                        # nothing faces +x
    assert (q.closest(p, side, 0.5)[0] == -1).all()
    # the shared query (the source's surface, built once per source): one object per contents, the
    # same answers as its own query, a new one when a vertex moves
    s1 = shared_query(v, f)
    assert shared_query(v.copy(), f.copy()) is s1
    for a, b in zip(s1.closest(p, up, 0.5), q.closest(p, up, 0.5)):
        assert np.array_equal(a, b)
    moved = v.copy()
    moved[0, 2] += 1e-9
    assert shared_query(moved, f) is not s1


def _grid(n: int, z: float, offset: int = 0):
    g = np.linspace(0, 1, n)
    xx, yy = np.meshgrid(g, g)
    v = np.column_stack([xx.ravel(), yy.ravel(), np.full(n * n, z)])
    corner = (np.arange(n - 1)[:, None] * n + np.arange(n - 1)[None]).ravel()        # lower-left of each quad
    a, b, c, d = corner, corner + 1, corner + n + 1, corner + n
    f = np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])]) + offset
    return v, f


def test_cut_off_vertex_moves_to_its_rings_sheet():
    """Two fine sheets 0.002 apart, not joined (a closed mouth's lips); a target grid between them whose
    vertices' closest points are on the lower sheet, one inner vertex's on the upper: that one is cut off
    from its whole ring and moves to the lower sheet; one with a single neighbour on the upper sheet
    beside it, or a boundary vertex, stays."""
    from warpwave.correspondence.consistency import repair_cut_off
    from warpwave.mesh import MeshTopology

    lower, fl = _grid(11, 0.0)
    upper, fu = _grid(11, 0.002, offset=len(lower))
    fine_x, fine_f = np.vstack([lower, upper]), np.vstack([fl, fu])
    fine_adj = MeshTopology.from_faces(fine_f).adjacency
    tv, tf = _grid(6, 0.001)
    tv[:, :2] += 0.013                                  # not over the fine vertices
    topo = MeshTopology.from_faces(tf)
    q_low, q_up = SurfaceQuery(lower, fl), SurfaceQuery(upper, fu - len(lower))
    face = q_low.closest(tv)[0]
    cut_off, boundary = 14, 3                           # an inner vertex and one on the rim (6 x 6 grid)
    face[[cut_off, boundary]] = q_up.closest(tv[[cut_off, boundary]])[0] + len(fl)
    frozen = np.asarray(topo.vertex_boundary, dtype=bool)
    assert frozen[boundary] and not frozen[cut_off]
    ids, new_face, bary, dist = repair_cut_off(tv, np.asarray(topo.edges), face, fine_x, fine_f, fine_adj, frozen)
    assert ids.tolist() == [cut_off]
    assert new_face[0] < len(fl)                         # on the lower sheet, right under the vertex
    p = np.einsum("k,kd->d", bary[0], fine_x[fine_f[new_face[0]]])
    np.testing.assert_allclose(p, [*tv[cut_off, :2], 0.0], atol=1e-12)
    assert np.isclose(dist[0], 0.001)
    # Two regions, each on its own sheet (the rows y >= 0.5 on the upper one): the vertices along their
    # border have half their ring across it, which is no cut, so nothing moves.
    face2 = face.copy()
    top = np.flatnonzero(tv[:, 1] > 0.5)
    face2[cut_off] = q_low.closest(tv[[cut_off]])[0][0]
    face2[top] = q_up.closest(tv[top])[0] + len(fl)
    assert repair_cut_off(tv, np.asarray(topo.edges), face2, fine_x, fine_f, fine_adj, frozen)[0].size == 0


def test_real_scan_other_topology(ict_remesh3, ict):
    """Lee Perry-Smith: a closed bust (mouth and eyes closed) of another topology and scale."""
    v, f, lm = lee_perry_smith()
    rm = ict_remesh3.transfer(v, f, lm)
    _maps_contract(rm, ict_remesh3, len(v))
    q = rm.quality
    assert q.ok, q.reasons
    assert q.flipped_faces < 0.01 * q.fine_faces    # issue 13: under 1% (measured 28 of 17,536)
    # The face is reached, the back of the head and the shoulders are not (they keep the neutral).
    nose = lm["mp68_30"]
    assert rm.reach[nose] == 1.0 and rm.reach[[lm[k] for k in lm]].min() > 0.99
    back = v[:, 2] < v[:, 2].min() + 0.2 * np.ptp(v[:, 2])
    assert rm.reach[back].max() == 0.0
    scale = np.linalg.norm(v[lm["mp68_36"]] - v[lm["mp68_45"]]) / np.linalg.norm(
        ict["neutral"][ict_landmarks()["mp68_36"]] - ict["neutral"][ict_landmarks()["mp68_45"]])
    il = ict_landmarks()
    d_jaw = rm.T @ (ict_remesh3.S @ (ict["jawOpen"] - ict["neutral"]))
    src_open = (ict["jawOpen"] - ict["neutral"])[il["mp68_62"], 1] - (ict["jawOpen"] - ict["neutral"])[il["mp68_66"], 1]
    assert d_jaw[lm["mp68_62"], 1] - d_jaw[lm["mp68_66"], 1] > 0.5 * scale * src_open
    d_blink = rm.T @ (ict_remesh3.S @ (ict["blink"] - ict["neutral"]))
    src_drop = -(ict["blink"] - ict["neutral"])[il["mp68_37"], 1]
    assert -d_blink[lm["mp68_37"], 1] > 0.5 * scale * src_drop       # the upper lid comes down


@pytest.fixture(scope="module")
def face_mask(ict):
    """The ICT identity cut to its face region (no ears, no neck), plus a detached sphere (an 'eye')."""
    x = ict["neutral"] + 2.0 * (ict["identity000"] - ict["neutral"])
    from scipy.sparse.csgraph import connected_components
    keep = ict_regions()["face"][ict["faces"]].all(axis=1)
    fm = ict["faces"][keep]
    n = len(x)
    adj = sp.coo_matrix((np.ones(2 * len(fm)), (np.r_[fm[:, 0], fm[:, 1]], np.r_[fm[:, 1], fm[:, 2]])), shape=(n, n))
    _, label = connected_components(adj, directed=False)
    fm = fm[label[fm[:, 0]] == np.bincount(label[fm[:, 0]]).argmax()]          # the largest piece
    used, fc = np.unique(fm, return_inverse=True)
    v = x[used]
    import trimesh
    ball = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    f = np.vstack([fc.reshape(-1, 3), ball.faces + len(v)])
    v = np.vstack([v, ball.vertices + x[ict_landmarks()["mp68_30"]] + [0, 0, 5.0]])
    lm = {n: int(np.searchsorted(used, s)) for n, s in ict_landmarks().items() if s in set(used.tolist())}
    return v, f, lm, len(ball.vertices), used


def test_face_mask_excludes_ears_and_neck(ict_remesh3, face_mask):
    v, f, lm, n_ball, used = face_mask
    rm = ict_remesh3.transfer(v, f, lm, exclude=("ears", "neck"))
    _maps_contract(rm, ict_remesh3, len(v))
    q = rm.quality
    assert q.components == 2 and q.dropped_vertices == n_ball
    assert rm.T[len(v) - n_ball:].nnz == 0 and rm.source_map[len(v) - n_ball:].nnz == 0
    assert "skin = 1 of 2 pieces" in q.summary()
    # Ears and neck are carried by their neighbours, not crushed: fine faces there keep their area
    # (relative to the source fine mesh, after the overall scale) and do not turn.
    reg = ict_regions()
    h = ict_remesh3.hierarchy
    ff = h.faces(h.levels)
    out = (ict_remesh3.S @ (reg["ears"] | reg["neck"]).astype(float) > 0.5)[ff].all(axis=1)
    def area(x):
        return 0.5 * np.linalg.norm(np.cross(x[ff[:, 1]] - x[ff[:, 0]], x[ff[:, 2]] - x[ff[:, 0]]), axis=1)
    ratio = area(rm.vertices)[out] / area(ict_remesh3.vertices)[out]
    ratio /= np.median(area(rm.vertices) / area(ict_remesh3.vertices))
    # Measured: 1st percentile 0.987 (0.969 without exclude: the rim rejection alone keeps them), min 0.976.
    assert out.sum() > 1000 and np.percentile(ratio, 1) > 0.9 and ratio.min() > 0.8
    assert q.flipped_faces <= 30
    assert q.reached > 0.97


# ---------------------------------------------------------------------------------------- bad input

@pytest.fixture
def no_fit(monkeypatch):
    """Errors must come before the fit: the fit raising AssertionError proves it never started."""
    def boom(*a, **k):
        raise AssertionError("the fit started")
    monkeypatch.setattr(corr, "nicp", boom)


def _lm_pairs(t, k=10):
    names = list(ict_landmarks())[:k]
    return {n: t["landmarks"][n] for n in names}


def test_bad_landmarks(ict_remesh3, retri_identity, no_fit):
    t = retri_identity
    v, f = t["vertices"], t["faces"]
    src = ict_landmarks()
    with pytest.raises(ValueError, match=r"vertex 99999 is out of range \[0, 3411\)"):
        ict_remesh3.transfer(v, f, {**_lm_pairs(t), "mp68_30": 99999})
    with pytest.raises(ValueError, match="triangle .* out of range"):
        ict_remesh3.transfer(v, f, {**_lm_pairs(t), "mp68_30": (10 ** 6, [1, 0, 0])})
    with pytest.raises(ValueError, match="source landmark 'pair_1': vertex 9409 is out of range"):
        ict_remesh3.transfer(v, f, np.array([[0, 0], [9409, 1], [2, 2], [3, 3]]))
    dup = dict(_lm_pairs(t))
    dup["mp68_31"] = 7
    dup["mp68_32"] = 7
    with pytest.raises(ValueError, match="target landmarks 'mp68_31' and 'mp68_32' are the same point"):
        ict_remesh3.transfer(v, f, dup)
    with pytest.raises(ValueError, match="source landmarks 'pair_0' and 'pair_1' are the same point"):
        ict_remesh3.transfer(v, f, np.array([[5, 0], [5, 1], [6, 2], [7, 3]]))
    with pytest.raises(ValueError, match="3 landmarks given; at least 4 are needed"):
        ict_remesh3.transfer(v, f, _lm_pairs(t, 3))
    with pytest.raises(ValueError, match="not among the source landmarks: 'nose'"):
        ict_remesh3.transfer(v, f, {**_lm_pairs(t), "nose": 3})
    with pytest.raises(ValueError, match="landmarks are required"):
        ict_remesh3.transfer(v, f)
    with pytest.raises(ValueError, match="barycentric"):
        ict_remesh3.transfer(v, f, {**_lm_pairs(t), "mp68_30": (0, [0.5, 0.6, 0.1])})
    with pytest.raises(ValueError, match="unknown source regions"):
        ict_remesh3.transfer(v, f, _lm_pairs(t), exclude=("tail",))
    assert len(src) == 100


def test_bad_target_mesh(ict_remesh3, retri_identity, no_fit):
    t = retri_identity
    v, f = t["vertices"], t["faces"]
    lm = _lm_pairs(t)
    # A fourth face on an interior edge: non-manifold.
    a, b = f[0, 0], f[0, 1]
    extra = np.vstack([f, [[b, a, f[5, 2]]], [[a, b, f[9, 2]]]])
    with pytest.raises(ValueError, match="not a manifold, consistently oriented surface.*(non-manifold|orientation)"):
        ict_remesh3.transfer(v, extra, lm)
    flipped = f.copy()
    flipped[100] = flipped[100, ::-1]
    with pytest.raises(ValueError, match="inconsistent orientation"):
        ict_remesh3.transfer(v, flipped, lm)
    with pytest.raises(ValueError, match=r"target faces\[0\] .* outside"):
        ict_remesh3.transfer(v, np.vstack([[0, 1, len(v)], f]), lm)
    with pytest.raises(ValueError, match=r"target vertices must have shape \(V, 3\)"):
        ict_remesh3.transfer(v[:, :2], f, lm)
    with pytest.raises(ValueError, match="finite|NaN|nan"):
        bad = v.copy()
        bad[3] = np.nan
        ict_remesh3.transfer(bad, f, lm)
    ids = [int(t["landmarks"][n][0]) for n in list(lm)[:5]]
    ids = [int(f[i, 0]) for i in ids]
    on_line = v.copy()
    on_line[ids] = v[ids[0]] + np.outer(np.arange(5), [0.3, 0.1, 0.0])       # five landmark vertices on a line
    with pytest.raises(ValueError, match="one line"):
        ict_remesh3.transfer(on_line, f, {n: i for n, i in zip(list(lm)[:5], ids)})


def test_errors_come_fast(ict_remesh3, retri_identity, no_fit):
    t = retri_identity
    t0 = time.perf_counter()
    with pytest.raises(ValueError):
        ict_remesh3.transfer(t["vertices"], t["faces"], {**_lm_pairs(t), "mp68_30": -1})
    assert time.perf_counter() - t0 < 2.0


# ---------------------------------------------------------------------------------------- io and data

def test_read_landmarks(tmp_path):
    p = tmp_path / "lm.json"
    p.write_text(json.dumps({"nose": 12, "chin": {"triangle": 3, "barycentric": [0.2, 0.3, 0.5]}}))
    assert read_landmarks(p) == {"nose": 12, "chin": (3, [0.2, 0.3, 0.5])}
    for bad, msg in (([1, 2], "object"), ({"a": -1}, "negative"), ({"a": 1.5}, "expected a vertex index"),
                     ({"a": {"triangle": 1}}, "keys"), ({"a": {"triangle": 1, "barycentric": [1, 1, 0]}}, "summing"),
                     ({"a": True}, "expected")):
        p.write_text(json.dumps(bad))
        with pytest.raises(ValueError, match=msg):
            read_landmarks(p)
    p.write_text("{not json")
    with pytest.raises(ValueError, match=str(p.name)):
        read_landmarks(p)


def test_bundled_landmarks_and_regions(ict):
    lm = ict_landmarks()
    assert len(lm) == 100 and len(set(lm.values())) == 100 and max(lm.values()) < 9409
    shared = json.loads((__import__("pathlib").Path(__file__).parents[1] / "warpwave" / "data" /
                         "ict_landmarks.json").read_text())
    assert shared == lm
    reg = ict_regions()
    assert set(reg) == {"face", "ears", "neck", "eye_rims", "mouth_rim"}
    assert not (reg["face"] & (reg["ears"] | reg["neck"])).any() and (reg["face"] | reg["ears"] | reg["neck"]).all()
    jaw_outline = {f"mp68_{i:02d}" for i in range(17)}           # on the face outline, partly over ears and neck
    assert all(reg["face"][i] for n, i in lm.items() if n not in jaw_outline)
    v, f, lps = lee_perry_smith()
    assert v.shape == (8838, 3) and f.shape == (17672, 3) and set(lps) == set(lm)


def test_catmull_rom_closed_follows_a_circle():
    """Samples of the closed centripetal Catmull-Rom curve through 12 points of a unit circle lie on the
    circle to 0.5% (measured 0.17%) and, in order, strictly between their two landmarks."""
    from warpwave.correspondence.contours import catmull_rom_closed

    k = 12
    a = 2 * np.pi * np.arange(k) / k
    p = np.column_stack([np.cos(a), np.sin(a), np.zeros(k)])
    c = catmull_rom_closed(p, 3)
    assert c.shape == (k, 3, 3)
    assert np.abs(np.linalg.norm(c[..., :2], axis=-1) - 1).max() < 0.005 and np.allclose(c[..., 2], 0)
    step = np.mod(np.arctan2(c[..., 1], c[..., 0]) - a[:, None], 2 * np.pi)
    assert (step > 0).all() and (step < 2 * np.pi / k).all() and (np.diff(step, axis=1) > 0).all()
    assert catmull_rom_closed(p, 0).shape == (k, 0, 3)


def test_contour_points_lie_on_both_faces(ict, retri_identity):
    """The lip contours with all their names given yield 3 matched points per segment, on the source's
    and the target's surface; a contour missing a name yields none."""
    from warpwave.correspondence.contours import contour_points
    from warpwave.correspondence.landmarks import resolve_pairs
    from warpwave.data import LIP_CONTOURS

    t = retri_identity
    sv, sf = ict["neutral"], ict["faces"].astype(np.int64)
    sq, tq = SurfaceQuery(sv, sf), SurfaceQuery(t["vertices"], t["faces"])
    pairs = resolve_pairs(t["landmarks"], ict_landmarks(), len(sv), sf, len(t["vertices"]), t["faces"])
    s, d, used = contour_points(pairs, LIP_CONTOURS, 3, sq, tq, sv, t["vertices"])
    n = 3 * sum(len(c) for c in LIP_CONTOURS.values())
    assert used == ["outer_lip", "inner_lip"] and s.shape == d.shape == (n, 3)
    assert sq.closest(s)[3].max() < 1e-9 and tq.closest(d)[3].max() < 1e-9
    # A matched pair lies apart as the contour's landmark pairs do (the identity is 2x the neutral's
    # offset; measured 0.845 cm at most against 0.848 for the landmarks), not across the mouth.
    lips = [pairs.names.index(n) for c in LIP_CONTOURS.values() for n in c]
    lm_gap = np.linalg.norm(pairs.source[lips] @ sv - pairs.target[lips] @ t["vertices"], axis=1)
    assert np.linalg.norm(s - d, axis=1).max() < 1.05 * lm_gap.max()
    partial = {k: v for k, v in t["landmarks"].items() if k != "mp68_62"}
    pairs = resolve_pairs(partial, ict_landmarks(), len(sv), sf, len(t["vertices"]), t["faces"])
    s, d, used = contour_points(pairs, LIP_CONTOURS, 3, sq, tq, sv, t["vertices"])
    assert used == ["outer_lip"] and len(s) == 3 * len(LIP_CONTOURS["outer_lip"])
    assert contour_points(pairs, LIP_CONTOURS, 0, sq, tq, sv, t["vertices"])[2] == []


def _ring(n: int, radius: float, phase: float = 0.0) -> np.ndarray:
    a = phase + 2 * np.pi * np.arange(n) / n
    return np.column_stack([radius * np.cos(a), radius * np.sin(a), np.zeros(n)])


def test_rim_points_match_rims_by_arc_length():
    """A 48-vertex source rim and a 20-vertex target rim (another phase, the other way round) of one unit
    circle, 12 lid landmarks 0.1 outside: every source rim vertex goes to the target rim point at its own
    angle, to 0.025 rad (measured 0.0124: a landmark 1.1 out projects onto a chord of the 20-gon up to
    atan(1.1 tan(pi/20)) - pi/20 = 0.015 rad away from its own angle, onto the 48-gon's 0.0065), and on
    the rim (the 20-gon's chords lie up to 0.012 inside the circle). A contour with a name missing, its
    landmarks out of order, or no loop near them is left out."""
    from warpwave.correspondence.contours import rim_points
    from warpwave.correspondence.landmarks import LandmarkPairs

    names = [f"l{k}" for k in range(12)]
    lm = _ring(12, 1.1, 0.1)
    src_rim = _ring(48, 1.0)
    tgt = np.vstack([_ring(20, 1.0, 0.3)[::-1], lm])             # rim vertices 0..19, then the landmarks
    tgt_loops = [np.arange(20)]
    eye = sp.eye(12, format="csr")

    def pairs(src_rows, tgt_rows):
        return LandmarkPairs(src_rows, tgt_rows, names)

    p = pairs(eye, sp.hstack([sp.csr_matrix((12, 20)), eye]).tocsr())
    ids, pts, used = rim_points(p, {"eye": tuple(names)}, [np.arange(48)], src_rim, lm, tgt_loops, tgt)
    assert used == ["eye"] and sorted(ids.tolist()) == list(range(48)) and pts.shape == (48, 3)
    turn = np.angle(np.exp(1j * (np.arctan2(pts[:, 1], pts[:, 0]) - np.arctan2(src_rim[ids, 1], src_rim[ids, 0]))))
    assert np.abs(turn).max() < 0.025
    assert np.all(np.abs(np.linalg.norm(pts, axis=1) - 1) < 0.013)
    # Left out: a name missing, landmarks out of the contour's order, landmarks far from every loop.
    assert rim_points(p, {"eye": tuple(names) + ("l99",)}, [np.arange(48)], src_rim, lm, tgt_loops, tgt)[2] == []
    shuffled = tuple(names[k] for k in (0, 2, 1, 3, 4, 5, 6, 7, 8, 9, 10, 11))
    assert rim_points(p, {"eye": shuffled}, [np.arange(48)], src_rim, lm, tgt_loops, tgt)[2] == []
    far = rim_points(p, {"eye": tuple(names)}, [np.arange(48)], src_rim + [0, 0, 5.0], lm, tgt_loops, tgt)
    assert far[2] == [] and far[0].shape == (0,) and far[1].shape == (0, 3)
