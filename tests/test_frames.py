"""Normals, Taubin curvature and consistent local frames (warpwave.frames) on analytic surfaces and the ICT face."""
import numpy as np
import pytest
import trimesh
from scipy.spatial import Delaunay

from warpwave import frames as fr
from warpwave.data import ict_face
from warpwave.frames import consistent_frames, paired_frames, principal_frames, vertex_normals
from warpwave.mesh import MeshTopology


# ---------------------------------------------------------------------------------------------- meshes
def hex_grid(h, half_width, half_height=None):
    """Equilateral triangulation of a rectangle in the xy plane with a vertex at the origin.

    Returns (points (V, 2), faces (F, 3) counter-clockwise seen from +z, index of the origin vertex)."""
    half_height = half_width if half_height is None else half_height
    rows = int(half_height / (h * np.sqrt(3) / 2))
    cols = int(half_width / h)
    pts = []
    for r in range(-rows, rows + 1):
        off = 0.5 * h * (r % 2)
        for c in range(-cols, cols + 1):
            pts.append((c * h + off, r * h * np.sqrt(3) / 2))
    pts = np.asarray(pts)
    faces = Delaunay(pts).simplices.astype(np.int64)
    a, b, c = pts[faces[:, 0]], pts[faces[:, 1]], pts[faces[:, 2]]
    cw = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0] < 0
    faces[cw] = faces[cw][:, [0, 2, 1]]
    # Drop the slivers Delaunay may put along the offset rows' ragged ends.
    area = 0.5 * np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    faces = faces[area > 0.2 * h * h]
    used = np.unique(faces)
    remap = np.full(len(pts), -1)
    remap[used] = np.arange(used.size)
    origin = int(remap[np.argmin(np.linalg.norm(pts, axis=1))])
    return pts[used], remap[faces].astype(np.int32), origin


def interior(faces, nv):
    return ~MeshTopology.from_faces(faces, nv).vertex_boundary


def first_neighbour(faces):
    t = MeshTopology.from_faces(faces)
    return t.ring[t.ring_ptr[:-1]].astype(np.int64)


def check_frames(frames):
    """Orthonormal and right-handed to rounding."""
    eye = np.einsum("nji,njk->nik", frames, frames)
    assert np.abs(eye - np.eye(3)).max() < 1e-12
    assert np.abs(np.linalg.det(frames) - 1.0).max() < 1e-12
    assert np.isfinite(frames).all()


def random_rotation(seed):
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


@pytest.fixture(scope="module")
def ict():
    v, f = ict_face()
    return v, f, first_neighbour(f)


# ---------------------------------------------------------------------------------------------- normals
def test_normals_of_sphere_point_outwards():
    m = trimesh.creation.icosphere(subdivisions=2, radius=3.0)
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    for weighting in ("angle", "area"):
        n = vertex_normals(v, f, weighting)
        assert n.dtype == np.float64 and n.shape == v.shape
        assert np.abs(np.linalg.norm(n, axis=1) - 1).max() < 1e-14
        # Averaged face normals on the uneven rings of the geodesic grid deviate from the radius by up
        # to 1.4 degrees (measured): cos > 0.999 allows 2.6.
        assert np.einsum("ij,ij->i", n, v / 3.0).min() > 0.999


def test_angle_normals_do_not_depend_on_edge_lengths():
    # Two perpendicular wedges meeting at vertex 0; stretching one wedge's far edge changes its area
    # (and the area-weighted normal) but not its corner angle (nor the angle-weighted normal).
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    f = np.array([[0, 1, 2], [0, 3, 1]])
    stretched = v.copy()
    stretched[2] = [0, 5, 0]
    assert np.allclose(vertex_normals(v, f)[0], vertex_normals(stretched, f)[0], atol=1e-15)
    assert np.allclose(vertex_normals(v, f)[0], [0, 1, 1] / np.sqrt(2), atol=1e-15)
    assert not np.allclose(vertex_normals(v, f, "area")[0], vertex_normals(stretched, f, "area")[0])


def test_normals_reject_bad_input():
    v = np.zeros((3, 3))
    with pytest.raises(ValueError, match="weighting"):
        vertex_normals(v + np.eye(3), [[0, 1, 2]], "cotan")
    with pytest.raises(ValueError, match="only 3 vertices"):
        vertex_normals(v, [[0, 1, 3]])
    with pytest.raises(ValueError, match="non-finite"):
        vertex_normals(np.full((3, 3), np.nan), [[0, 1, 2]])


# ---------------------------------------------------------------------------------------------- Taubin
@pytest.mark.parametrize("method, tol", [("taubin", 0.10), ("lsq", 0.02)])
def test_sphere_is_umbilic(method, tol):
    """Geodesic sphere r = 2 (162 vertices). Taubin's uniform-ring formulas carry a spurious anisotropy
    on the icosahedral grid (measured |k - 1/r| <= 0.093 / r); the least-squares variant <= 0.010 / r."""
    r = 2.0
    m = trimesh.creation.icosphere(subdivisions=2, radius=r)
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    pf = principal_frames(v, f, method=method)
    assert np.abs(pf.k1 - 1 / r).max() < tol / r and np.abs(pf.k2 - 1 / r).max() < tol / r
    assert (pf.k1 >= pf.k2).all() and not pf.degenerate.any()
    basis = np.stack([pf.normals, pf.dir1, pf.dir2], axis=2)
    check_frames(basis)
    lf = consistent_frames(v, f, first_neighbour(f), method=method)
    check_frames(lf.frames)
    assert lf.fallback.all() and (lf.reason == fr.REASON_UMBILIC).all()


@pytest.mark.parametrize("method", ["taubin", "lsq"])
def test_cylinder_directions_and_curvatures(method):
    """Cylinder patch of radius 2 (axis y) from an equilateral grid with h = 0.1: k1 = 1/r across the
    axis, k2 = 0 along it. The chord estimate errs by O((h/r)^2) = 2.5e-3; tolerance 1e-2 / r."""
    r, h = 2.0, 0.1
    pts, f, _ = hex_grid(h, 1.5, 0.8)
    s, y = pts[:, 0], pts[:, 1]
    v = np.stack([r * np.sin(s / r), y, r * np.cos(s / r)], axis=1)
    pf = principal_frames(v, f, method=method)
    # Vertices two rings away from the (ragged) border have regular hexagonal rings.
    ins = (np.abs(s) < 1.5 - 2 * h) & (np.abs(y) < 0.8 - 2 * h)
    assert ins.sum() > 200
    outward = np.stack([np.sin(s / r), 0 * s, np.cos(s / r)], axis=1)
    around = np.stack([np.cos(s / r), 0 * s, -np.sin(s / r)], axis=1)
    assert np.einsum("ij,ij->i", pf.normals[ins], outward[ins]).min() > 1 - 1e-6
    assert np.abs(pf.k1[ins] - 1 / r).max() < 1e-2 / r
    assert np.abs(pf.k2[ins]).max() < 1e-2 / r
    assert np.abs(np.einsum("ij,ij->i", pf.dir1[ins], around[ins])).min() > 1 - 1e-4
    assert np.abs(pf.dir2[ins][:, 1]).min() > 1 - 1e-4
    lf = consistent_frames(v, f, first_neighbour(f), method=method)
    check_frames(lf.frames)
    assert (lf.reason[ins] != fr.REASON_UMBILIC).all() and (~lf.fallback[ins]).sum() > 0.5 * ins.sum()


@pytest.mark.parametrize("method", ["taubin", "lsq"])
def test_saddle_at_origin(method):
    """z = (x^2 - y^2) / 2 on an equilateral grid h = 0.02: at the origin the normal is +z, the surface
    bends towards it along x (k = -1) and away along y (k = +1). Error O(h^2); tolerance 1e-2."""
    pts, f, o = hex_grid(0.02, 0.2)
    v = np.column_stack([pts, 0.5 * (pts[:, 0] ** 2 - pts[:, 1] ** 2)])
    pf = principal_frames(v, f, method=method)
    assert np.allclose(pf.normals[o], [0, 0, 1], atol=1e-12)
    assert abs(pf.k1[o] - 1) < 1e-2 and abs(pf.k2[o] + 1) < 1e-2
    assert abs(abs(pf.dir1[o][1]) - 1) < 1e-6 and abs(abs(pf.dir2[o][0]) - 1) < 1e-6


def test_taubin_formula_on_one_hexagonal_ring():
    """A regular hexagonal ring (radius h = 1e-3) on z = -(a x^2 + b y^2)/2: by symmetry N = +z, the
    ring's direction moments are those of a uniform ring, so Taubin's k1 = 3 m11 - m22, k2 = 3 m22 - m11
    is exact for the chord curvatures kappa_j = (a c^2 + b s^2) / (1 + z_j^2 / h^2); they and the face
    areas deviate from the ideal by O(h^2) = 1e-6, hence the tolerance 1e-5."""
    a, b, h = 1.0, 0.4, 1e-3
    ang = np.arange(6) * np.pi / 3
    ring = np.column_stack([h * np.cos(ang), h * np.sin(ang)])
    ring = np.column_stack([ring, -(a * ring[:, 0] ** 2 + b * ring[:, 1] ** 2) / 2])
    v = np.vstack([[0, 0, 0], ring])
    f = np.array([[0, 1 + k, 1 + (k + 1) % 6] for k in range(6)])
    pf = principal_frames(v, f)
    assert np.allclose(pf.normals[0], [0, 0, 1], atol=1e-15)
    assert abs(pf.k1[0] - a) < 1e-5 and abs(pf.k2[0] - b) < 1e-5
    assert abs(abs(pf.dir1[0][0]) - 1) < 1e-9


# ---------------------------------------------------------------------------------------------- frames
def test_frames_are_orthonormal_right_handed_on_ict(ict):
    v, f, ref = ict
    for mode in ("principal", "edge"):
        lf = consistent_frames(v, f, ref, mode=mode)
        assert lf.frames.shape == (len(v), 3, 3) and lf.frames.dtype == np.float64
        check_frames(lf.frames)
        assert np.allclose(lf.frames[:, :, 0], vertex_normals(v, f), atol=1e-15)
    # Edge mode: J is the unit tangent projection of the reference edge, exactly.
    lf = consistent_frames(v, f, ref, mode="edge")
    d = v[ref] - v
    n = lf.frames[:, :, 0]
    t = d - np.einsum("ij,ij->i", d, n)[:, None] * n
    assert np.allclose(lf.frames[:, :, 1], t / np.linalg.norm(t, axis=1)[:, None], atol=1e-14)
    assert lf.fallback.all() and (lf.reason == fr.REASON_EDGE_MODE).all()


def test_principal_frame_follows_the_axis_nearest_the_reference(ict):
    v, f, ref = ict
    lf = consistent_frames(v, f, ref)
    pf = principal_frames(v, f)
    use = ~lf.fallback
    assert use.sum() > 0.7 * len(v)                        # measured 7899 / 9409 with the defaults
    j = lf.frames[use, :, 1]
    c1 = np.abs(np.einsum("ij,ij->i", j, pf.dir1[use]))
    c2 = np.abs(np.einsum("ij,ij->i", j, pf.dir2[use]))
    assert np.allclose(np.maximum(c1, c2), 1, atol=1e-12)    # J is a principal axis
    d = v[ref[use]] - v[use]
    assert (np.einsum("ij,ij->i", j, d) > 0).all()            # pointing towards the reference


def test_fallback_decision_is_scale_invariant(ict):
    v, f, ref = ict
    base = consistent_frames(v, f, ref)
    assert 0 < base.fallback.sum() < len(v)
    for s in (1e3, 1e-3):
        lf = consistent_frames(v * s, f, ref)
        assert np.array_equal(lf.reason, base.reason)
        assert np.abs(lf.frames - base.frames).max() < 1e-9


def test_frames_rotate_with_the_mesh(ict):
    v, f, ref = ict
    R = random_rotation(4)
    base = consistent_frames(v, f, ref)
    rot = consistent_frames(v @ R.T + np.array([3.0, -1.0, 2.0]), f, ref)
    assert np.array_equal(rot.reason, base.reason)
    assert np.abs(rot.frames - R @ base.frames).max() < 1e-10
    pf, pr = principal_frames(v, f), principal_frames(v @ R.T, f)
    assert np.allclose(pr.k1, pf.k1, rtol=0, atol=1e-9 * np.abs(pf.k1).max())
    # Principal directions are axes: they rotate up to sign.
    ok = ~base.fallback
    assert np.abs(np.abs(np.einsum("ij,ij->i", pr.dir1[ok], pf.dir1[ok] @ R.T)) - 1).max() < 1e-9


def test_sign_and_order_of_principal_directions_do_not_matter():
    rng = np.random.default_rng(0)
    n = np.tile([0.0, 0.0, 1.0], (50, 1))
    phi = rng.uniform(0, 2 * np.pi, 50)
    d1 = np.column_stack([np.cos(phi), np.sin(phi), 0 * phi])
    d2 = np.cross(n, d1)
    psi = rng.uniform(0, 2 * np.pi, 50)
    t = np.column_stack([np.cos(psi), np.sin(psi), 0 * psi])
    cand = np.ones(50, dtype=bool)
    j0, amb0 = fr._orient(n, d1, d2, t, cand, fr.AXIS_TOL)
    for a, b in ((-d1, d2), (d1, -d2), (-d1, -d2), (d2, d1), (-d2, d1), (d2, -d1)):
        j, amb = fr._orient(n, a, b, t, cand, fr.AXIS_TOL)
        assert np.array_equal(j, j0) and np.array_equal(amb, amb0)
    assert (np.einsum("ij,ij->i", j0, t) >= np.sqrt(0.5) - 1e-12).all()


def test_swapped_anisotropy_between_source_and_target_keeps_j():
    """Source z = -(x^2 + 0.3 y^2)/2, target z = -(0.3 x^2 + y^2)/2 on the same grid: k1 lies along x in
    one and along y in the other, yet J at the origin follows the reference neighbour in both."""
    pts, f, o = hex_grid(0.05, 0.4)
    src = np.column_stack([pts, -(pts[:, 0] ** 2 + 0.3 * pts[:, 1] ** 2) / 2])
    tgt = np.column_stack([pts, -(0.3 * pts[:, 0] ** 2 + pts[:, 1] ** 2) / 2])
    ps, pt = principal_frames(src, f), principal_frames(tgt, f)
    assert abs(abs(ps.dir1[o][0]) - 1) < 1e-6 and abs(abs(pt.dir1[o][1]) - 1) < 1e-6   # swapped
    nbrs = MeshTopology.from_faces(f).one_ring(o)
    assert len(nbrs) == 6
    for nb in nbrs:
        ref = first_neighbour(f)
        ref[o] = nb
        s, t = paired_frames(src, tgt, f, ref)
        assert not s.fallback[o] and not t.fallback[o]
        assert np.abs(s.frames[o] - t.frames[o]).max() < 1e-9
        d = pts[nb] / np.linalg.norm(pts[nb])
        # Neighbours lie at multiples of 60 degrees: J is the coordinate axis within 30 degrees of d.
        axis = np.zeros(3)
        k = int(np.argmax(np.abs(d)))
        axis[k] = np.sign(d[k])
        assert np.abs(s.frames[o][:, 1] - axis).max() < 1e-6
        assert np.abs(s.frames[o][:, 2] - np.cross([0, 0, 1], axis)).max() < 1e-6


def test_paired_frames_share_the_fallback(ict):
    v, f, ref = ict
    w, _ = ict_face("identity000")
    s0, t0 = consistent_frames(v, f, ref), consistent_frames(w, f, ref)
    assert not np.array_equal(s0.fallback, t0.fallback)      # the two faces differ somewhere
    s, t = paired_frames(v, w, f, ref)
    assert np.array_equal(s.fallback, t.fallback)
    assert np.array_equal(s.fallback, s0.fallback | t0.fallback)
    check_frames(s.frames)
    check_frames(t.frames)
    only_t = t0.fallback & ~s0.fallback
    assert (s.reason[only_t] == fr.REASON_FORCED).all()


def test_max_twist_forces_the_edge_frame_where_the_axes_turn_apart(ict):
    """paired_frames(max_twist=10) on the ICT face against a 2.5x exaggerated identity: exactly the
    principal vertices whose J turns (relative to the reference tangent) by more than 10 degrees more
    on one face than on the other take the edge frame on both, with the edge-mode frames there;
    every other vertex keeps the max_twist=None result bit for bit."""
    v, f, ref = ict
    w = v + 2.5 * (ict_face("identity000")[0] - v)
    s, t = paired_frames(v, w, f, ref)
    es, et = paired_frames(v, w, f, ref, mode="edge")
    angle = lambda lf, e: np.arctan2(np.einsum("ij,ij->i", np.cross(e[:, :, 1], lf.frames[:, :, 1]),
                                               lf.frames[:, :, 0]),
                                     np.einsum("ij,ij->i", e[:, :, 1], lf.frames[:, :, 1]))
    twist = np.degrees(np.abs(np.angle(np.exp(1j * (angle(s, es.frames) - angle(t, et.frames))))))
    expect = ~s.fallback & (twist > 10)
    assert expect.sum() > 10                                  # the test is exercised on this pair
    s10, t10 = paired_frames(v, w, f, ref, max_twist=10)
    assert np.array_equal(s10.fallback, s.fallback | expect) and np.array_equal(t10.fallback, s10.fallback)
    for got, plain, edge in ((s10, s, es), (t10, t, et)):
        assert (got.reason[expect] == fr.REASON_FORCED).all()
        assert np.array_equal(got.reason[~expect], plain.reason[~expect])
        assert np.array_equal(got.frames[~expect], plain.frames[~expect])
        assert np.abs(got.frames[expect] - edge.frames[expect]).max() < 1e-12   # same normals, J = t
        check_frames(got.frames)
    s180, _ = paired_frames(v, w, f, ref, max_twist=180)
    assert np.array_equal(s180.frames, s.frames)
    for bad in (-1, 181, float("nan")):
        with pytest.raises(ValueError, match="max_twist"):
            paired_frames(v, w, f, ref, max_twist=bad)


def test_vertex_ids_select_rows(ict):
    v, f, ref = ict
    ids = np.array([5, 100, 7000])
    full = consistent_frames(v, f, ref)
    sub = consistent_frames(v, f, ref[ids], vertex_ids=ids)
    assert np.array_equal(sub.frames, full.frames[ids]) and np.array_equal(sub.reason, full.reason[ids])


# ---------------------------------------------------------------------------------------------- degenerate
def test_single_triangle_has_no_nan():
    v = np.array([[0, 0, 0], [1, 0, 0], [0.2, 0.9, 0]], float)
    f = np.array([[0, 1, 2]])
    pf = principal_frames(v, f)
    assert pf.degenerate.all()                                  # two directions only: tensor underdetermined
    for arr in (pf.normals, pf.dir1, pf.dir2, pf.k1, pf.k2):
        assert np.isfinite(arr).all()
    lf = consistent_frames(v, f, np.array([1, 2, 0]))
    check_frames(lf.frames)
    assert (lf.reason == fr.REASON_DEGENERATE).all()


def test_zero_area_triangle_has_no_nan():
    v = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], float)
    f = np.array([[0, 1, 2]])
    n = vertex_normals(v, f)
    assert np.allclose(n, [0, 0, 1])
    lf = consistent_frames(v, f, np.array([1, 2, 0]))
    check_frames(lf.frames)
    assert lf.fallback.all()


def test_flat_plane_falls_back_everywhere_and_corner_is_degenerate():
    # 6 x 6 square grid split into triangles: interior vertices are flat, the two corners with a single
    # triangle are degenerate; nothing is NaN.
    n = 6
    x, y = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float), indexing="ij")
    v = np.column_stack([x.ravel(), y.ravel(), np.zeros(n * n)]) * 0.37
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    f = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    pf = principal_frames(v, f)
    assert np.isfinite(pf.k1).all() and np.abs(pf.k1).max() == 0 and np.abs(pf.k2).max() == 0
    corners = [idx[-1, 0], idx[0, -1]]                           # the corners with one triangle
    assert pf.degenerate[corners].all()
    lf = consistent_frames(v, f, first_neighbour(f))
    check_frames(lf.frames)
    assert lf.fallback.all()
    assert (lf.reason[corners] == fr.REASON_DEGENERATE).all()
    assert (lf.reason[interior(f, len(v))] == fr.REASON_FLAT).all()


def test_reference_along_the_normal_picks_another_neighbour():
    # A vertex whose reference edge runs along its normal: the next neighbour (ascending index after the
    # reference, wrapping) gives the tangent.
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0], [0, 0, 1.0]])
    normals = np.tile([0.0, 0.0, 1.0], (6, 1))
    ptr, nbr = fr._neighbour_csr(np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1], [1, 5, 2]]), 6)
    t, none = fr._reference_tangents(v, normals, np.array([0]), np.array([5]), ptr, nbr)
    assert not none.any() and np.allclose(t[0], [1, 0, 0])       # vertex 5 is no neighbour of 0: wraps to 1
    t, none = fr._reference_tangents(v, normals, np.array([0]), np.array([2]), ptr, nbr)
    assert np.allclose(t[0], [0, 1, 0])
    # All candidates along the normal: a Householder tangent, flagged.
    t, none = fr._reference_tangents(np.array([[0, 0, 0], [0, 0, 1.0]]), normals[:2], np.array([0]),
                                     np.array([1]), np.array([0, 1, 2]), np.array([1, 0]))
    assert none.all() and abs(t[0] @ [0, 0, 1]) < 1e-15 and abs(np.linalg.norm(t[0]) - 1) < 1e-15


def test_consistent_frames_reject_bad_arguments(ict):
    v, f, ref = ict
    with pytest.raises(ValueError, match="mode"):
        consistent_frames(v, f, ref, mode="curvature")
    with pytest.raises(ValueError, match="reference must have shape"):
        consistent_frames(v, f, ref[:-1])
    bad = ref.copy()
    bad[3] = 3
    with pytest.raises(ValueError, match=r"reference\[3\] = 3"):
        consistent_frames(v, f, bad)
    with pytest.raises(ValueError, match="umbilic_tol"):
        consistent_frames(v, f, ref, umbilic_tol=-1)
    with pytest.raises(ValueError, match="force_edge"):
        consistent_frames(v, f, ref, force_edge=np.zeros(3, bool))
    with pytest.raises(ValueError, match="method"):
        principal_frames(v, f, method="rusinkiewicz")
