"""Output-error least-squares fits of the modal model and its effects: the parameter layout,
the time-domain fit and the frequency-domain fit of a periodic record's linear model."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.optimize

from harness.config.diagnosis import DEFAULT, DiagnosisConfig
from harness.effects import registry
from harness.effects.base import FittedEffect

from .model import ModalModel, frequency_response, state_matrices
from .records import Data
from .simulate import simulate_model


@dataclass(frozen=True)
class Layout:
    """How the linear parameter vector maps onto a :class:`ModalModel`."""

    n: int
    p: int
    m: int
    tied: dict[int, int]  # input index -> output index sharing its mode-shape row
    residual: bool = False  # the model carries out-of-band residual terms
    xi_diagonal: bool = False  # Xi held diagonal (not identifiable: more modes than sensors)

    def xi_index(self) -> tuple[np.ndarray, np.ndarray]:
        """Indices of the fitted Xi entries (the diagonal, or the upper triangle)."""
        n = self.n
        return (np.arange(n), np.arange(n)) if self.xi_diagonal else np.triu_indices(n)

    def size(self) -> int:
        """Number of linear parameters."""
        return self.n + len(self.xi_index()[0]) + self.p * self.n + \
            (self.m - len(self.tied)) * self.n + (2 * self.p * self.m if self.residual else 0)

    def pack(self, mm: ModalModel) -> np.ndarray:
        """The parameter vector of ``mm``: omega2, Xi, phi_y, the untied phi_u, residuals."""
        iu = self.xi_index()
        free_u = [j for j in range(self.m) if j not in self.tied]
        extra = [mm.residual.ravel()] if self.residual else []
        return np.concatenate([mm.omega2, mm.Xi[iu], mm.phi_y.ravel(),
                               mm.phi_u[free_u].ravel(), *extra])

    def scales(self, mm: ModalModel, residual_scale: float = 1.0) -> np.ndarray:
        """Typical size of each packed parameter (the solver's ``x_scale``): |omega2|, the
        geometric mean of the two modes' diagonal damping for Xi entries, each mode's RMS
        shape for its shape entries. One scale for all would let a trust-region step of
        the size of omega2 (~1e3) move a mode shape of 0.03 (it did, on the F-16)."""
        iu = self.xi_index()
        xd = np.abs(np.diag(mm.Xi)) + 1e-6 * np.sqrt(np.abs(mm.omega2))
        col = np.sqrt(np.mean(np.vstack([mm.phi_y, mm.phi_u]) ** 2, axis=0)) + 1e-300
        free_u = [j for j in range(self.m) if j not in self.tied]
        parts = [np.abs(mm.omega2) + 1e-6 * np.max(np.abs(mm.omega2)),
                 np.sqrt(np.outer(xd, xd))[iu], np.tile(col, self.p),
                 np.tile(col, len(free_u))]
        if self.residual:
            parts.append(np.full(2 * self.p * self.m, residual_scale))
        return np.concatenate(parts)

    def unpack(self, v: np.ndarray) -> ModalModel:
        """The :class:`ModalModel` of parameter vector ``v``."""
        n, p, m = self.n, self.p, self.m
        k = 0
        omega2 = v[k : k + n]
        k += n
        Xi = np.zeros((n, n))
        iu = self.xi_index()
        Xi[iu] = v[k : k + len(iu[0])]
        Xi = Xi + np.triu(Xi, 1).T
        k += len(iu[0])
        phi_y = v[k : k + p * n].reshape(p, n)
        k += p * n
        phi_u = np.zeros((m, n))
        for j in range(m):
            if j in self.tied:
                phi_u[j] = phi_y[self.tied[j]]
            else:
                phi_u[j] = v[k : k + n]
                k += n
        residual = v[k : k + 2 * p * m].reshape(p, m, 2).copy() if self.residual else None
        return ModalModel(omega2.copy(), Xi, phi_y.copy(), phi_u, residual, self.xi_diagonal)


@dataclass(frozen=True)
class Fit:
    """A fitted model: modal model, effects, weighted residual, SSE, parameter std.

    ``residual`` and ``prediction`` are the scored part (:meth:`Data.project`); ``states``
    cover the whole simulated record."""

    model: ModalModel
    effects: tuple[FittedEffect, ...]
    residual: np.ndarray  # (B, Ns, p) measured - predicted (data units)
    prediction: np.ndarray
    states: np.ndarray
    sse: float  # weighted
    n_params: int
    jac: np.ndarray | None = None
    effect_std: tuple[dict[str, float], ...] = field(default_factory=tuple)


def effect_names(e: FittedEffect, p: int) -> tuple[str, ...]:
    """Names of the fitted parameters of ``e`` in a model of ``p`` outputs."""
    return registry.get(e.kind).parameter_names(e, p)


def effect_bounds(effects: Sequence[FittedEffect], p: int, dt: float, *,
                  config: DiagnosisConfig = DEFAULT) -> tuple[np.ndarray, np.ndarray]:
    """Physical (lo, hi) bounds of the effects' fitted parameters, in fit order."""
    lo, hi = [], []
    for e in effects:
        k = registry.get(e.kind)
        for name in k.parameter_names(e, p):
            a, b = k.bounds(name, dt, config)
            lo.append(a), hi.append(b)
    return np.array(lo, float), np.array(hi, float)


def effect_vector(effects: Sequence[FittedEffect], p: int) -> np.ndarray:
    """The effects' fitted parameters as one vector, in fit order."""
    return np.array([e.parameters[k] for e in effects for k in effect_names(e, p)], float)


def effects_from(v: np.ndarray, effects: Sequence[FittedEffect],
                 p: int) -> tuple[FittedEffect, ...]:
    """``effects`` with their fitted parameters replaced from vector ``v``."""
    out, k = [], 0
    for e in effects:
        names = effect_names(e, p)
        fitted = dict(zip(names, map(float, v[k : k + len(names)]), strict=True))
        # parameters that are not fitted (implicit sub-steps) are kept
        out.append(replace(e, parameters={**e.parameters, **fitted}))
        k += len(names)
    return tuple(out)


def layout(d: Data, mm: ModalModel) -> Layout:
    """The parameter layout of ``mm`` fitted to ``d``."""
    return Layout(mm.n, d.y.shape[-1], d.u.shape[-1], d.tied, mm.residual is not None,
                  mm.xi_diagonal)


def evaluate(d: Data, mm: ModalModel, effects: Sequence[FittedEffect], jac=None,
             effect_std=(), *, config: DiagnosisConfig = DEFAULT) -> Fit:
    """The :class:`Fit` of ``mm`` with ``effects`` on ``d`` as it stands (no fitting)."""
    yp, st = simulate_model(mm, effects, d.u, d.dt, d.quantity, return_state=True,
                            hold=d.hold, config=config)
    yp = d.project(yp)
    r = d.y_scored - yp
    sse = float(np.sum((r * d.weight) ** 2))
    k = layout(d, mm).size() + len(effect_vector(effects, d.y.shape[-1]))
    return Fit(mm, tuple(effects), r, yp, st, sse, k, jac, tuple(effect_std))


def parameter_std(jac: np.ndarray, sse: float, n_obs: int, *,
                  rcond: float = 1e-10) -> np.ndarray:
    """Gauss-Newton standard deviations ``sqrt(diag(s^2 (J^T J)^-1))``, s^2 = SSE / (n_obs -
    k), from the SVD of the column-scaled Jacobian ``J``; NaN for a parameter the data do
    not determine.

    Each column is scaled to unit norm first and the SVD is of ``J`` itself, not of
    ``J^T J``: the parameters differ by 1e14 in size (an F-16 k3 of -2.9e10 beside extra-mode
    gains of 2e-4), ``J^T J`` then had a condition number past 1e22, and its pseudo-inverse
    cut off the k3 direction, so k3 got a std of 1.5 (it is 5e8 there). ``n_obs`` is the
    number of independent observations (a band-limited periodic residual has 2 per DFT line
    and channel, not one per sample: 1602, not 24576, on the F-16). A direction whose
    singular value is below ``rcond`` times the largest is not determined: every parameter
    with a weight above 1e-3 in it gets NaN, never the zero variance a truncated inverse
    gives.
    """
    cov = parameter_covariance(jac, sse, n_obs, rcond=rcond)
    with np.errstate(invalid="ignore"):
        return np.sqrt(np.diag(cov))


def parameter_covariance(jac: np.ndarray, sse: float, n_obs: int, *,
                         rcond: float = 1e-10) -> np.ndarray:
    """The Gauss-Newton covariance ``s^2 (J^T J)^-1`` behind :func:`parameter_std` (same
    column scaling, SVD and ``rcond``); rows and columns of undetermined parameters NaN."""
    jac = np.asarray(jac, float)
    k = jac.shape[1]
    cov = np.full((k, k), np.nan)
    if k == 0 or not np.all(np.isfinite(jac)):
        return cov
    s2 = sse / max(n_obs - k, 1)
    norms = np.linalg.norm(jac, axis=0)
    live = norms > 0
    if not live.any():
        return cov
    try:
        _, S, Vt = np.linalg.svd(jac[:, live] / norms[live], full_matrices=False)
    except np.linalg.LinAlgError:
        return cov
    keep = S > rcond * S[0]
    w = Vt[keep] / S[keep, None]
    c = (w.T @ w) * s2 / np.outer(norms[live], norms[live])
    lost = np.any(np.abs(Vt[~keep]) > 1e-3, axis=0)
    c[lost, :] = np.nan
    c[:, lost] = np.nan
    idx = np.flatnonzero(live)
    cov[np.ix_(idx, idx)] = c
    return cov


def fit_modal_intervals(d: Data, f: Fit) -> dict | None:
    """90 % intervals of the linear model's frequencies (Hz) and damping ratios from
    the fit's Gauss-Newton covariance of omega2 and the Xi diagonal (first-order, normal
    quantile), or None when the fit kept no Jacobian (a held linear part, the large-model
    route). The covariance is of the linear parameters with the fitted effects held at
    their values (the fit's linear Jacobian columns), so it is a local interval given the
    model, like ``parameters_std``.

    Returns {"frequency_hz_ci90": [[lo, hi], ...], "damping_ratio_ci90": [[lo, hi], ...]}
    (None entries where a parameter is not determined).
    """
    from scipy.stats import norm

    if f.jac is None or f.jac.shape[1] == 0:
        return None
    lay = layout(d, f.model)
    if f.jac.shape[1] != lay.size():
        return None
    cov = parameter_covariance(f.jac, f.sse, d.n_obs)
    n = lay.n
    iu = lay.xi_index()
    diag_pos = {int(i): n + k for k, (i, j) in enumerate(zip(*iu, strict=True)) if i == j}
    z = float(norm.ppf(0.95))  # two-sided 90 %
    freq, zeta = [], []
    with np.errstate(all="ignore"):  # a zero or negative omega2 gives None, not a warning
        for k in range(n):
            iv_f, iv_z = _mode_intervals(f.model, k, cov, diag_pos[k], z)
            freq.append(iv_f)
            zeta.append(iv_z)
    return {"frequency_hz_ci90": freq, "damping_ratio_ci90": zeta}


def _mode_intervals(mm: ModalModel, k: int, cov: np.ndarray, ix: int, z: float
                    ) -> tuple[list[float] | None, list[float] | None]:
    """First-order [lo, hi] of mode k's frequency (Hz) and damping ratio from ``cov`` of
    the packed parameters (omega2 of mode k at index k, its Xi diagonal at ``ix``)."""
    w = np.sqrt(abs(float(mm.omega2[k])))
    xk = float(mm.Xi[k, k])
    fk, zk = w / (2 * np.pi), xk / (2 * w)
    # gradients of f = sqrt(omega2) / 2 pi and zeta = Xi_kk / (2 sqrt(omega2))
    g_f = {k: 1.0 / (4 * np.pi * w)}
    g_z = {k: -xk / (4 * w ** 3), ix: 1.0 / (2 * w)}
    out = []
    for val, g in ((fk, g_f), (zk, g_z)):
        ids = np.array(list(g))
        gv = np.array(list(g.values()))
        var = float(gv @ cov[np.ix_(ids, ids)] @ gv)
        ok = np.isfinite(var) and var >= 0 and np.isfinite(val)
        out.append([val - z * np.sqrt(var), val + z * np.sqrt(var)] if ok else None)
    return out[0], out[1]


def fit(d: Data, mm: ModalModel, effects: Sequence[FittedEffect] = (), *,
        linear: str | None = None, max_nfev: int | None = None,
        config: DiagnosisConfig = DEFAULT) -> Fit:
    """Least-squares output-error fit of the linear parameters and the effects' together.

    ``linear``: which linear parameters are fitted with the effects: "all" (frequencies,
    damping, mode shapes; the default: a nonlinearity biases the mode shapes of the
    linear-only fit, and holding them left a cubic spring at 1.6x the noise floor),
    "modal" (frequencies and Xi) or "none". A large model (over
    :data:`harness.diagnosis.large.LARGE_PARAMS` linear parameters) with effects is fitted
    with its linear part held, unless ``linear="modal"`` is asked with a structural effect:
    then the whole linear part is refitted by the modal route in turn with the effects
    (:func:`harness.diagnosis.large.fit_with_effects`, ``max_nfev`` cycles).
    """
    from . import large

    structural = any(registry.family(e.kind) == "structural" for e in effects)
    if (linear == "modal" and effects and structural and large.supported(d)
            and layout(d, mm).size() > large.LARGE_PARAMS):
        # the joint fit of a large model (asked for explicitly, when the held fit was
        # inconclusive): the linear part refitted by the modal route in turn with the
        # effects held (harness.diagnosis.large.fit_with_effects), ``max_nfev`` cycles
        cycles = {} if max_nfev is None else {"cycles": max_nfev}
        return large.fit_with_effects(
            d, mm, effects, lambda d2, m2, e2: fit(d2, m2, e2, linear="none", config=config),
            **cycles)
    if linear is None:
        linear = "all"
    if layout(d, mm).size() > large.LARGE_PARAMS:
        # a large structure (the 36-mode truss: 1350 linear parameters): a finite-difference
        # Jacobian of the linear parameters is out of reach (one 513-parameter fit had not
        # finished after 49 min). The linear model alone is fitted by the modal route
        # (harness.diagnosis.large); with effects the linear model is held
        if not effects and linear != "none" and large.supported(d):
            budget = {} if max_nfev is None else {"vp_iter": min(max_nfev, 4),
                                                  "match_iter": 3 * max_nfev}
            return evaluate(d, large.fit_linear(d, mm, **budget), (), config=config)
        linear = "none"
    n0 = config.continuation_samples
    if (structural and linear != "none" and max_nfev is None and d.noise_var is None
            and d.lines is None and d.start == 0 and d.y.shape[1] > 2 * n0):
        # a long record: the phase of a nonlinear response drifts over hundreds of periods,
        # and the fit on the whole record stalled in a local minimum (one-DOF, 40,600
        # samples: NRMSE 0.39, k3 7 % off); fitted on prefixes first it reaches the floor
        # (k3 to 1e-5) in half the time
        while d.y.shape[1] > 2 * n0:
            pre = fit(replace(d, u=d.u[:, :n0], y=d.y[:, :n0]), mm, effects, linear=linear,
                      config=replace(config, continuation_samples=n0))
            if not math.isfinite(pre.sse):
                break
            mm, effects = pre.model, pre.effects
            n0 = 3 * n0
    lay = layout(d, mm)
    p = d.y.shape[-1]
    v_all = lay.pack(mm)
    n_modal = mm.n + len(lay.xi_index()[0])
    n_lin = {"all": len(v_all), "modal": n_modal, "none": 0}[linear]
    v_lin = v_all[:n_lin]
    v_eff = effect_vector(effects, p)

    def split(v):
        m2 = lay.unpack(np.concatenate([v[:n_lin], v_all[n_lin:]])) if n_lin else mm
        return m2, effects_from(v[n_lin:], effects, p)

    cap = config.residual_cap

    def fun(v):
        m2, e2 = split(v)
        with np.errstate(all="ignore"):
            try:
                yp = simulate_model(m2, e2, d.u, d.dt, d.quantity, hold=d.hold, config=config)
            except (np.linalg.LinAlgError, FloatingPointError, OverflowError, ValueError):
                # a trial step the model cannot be simulated at (a singular implicit step,
                # eig of a non-finite matrix): as bad as a diverged one
                return np.full(d.y_scored.size, cap)
            r = ((d.y_scored - d.project(yp)) * d.weight).ravel()
        # an unstable trial step: a large finite residual sends the solver back; a huge
        # one (a diverging nonlinear simulation) is capped, or its square overflows the
        # solver's cost ("Array must not contain infs or NaNs")
        return np.clip(np.where(np.isfinite(r), r, cap), -cap, cap)

    lo_e, hi_e = effect_bounds(effects, p, d.dt, config=config)
    margin = 1e-9 * np.clip(hi_e - lo_e, 0, 1)
    v_eff = np.clip(v_eff, lo_e + margin, hi_e - margin)
    v0 = np.concatenate([v_lin, v_eff])
    if v0.size == 0:
        # nothing to fit (a held linear model with an effect of no fitted parameter)
        return evaluate(d, mm, effects, config=config)
    lo = np.concatenate([np.full(n_lin, -np.inf), lo_e])
    hi = np.concatenate([np.full(n_lin, np.inf), hi_e])
    if d.noise_var is None:
        # pulse records: one scale from the parameters' sizes (the diagnoses measured in
        # the README converge to their optimum from the ERA start with it; the per-group
        # scales below stopped the 3-DOF bias + delay case at a delay 9 % short)
        scale = np.abs(v0) + 1e-3 * (np.max(np.abs(v0)) if v0.size else 1.0)
    else:
        # periodic records: per-group scales (one scale let a step of the size of omega2
        # move F-16 mode shapes of 0.03); residual terms start at zero, scaled by output
        # over input RMS
        scale = np.concatenate([lay.scales(mm, d.residual_scale)[:n_lin],
                                np.abs(v_eff) + 1e-3 * (np.max(np.abs(v_eff)) if v_eff.size
                                                        else 1.0)])
    if max_nfev is None:
        max_nfev = (config.nfev_structural * (len(v0) + 1) if structural
                    else config.nfev_linear * max(len(v0), 1))
    if linear == "none":
        # effects alone: the solver works on v / scale. scipy's gtol test reads the gradient
        # unscaled by x_scale, and dr/dk3 ~ 1e-10 (k3 ~ 1e9) stopped a held cubic fit at its
        # start ("gtol termination" after one evaluation)
        res = scipy.optimize.least_squares(lambda z: fun(z * scale), v0 / scale, method="trf",
                                           max_nfev=max_nfev, bounds=(lo / scale, hi / scale))
        res.x, res.jac = res.x * scale, res.jac / scale
    else:
        res = scipy.optimize.least_squares(fun, v0, x_scale=scale, method="trf",
                                           max_nfev=max_nfev, bounds=(lo, hi))
    m2, e2 = split(res.x)
    std = parameter_std(res.jac, 2 * res.cost, d.n_obs)
    std_e = std[n_lin:]
    stds, k = [], 0
    for e in e2:
        names = effect_names(e, p)
        stds.append(dict(zip(names, map(float, std_e[k : k + len(names)]), strict=True)))
        k += len(names)
    jac_lin = res.jac[:, :n_lin] if n_lin else None
    return evaluate(d, m2, e2, jac_lin, stds, config=config)


def fit_periodic_linear(d: Data, mm: ModalModel, *,
                        config: DiagnosisConfig = DEFAULT) -> ModalModel:
    """Output-error fit of the linear model to the averaged period on the scored lines, in
    the frequency domain (the steady state is exact there, and one evaluation is a few
    small solves instead of a simulation of the warm-up). Its result starts the
    time-domain fit, which then takes a few iterations instead of hundreds."""
    lay = layout(d, mm)
    P = d.y.shape[1] - d.start
    U = np.fft.rfft(d.u[:, d.start :], axis=1)
    Y = np.fft.rfft(d.y[:, d.start :], axis=1)
    lines = np.ones(U.shape[1], bool) if d.lines is None else d.lines.copy()
    lines[0] = False  # the mean is not a steady-state response of a structure
    omega = 2 * np.pi * np.fft.rfftfreq(P, d.dt)[lines]
    U, Y = U[:, lines], Y[:, lines]
    w = d.weight  # (B, 1, p)

    def fun(v):
        m2 = lay.unpack(v)
        if np.any(np.linalg.eigvals(state_matrices(m2)[0]).real >= 0):
            # the steady state of an unstable model exists on paper only: send it back
            return np.full(2 * Y.size, config.residual_cap)
        H = frequency_response(m2, omega, d.dt, d.quantity, d.hold)
        E = (Y - np.einsum("lpm,blm->blp", H, U)) * w
        return np.concatenate([E.real.ravel(), E.imag.ravel()])

    res = scipy.optimize.least_squares(fun, lay.pack(mm), x_scale=lay.scales(mm, d.residual_scale),
                                       method="trf",
                                       max_nfev=config.nfev_periodic * (lay.size() + 1))
    return lay.unpack(res.x)


__all__ = ["Fit", "Layout", "effect_bounds", "effect_names", "effect_vector", "effects_from",
           "evaluate", "fit", "fit_modal_intervals", "fit_periodic_linear", "layout",
           "parameter_covariance", "parameter_std"]
