"""The FRF route recovers exact (periodic) Markov parameters of simulated structures.

Reference values: the exact ZOH model (see ``test_okid.py``), its discrete frequency response
``H(z) = D + C (z I - A)^-1 B`` at ``z = exp(2 pi i l / P)``, and its periodic pulse response
``h_P[k] = sum_j h[k + j P]``, which in closed form is the pulse response of
``(A, (I - A^P)^-1 B, C, D + C A^(P-1) (I - A^P)^-1 B)``.
"""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from identification.errors import IdentificationError
from identification.frf import (
    correct_wraparound,
    h1_estimate,
    impulse_invariant_to_zoh,
    markov_from_frf,
    markov_from_periodic,
)
from identification.realization import DiscreteRealization, markov_parameters

# The structure builders live in test_okid.py; load it by path so this works whatever the
# pytest import mode (test modules are not a package here).
_spec = importlib.util.spec_from_file_location(
    "_okid_test_helpers", Path(__file__).with_name("test_okid.py")
)
_helpers = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_helpers)
mdof_structure, zoh, simulate, rel_err, truss = (
    _helpers.mdof_structure,
    _helpers.zoh,
    _helpers.simulate,
    _helpers.rel_err,
    _helpers.truss,
)


def periodic_realization(r: DiscreteRealization, period: int) -> DiscreteRealization:
    """The realization whose pulse response is h_P (closed form of the wrap-around)."""
    a_p1 = np.linalg.matrix_power(r.A, period - 1)
    b_p = np.linalg.solve(np.eye(r.order) - r.A @ a_p1, r.B)
    return dataclasses.replace(r, B=b_p, D=r.D + r.C @ a_p1 @ b_p)


def discrete_frf(r: DiscreteRealization, period: int) -> np.ndarray:
    """H(exp(2 pi i l / P)) at lines l = 0 .. P // 2, shape (L, p, m)."""
    z = np.exp(2j * np.pi * np.arange(period // 2 + 1) / period)
    eye = np.eye(r.order)
    return np.stack([r.D + r.C @ np.linalg.solve(zl * eye - r.A, r.B) for zl in z])


def steady_state(r: DiscreteRealization, u_period: np.ndarray, n_periods: int):
    """Input repeated n_periods times and the exact periodic steady-state response."""
    period = u_period.shape[0]
    x = np.zeros(r.order)
    for k in range(period):
        x = r.A @ x + r.B @ u_period[k]
    x0 = np.linalg.solve(np.eye(r.order) - np.linalg.matrix_power(r.A, period), x)
    u = np.tile(u_period, (n_periods, 1))
    return u, simulate(r, u, x0)


def noise_records(r: DiscreteRealization, period: int, n_records: int, n_periods: int, seed: int):
    """Experiments with independent periodic white noise on every input, in steady state."""
    rng = np.random.default_rng(seed)
    m = r.B.shape[1]
    return [steady_state(r, rng.standard_normal((period, m)), n_periods) for _ in range(n_records)]


def three_dof(
    quantity: str = "displacement", seed: int = 3, mass_damping: float = 1.0
) -> DiscreteRealization:
    s = mdof_structure(3, 1, np.array([0]), seed=seed, quantity=quantity, mass_damping=mass_damping)
    return zoh(s, 0.02)


def test_truss_periodic_noise_two_experiments_exact_markov():
    # MIMO (2 inputs, 18 outputs): two experiments with independent periodic white noise.
    # P dt = 40.96 s; the slowest decay rate is 0.645 1/s, so the wrap-around is exp(-26).
    r = truss("acceleration")
    period = 4096
    res = markov_from_periodic(noise_records(r, period, 2, 2, seed=20), period=period, dt=r.dt)
    assert res.markov.shape == (period, 18, 2)
    assert res.period == period and res.dt == r.dt and not res.band_limited
    assert res.estimate is not None and res.estimate.excited.all()
    assert res.estimate.n_averages == 4
    assert np.nanmin(res.estimate.coherence) > 1 - 1e-9
    h_p = markov_parameters(periodic_realization(r, period), period)
    assert rel_err(res.markov, h_p) < 1e-9
    assert rel_err(res.markov[:1000], markov_parameters(r, 1000)) < 1e-6
    np.testing.assert_allclose(res.freqs_hz[-1], 1 / (2 * r.dt))


def test_h1_equals_exact_discrete_frf():
    # Also with inputs in very different units: excitation is judged on unit-power inputs.
    r = truss("displacement")
    period = 1024
    records = noise_records(r, period, 3, 1, seed=21)
    est = h1_estimate(records, None, period, dt=r.dt)
    exact = discrete_frf(r, period)
    assert np.max(np.abs(est.frf - exact)) < 1e-9 * np.max(np.abs(exact))
    kilo = np.diag([1e3, 1e-3])
    scaled = h1_estimate([(u @ kilo, y) for u, y in records], period=period, dt=r.dt)
    assert scaled.excited.all()
    assert np.max(np.abs(scaled.frf @ kilo - exact)) < 1e-9 * np.max(np.abs(exact))
    np.testing.assert_allclose(est.freqs_hz, np.arange(513) / (period * r.dt))


def test_siso_transient_discarded():
    # From rest: the start-up transient decays by at least exp(-0.5 * 20.48) per period, so
    # discarding 3 periods leaves round-off; without discarding, the first period's transient
    # leaks into the estimate.
    r = three_dof()
    period = 1024
    u_p = np.random.default_rng(22).standard_normal((period, 1))
    u = np.tile(u_p, (6, 1))
    y = simulate(r, u)
    h_p = markov_parameters(periodic_realization(r, period), period)
    good = markov_from_periodic(u, y, period, discard_periods=3, dt=r.dt)
    assert rel_err(good.markov, h_p) < 1e-9
    assert good.estimate.output_nonperiodicity < 1e-9
    assert good.estimate.input_nonperiodicity < 1e-15
    leaky = markov_from_periodic(u, y, period, dt=r.dt)
    assert rel_err(leaky.markov, h_p) > 1e-6
    assert leaky.estimate.output_nonperiodicity > 1e-6


def test_band_limited_multisine_is_zero_filled_exact_frf():
    r = three_dof("acceleration")
    period = 1024
    lines = np.arange(10, 101)
    rng = np.random.default_rng(23)
    spectrum = np.zeros(period // 2 + 1, dtype=complex)
    spectrum[lines] = np.exp(2j * np.pi * rng.uniform(size=lines.size))
    u_p = np.fft.irfft(spectrum, n=period)[:, None]
    u, y = steady_state(r, u_p, 2)
    res = markov_from_periodic(u, y, period, dt=r.dt)
    assert res.band_limited
    assert np.array_equal(np.flatnonzero(res.used), lines)
    band = np.zeros_like(discrete_frf(r, period))
    band[lines] = discrete_frf(r, period)[lines]
    expected = np.fft.irfft(band, n=period, axis=0)
    assert rel_err(res.markov, expected) < 1e-9
    # A coarser result grid for a low band: lines above 1/(2 markov_dt) are dropped, the IFFT
    # is 1/4 as long and samples the same band-limited sequence, 4 times larger (a pulse held
    # 4 times longer).
    coarse = markov_from_periodic(u, y, period, dt=r.dt, markov_dt=4 * r.dt)
    assert coarse.period == period // 4 and coarse.dt == 4 * r.dt
    assert rel_err(coarse.markov, 4 * expected[::4]) < 1e-9
    # band_hz zeroes lines outside the band even where the input has power.
    band_hz = (20 / (period * r.dt), 50 / (period * r.dt))
    narrow = markov_from_periodic(u, y, period, dt=r.dt, band_hz=band_hz)
    assert np.array_equal(np.flatnonzero(narrow.used), np.arange(20, 51))


def test_markov_from_frf_uniform_lines_to_nyquist():
    # An FRF given at uniform lines 0 .. f_max (here 0.025 Hz to 25 Hz): dt = 1 / (2 f_max),
    # record length T = 1 / df, IFFT length P = 2 f_max / df.
    r = zoh(mdof_structure(4, 2, np.array([0, 1, 3]), seed=9, quantity="acceleration"), 0.02)
    period = 2000
    h = discrete_frf(r, period)
    freqs = np.arange(h.shape[0]) / (period * r.dt)
    res = markov_from_frf(freqs, h)
    assert res.period == period
    np.testing.assert_allclose(res.dt, r.dt, rtol=1e-12)
    assert not res.band_limited
    assert rel_err(res.markov, markov_parameters(periodic_realization(r, period), period)) < 1e-9
    same = markov_from_frf(freqs, h, dt=r.dt, n_markov=300)
    np.testing.assert_allclose(same.markov, res.markov[:300], rtol=0, atol=1e-14)
    # Lines missing below the first given one are zero-filled: band-limited.
    no_dc = markov_from_frf(freqs[1:], h[1:])
    assert no_dc.band_limited and not no_dc.used[0] and no_dc.used[1:].all()
    # Zero padding to half the interval doubles the IFFT length; lines above 25 Hz are empty.
    padded = markov_from_frf(freqs, h, dt=r.dt / 2)
    assert padded.period == 2 * period and padded.band_limited
    assert not padded.used[period // 2 + 1 :].any()


def test_correct_wraparound_recovers_exact_input_matrix():
    # ERA on h_P[0 .. n] (n < P) returns A, C exactly and B_P, D_P; here the realization ERA
    # would return is built in closed form and checked against the FRF route's h_P.
    r = three_dof("acceleration", seed=10, mass_damping=0.0)
    period = 256  # 5.12 s, lightly damped: the pulse response is far from decayed
    res = markov_from_frf(np.arange(period // 2 + 1) / (period * r.dt), discrete_frf(r, period))
    wrapped = periodic_realization(r, period)
    assert rel_err(markov_parameters(wrapped, period), res.markov) < 1e-9
    assert rel_err(res.markov, markov_parameters(r, period)) > 1e-3
    fixed = correct_wraparound(wrapped, period)
    np.testing.assert_allclose(fixed.B, r.B, rtol=0, atol=1e-10 * np.abs(r.B).max())
    np.testing.assert_allclose(fixed.D, r.D, rtol=0, atol=1e-10 * np.abs(r.D).max())
    assert fixed.A is wrapped.A and fixed.dt == r.dt


def test_continuous_frf_gives_impulse_invariant_markov_and_converts_to_zoh():
    # A continuous-time receptance sampled at lines 0 .. f_max, modes below 15 Hz, Nyquist 25 Hz:
    # the IFFT is dt h_c(k dt) up to the aliased FRF tails (~1/f^2 here, below 1 %).
    s = mdof_structure(2, 1, np.array([0]), seed=3)
    dt, period = 0.02, 4096
    f = np.arange(period // 2 + 1) / (period * dt)
    eye = np.eye(4)
    h_c = np.stack([s.C @ np.linalg.solve(2j * np.pi * fl * eye - s.A, s.B) + s.D for fl in f])
    res = markov_from_frf(f, h_c)
    r = zoh(s, dt)
    ii = dataclasses.replace(r, B=dt * r.A @ s.B, D=s.D + dt * s.C @ s.B / 2)
    # Lags 1 .. 299; lag 0 collects the most aliasing (here 5 % of the peak).
    k = slice(1, 300)
    assert rel_err(res.markov[k], markov_parameters(ii, 300)[k]) < 1e-2
    assert rel_err(res.markov[k], markov_parameters(r, 300)[k]) > 0.1  # not the ZOH convention
    # The exact impulse-invariant realization converts to the exact ZOH one.
    back = impulse_invariant_to_zoh(ii)
    np.testing.assert_allclose(back.B, r.B, rtol=0, atol=1e-12 * np.abs(r.B).max())
    np.testing.assert_allclose(back.D, r.D, rtol=0, atol=1e-12)
    a_c = mdof_structure(3, 2, np.array([0, 2]), seed=4, quantity="acceleration")
    acc = zoh(a_c, dt)
    ii_acc = dataclasses.replace(acc, B=dt * acc.A @ a_c.B, D=a_c.D + dt * a_c.C @ a_c.B / 2)
    back = impulse_invariant_to_zoh(ii_acc)
    np.testing.assert_allclose(back.B, acc.B, rtol=0, atol=1e-12 * np.abs(acc.B).max())
    np.testing.assert_allclose(back.D, acc.D, rtol=0, atol=1e-12 * np.abs(acc.D).max())


def test_output_noise_averages_out_over_periods():
    r = three_dof()
    period = 512
    u_p = np.random.default_rng(24).standard_normal((period, 1))
    u, y = steady_state(r, u_p, 64)
    noise = 0.05 * y.std() * np.random.default_rng(25).standard_normal(y.shape)
    exact = markov_parameters(periodic_realization(r, period), period)
    errs = []
    for n in (4, 64):
        res = markov_from_periodic(u, y + noise, period, n_periods=n, dt=r.dt)
        errs.append(rel_err(res.markov, exact))
        assert np.nanmax(res.estimate.coherence) < 1.0
    assert errs[1] < errs[0] / 2  # about sqrt(16) = 4 times smaller


# ---- bad input: IdentificationError naming the problem and the fix ----------------------------


def test_error_mimo_single_periodic_record_needs_experiments():
    r = truss()
    u_p = np.random.default_rng(26).standard_normal((256, 2))
    u, y = steady_state(r, u_p, 3)
    with pytest.raises(IdentificationError, match="at least 2 experiments.*list of records"):
        h1_estimate(u, y, 256)


def test_error_periodic_inputs_bad():
    r = three_dof()
    u_p = np.random.default_rng(27).standard_normal((128, 1))
    u, y = steady_state(r, u_p, 2)
    with pytest.raises(IdentificationError, match="2 complete period.*record longer"):
        h1_estimate(u, y, 128, discard_periods=2)
    with pytest.raises(IdentificationError, match="2 complete period"):
        h1_estimate(u, y, 128, n_periods=3)
    with pytest.raises(IdentificationError, match="channel\\(s\\) \\[0\\] are identically zero"):
        h1_estimate(np.zeros_like(u), y, 128)
    with pytest.raises(IdentificationError, match="period must be an integer >= 2"):
        h1_estimate(u, y, 1)
    with pytest.raises(IdentificationError, match="period .* is required"):
        h1_estimate(u, y)
    with pytest.raises(IdentificationError, match="samples but y has"):
        h1_estimate(u, y[:-1], 128)
    bad = y.copy()
    bad[5] = np.nan
    with pytest.raises(IdentificationError, match="non-finite"):
        h1_estimate(u, bad, 128)
    with pytest.raises(IdentificationError, match="n_markov=200 exceeds"):
        markov_from_periodic(u, y, 128, 200)
    with pytest.warns(UserWarning, match="not periodic with period 100"):
        h1_estimate(u, y, 100)


def test_error_markov_from_frf_bad_lines():
    h = np.ones((11, 1, 1), dtype=complex)
    f = np.arange(11.0)
    with pytest.raises(IdentificationError, match="uniformly spaced"):
        markov_from_frf(np.r_[f[:5], f[5:] + 0.1], h)
    with pytest.raises(IdentificationError, match="not a non-negative multiple"):
        markov_from_frf(f + 0.5, h)
    with pytest.raises(IdentificationError, match="reshape a single FRF"):
        markov_from_frf(f, h[:, 0, 0])
    with pytest.raises(IdentificationError, match="reshape"):
        markov_from_frf(f[:-1], h)
    bad = h.copy()
    bad[3] = np.inf
    with pytest.raises(IdentificationError, match="non-finite.*line 3"):
        markov_from_frf(f, bad)
    with pytest.raises(IdentificationError, match="does not fit the line spacing"):
        markov_from_frf(f, h, dt=0.03)
    with pytest.raises(IdentificationError, match="exceeds the IFFT length 20"):
        markov_from_frf(f, h, n_markov=21)
    with pytest.raises(IdentificationError, match="1-D array"):
        markov_from_frf(f + 1j, h)
