"""The shared Levenberg-Marquardt routine (identification.levenberg_marquardt) and the
name it had in harness.diagnosis.large, in both of that name's forms."""

from __future__ import annotations

import numpy as np
import pytest

from harness.diagnosis import large
from identification.levenberg_marquardt import from_residual, levenberg_marquardt

START = np.array([-1.2, 1.0])


def _rosenbrock(x: np.ndarray) -> np.ndarray:
    return np.array([10 * (x[1] - x[0] ** 2), 1 - x[0]])


def _jacobian(x: np.ndarray) -> np.ndarray:
    return np.array([[-20 * x[0], 10.0], [-1.0, 0.0]])


_evaluate, _normal = from_residual(_rosenbrock, _jacobian)


def test_the_routine_reaches_the_minimum_of_the_rosenbrock_valley():
    """From the classical start (-1.2, 1) to the minimizer (1, 1) to 1e-8, cost to 1e-16."""
    v, r, it = levenberg_marquardt(_evaluate, _normal, START, max_iter=200)
    np.testing.assert_allclose(v, [1.0, 1.0], atol=1e-8)
    assert float(r @ r) < 1e-16 and 1 < it < 200


def test_bounds_keep_every_point_in_the_box_and_reach_its_minimum():
    """With x0 <= 0.5 every evaluated point is in the box, and the routine ends on the
    bound with the cost of the box's minimizer (0.5, 0.25), 0.25, to 1e-5 of it (a clipped
    step is not a projected one: near the bound it shrinks, measured 0.25 + 1.8e-6 at
    x1 = 0.25013)."""
    lo, hi = np.array([-2.0, -2.0]), np.array([0.5, 2.0])
    seen = []

    def evaluate(x):
        seen.append(x.copy())
        return _evaluate(x)

    v, r, _ = levenberg_marquardt(evaluate, _normal, np.clip(START, lo, hi), max_iter=200,
                                  bounds=(lo, hi))
    seen = np.array(seen)
    assert np.all(seen >= lo) and np.all(seen <= hi)
    assert v[0] == 0.5 and float(r @ r) == pytest.approx(0.25, rel=1e-5)


def test_no_trial_step_once_the_damping_reaches_mu_max():
    """A start damping at mu_max: the cost is evaluated once and the start returned; a
    rule with neither a count nor a ceiling on the trial steps is refused."""
    calls = []

    def evaluate(x):
        calls.append(x)
        return _evaluate(x)

    v, _, it = levenberg_marquardt(evaluate, _normal, START, max_iter=5, max_tries=None,
                                   mu=1e6, mu_max=1e6)
    assert len(calls) == 1 and it == 1 and np.array_equal(v, START)
    with pytest.raises(ValueError, match="max_tries or a finite mu_max"):
        levenberg_marquardt(_evaluate, _normal, START, max_iter=5, max_tries=None)


def test_the_old_name_takes_both_of_its_forms():
    """harness.diagnosis.large.levenberg_marquardt: the form before the 2026-12-22 first
    session, (fun, jac, v) -> (v, iterations), and the one since, (evaluate, normal, v) ->
    (v, state, iterations); both are the routine's steps, to the bit."""
    ref_v, ref_r, ref_it = levenberg_marquardt(_evaluate, _normal, START, max_iter=50)
    v, it = large.levenberg_marquardt(_rosenbrock, _jacobian, START, max_iter=50)
    assert np.array_equal(v, ref_v) and it == ref_it
    v, r, it = large.levenberg_marquardt(_evaluate, _normal, START, max_iter=50)
    assert np.array_equal(v, ref_v) and np.array_equal(r, ref_r) and it == ref_it
    # the old form's keywords
    v, it = large.levenberg_marquardt(_rosenbrock, _jacobian, START, max_iter=3, ftol=1e-10,
                                      max_tries=12)
    assert it == 3 and not np.array_equal(v, START)
    assert "levenberg_marquardt" in large.__all__
