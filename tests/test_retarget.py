"""Retargeter invariants (docs/design.md §7) on small semi-regular meshes; the real face is in test_real_face.py."""
import numpy as np
import pytest
import trimesh

from warpwave import Hierarchy, Retargeter, build_plan, subdivide
from warpwave.retarget import FRAME_MODES, support_rotations
from warpwave.frames import principal_frames


def grid(n=6, extent=1.0, union_jack=False):
    """Regular (n+1)^2 grid over [-extent, extent]^2, CCW from +z, each quad split along one diagonal;
    with ``union_jack`` the diagonals alternate so that vertices with even i + j have valence 8 (the
    centre is then symmetric under x -> -x and y -> -y: its principal directions are exactly x and y)."""
    xs = np.linspace(-extent, extent, n + 1)
    xy = np.array([[x, y] for y in xs for x in xs])
    f = []
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i
            b, c, d = a + 1, a + n + 2, a + n + 1
            f += [[a, b, d], [b, c, d]] if union_jack and (i + j) % 2 else [[a, b, c], [a, c, d]]
    return xy, np.array(f)


def height_field(h, xy0, fn):
    """Fine positions on z = fn(x, y): (x, y) refined by Butterfly subdivision of the flat base."""
    flat = np.column_stack([xy0, np.zeros(len(xy0))])
    fine = subdivide(h, flat)
    fine[:, 2] = fn(fine[:, 0], fine[:, 1])
    return fine


@pytest.fixture(scope="module")
def patch():
    xy0, f0 = grid(6)
    h = Hierarchy.from_base(f0, 2)
    bump = lambda x, y: 0.3 * np.exp(-(x**2 + y**2)) + 0.05 * x * y
    source = height_field(h, xy0, bump)
    rng = np.random.default_rng(0)
    vn = h.num_vertices()
    # An expression-like motion with coarse and fine content (so details matter) plus noise, 5 frames.
    x, y = source[:, 0], source[:, 1]
    motion = np.column_stack([np.sin(2 * y) + 0.5 * np.sin(9 * x), np.cos(x) + 0.5 * np.cos(8 * y),
                              x * y + 0.5 * np.sin(7 * x) * np.cos(7 * y)])
    frames = np.stack([source + t * 0.05 * motion + 1e-3 * rng.standard_normal((vn, 3))
                       for t in (0.2, 0.5, 1.0, -0.7, 0.0)])
    return h, source, frames


@pytest.fixture(scope="module")
def sphere():
    ico = trimesh.creation.icosahedron()
    h = Hierarchy.from_base(ico.faces, 2)
    fine = subdivide(h, ico.vertices)
    fine /= np.linalg.norm(fine, axis=1, keepdims=True)
    fine *= 1 + 0.1 * np.sin(3 * fine[:, :1]) * np.cos(2 * fine[:, 1:2])   # a lumpy sphere: no umbilics
    rng = np.random.default_rng(1)
    frames = fine + 0.02 * rng.standard_normal((4,) + fine.shape)
    return h, fine, frames


@pytest.mark.parametrize("details", ["global", "local"])
@pytest.mark.parametrize("frames_mode", FRAME_MODES)
@pytest.mark.parametrize("mesh", ["patch", "sphere"])
def test_source_onto_itself_returns_source(mesh, frames_mode, details, request):
    h, neutral, frames = request.getfixturevalue(mesh)
    r = Retargeter(h, neutral, neutral, frames=frames_mode, details=details)
    assert r.scale == pytest.approx(1.0, abs=1e-14)
    out = r.retarget(frames)
    # float64 analysis/synthesis round trip and R R^T = I: errors are a few hundred ulps of |x| ~ 1.
    np.testing.assert_allclose(out, frames, rtol=0, atol=1e-10)
    np.testing.assert_allclose(r.retarget(frames[2]), frames[2], rtol=0, atol=1e-10)


@pytest.mark.parametrize("details", ["global", "local"])
def test_zero_displacement_returns_target_neutral_exactly(patch, details):
    h, source, _ = patch
    target = source * [1.2, 0.9, 1.5] + [0.1, -0.3, 2.0]
    r = Retargeter(h, source, target, details=details)
    np.testing.assert_array_equal(r.retarget(source), target)
    np.testing.assert_array_equal(r.retarget(np.stack([source, source])), np.stack([target, target]))


def test_linear_in_the_displacement(patch):
    h, source, frames = patch
    target = source * [1.1, 1.0, 0.8] + 0.02 * np.sin(source)
    r = Retargeter(h, source, target, details="local")
    d1, d2 = frames[0] - source, frames[3] - source
    lhs = r.retarget(source + 2.0 * d1 - 0.5 * d2) - target
    rhs = 2.0 * (r.retarget(source + d1) - target) - 0.5 * (r.retarget(source + d2) - target)
    np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-12)


def rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


@pytest.mark.parametrize("mesh", ["patch", "sphere"])
def test_local_details_follow_a_similarity_transform_and_global_do_not(mesh, request):
    h, source, frames = request.getfixturevalue(mesh)
    rot, c, t = rotation([1, 2, 0.5], 1.1), 2.5, np.array([3.0, -1.0, 0.5])
    sim = lambda x: c * x @ rot.T + t
    target = sim(source)
    expected = sim(frames)
    disp = np.linalg.norm(expected - target)

    local = Retargeter(h, source, target, details="local")
    assert local.scale == pytest.approx(c, rel=1e-12)
    err = np.linalg.norm(local.retarget(frames) - expected) / disp
    assert err < 1e-8, err

    glob = Retargeter(h, source, target, details="global")
    err_global = np.linalg.norm(glob.retarget(frames) - expected) / disp
    # The paper's m_hat = m copies details in world axes: a rotated target gets unrotated details.
    assert err_global > 0.1, err_global


def test_scale_options(patch):
    h, source, frames = patch
    target = 3.0 * source
    assert Retargeter(h, source, target).scale == pytest.approx(3.0, rel=1e-12)
    assert Retargeter(h, source, target, scale="area").scale == pytest.approx(9.0, rel=1e-12)
    assert Retargeter(h, source, target, scale=0.25).scale == 0.25
    for bad in ("volume", -1.0, 0.0, float("nan")):
        with pytest.raises(ValueError, match="scale"):
            Retargeter(h, source, target, scale=bad)


def test_principal_order_swap_does_not_rotate_tangential_motion():
    """Source bump curves most along x, target most along y: raw principal frames swap J and K at the
    apex; consistent frames keep J toward the same canonical neighbour, so the motion keeps its axis."""
    xy0, f0 = grid(6, union_jack=True)
    apex = int(np.argmin(np.linalg.norm(xy0, axis=1)))
    # Put the face holding the directed edge apex -> (its +x neighbour) first, so that neighbour is the
    # canonical reference (ring[0]); a diagonal reference bisects the axes and rightly falls back.
    first = next(k for k, tri in enumerate(f0.tolist()) if any(
        tri[c] == apex and tri[(c + 1) % 3] == apex + 1 for c in range(3)))
    f0 = np.vstack([f0[first:first + 1], np.delete(f0, first, axis=0)])
    h = Hierarchy.from_base(f0, 2)
    assert h.topology(0).one_ring(apex)[0] == apex + 1 and h.topology(0).valence[apex] == 8
    source = height_field(h, xy0, lambda x, y: -(0.6 * x**2 + 0.2 * y**2))
    target = height_field(h, xy0, lambda x, y: -(0.2 * x**2 + 0.6 * y**2))
    ps, pt = principal_frames(source, h.faces()), principal_frames(target, h.faces())
    # The construction really swaps the raw principal order at the apex (so the test can fail).
    assert abs(ps.dir1[apex] @ pt.dir1[apex]) < 1e-6

    r = Retargeter(h, source, target, frames="principal")
    assert not r.fallback0[apex]
    # The base coefficient map at the apex keeps tangential motion on its axis: M x = s x.
    m = r.plan.coefficient_maps[apex]
    np.testing.assert_allclose(m @ [1.0, 0, 0], [r.scale, 0, 0], atol=1e-9)
    np.testing.assert_allclose(m @ [0, 1.0, 0], [0, r.scale, 0], atol=1e-9)
    motion = np.zeros_like(source)
    motion[apex] = [0.05, 0.0, 0.0]                      # pull the apex along +x
    out = r.retarget(source + motion) - target
    d = out[apex] / np.linalg.norm(out[apex])
    assert d[0] > 0.999, d


@pytest.mark.parametrize("kwargs, match", [
    (dict(frames="curvature"), "frames"),
    (dict(details="world"), "details"),
    (dict(backend="torch"), "backend"),
    (dict(chunk_frames=-1), "chunk_frames"),
    (dict(chunk_frames=0), "chunk_frames"),
    (dict(chunk_frames=2.5), "chunk_frames"),
])
def test_bad_options(patch, kwargs, match):
    h, source, _ = patch
    with pytest.raises(ValueError, match=match):
        Retargeter(h, source, source, **kwargs)


def test_bad_shapes_name_expected_shape(patch):
    h, source, frames = patch
    vn = h.num_vertices()
    with pytest.raises(ValueError, match=rf"\({vn}, 3\)"):
        Retargeter(h, source[:-1], source)
    r = Retargeter(h, source, source)
    with pytest.raises(ValueError, match=rf"\({vn}, 3\)"):
        r.retarget(frames[:, :-2])
    bad = frames.copy()
    bad[3, 17, 1] = np.nan
    with pytest.raises(ValueError, match="frame 3, vertex 17"):
        r.retarget(bad)
    # frames are converted and checked a chunk at a time; the index still counts from the batch start
    with pytest.raises(ValueError, match="frame 3, vertex 17"):
        Retargeter(h, source, source, chunk_frames=2).retarget(bad.astype(np.float32))
    with pytest.raises(ValueError, match=r"holds a non-finite value \(nan\) at vertex 17$"):
        r.retarget(bad[3])


def test_chunking_does_not_change_the_result(patch):
    h, source, frames = patch
    target = source * 1.3
    a = Retargeter(h, source, target, details="local").retarget(frames)
    b = Retargeter(h, source, target, details="local", chunk_frames=2).retarget(frames)
    np.testing.assert_array_equal(a, b)


def test_linear_operator_equals_the_lifted_path(patch):
    h, source, frames = patch
    target = source * [1.1, 0.9, 1.2] + 0.01 * np.cos(3 * source)
    r = Retargeter(h, source, target, details="local")
    op, offset = r.linear_operator()
    vn = h.num_vertices()
    assert op.shape == (3 * vn, 3 * vn)
    for x in frames[:3]:
        np.testing.assert_allclose((op @ x.reshape(-1) + offset).reshape(vn, 3), r.retarget(x), rtol=0, atol=1e-11)


@pytest.mark.parametrize("mode", FRAME_MODES)
@pytest.mark.parametrize("details", ["global", "local"])
def test_build_plan_alone_is_the_retargeters_plan(sphere, details, mode):
    """build_plan is the Retargeter's whole precomputation: the same maps bit for bit; each map is
    s R_T R_S^T (so M M^T = s^2 I to float64 rounding, 1e-12), the identity from identity_from on."""
    h, fine, frames = sphere
    target = 1.3 * fine + 0.05 * np.sin(4 * fine)
    plan = build_plan(h, fine, target, scale="length", frames=mode, details=details,
                      lifting="lounsbery", disk=1, max_twist=10)
    r = Retargeter(h, fine, target, details=details, frames=mode)
    assert np.array_equal(plan.coefficient_maps, r.plan.coefficient_maps)
    assert plan.scale == r.scale and np.array_equal(plan.fallback0, r.fallback0)
    assert np.array_equal(plan.source_frames0, r.source_frames0)
    assert plan.identity_from == (h.num_vertices(0) if details == "global" else h.num_vertices())
    m = plan.coefficient_maps
    k = plan.identity_from
    gram = np.einsum("vab,vcb->vac", m[:k], m[:k])
    assert np.abs(gram - plan.scale ** 2 * np.eye(3)).max() < 1e-12
    assert np.array_equal(m[k:], np.broadcast_to(np.eye(3), m[k:].shape))
    with pytest.raises(ValueError, match="details"):
        build_plan(h, fine, target, scale="length", frames="principal", details="world", lifting="lounsbery",
                   disk=1, max_twist=10)


def _rotation(axis, degrees):
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    t = np.radians(degrees)
    return np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * k @ k


def test_support_rotations_recover_a_rigid_turn_and_the_identity(sphere):
    """frames="region": each base vertex's rotation is the best rigid fit of its scaling function's
    region, so equal faces give the identity and a rigidly turned, scaled and moved target gives that
    turn at every base vertex (both to 1e-12: float64 SVD of a well-conditioned 3x3 covariance)."""
    h, fine, _ = sphere
    r = Retargeter(h, fine, fine)
    assert r.frames_mode == "region"                         # the default
    rot = support_rotations(r.transform, fine, fine)
    assert np.abs(rot - np.eye(3)).max() < 1e-12
    turn = _rotation([1, 2, 0.5], 35.0)
    moved = 0.7 * fine @ turn.T + np.array([3.0, -1.0, 2.0])
    rot = support_rotations(r.transform, fine, moved)
    assert np.abs(rot - turn).max() < 1e-12
    assert np.abs(np.linalg.det(rot) - 1).max() < 1e-12
    # The whole retarget then equals the turned, scaled source motion (global details copy the
    # details in world axes, so only local details turn every level).
    rt = Retargeter(h, fine, moved, details="local")
    d = 0.01 * np.sin(5 * fine)
    out = rt.retarget(fine + d)
    assert np.abs(out - (moved + 0.7 * d @ turn.T)).max() < 1e-12 * np.abs(moved).max() * 10


def test_region_rotations_are_smaller_than_point_frames_on_ict():
    """On the ICT face and identity002 (bundled), the region fit turns base displacements by less than
    the paper's principal point frames do (the source of its larger worst-vertex errors,
    bench/quality.py): measured 9.5 -> 4.4 degrees at the worst base vertex. Asserted: at most 3/4 of
    the principal frames' worst angle, and every region rotation a proper rotation (det 1, 1e-12)."""
    import warpwave as ww
    from warpwave.data import ict_face

    v, f = ict_face()
    rm = ww.remesh(v, f, levels=2)
    target = ict_face("identity002")[0]
    fine_s, fine_t = rm.S @ v, rm.S @ target

    def worst_angle(r):
        m = r.plan.coefficient_maps[:rm.hierarchy.num_vertices(0)] / r.scale
        assert np.abs(np.linalg.det(m) - 1).max() < 1e-12
        return np.degrees(np.arccos(np.clip((np.trace(m, axis1=1, axis2=2) - 1) / 2, -1, 1))).max()

    region = worst_angle(Retargeter(rm.hierarchy, fine_s, fine_t))
    principal = worst_angle(Retargeter(rm.hierarchy, fine_s, fine_t, frames="principal"))
    assert region < 0.75 * principal, (region, principal)
