"""Data evidence of dynamics the nominal realization lacks, and the estimate with them.

A mode at the noise floor that ERA does not realize leaves its energy in the data; the
realization's neighbouring poles absorb part of it and are pulled toward it, with the same
sign in every record (the truss at 5 % noise: 76.1, 77.1 Hz up and 80.8 Hz down toward the
lost 78.9 Hz mode, by 4-11 Monte Carlo sd; docs/uncertainty.md, "The cause, measured").
Replicates re-simulated from the nominal model cannot show that bias. Two steps here:

1. **residual peaks** (:func:`residual_peaks`): the residual of the nominal fit, Markov
   parameters minus the realization's, over the noise level estimated from it, is
   correlated with a damped complex exponential on a frequency grid (a matched filter:
   the energy of the residual's best one-pole fit at that frequency, summed over the
   ``p m`` channels, over its expectation under white noise). White noise gives 1 on
   average (a chi-square with ``2 p m`` degrees of freedom over ``2 p m``); a peak above
   ``max(PEAK_FLOOR, the level white noise exceeds with probability PEAK_ALPHA anywhere on
   the grid)`` is unmodelled dynamics. The filter uses the pole's exponential form, which
   the Hankel SVD does not, so it sees modes below the Hankel's noise floor.
2. **refit** (:func:`refit_with_peaks`): the Markov parameters are fitted by the nominal
   poles plus one pole per peak, by separable least squares (Golub & Pereyra 1973,
   variable projection; Kaufman's Jacobian, Levenberg-Marquardt steps by
   :func:`identification.levenberg_marquardt.levenberg_marquardt`), freeing the poles of
   the peaks and of the ``FREE_NEIGHBOURS`` nominal modes on each side of every peak and
   keeping the others at the nominal values (their columns projected out); residues are
   per channel (linear given the poles), each mode's shapes their rank-one part.

The refit's modes are an alternative estimate of the same data with the dynamics the
nominal lacks: :func:`identification.uncertainty.modal_intervals` (``unmodelled=True``)
widens an interval to contain it, as it does for the estimates at higher orders. Measured
(docs/uncertainty.md, "The unmodelled-dynamics term"): on the truss at 5 % the refit moves
the 61.1 Hz mode's error from +0.375 to +0.005 Hz and the 80.8 Hz mode's from -0.638 to
-0.107 Hz (trial 0), every neighbour of a lost mode to within 0.8 Monte Carlo sd (median
of 6 trials; ERA: 2.8-11 sd), and realizes the lost 65.6 and 78.9 Hz modes in 6 of 6
trials (63.1 Hz in 2); the 3-DOF and the chain at 1 % have no peak in any trial
(docs/studies/unmodelled_bias.py, interval_coverage.py --unmodelled).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
from scipy.stats import chi2

from .levenberg_marquardt import levenberg_marquardt
from .modal import ComplexModes
from .realization import DiscreteRealization, markov_parameters

#: A residual peak counts when its energy over the white-noise expectation exceeds this
#: (chosen on the truss at 5 % noise, trials 0-1: the lost modes' peaks are 5.4-10.9) ...
PEAK_FLOOR = 4.0
#: ... and the level white noise exceeds with this probability anywhere on the grid (a
#: Bonferroni bound over the grid's frequencies; it dominates for few channels: 10.8 for
#: one channel and 850 frequencies).
PEAK_ALPHA = 0.01
#: At most this many peaks, the largest first.
MAX_PEAKS = 6
#: Nominal modes freed in the refit on each side of every peak.
FREE_NEIGHBOURS = 2
#: The matched filter reads the record until its template has decayed by exp(-DECAY), the
#: refit until the slowest freed pole has decayed by exp(-REFIT_DECAY) (at least 4 samples
#: per basis column): beyond, the weak modes the refit is about carry nothing but noise.
DECAY = 8.0
REFIT_DECAY = 6.0
#: Levenberg-Marquardt iterations of the refit.
MAX_ITER = 10


def _standardized_residual(markov: np.ndarray, realization: DiscreteRealization,
                           sigma: np.ndarray, fit: np.ndarray | None = None) -> np.ndarray:
    n_mk = markov.shape[0]
    fit = markov_parameters(realization, n_mk) if fit is None else fit
    safe = np.where(sigma > 0, sigma, np.inf)
    return ((markov[1:] - fit[1:]) / safe[None]).reshape(n_mk - 1, -1)


def filter_energy(residual: np.ndarray, dt: float, freqs: np.ndarray, zeta: float,
                  chunks: int = 8) -> np.ndarray:
    """(F,) matched-filter energy of a standardized residual at each frequency.

    Parameters
    ----------
    residual : (K, P) residual over its noise sd per channel, samples k = 0, 1, ...
    dt : sampling interval, s.
    freqs : (F,) frequencies, Hz, increasing.
    zeta : damping ratio of the template ``exp(lam k dt)``.

    Returns
    -------
    ``sum_ch |g^H r_ch|^2 / (||g||^2 P)`` per frequency: 1 on average for white noise.
    """
    out = np.empty(freqs.size)
    for idx in np.array_split(np.arange(freqs.size), chunks):
        if idx.size == 0:
            continue
        w = 2 * np.pi * freqs[idx]
        k = int(min(residual.shape[0], np.ceil(DECAY / max(zeta * w[0] * dt, 1e-12))))
        lam = w * (-zeta + 1j * np.sqrt(max(1 - zeta**2, 0.0)))
        # the template z^k by a running product (a complex exponential per entry cost
        # twice the products below); |g^H r|^2 from two real products
        steps = np.empty((k, idx.size), dtype=complex)
        steps[0] = 1.0
        steps[1:] = np.exp(lam * dt)[None, :]
        g = np.cumprod(steps, axis=0)
        re, im = g.real.T @ residual[:k], g.imag.T @ residual[:k]
        out[idx] = (np.sum(re**2 + im**2, axis=1) / np.sum(np.abs(g) ** 2, axis=0)
                    / residual.shape[1])
    return out


def residual_peaks(markov: np.ndarray, realization: DiscreteRealization, modes: ComplexModes,
                   sigma: np.ndarray, fit: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray, float]:
    """Frequencies (Hz) and energies of the residual's peaks beyond the threshold, and
    the threshold (module docstring, step 1); largest first, at most ``MAX_PEAKS``.

    ``sigma`` (p, m): the noise sd per channel (``uncertainty.noise_level``); the template
    damping is the median of ``modes``'s. Grid: half the record's frequency resolution,
    up to 1.05 x the highest mode (below Nyquist). ``fit``: the realization's Markov
    parameters over the record, when the caller has them (computed here otherwise)."""
    n_mk, p, m = markov.shape
    dt = float(realization.dt)
    if modes.n_modes == 0 or n_mk < 8:
        return np.zeros(0), np.zeros(0), np.inf
    zeta = float(np.clip(np.median(-modes.lam.real / np.abs(modes.lam)), 1e-4, 0.5))
    df = 0.5 / ((n_mk - 1) * dt)
    top = min(1.05 * float(np.max(np.abs(modes.lam))) / (2 * np.pi), 0.5 / dt - df)
    freqs = np.arange(df, top, df)
    if freqs.size < 3:
        return np.zeros(0), np.zeros(0), np.inf
    e = filter_energy(_standardized_residual(markov, realization, sigma, fit), dt, freqs, zeta)
    dof = 2 * p * m
    thr = max(PEAK_FLOOR, float(chi2.ppf(1.0 - PEAK_ALPHA / freqs.size, dof)) / dof)
    inner = np.flatnonzero((e[1:-1] > e[:-2]) & (e[1:-1] >= e[2:]) & (e[1:-1] > thr)) + 1
    inner = inner[np.argsort(-e[inner])][:MAX_PEAKS]
    return freqs[inner], e[inner], thr


def _basis(lam: np.ndarray, dt: float, k: int) -> np.ndarray:
    g = np.exp(np.outer(np.arange(k), lam * dt))
    return np.hstack([g.real, g.imag])


def refit_with_peaks(markov: np.ndarray, realization: DiscreteRealization,
                     modes: ComplexModes, sigma: np.ndarray,
                     peaks_hz: np.ndarray) -> ComplexModes | None:
    """``modes`` refitted to ``markov`` with one extra pole per peak (module docstring,
    step 2): the nominal modes, those near a peak replaced by their refitted values (shapes
    scaled to the nominal's), then the extra modes. None without peaks or when the fit
    fails (a singular basis)."""
    peaks_hz = np.asarray(peaks_hz, dtype=float)
    if peaks_hz.size == 0 or modes.n_modes == 0:
        return None
    n_mk, p, m = markov.shape
    dt = float(realization.dt)
    n0 = modes.n_modes
    f0 = np.abs(modes.lam) / (2 * np.pi)
    zeta = float(np.clip(np.median(-modes.lam.real / np.abs(modes.lam)), 1e-4, 0.5))
    lam = np.concatenate([modes.lam, 2 * np.pi * peaks_hz * (-zeta + 1j * np.sqrt(1 - zeta**2))])
    free = set(range(n0, lam.size))
    for f in peaks_hz:
        below, above = np.flatnonzero(f0 < f), np.flatnonzero(f0 >= f)
        free.update(below[np.argsort(f - f0[below])][:FREE_NEIGHBOURS].tolist())
        free.update(above[np.argsort(f0[above] - f)][:FREE_NEIGHBOURS].tolist())
    free = np.array(sorted(free))
    fixed = np.setdiff1d(np.arange(lam.size), free)
    k = int(np.ceil(REFIT_DECAY / (np.min(-lam[free].real) * dt)))
    k = min(max(k, 8 * lam.size), n_mk - 1)
    if k <= 2 * lam.size:
        return None
    safe = np.where(sigma > 0, sigma, np.inf)
    y = (markov[1 : k + 1] / safe[None]).reshape(k, -1)
    qf = (sla.qr(_basis(lam[fixed], dt, k), mode="economic")[0] if fixed.size
          else np.zeros((k, 0)))
    yp = y - qf @ (qf.T @ y)
    nf = free.size
    scale = np.abs(lam[free])
    x0 = np.concatenate([lam[free].real / scale, lam[free].imag / scale])
    lo = np.concatenate([np.full(nf, -0.2), 0.97 * x0[nf:]])
    hi = np.concatenate([np.full(nf, -1e-5), 1.03 * x0[nf:]])
    x = np.clip(x0, lo, hi)
    steps = np.arange(k)[:, None]

    def factor(x: np.ndarray):
        b = _basis(scale * (x[:nf] + 1j * x[nf:]), dt, k)
        b -= qf @ (qf.T @ b)
        q, r = sla.qr(b, mode="economic")
        qty = q.T @ yp
        return q, qty, sla.solve_triangular(r, qty)

    def residual(q, qty) -> np.ndarray:
        return (yp - q @ qty).ravel()

    def normal_equations(x, q, coef, res) -> tuple[np.ndarray, np.ndarray]:
        # Kaufman's Jacobian J_i = -P_perp (d B / d x_i) coef, as J^T J and J^T r: each
        # column is P_perp of a rank-two (K, P) matrix U_i V_i^T (U_i the derivative of one
        # pole's two basis columns, V_i their coefficients), so J^T J and J^T r are traces
        # of small products and J itself (K P x 2 nf) is never formed
        lam_x = scale * (x[:nf] + 1j * x[nf:])
        dg = steps * dt * np.exp(steps * (lam_x * dt)[None, :])
        d = np.concatenate([dg * scale[None, :], dg * (1j * scale)[None, :]], axis=1)
        u = np.stack([d.real, d.imag], axis=-1).reshape(k, 4 * nf)
        v = np.stack([coef[:nf], coef[nf:]], axis=-1)          # (nf, P, 2)
        v = np.concatenate([v, v], axis=0).transpose(1, 0, 2).reshape(-1, 4 * nf)
        pu = u - qf @ (qf.T @ u)
        pu -= q @ (q.T @ pu)
        hess = ((u.T @ pu) * (v.T @ v)).reshape(2 * nf, 2, 2 * nf, 2).sum(axis=(1, 3))
        r_mat = res.reshape(k, -1)
        grad = -np.sum((u.T @ r_mat) * v.T, axis=1).reshape(2 * nf, 2).sum(axis=1)
        return hess, grad

    def evaluate(x: np.ndarray):
        q, qty, coef = factor(x)
        res = residual(q, qty)
        return float(res @ res), (q, coef, res)

    def normal(x: np.ndarray, state) -> tuple[np.ndarray, np.ndarray]:
        q, coef, res = state
        return normal_equations(x, q, coef, res)

    try:
        with np.errstate(all="ignore"):
            x, _, _ = levenberg_marquardt(evaluate, normal, x, max_iter=MAX_ITER, ftol=1e-8,
                                          max_tries=None, mu_max=1e6, bounds=(lo, hi))
            lam_f = lam.copy()
            lam_f[free] = scale * (x[:nf] + 1j * x[nf:])
            full = np.linalg.lstsq(_basis(lam_f, dt, k), y, rcond=None)[0]
    except (np.linalg.LinAlgError, ValueError):
        return None
    if not np.all(np.isfinite(full)):
        return None
    q_all = lam_f.size
    residues = (full[:q_all] - 1j * full[q_all:]) * sigma.ravel()[None, :] / 2
    lam_a, b_a, c_a = modes.lam.copy(), modes.b.copy(), modes.c.copy()
    ex_lam, ex_b, ex_c = [], [], []
    for j in free:
        # y_k = 2 Re(c b_d^T z^(k-1)): the rank-one part of the (p, m) residue
        u, s, vh = np.linalg.svd(residues[j].reshape(p, m))
        c = u[:, 0] * np.sqrt(s[0])
        zj = np.exp(lam_f[j] * dt)
        b = (lam_f[j] / (zj - 1)) * np.sqrt(s[0]) * vh[0]  # ZOH, as complex_modes_discrete
        if j < n0:
            beta = np.vdot(c, modes.c[:, j]) / max(np.vdot(c, c).real, 1e-300)
            lam_a[j], b_a[j], c_a[:, j] = lam_f[j], b / beta, c * beta
        else:
            ex_lam.append(lam_f[j])
            ex_b.append(b)
            ex_c.append(c)
    return ComplexModes(lam=np.concatenate([lam_a, ex_lam]).astype(complex),
                        b=np.vstack([b_a] + [v[None] for v in ex_b]),
                        c=np.hstack([c_a] + [v[:, None] for v in ex_c]), d=modes.d)


def unmodelled_refit(markov: np.ndarray, realization: DiscreteRealization,
                     modes: ComplexModes, sigma: np.ndarray,
                     fit: np.ndarray | None = None) -> ComplexModes | None:
    """:func:`refit_with_peaks` at :func:`residual_peaks`'s peaks; None without any
    (``fit`` as in :func:`residual_peaks`)."""
    peaks, _, _ = residual_peaks(markov, realization, modes, sigma, fit)
    return refit_with_peaks(markov, realization, modes, sigma, peaks)
