"""The method reported per mode: which shape uncertainty decides for a coupled mode."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from identification.mode_selection import MAX_SHAPE_UNCERTAINTY, mode_methods

LIMIT = MAX_SHAPE_UNCERTAINTY


def test_corrected_shape_uncertainty_decides_for_a_coupled_mode():
    """A coupled mode whose CBSI shape is too uncertain is still reported corrected when its
    corrected shape is certain; a coupled mode whose corrected shape is uncertain falls back
    to the standard shape even if its CBSI shape was fine."""
    mpc = np.array([0.5, 0.5, 0.5])
    m = mode_methods(mpc, [0, 1], cbsi_shape_uncertainty=np.array([2, 0.1, 0.1]) * LIMIT,
                     corrected_shape_uncertainty=np.array([0.1, 3.0, np.nan]) * LIMIT)
    assert m == ("corrected", "standard", "cbsi")


def test_without_a_corrected_interval_the_cbsi_rule_stays():
    """NaN (the correction failed in too many replicates): the CBSI shape's uncertainty
    decides as it did before the corrected one was considered."""
    mpc = np.array([0.5, 0.5])
    u = np.array([2.0, 0.1]) * LIMIT
    old = mode_methods(mpc, [0, 1], cbsi_shape_uncertainty=u)
    new = mode_methods(mpc, [0, 1], cbsi_shape_uncertainty=u,
                       corrected_shape_uncertainty=np.full(2, np.nan))
    assert old == new == ("standard", "corrected")


@given(st.lists(st.tuples(st.floats(0.0, 1.0), st.booleans(), st.floats(0.0, 0.3),
                          st.one_of(st.just(float("nan")), st.floats(0.0, 0.3))),
                min_size=1, max_size=12))
def test_a_real_mode_is_standard_and_an_uncoupled_one_ignores_the_corrected_term(rows):
    mpc = np.array([r[0] for r in rows])
    coupled = [i for i, r in enumerate(rows) if r[1]]
    uc = np.array([r[2] for r in rows])
    ucor = np.array([r[3] if r[1] else np.nan for r in rows])
    with_c = mode_methods(mpc, coupled, cbsi_shape_uncertainty=uc,
                          corrected_shape_uncertainty=ucor)
    without = mode_methods(mpc, coupled, cbsi_shape_uncertainty=uc)
    for i, r in enumerate(rows):
        if mpc[i] >= 0.995:
            assert with_c[i] == "standard"
        if not r[1]:
            assert with_c[i] == without[i]
        assert with_c[i] in ("standard", "cbsi" if not r[1] else "corrected")
