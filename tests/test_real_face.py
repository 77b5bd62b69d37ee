"""Retargeting on the real ICT face (remeshed), compared with ICT's own linear transfer.

ICT expressions are identity-independent deltas, so "target neutral + the same delta" is the model's
own transfer: a sanity reference, not ground truth. The wavelet method rotates base displacements with
the local frames and rescales them, so it differs from the delta copy by the frame rotations between
the faces; we assert it stays close everywhere. Measured (3 levels, default base, the then-default principal frames,
global details, max_twist 10): mean error 0.3-0.7% and max 4-13% of the expression's largest
displacement for identities 0 and 1; 2.5x exaggerated identities: mean 0.7-1.7%, max 9-28% (the max
sits at mouth-corner boundary vertices, where the base frames of the two faces turn by up to 24 deg).
"""
import numpy as np
import pytest

from warpwave import Retargeter


@pytest.mark.parametrize("identity, amount", [("identity000", 1.0), ("identity001", 1.0), ("identity000", 2.5),
                                              ("identity001", 2.5)])
@pytest.mark.parametrize("expression", ["smile", "frown", "jawOpen"])
def test_close_to_ict_linear_transfer(ict, ict_remesh3, identity, amount, expression):
    rm, v = ict_remesh3, ict["neutral"]
    target_orig = v + amount * (ict[identity] - v)
    source = rm.vertices
    target = rm.sample(target_orig)
    frame = rm.sample(ict[expression])
    reference = rm.sample(target_orig + ict[expression] - v)
    r = Retargeter(rm.hierarchy, source, target)
    out = r.retarget(frame)
    disp = np.linalg.norm(frame - source, axis=1).max()
    err = np.linalg.norm(out - reference, axis=1)
    print(f"{identity} x{amount} {expression}: s={r.scale:.4f} mean {err.mean() / disp:.4f} "
          f"max {err.max() / disp:.4f} of the largest displacement ({disp:.3f} cm)")
    assert err.mean() < 0.03 * disp
    assert err.max() < (0.2 if amount == 1.0 else 0.35) * disp


def test_back_to_original_topology(ict, ict_remesh3):
    """The retargeted smile mapped back to the 9409 original vertices stays close to the linear transfer."""
    rm, v = ict_remesh3, ict["neutral"]
    target_orig = ict["identity000"]
    r = Retargeter(rm.hierarchy, rm.vertices, rm.sample(target_orig))
    out = rm.to_original(r.retarget(rm.sample(np.stack([v, ict["smile"]]))), neutral=target_orig)
    assert out.shape == (2, 9409, 3)
    np.testing.assert_allclose(out[0], target_orig, atol=1e-9)        # neutral in, target neutral out
    reference = target_orig + ict["smile"] - v
    disp = np.linalg.norm(ict["smile"] - v, axis=1).max()
    err = np.linalg.norm(out[1] - reference, axis=1)
    print(f"original topology: mean {err.mean() / disp:.4f} p99 {np.percentile(err, 99) / disp:.4f} max {err.max() / disp:.4f}")
    assert err.mean() < 0.03 * disp and err.max() < 0.3 * disp
