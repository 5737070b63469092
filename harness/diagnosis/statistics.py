"""Is the residual noise? The noise floor, the Ljung-Box and F tests, NRMSE, BIC, and the
modal error against a truth record (scoring only)."""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg
import scipy.stats

from harness.config.diagnosis import DEFAULT, DiagnosisConfig
from harness.data.experiment import Experiment

from .fit import Fit
from .model import ModalModel
from .records import Data


def band_start(d: Data, mm: ModalModel, *, config: DiagnosisConfig = DEFAULT) -> float:
    """Frequency (Hz) above which the residual of ``mm`` on ``d`` is read as noise: a
    multiple of the highest mode, clipped to a band of the Nyquist frequency."""
    f_max = float(np.sqrt(np.max(np.abs(mm.omega2)))) / (2 * np.pi)
    nyq = 0.5 / d.dt
    lo, hi = config.band_start_nyquist
    return min(max(config.band_start_modes * f_max, lo * nyq), hi * nyq)


def noise_floor(d: Data, f: Fit, *, config: DiagnosisConfig = DEFAULT) -> np.ndarray:
    """(p,) noise std per channel (relative to the channel RMS): periodic records, from
    the spread over periods; otherwise from the flat top of the weighted residual
    periodogram."""
    if d.noise_var is not None:
        return np.sqrt(d.noise_var)
    r = f.residual * d.weight
    N = r.shape[1]
    P = np.abs(np.fft.rfft(r - r.mean(axis=1, keepdims=True), axis=1)) ** 2 / N
    freqs = np.fft.rfftfreq(N, d.dt)
    band = freqs >= band_start(d, f.model, config=config)
    if band.sum() < config.min_floor_lines:
        band = freqs >= 0.75 * freqs[-1]
    # the periodogram of white noise is sigma^2 * Exp(1): its median is sigma^2 ln 2
    med = np.median(P[:, band], axis=(0, 1))
    return np.sqrt(med / math.log(2))


def ljung_box(r: np.ndarray, lags: int = DEFAULT.lb_lags) -> float:
    """Pooled Ljung-Box p-value over every (test, channel) series of (B, N, p) residuals."""
    B, N, p = r.shape
    x = r - r.mean(axis=1, keepdims=True)
    den = np.sum(x**2, axis=1)
    q = np.zeros((B, p))
    for k in range(1, lags + 1):
        rho = np.sum(x[:, k:] * x[:, :-k], axis=1) / np.where(den > 0, den, 1)
        q += rho**2 / (N - k)
    q *= N * (N + 2)
    return float(scipy.stats.chi2.sf(q.sum(), B * p * lags))


def nrmse(d: Data, r: np.ndarray) -> tuple[np.ndarray, float]:
    """Per-channel RMS(residual)/RMS(measurement) (RMS over tests) and the RMS over channels."""
    per = np.sqrt(np.mean((r * d.weight) ** 2, axis=(0, 1)))
    return per, float(np.sqrt(np.mean(per**2)))


def bic(f: Fit, n_obs: int) -> float:
    """Bayesian information criterion of ``f`` on ``n_obs`` observations (Gaussian errors)."""
    return n_obs * math.log(max(f.sse, 1e-300) / n_obs) + f.n_params * math.log(n_obs)


def noise_f_test(d: Data, f: Fit) -> float:
    """p-value of "the residual is the averaging noise" (periodic records): the residual
    variance per degree of freedom over the noise variance from the spread over periods,
    an F(n_obs - n_params, noise_dof) ratio."""
    dof1 = max(d.n_obs - f.n_params, 1)
    # the noise of each channel's band, in the residual's (weighted) units
    expected = float(np.sum(d.noise_var)) * d.y.shape[0] * (d.y.shape[1] - d.start)
    ratio = f.sse / expected * d.n_obs / dof1
    return float(scipy.stats.f.sf(ratio, dof1, d.noise_dof))


def consistent(d: Data, f: Fit, *,
               config: DiagnosisConfig = DEFAULT) -> tuple[bool, float, float, float]:
    """(consistent, NRMSE, noise floor, p-value of the noise test): Ljung-Box whiteness,
    or for periodic records the F test against the noise measured over periods (their
    noise need not be white, and band-limiting colours it)."""
    _, overall = nrmse(d, f.residual)
    floor = noise_floor(d, f, config=config)
    floor_overall = float(np.sqrt(np.mean(floor**2)))
    p = (ljung_box(f.residual * d.weight, config.lb_lags) if d.noise_var is None
         else noise_f_test(d, f))
    ok = p > config.lb_alpha and overall <= config.floor_ratio * floor_overall
    return ok, overall, floor_overall, p


def truth_error(exp: Experiment, mm: ModalModel) -> dict | None:
    """Frequency, damping and Xi errors of ``mm`` against the truth record (None if absent).
    Scoring only: nothing the diagnosis decides reads it."""
    tr = exp.truth
    if tr is None:
        return None
    w2, Phi = scipy.linalg.eigh(tr.K, tr.M)
    if len(w2) != mm.n:
        return {"note": f"model has {mm.n} modes, truth {len(w2)}"}
    Xi_t = Phi.T @ tr.D @ Phi
    # sign gauge: each mode positive at the first input
    s_t = np.sign((tr.B.T @ Phi)[0])
    s_t[s_t == 0] = 1
    Xi_t = Xi_t * np.outer(s_t, s_t)
    order = np.argsort(mm.omega2)
    s_m = np.sign(mm.phi_u[0][order])
    s_m[s_m == 0] = 1
    Xi_m = mm.Xi[np.ix_(order, order)] * np.outer(s_m, s_m)
    w_t, w_m = np.sqrt(w2), np.sqrt(np.abs(mm.omega2[order]))
    z_t, z_m = np.diag(Xi_t) / (2 * w_t), np.diag(Xi_m) / (2 * w_m)
    return {"frequency_rel_max": float(np.max(np.abs(w_m / w_t - 1))),
            "damping_ratio_abs_max": float(np.max(np.abs(z_m - z_t))),
            "xi_rel": float(np.linalg.norm(Xi_m - Xi_t) / np.linalg.norm(Xi_t))}


__all__ = ["band_start", "bic", "consistent", "ljung_box", "noise_f_test", "noise_floor",
           "nrmse", "truth_error"]
