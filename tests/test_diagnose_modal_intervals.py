"""90 % intervals of the diagnosis model's frequencies and damping ratios (issue 14 item 7:
the modal before/after with intervals)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import harness
import scenes
from harness.diagnosis import diagnose
from harness.diagnosis.fit import parameter_covariance, parameter_std


def test_covariance_of_a_linear_regression_is_s2_inverse_normal_matrix():
    """Reference value: for y = J theta + e, s^2 (J^T J)^-1 with s^2 = SSE / (n - k)."""
    rng = np.random.default_rng(0)
    jac = rng.standard_normal((200, 4)) * np.array([1.0, 1e3, 1e-4, 7.0])  # badly scaled
    sse, n = 3.7, 200
    expected = sse / (n - 4) * np.linalg.inv(jac.T @ jac)
    np.testing.assert_allclose(parameter_covariance(jac, sse, n), expected, rtol=1e-9)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 6), st.booleans())
def test_parameter_std_is_the_covariance_diagonal(seed, k, deficient):
    """parameter_std is sqrt(diag) of parameter_covariance, NaN for the same undetermined
    parameters (a duplicated column makes both copies undetermined)."""
    rng = np.random.default_rng(seed)
    jac = rng.standard_normal((50, k))
    if deficient:
        jac[:, -1] = jac[:, 0]
    std = parameter_std(jac, 1.0, 50)
    cov = parameter_covariance(jac, 1.0, 50)
    np.testing.assert_array_equal(np.isnan(std), np.isnan(np.diag(cov)))
    ok = ~np.isnan(std)
    np.testing.assert_allclose(std[ok], np.sqrt(np.diag(cov))[ok], rtol=1e-12)
    if deficient:
        assert np.isnan(std[0]) and np.isnan(std[-1])


def test_diagnosis_modal_before_after_carry_intervals_around_the_estimates():
    """A clean 3-DOF record: before and after hold one [lo, hi] per mode for the frequency
    and the damping ratio, each containing the fitted value; the pinned keys are kept."""
    exp = harness.simulate_experiment(scenes.load("spring_mass_3dof"), noise=0.01, seed=3)
    out = diagnose(exp).as_dict()
    for key in ("nrmse_before", "nrmse_after", "noise_floor", "consistent_with_noise",
                "effects", "trials"):
        assert key in out
    for when in ("before", "after"):
        m = out["modal"][when]
        for value, ci in (("frequency_hz", "frequency_hz_ci90"),
                          ("damping_ratio", "damping_ratio_ci90")):
            assert len(m[ci]) == len(m[value]) == 3
            for v, (lo, hi) in zip(m[value], m[ci], strict=True):
                assert lo < v < hi


def test_diagnosis_frequency_intervals_cover_the_normal_modes():
    """Coverage on 40 clean 3-DOF records at 1 % (seeds 200-239): the intervals of the
    normal-mode frequencies and modal damping ratios contain the truth in 85-95 % of the
    120 mode-records, within their Monte Carlo error (CLI records of the same seeds: 0.93
    and 0.88)."""
    t = scenes.load("spring_mass_3dof").truth()
    f_true = np.sqrt(t.omega2) / (2 * np.pi)
    z_true = np.diag(t.Xi) / (2 * np.sqrt(t.omega2))
    hit_f = hit_z = 0
    for seed in range(200, 240):
        exp = harness.simulate_experiment(scenes.load("spring_mass_3dof"), noise=0.01,
                                          seed=seed)
        m = diagnose(exp).as_dict()["modal"]["before"]
        for k in range(3):
            lo, hi = m["frequency_hz_ci90"][k]
            hit_f += lo <= f_true[k] <= hi
            lo, hi = m["damping_ratio_ci90"][k]
            hit_z += lo <= z_true[k] <= hi
    assert 0.80 <= hit_f / 120 <= 0.98 and 0.80 <= hit_z / 120 <= 0.98, (hit_f, hit_z)
