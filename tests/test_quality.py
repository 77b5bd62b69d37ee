"""Retarget quality against ICT's linear model and deformation transfer (bench/quality.py, a subset).

ICT's expression deltas are identity independent, so ``target + delta`` is the model's own transfer:
a reference, not a capture. Two identities the default tests do not otherwise use at 2x (the
issue's exaggerated targets), all 12 poses of ``bench.quality.POSES``. The full table (identities
000-003, 1x and 2x, self-intersections) is ``python -m bench.quality``.
"""
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench.quality import lid_excess, print_table, study, summary  # noqa: E402

# The lids must close as the reference's do: the blink's median lid gap within 5% of the reference's
# (the bound; measured 0.0% with the contact band, 5.9-10.8% without it).
LID_BOUND = 0.05


@pytest.fixture(scope="module")
def table(ict_remesh3):
    rows = study(ict_remesh3, identities=(1, 2), factors=(2.0,), intersections=False)
    summ = summary(rows)
    print()
    print_table(summ)
    return rows, summ


def test_mean_error_below_deformation_transfer(table):
    _, summ = table
    for ident in (1, 2):
        by = {s["method"]: s for s in summ if s["identity"] == ident}
        assert by["warpwave"]["mean_rel_mean"] < by["DT"]["mean_rel_mean"]
        # and the residual level lowers it (what the semi-regular mesh drops is carried)
        assert by["warpwave"]["mean_rel_mean"] < by["warpwave-nores"]["mean_rel_mean"]


def test_lids_close_like_the_reference(table):
    rows, _ = table
    for r in rows:
        if r["pose"] == "blink" and r["method"] == "warpwave":
            assert abs(lid_excess(r)) <= LID_BOUND, (r["identity"], lid_excess(r))


def test_max_error_at_or_below_deformation_transfer(table):
    """The worst vertex: at or below deformation transfer's on these targets. Measured (defaults:
    ``frames="region"``, the contact plateau): 0.066 vs 0.104 (identity001 x2) and 0.131 vs 0.148
    (identity002 x2); the paper's principal point frames with the first contact band gave 0.098 and
    0.204 (bench/quality.py, which has all 8 targets: at or below DT on each)."""
    _, summ = table
    for ident in (1, 2):
        by = {s["method"]: s for s in summ if s["identity"] == ident}
        assert by["warpwave"]["max_rel_max"] <= by["DT"]["max_rel_max"], (ident, by["warpwave"]["max_rel_max"])
