"""The unmodelled-dynamics term of the intervals (identification.residual_refit)."""

from __future__ import annotations

import dataclasses

import numpy as np
from systems import paper_system

import identification as idn
from identification.residual_refit import refit_with_peaks, residual_peaks
from identification.uncertainty import modal_intervals, noise_level

DT = 0.1
N_MARKOV = 200
KW = dict(rows=40, cols=120)


def _noisy(mk: np.ndarray, frac: float, seed: int) -> np.ndarray:
    rms = np.sqrt(np.mean(mk[1:] ** 2, axis=0, keepdims=True))
    out = mk + frac * rms * np.random.default_rng(seed).standard_normal(mk.shape)
    out[0] = mk[0]
    return out


def _without_middle_mode(mk: np.ndarray) -> idn.EraResult:
    """ERA at 4 states of the paper system's Markov parameters without its 0.336 Hz mode
    (its modal input rows zeroed in the exact 6-state realization): a nominal model that
    lacks a mode between two it has."""
    r6 = idn.era(mk, dt=DT, order=6, **KW)
    z, w = np.linalg.eig(np.asarray(r6.A))
    lam = np.log(z.astype(complex)) / DT
    keep = np.ones(z.size)
    keep[np.argsort(np.abs(np.abs(lam) / (2 * np.pi) - 0.336))[:2]] = 0.0
    b = (w @ (keep[:, None] * np.linalg.solve(w, np.asarray(r6.B)))).real
    sub = idn.markov_parameters(dataclasses.replace(r6, B=b), mk.shape[0])
    return idn.era(sub, dt=DT, order=4, **KW)


def test_no_residual_peak_when_the_model_has_every_mode():
    """ERA at the true order on 1 % noise: the residual is the noise, no peak (5 seeds)."""
    mk = paper_system().markov(DT, N_MARKOV)
    for seed in range(5):
        x = _noisy(mk, 0.01, seed)
        r = idn.era(x, dt=DT, order=6, **KW)
        peaks, _, thr = residual_peaks(x, r, idn.complex_modes_discrete(r), noise_level(x, r))
        assert peaks.size == 0 and thr >= 4.0


def _markov_of(modes: idn.ComplexModes, n: int) -> np.ndarray:
    """(n, p, m) pulse response of complex modes under ZOH: 2 Re sum c b_d^T z^(k-1)."""
    z = np.exp(modes.lam * DT)
    bd = ((z - 1) / modes.lam)[:, None] * modes.b
    out = np.zeros((n, modes.c.shape[0], bd.shape[1]))
    for k in range(1, n):
        out[k] = 2 * np.real((modes.c * z ** (k - 1)) @ bd)
    return out


def test_the_refit_finds_the_missing_mode_and_explains_the_data():
    """A nominal model without the 0.336 Hz mode: the residual peaks there (within 5 %),
    and the refit with a pole at the peak has a mode within 5 % of it and leaves less
    than half the nominal model's residual."""
    sysm = paper_system()
    mk = sysm.markov(DT, N_MARKOV)
    lam = np.linalg.eigvals(sysm.continuous().A)
    lam = lam[lam.imag > 0]
    f_exact = np.sort(np.abs(lam) / (2 * np.pi))
    x = _noisy(mk, 0.005, 0)
    r = _without_middle_mode(mk)
    cm = idn.complex_modes_discrete(r)
    sigma = noise_level(x, r)
    peaks, energy, thr = residual_peaks(x, r, cm, sigma)
    assert peaks.size >= 1 and np.min(np.abs(peaks - f_exact[1])) < 0.05 * f_exact[1]
    assert np.all(energy > thr)
    alt = refit_with_peaks(x, r, cm, sigma, peaks)
    f_alt = np.abs(alt.lam) / (2 * np.pi)
    assert alt.n_modes == cm.n_modes + peaks.size
    assert np.min(np.abs(f_alt[cm.n_modes:] - f_exact[1])) < 0.05 * f_exact[1]
    res_nom = np.sum((x[1:] - idn.markov_parameters(r, N_MARKOV)[1:]) ** 2)
    res_alt = np.sum((x[1:] - _markov_of(alt, N_MARKOV)[1:]) ** 2)
    assert res_alt < 0.5 * res_nom


def test_the_unmodelled_term_only_widens_and_spans_the_refit():
    """modal_intervals(unmodelled=True) contains the intervals without the term and every
    refitted frequency further than the replicates' spread from the estimate; on a model
    with every mode (no peak) the term changes nothing."""
    mk = paper_system().markov(DT, N_MARKOV)
    x = _noisy(mk, 0.005, 0)
    r = _without_middle_mode(mk)
    kw = dict(n_boot=12, seed=0, realization=r, **KW)
    wide = modal_intervals(x, DT, 4, {0: 1}, unmodelled=True, **kw)
    base = modal_intervals(x, DT, 4, {0: 1}, **kw)
    for lo, hi, lo0, hi0 in ((wide.freq_hz_lo, wide.freq_hz_hi, base.freq_hz_lo, base.freq_hz_hi),
                             (wide.zeta_lo, wide.zeta_hi, base.zeta_lo, base.zeta_hi),
                             (wide.xi_cbsi_lo, wide.xi_cbsi_hi, base.xi_cbsi_lo, base.xi_cbsi_hi)):
        have = np.isfinite(lo0)
        assert np.array_equal(have, np.isfinite(lo))
        assert np.all(lo[have] <= lo0[have]) and np.all(hi[have] >= hi0[have])
    cm = idn.complex_modes_discrete(r)
    sigma = noise_level(x, r)
    alt = refit_with_peaks(x, r, cm, sigma, residual_peaks(x, r, cm, sigma)[0])
    f_alt = np.abs(alt.lam[: cm.n_modes]) / (2 * np.pi)
    have = np.isfinite(base.freq_hz_lo)
    assert np.any(have)
    f_alt, lo, hi = f_alt[have], wide.freq_hz_lo[have], wide.freq_hz_hi[have]
    assert np.all((lo <= f_alt) & (f_alt <= hi))
    full = idn.era(_noisy(mk, 0.01, 1), dt=DT, order=6, **KW)
    kw = dict(n_boot=8, seed=0, realization=full, **KW)
    same = modal_intervals(_noisy(mk, 0.01, 1), DT, 6, {0: 1}, unmodelled=True, **kw)
    plain = modal_intervals(_noisy(mk, 0.01, 1), DT, 6, {0: 1}, **kw)
    assert np.array_equal(same.freq_hz_lo, plain.freq_hz_lo)
    assert np.array_equal(same.phi_y_hi, plain.phi_y_hi)
