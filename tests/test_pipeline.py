"""The public pipeline ``Remesh.retargeter``: own topology in, own topology out, the residual level.

Bounds. The reference path is float64 with ~10 sparse sums per output value, so results agree to
~1e-12 of the positions; "exact" is asserted as 1e-9 of the largest displacement. The Warp path is
float32 at displacement scale: inputs and outputs round to float32 at coordinates up to
``max|x|`` (~17 cm here), i.e. to ``eps32 * max|x|``, and the ~10 weighted sums in between add a few
``eps32`` of the displacement; the bound is ``8 eps32 max|x| + 1e-5 max|d|``.
"""
import numpy as np
import pytest

import stage_errors
from warpwave.data import ict_face, ict_shape_names

EPS32 = float(np.finfo(np.float32).eps)
EXPRESSIONS = [n for n in ict_shape_names() if n != "generic_neutral_mesh" and not n.startswith("identity")]


@pytest.fixture(scope="module")
def frames(ict):
    """(E, 9409, 3): every bundled expression as a full mesh of the generic neutral's topology."""
    return np.stack([ict_face(n)[0] for n in EXPRESSIONS])


def f32_bound(x, d):
    return 8 * EPS32 * float(np.abs(x).max()) + 1e-5 * float(np.abs(d).max())


@pytest.mark.parametrize("details", ["global", "local"])
def test_self_retarget_is_exact(ict_remesh3, ict, frames, details):
    v = ict["neutral"]
    rt = ict_remesh3.retargeter(v, details=details)
    out = rt.retarget(frames)
    d = frames - v
    assert out.shape == frames.shape and out.dtype == np.float64
    rel = np.abs(out - frames).max() / np.abs(d).max()
    assert rel < 1e-9, rel
    # Without the residual level the semi-regular mesh drops part of the motion (docs/design.md §10):
    # this is what the residual restores, so it must be far from exact.
    lossy = ict_remesh3.retargeter(v, details=details, residual=False).retarget(frames)
    assert np.abs(lossy - frames).max() / np.abs(d).max() > 0.01


@pytest.mark.parametrize("details", ["global", "local"])
def test_self_retarget_warp(ict_remesh3, ict, frames, details, device):
    v = ict["neutral"]
    rt = ict_remesh3.retargeter(v, details=details, backend="warp", device=device)
    out = rt.retarget(frames)
    assert out.dtype == np.float32 and out.shape == frames.shape
    stage_errors.check(out, frames, f32_bound(frames, frames - v), "pipeline self-retarget", device)
    one = rt.preview(frames[3])
    stage_errors.check(one, frames[3], f32_bound(frames, frames - v), "pipeline preview", device)


@pytest.mark.parametrize("details", ["global", "local"])
def test_warp_equals_scipy_on_another_identity(ict_remesh3, ict, frames, details, device):
    v = ict["neutral"]
    target = v + 2.0 * (ict["identity000"] - v)
    ref = ict_remesh3.retargeter(target, details=details).retarget(frames)
    got = ict_remesh3.retargeter(target, details=details, backend="warp", device=device).retarget(frames)
    stage_errors.check(got, ref, f32_bound(ref, frames - v), "pipeline warp vs scipy", device)


def test_zero_motion_returns_the_target_neutral(ict_remesh3, ict):
    v = ict["neutral"]
    target = ict["identity001"]
    for details in ("global", "local"):
        out = ict_remesh3.retargeter(target, details=details).retarget(v)
        np.testing.assert_array_equal(out, target)


def test_without_residual_it_is_the_papers_map(ict_remesh3, ict, frames):
    """residual=False, contacts=False is exactly sample -> Retargeter -> to_original (the paper's map)."""
    from warpwave import Retargeter

    rm, v = ict_remesh3, ict["neutral"]
    target = ict["identity000"]
    got = rm.retargeter(target, details="local", residual=False, contacts=False).retarget(frames[:4])
    r = Retargeter(rm.hierarchy, rm.sample(v), rm.sample(target), details="local")
    want = rm.to_original(r.retarget(rm.sample(frames[:4])), neutral=target)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * np.abs(frames - v).max())


def test_linear_in_the_displacement(ict_remesh3, ict):
    v = ict["neutral"]
    rt = ict_remesh3.retargeter(ict["identity000"], details="local")
    a, b = ict["blink"] - v, ict["jawOpen"] - v
    y0 = rt.retarget(v)
    ya, yb = rt.retarget(v + a) - y0, rt.retarget(v + b) - y0
    mix = rt.retarget(v + 0.3 * a - 1.7 * b) - y0
    np.testing.assert_allclose(mix, 0.3 * ya - 1.7 * yb, rtol=0, atol=1e-9 * np.abs(mix).max())


def test_residual_lowers_the_error_against_icts_linear_model(ict_remesh3, ict):
    """On another identity the residual carries the lid motion the semi-regular mesh drops: the error
    against ICT's own transfer (target + delta) falls, at the mean and at the worst vertex."""
    v = ict["neutral"]
    target = v + 2.0 * (ict["identity000"] - v)
    blink = ict["blink"]
    ref = target + (blink - v)
    d = np.linalg.norm(ref - target, axis=1)
    errs = {}
    for residual in (True, False):
        # Without the contact band, which near the lids carries the source motion whole (and would
        # hide the residual's part there).
        out = ict_remesh3.retargeter(target, residual=residual, contacts=False).retarget(blink)
        e = np.linalg.norm(out - ref, axis=1)
        errs[residual] = (e.mean() / d.mean(), e.max() / d.max())
    print(f"blink on 2x identity000: with residual mean {errs[True][0]:.4f} max {errs[True][1]:.4f}; "
          f"without mean {errs[False][0]:.4f} max {errs[False][1]:.4f}")
    assert errs[True][0] < 0.9 * errs[False][0]
    assert errs[True][1] < errs[False][1]


def test_shapes_chunks_and_preview(ict_remesh3, ict, frames):
    v = ict["neutral"]
    rt = ict_remesh3.retargeter(ict["identity001"], chunk_frames=3)
    batch = rt.retarget(frames[:7])
    assert batch.shape == (7, v.shape[0], 3)
    assert rt.retarget(frames[2]).shape == v.shape
    np.testing.assert_array_equal(rt.preview(frames[2]), rt.retarget(frames[2]))
    streamed = np.concatenate(list(rt.retarget_chunks([frames[:2], frames[2:5], frames[5:7]])))
    np.testing.assert_allclose(streamed, batch, rtol=0, atol=1e-12)
    assert rt.num_source_vertices == rt.num_target_vertices == v.shape[0]
    assert rt.target_faces.shape == ict["faces"].shape
    assert rt.options["details"] == "global" if "details" in rt.options else True
    # Remesh.sample / to_original keep the rank of their input.
    assert ict_remesh3.sample(v).shape == (ict_remesh3.num_fine, 3)
    assert ict_remesh3.to_original(ict_remesh3.sample(v)).shape == v.shape


def test_bad_input_is_named(ict_remesh3, ict, frames):
    v = ict["neutral"]
    rt = ict_remesh3.retargeter(v)
    with pytest.raises(ValueError, match=r"frames must have shape \(9409, 3\)"):
        rt.retarget(np.zeros((2, 100, 3)))
    bad = frames[:3].copy()
    bad[2, 77, 1] = np.nan
    with pytest.raises(ValueError, match=r"frame 2.*vertex 77|vertex 77.*frame 2"):
        rt.retarget(bad)
    with pytest.raises(TypeError, match="unknown option"):
        ict_remesh3.retargeter(v, detail="local")
    with pytest.raises(ValueError, match="residual"):
        ict_remesh3.retargeter(v, residual="yes")
    with pytest.raises(ValueError, match="target_vertices"):
        ict_remesh3.retargeter(v[:-1])
    rw = ict_remesh3.retargeter(v, backend="warp", device="cpu")
    with pytest.raises(ValueError, match="frame 2, vertex 77"):
        rw.retarget(bad)


def _folded_strip(n=40, gap=0.2, length=2.0, width=1.0):
    """A strip folded into two parallel sheets ``gap`` apart, joined by a half cylinder, and the same
    strip flat: (vertices, faces) twice, with the sheets' vertices (x > gap) flagged."""
    bend = np.pi * gap / 2
    s = np.linspace(0.0, 2 * length + bend, 2 * n + 1)
    y = np.linspace(0.0, width, 6)
    grid = np.array([(a, b) for a in s for b in y])
    r = gap / 2

    def fold(a):
        if a <= length:
            return length - a, -r
        if a >= length + bend:
            return a - length - bend, r
        t = (a - length) / r
        return -r * np.sin(t), -r * np.cos(t)

    folded = np.array([(*fold(a), b) for a, b in grid])[:, [0, 2, 1]]
    flat = np.c_[grid[:, 0], np.zeros(len(grid)), grid[:, 1]]
    m = len(y)
    faces = []
    for i in range(len(s) - 1):
        for j in range(m - 1):
            a, b, c, d = i * m + j, i * m + j + 1, (i + 1) * m + j, (i + 1) * m + j + 1
            faces += [(a, c, b), (b, c, d)]
    return folded, flat, np.array(faces), folded[:, 0] > gap


def test_sheet_weights_find_two_sheets_facing_each_other():
    """Two sheets 0.2 apart, joined by a fold: weight 1 on both sheets near each other, 0 on the same
    strip flat (no detour there) and beyond the reach."""
    from warpwave.pipeline import sheet_weights

    folded, flat, faces, sheet = _folded_strip()
    w = sheet_weights(folded, faces, reach=0.3)
    assert w.shape == (len(folded),) and np.all((0 <= w) & (w <= 1))
    assert np.all(w[sheet] == 1.0)
    np.testing.assert_array_equal(sheet_weights(flat, faces, reach=0.3), 0.0)
    with pytest.raises(ValueError, match="reach"):
        sheet_weights(folded, faces, reach=0.0)


def _crossings(ict_remesh3, ict, identity, pose):
    """The retargeter onto 2x ``identity`` and the self-intersecting face counts of ``pose`` (ICT
    topology) retargeted by it and of ICT's own model (``target + pose - neutral``)."""
    from warpwave.contacts import self_intersecting_faces

    v, f = ict["neutral"], ict["faces"]
    target = v + 2.0 * (ict_face(identity)[0] - v)
    rt = ict_remesh3.retargeter(target)
    return rt, self_intersecting_faces(rt.retarget(pose), f).size, self_intersecting_faces(target + pose - v, f).size


def test_the_nasal_septum_is_a_contact(ict_remesh3, ict):
    """The two walls of the septum (0.24 cm apart on the ICT neutral, 0.10 on 2x identity002) carry the
    source motion: jaw open + pucker has as many self-intersecting faces as ICT's own model (42; 50
    before the sheets, when the two nostrils' base rotations pushed the walls through each other)."""
    v = ict["neutral"]
    pose = v + 0.6 * (ict["jawOpen"] - v) + (ict_face("mouthPucker")[0] - v)
    rt, ours, ref = _crossings(ict_remesh3, ict, "identity002", pose)
    assert np.all(rt.contact_weights[[4872, 5330]] == 1.0)          # the two walls, by the nostrils
    assert ours <= 1.1 * ref, (ours, ref)


def test_sheets_are_searched_once_per_source(ict_remesh3, ict, monkeypatch):
    """Retargeters onto several targets of one source share its sheet search (kept on the source
    Remesh with the holes' bands and lid margins), and give the contact band they would give alone; a
    changed source neutral is searched anew."""
    import warpwave.pipeline as pipeline

    calls = []
    real = pipeline.sheet_weights
    monkeypatch.setattr(pipeline, "sheet_weights", lambda *a, **k: calls.append(1) or real(*a, **k))
    ict_remesh3.__dict__.pop("_source_contacts", None)
    v = ict["neutral"]
    bands = [ict_remesh3.retargeter(v + k * (ict_face("identity001")[0] - v)).contact_weights for k in (1.0, 2.0)]
    assert len(calls) == 1
    ict_remesh3.__dict__.pop("_source_contacts")
    again = ict_remesh3.retargeter(v + 2.0 * (ict_face("identity001")[0] - v)).contact_weights
    assert len(calls) == 2 and np.array_equal(again, bands[1])
    cached = next(w for k, w in ict_remesh3._source_contacts[1].items() if k[0] == "sheets")
    key = pipeline._source_sheet_weights(ict_remesh3, v + 1e-3, ict["faces"], 0.1)
    assert len(calls) == 3 and key.shape == cached.shape and not key.flags.writeable


def test_blinking_lids_do_not_cross_beyond_the_reference(ict_remesh3, ict):
    """2x identity003's hole contour is 2.0% wider than the generic's, its lid margins 0.1%: the lids'
    factor is the smaller (FaceRetargeter._contact_band), so a full blink has no more self-intersecting
    faces than ICT's own model beyond the issue's 10% (measured 145 against 147; 164 with the contour's
    1.020, when the lids travelled 2% past where the source's meet)."""
    _, ours, ref = _crossings(ict_remesh3, ict, "identity003", ict["blink"])
    assert ours <= 1.1 * ref, (ours, ref)


def test_lid_landmark_gap_ratio(ict):
    """The lids' opening at their landmarks: 1 on the face itself, 2 on the face scaled 2x, None where
    the target's landmarks do not hold 3 lid pairs (then the hole contour's ratio alone is used)."""
    import scipy.sparse as sp

    from warpwave.correspondence.landmarks import LandmarkPairs
    from warpwave.data import LID_LANDMARK_PAIRS, ict_landmarks
    from warpwave.pipeline import lid_landmark_gap_ratio

    v = ict["neutral"]
    lm = ict_landmarks()
    names = list(lm)
    rows = sp.csr_matrix((np.ones(len(names)), (np.arange(len(names)), [lm[n] for n in names])),
                         shape=(len(names), len(v)))
    pairs = LandmarkPairs(rows, rows, names)
    for eye in ("eye_left", "eye_right"):
        assert lid_landmark_gap_ratio(pairs, v, v, eye) == pytest.approx(1.0, abs=1e-12)
        assert lid_landmark_gap_ratio(pairs, v, 2.0 * v, eye) == pytest.approx(2.0, rel=1e-12)
    assert lid_landmark_gap_ratio(pairs, v, v, "mouth") is None
    assert lid_landmark_gap_ratio(None, v, v, "eye_left") is None
    few = [n for u, lo in LID_LANDMARK_PAIRS["eye_left"][:2] for n in (u, lo)]
    keep = [names.index(n) for n in few]
    assert lid_landmark_gap_ratio(LandmarkPairs(rows[keep], rows[keep], few), v, v, "eye_left") is None
