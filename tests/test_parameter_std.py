"""Gauss-Newton parameter standard deviations of the diagnosis fits
(:func:`harness.diagnosis.fit.parameter_std`): right whatever the parameters' sizes, NaN for
what the data do not determine (issue 14: the F-16 k3 std of 1.5 for k3 = -2.9e10)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from harness.diagnosis.fit import parameter_std


def _reference(X, sse, n_obs):
    """The textbook sqrt(diag(s^2 (X^T X)^-1)), computed on unit-size columns."""
    d = np.linalg.norm(X, axis=0)
    cov = np.linalg.inv((X / d).T @ (X / d)) / np.outer(d, d)
    return np.sqrt(np.diag(cov) * sse / (n_obs - X.shape[1]))


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-12, 12), min_size=2, max_size=6), st.integers(0, 2**31 - 1))
def test_std_is_the_textbook_one_for_parameters_of_any_size(log_sizes, seed):
    """Columns whose sizes differ by up to 1e24 (dr/dk3 ~ 1e-9 beside gains' 1e4)."""
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((200, len(log_sizes))) * 10.0 ** np.array(log_sizes)
    std = parameter_std(X, 3.0, 200)
    np.testing.assert_allclose(std, _reference(X, 3.0, 200), rtol=1e-6)


def test_the_old_normal_equations_lost_the_small_column_and_this_does_not():
    """A k3-like column (1e-9) beside large ones (1e4): the pseudo-inverse of J^T J cut it
    off and gave a std 1e13 too small."""
    rng = np.random.default_rng(0)
    X = rng.standard_normal((500, 4)) * np.array([3e4, 2e4, 1e3, 2e-9])
    std = parameter_std(X, 1.0, 500)
    ref = _reference(X, 1.0, 500)
    old = np.sqrt(np.clip(np.diag(np.linalg.pinv(X.T @ X)), 0, None) / 496)
    assert old[-1] < 1e-6 * ref[-1]
    np.testing.assert_allclose(std, ref, rtol=1e-8)


def test_independent_observations_set_the_residual_variance():
    """A band-limited residual: s^2 per independent observation, not per sample."""
    X = np.random.default_rng(1).standard_normal((1000, 2))
    ratio = parameter_std(X, 1.0, 100)[0] / parameter_std(X, 1.0, 1000)[0]
    assert ratio == pytest.approx(np.sqrt((1000 - 2) / (100 - 2)), rel=1e-12)


def test_undetermined_parameters_are_nan_not_zero():
    rng = np.random.default_rng(2)
    a, b = rng.standard_normal((2, 300))
    X = np.column_stack([a, b, 2 * a, np.zeros(300)])  # 0 and 2 collinear, 3 absent
    std = parameter_std(X, 1.0, 300)
    assert np.isnan(std[[0, 2, 3]]).all()
    assert np.isfinite(std[1]) and std[1] > 0
    assert np.isnan(parameter_std(np.full((10, 2), np.inf), 1.0, 10)).all()
