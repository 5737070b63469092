"""Diagnosis: residual of the identified linear model -> the effect it lacks -> add it.

Steps (issue 5), from the experiment's tests alone (the truth record is read only to score):

1. Linear model: ERA -> CBSI -> correction of all identified modes gives a second-order
   modal model ``q'' + Xi q' + diag(omega2) q = phi_u^T u``, ``y = phi_y q`` (symmetric
   gauge: the collocated input shares its sensor's row of ``phi_y``). It is refined by an
   output-error least-squares fit on every test. The second-order structure is what
   makes the effects visible: a first-order ERA realization would absorb a channel delay
   into complex residues and a bias into a pole at z = 1.
2. Residual = measured - predicted, weighted per channel by 1 / RMS(measurement) (the noise
   of these records is a fraction of each channel's RMS). NRMSE per channel is
   RMS(residual) / RMS(measurement); overall is the RMS over channels. Noise floor: the
   median of the residual periodogram above the structure's band (white noise has a flat
   spectrum; model error lives near the modes). Consistent with noise: a pooled Ljung-Box
   test over every (test, channel) series and NRMSE within 25 % of the noise floor.
3. Candidates are scored by a Lagrange-multiplier (score) test: each effect's first-order
   regressor (delay: -dy/dt of the prediction; bias: 1 and t; structural: the linear
   model's response to the effect force g(y_j, v_j) at DOF j; missing mode: a damped
   oscillator at the residual's spectral peak), projected off what the linear parameters
   can absorb (the fit's Jacobian), and ranked by the residual energy it explains.
4. The best candidate is added and fitted together with the linear parameters (nonlinear
   modal simulation for structural effects); it is kept when BIC drops by more than
   ``BIC_MARGIN``; repeat until consistent with noise.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.stats

import identification as idn

from . import effects as fx
from .experiment import Experiment

#: Ljung-Box lags per series and the p-value below which the residual is "not white".
LB_LAGS = 20
LB_ALPHA = 1e-3
#: NRMSE above this multiple of the noise floor is not noise.
FLOOR_RATIO = 1.25
#: BIC decrease an added effect must buy (a strong-evidence margin, Kass & Raftery 1995).
BIC_MARGIN = 10.0
#: Integrator sub-steps per sample of the nonlinear modal simulation.
SUBSTEPS = 8
#: ... enough for smooth (cubic, v|v|) effect forces
SUBSTEPS_SMOOTH = 4
MAX_EFFECTS = 3
#: an added effect must also remove this fraction of the residual energy
MIN_GAIN = 0.08
#: candidate kinds, in the order they are tried (ties: the first wins)
CANDIDATES = ("sensor_bias", "sensor_delay", "sample_offset", "unmodeled_mode",
              "coulomb_friction", "cubic_stiffness", "quadratic_damping")


# ------------------------------------------------------------------------------ models


@dataclass(frozen=True)
class ModalModel:
    """Second-order modal model in the symmetric (mass-normalized) gauge.

    Attributes
    ----------
    omega2 : (n,) squared undamped frequencies, (rad/s)^2.
    Xi : (n, n) symmetric modal damping matrix, rad/s.
    phi_y : (p, n) mode shapes at the outputs (displacement).
    phi_u : (m, n) mode shapes at the inputs.
    """

    omega2: np.ndarray
    Xi: np.ndarray
    phi_y: np.ndarray
    phi_u: np.ndarray

    @property
    def n(self) -> int:
        return len(self.omega2)


@dataclass(frozen=True)
class FittedEffect:
    """An effect in the model: kind, output index (or None), its parameters."""

    kind: str
    channel: int | None
    parameters: dict[str, float]


@dataclass(frozen=True)
class Layout:
    """How the linear parameter vector maps onto a :class:`ModalModel`."""

    n: int
    p: int
    m: int
    tied: dict[int, int]  # input index -> output index sharing its mode-shape row

    def size(self) -> int:
        return self.n + self.n * (self.n + 1) // 2 + self.p * self.n + \
            (self.m - len(self.tied)) * self.n

    def pack(self, mm: ModalModel) -> np.ndarray:
        iu = np.triu_indices(self.n)
        free_u = [j for j in range(self.m) if j not in self.tied]
        return np.concatenate([mm.omega2, mm.Xi[iu], mm.phi_y.ravel(),
                               mm.phi_u[free_u].ravel()])

    def unpack(self, v: np.ndarray) -> ModalModel:
        n, p, m = self.n, self.p, self.m
        k = 0
        omega2 = v[k : k + n]
        k += n
        Xi = np.zeros((n, n))
        iu = np.triu_indices(n)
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
        return ModalModel(omega2.copy(), Xi, phi_y.copy(), phi_u)


# effect parameter vectors (fit order) per kind
_EFFECT_PARAMS = {
    "sensor_bias": ("offset", "drift"),
    "sensor_delay": ("seconds",),
    "sample_offset": ("seconds",),
    "coulomb_friction": ("force",),
    "cubic_stiffness": ("k3",),
    "quadratic_damping": ("c2",),
    "implicit_integrator": (),  # sub-steps are a discrete choice, tried, not fitted
}


def _effect_names(e: FittedEffect, p: int) -> tuple[str, ...]:
    if e.kind == "unmodeled_mode":
        cols = range(p) if e.channel is None else (e.channel,)
        return ("frequency_hz", "damping_ratio", *(f"gain_{j}" for j in cols))
    return _EFFECT_PARAMS[e.kind]


def _discrete(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH discretization of x' = A x + B u at step h."""
    ns, nb = A.shape[0], B.shape[1]
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((nb, ns + nb))]]) * h)
    return E[:ns, :ns], E[:ns, ns:]


def _state_matrices(mm: ModalModel) -> tuple[np.ndarray, np.ndarray]:
    n = mm.n
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.diag(mm.omega2), -mm.Xi]])
    B = np.vstack([np.zeros((n, mm.phi_u.shape[0])), mm.phi_u.T])
    return A, B


def _linear_states(A: np.ndarray, B: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """(B, N, ns) states x[k] (x[0] = 0) of the ZOH-discretized system, by modal filters."""
    return _discrete_states(*_discrete(A, B, dt), u)


def _discrete_states(Ad: np.ndarray, Bd: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(B, N, ns) states of x[k+1] = Ad x[k] + Bd u[k], x[0] = 0.

    In the eigenbasis of Ad every state is a first-order recursion, run by
    ``scipy.signal.lfilter`` (compiled) instead of a Python loop over samples.
    """
    import scipy.signal

    lam, V = np.linalg.eig(Ad)
    if np.linalg.cond(V) > 1e8:  # defective: fall back to the plain recursion
        x = np.zeros((u.shape[0], Ad.shape[0]))
        out = np.empty((u.shape[0], u.shape[1], Ad.shape[0]))
        drive = u @ Bd.T
        for k in range(u.shape[1]):
            out[:, k] = x
            x = x @ Ad.T + drive[:, k]
        return out
    g = u @ np.linalg.solve(V, Bd).T  # (B, N, ns) modal drive
    z = np.empty(g.shape, dtype=complex)
    for i, li in enumerate(lam):
        # z[k+1] = li z[k] + g[k]  ->  z = filter(g) delayed by one sample
        zi = scipy.signal.lfilter([1.0], [1.0, -li], g[:, :, i], axis=1)
        z[:, 0, i] = 0.0
        z[:, 1:, i] = zi[:, :-1]
    return np.real(z @ V.T)


def _implicit_states(mm: ModalModel, u: np.ndarray, dt: float, substeps: int) -> np.ndarray:
    """(B, N, 2n) states of MuJoCo's implicit integrator applied to the modal model.

    MuJoCo's ``implicit`` step treats the damping implicitly and the stiffness explicitly:
    v+ = v + h (I + h Xi)^-1 (phi_u^T u - Omega^2 q - Xi v), q+ = q + h v+ (unit modal
    mass), with the input held over the step.
    """
    n = mm.n
    h = dt / substeps
    Minv = np.linalg.inv(np.eye(n) + h * mm.Xi)
    # one step as a linear map on [q, v] plus the input drive
    Av = np.hstack([-h * Minv @ np.diag(mm.omega2), np.eye(n) - h * Minv @ mm.Xi])
    A1 = np.vstack([np.hstack([np.eye(n), np.zeros((n, n))]) + h * Av, Av])
    Bv = h * Minv @ mm.phi_u.T
    B1 = np.vstack([h * Bv, Bv])
    # sub-steps of one sample compose into one map (the input is held over the sample)
    Ad = np.linalg.matrix_power(A1, substeps)
    Bd = sum(np.linalg.matrix_power(A1, k) for k in range(substeps)) @ B1
    return _discrete_states(Ad, Bd, u)


def _structural_force(e: FittedEffect, y: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Force (acting on the structure) of a smooth structural effect at a DOF (friction:
    zero here, it is applied as a stick/slip impulse in :func:`simulate_model`)."""
    prm = e.parameters
    if e.kind == "coulomb_friction":
        return np.zeros_like(v)
    if e.kind == "cubic_stiffness":
        return -prm["k3"] * y**3
    return -prm["c2"] * v * np.abs(v)


def simulate_model(mm: ModalModel, effects: Sequence[FittedEffect], u: np.ndarray, dt: float,
                   quantity: str = "displacement", substeps: int | None = None,
                   return_state: bool = False):
    """(B, N, p) outputs of the modal model plus effects for (B, N, m) ZOH inputs.

    Linear part exact (matrix exponential); structural effect forces enter each of
    ``substeps`` sub-steps as a held force, Heun-averaged over its two ends.
    With ``return_state`` also the (B, N, 2n) modal states at the samples.
    """
    u = np.asarray(u, float)
    nb, N, _ = u.shape
    n = mm.n
    A, B = _state_matrices(mm)
    structural = [e for e in effects if e.kind in fx.STRUCTURAL]
    Cq = mm.phi_y
    states = np.empty((nb, N, 2 * n))
    implicit = [e for e in effects if e.kind == "implicit_integrator"]
    if implicit and not structural:
        states = _implicit_states(mm, u, dt, int(implicit[0].parameters["substeps"]))
    elif not structural:
        states = _linear_states(A, B, u, dt)
    else:
        if substeps is None:
            friction = any(e.kind == "coulomb_friction" for e in structural)
            substeps = SUBSTEPS if friction else SUBSTEPS_SMOOTH
        h = dt / substeps
        G = np.vstack([mm.phi_y[e.channel] for e in structural]).T  # (n, E)
        Ad, BdAll = _discrete(A, np.hstack([B, np.vstack([np.zeros_like(G), G])]), h)
        Bd, Bg = BdAll[:, : B.shape[1]], BdAll[:, B.shape[1] :]
        drive = u @ Bd.T
        rows = np.array([e.channel for e in structural])
        x = np.zeros((nb, 2 * n))
        AdT, BgT = Ad.T, Bg.T
        # positions and velocities of the effect DOFs in one product per sub-step
        Cpv = np.vstack([np.hstack([Cq[rows], np.zeros_like(Cq[rows])]),
                         np.hstack([np.zeros_like(Cq[rows]), Cq[rows]])]).T
        ne = len(structural)

        smooth = [i for i, e in enumerate(structural) if e.kind != "coulomb_friction"]
        dry = [(i, e.parameters["force"]) for i, e in enumerate(structural)
               if e.kind == "coulomb_friction"]
        # velocity change at a friction DOF per unit force held over a sub-step
        dv_df = [float(Bg[:, i] @ Cpv[:, ne + i]) for i, _ in dry]

        def forces(x):
            pv = x @ Cpv
            f = np.zeros((x.shape[0], ne))
            for i in smooth:
                f[:, i] = _structural_force(structural[i], pv[:, i], pv[:, ne + i])
            return f

        for k in range(N):
            states[:, k] = x
            dk = drive[:, k]
            for _ in range(substeps):
                # Heun: the force at both ends of the sub-step, averaged (second order)
                base = x @ AdT + dk
                if smooth:
                    f0 = forces(x)
                    f1 = forces(base + f0 @ BgT)
                    base = base + (0.5 * (f0 + f1)) @ BgT
                # dry friction as MuJoCo's hard frictionloss: the force that stops the DOF
                # over the sub-step if it is within +-F (stick), else +-F against it (slip)
                for (i, F), g in zip(dry, dv_df, strict=True):
                    v_trial = base @ Cpv[:, ne + i]
                    f = np.clip(-v_trial / g, -F, F)
                    base = base + f[:, None] * Bg[:, i]
                x = base
    if quantity == "displacement":
        y = states[:, :, :n] @ Cq.T
    elif quantity == "velocity":
        y = states[:, :, n:] @ Cq.T
    else:
        raise ValueError(f"diagnose handles displacement or velocity outputs, not {quantity!r}")
    if not np.all(np.isfinite(y)):  # an unstable trial model: no output effects on inf
        y = np.full_like(y, np.nan)
        return (y, states) if return_state else y
    t = np.arange(N) * dt
    for e in effects:
        prm, j = e.parameters, e.channel
        if e.kind == "sensor_bias":
            y[..., j] += prm["offset"] + prm["drift"] * t
        elif e.kind == "sensor_delay":
            y[..., j : j + 1] = fx.delay_signal(y[..., j : j + 1], dt, prm["seconds"])
        elif e.kind == "sample_offset":
            y = fx.delay_signal(y, dt, prm["seconds"])
        elif e.kind == "unmodeled_mode":
            xm = fx.mode_response(u, np.ones(u.shape[-1]), dt, prm["frequency_hz"],
                                  max(prm["damping_ratio"], 0.0))
            cols = range(y.shape[-1]) if j is None else (j,)
            for c in cols:
                y[..., c] += prm[f"gain_{c}"] * xm
    return (y, states) if return_state else y


# ------------------------------------------------------------------------------ the data


@dataclass(frozen=True)
class _Data:
    u: np.ndarray  # (B, N, m)
    y: np.ndarray  # (B, N, p)
    dt: float
    quantity: str
    weight: np.ndarray  # (B, 1, p) 1 / RMS of each test's channel
    amplitude: np.ndarray  # (B,) peak |u| of each test
    tied: dict[int, int]  # collocated input -> output index (shared mode-shape row)


def _data(exp: Experiment) -> _Data:
    from .identify import collocated_indices

    lengths = {t.y.shape[0] for t in exp.tests}
    if len(lengths) != 1:
        raise ValueError(f"diagnose needs tests of one length, got lengths {sorted(lengths)}")
    u = np.stack([t.u for t in exp.tests]).astype(float)
    y = np.stack([t.y for t in exp.tests]).astype(float)
    if exp.output_quantity not in ("displacement", "velocity"):
        raise ValueError("diagnose handles displacement or velocity outputs, not "
                         f"{exp.output_quantity!r}")
    # weights: the harness' noise is a fraction of each test's channel RMS
    rms = np.sqrt(np.mean(y**2, axis=1, keepdims=True))
    if np.any(rms == 0):
        raise ValueError("an output channel is identically zero; nothing to diagnose")
    return _Data(u, y, float(exp.dt), exp.output_quantity, 1.0 / rms,
                 np.max(np.abs(u), axis=(1, 2)), dict(collocated_indices(exp)))


def _initial_model(exp: Experiment, order: int | None) -> ModalModel:
    """Second-order model of the strongest underdamped ERA modes (at most one per output).

    ERA is asked for four states more than two per output so that record-wide artifacts
    (a bias is a real pole at z = 1, a drift a double one) do not crowd out a structural
    mode; the modes kept are the ``p`` with the largest pulse amplitude |c| |b|.
    """
    from .identify import collocated_indices, identify

    p = len(exp.outputs)
    idf = identify(exp, order=order or 2 * p + 4, emac_min=0.0)
    modes = idf.modes
    # initial pulse-response amplitude, not energy: a lightly damped, lightly excited extra
    # mode has a large energy but a small amplitude, and it is the one the model should lack
    weight = np.linalg.norm(modes.c, axis=0) * np.linalg.norm(modes.b, axis=1)
    keep = np.sort(np.argsort(-weight)[:p])
    modes = idn.ComplexModes(lam=modes.lam[keep], b=modes.b[keep], c=modes.c[:, keep],
                             d=modes.d, excluded=modes.excluded)
    colloc = collocated_indices(exp)
    if not colloc:
        raise ValueError("diagnose needs at least one collocated input/output pair")
    try:
        cb = idn.cbsi(modes, collocated=colloc)
    except idn.IdentificationError as exc:
        raise ValueError(f"no linear model: CBSI failed: {exc}") from exc
    try:
        cm = idn.correct(cb)
        Xi, phi_y, phi_u = cm.Xi, cm.phi_y, cm.phi_u  # correct() returns Xi symmetric
        omega2 = cm.omega2
    except idn.IdentificationError:
        # an effect can distort the modes past a physical correction; the CBSI model
        # (diagonal Xi) is still a fair start for the output-error fit
        omega2, Xi, phi_y, phi_u = cb.omega2, np.diag(cb.xi), cb.phi_y, cb.phi_u
    return ModalModel(np.asarray(omega2, float), np.asarray(Xi, float),
                      np.real(np.asarray(phi_y, float)), np.real(np.asarray(phi_u, float)))


# ------------------------------------------------------------------------------ fitting


@dataclass(frozen=True)
class Fit:
    """A fitted model: modal model, effects, weighted residual, SSE, parameter std."""

    model: ModalModel
    effects: tuple[FittedEffect, ...]
    residual: np.ndarray  # (B, N, p) measured - predicted (data units)
    prediction: np.ndarray
    states: np.ndarray
    sse: float  # weighted
    n_params: int
    jac: np.ndarray | None = None
    effect_std: tuple[dict[str, float], ...] = field(default_factory=tuple)


def _effect_bounds(effects: Sequence[FittedEffect], p: int,
                   dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Physical bounds of the effect parameters (non-negative forces, delays < 10 samples)."""
    lo, hi = [], []
    for e in effects:
        for name in _effect_names(e, p):
            if name == "seconds":
                lo.append(0.0), hi.append(10 * dt)
            elif name in ("force", "k3", "c2"):
                lo.append(0.0), hi.append(np.inf)
            elif name == "damping_ratio":
                lo.append(1e-4), hi.append(0.5)
            elif name == "frequency_hz":
                lo.append(1e-6), hi.append(0.5 / dt)
            else:
                lo.append(-np.inf), hi.append(np.inf)
    return np.array(lo, float), np.array(hi, float)


def _effect_vector(effects: Sequence[FittedEffect], p: int) -> np.ndarray:
    return np.array([e.parameters[k] for e in effects for k in _effect_names(e, p)], float)


def _effects_from(v: np.ndarray, effects: Sequence[FittedEffect], p: int):
    out, k = [], 0
    for e in effects:
        names = _effect_names(e, p)
        fitted = dict(zip(names, map(float, v[k : k + len(names)]), strict=True))
        # parameters that are not fitted (implicit sub-steps) are kept
        out.append(replace(e, parameters={**e.parameters, **fitted}))
        k += len(names)
    return tuple(out)


def _evaluate(d: _Data, mm: ModalModel, effects: Sequence[FittedEffect], jac=None,
              effect_std=()) -> Fit:
    yp, st = simulate_model(mm, effects, d.u, d.dt, d.quantity, return_state=True)
    r = d.y - yp
    sse = float(np.sum((r * d.weight) ** 2))
    k = _layout(d, mm).size() + len(_effect_vector(effects, d.y.shape[-1]))
    return Fit(mm, tuple(effects), r, yp, st, sse, k, jac, tuple(effect_std))


def _layout(d: _Data, mm: ModalModel) -> Layout:
    return Layout(mm.n, d.y.shape[-1], d.u.shape[-1], d.tied)


def fit(d: _Data, mm: ModalModel, effects: Sequence[FittedEffect] = (), *,
        linear: str | None = None, max_nfev: int | None = None) -> Fit:
    """Least-squares output-error fit of the linear parameters and the effects' together.

    ``linear``: which linear parameters are fitted with the effects: "all" (frequencies,
    damping, mode shapes; the default: a nonlinearity biases the mode shapes of the
    linear-only fit, and holding them left a cubic spring at 1.6x the noise floor),
    "modal" (frequencies and Xi) or "none".
    """
    structural = any(e.kind in fx.STRUCTURAL for e in effects)
    if linear is None:
        linear = "all"
    lay = _layout(d, mm)
    p = d.y.shape[-1]
    v_all = lay.pack(mm)
    n_lin = {"all": len(v_all), "modal": mm.n + mm.n * (mm.n + 1) // 2, "none": 0}[linear]
    v_lin = v_all[:n_lin]
    v_eff = _effect_vector(effects, p)

    def split(v):
        m2 = lay.unpack(np.concatenate([v[:n_lin], v_all[n_lin:]])) if n_lin else mm
        return m2, _effects_from(v[n_lin:], effects, p)

    def fun(v):
        m2, e2 = split(v)
        with np.errstate(all="ignore"):
            r = ((d.y - simulate_model(m2, e2, d.u, d.dt, d.quantity)) * d.weight).ravel()
        # an unstable trial step: a large finite residual sends the solver back
        return np.where(np.isfinite(r), r, 1e6)

    lo_e, hi_e = _effect_bounds(effects, p, d.dt)
    margin = 1e-9 * np.clip(hi_e - lo_e, 0, 1)
    v_eff = np.clip(v_eff, lo_e + margin, hi_e - margin)
    v0 = np.concatenate([v_lin, v_eff])
    lo = np.concatenate([np.full(n_lin, -np.inf), lo_e])
    hi = np.concatenate([np.full(n_lin, np.inf), hi_e])
    scale = np.abs(v0) + 1e-3 * (np.max(np.abs(v0)) if v0.size else 1.0)
    if max_nfev is None:
        max_nfev = 6 * (len(v0) + 1) if structural else 40 * max(len(v0), 1)
    res = scipy.optimize.least_squares(fun, v0, x_scale=scale, method="trf", max_nfev=max_nfev,
                                       bounds=(lo, hi))
    m2, e2 = split(res.x)
    # parameter std from the Gauss-Newton covariance s^2 (J^T J)^-1
    n_obs = res.fun.size
    s2 = 2 * res.cost / max(n_obs - len(res.x), 1)
    try:
        cov = s2 * np.linalg.pinv(res.jac.T @ res.jac)
        std = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        std = np.full(len(res.x), np.nan)
    std_e = std[n_lin:]
    stds, k = [], 0
    for e in e2:
        names = _effect_names(e, p)
        stds.append(dict(zip(names, map(float, std_e[k : k + len(names)]), strict=True)))
        k += len(names)
    jac_lin = res.jac[:, :n_lin] if n_lin else None
    return _evaluate(d, m2, e2, jac_lin, stds)


# ------------------------------------------------------------------------------ statistics


def _band_start(d: _Data, mm: ModalModel) -> float:
    f_max = float(np.sqrt(np.max(np.abs(mm.omega2)))) / (2 * np.pi)
    nyq = 0.5 / d.dt
    return min(max(2.5 * f_max, 0.4 * nyq), 0.75 * nyq)


def noise_floor(d: _Data, f: Fit) -> np.ndarray:
    """(p,) noise std per channel (relative to the channel RMS) from the flat top of the
    weighted residual periodogram."""
    r = f.residual * d.weight
    N = r.shape[1]
    P = np.abs(np.fft.rfft(r - r.mean(axis=1, keepdims=True), axis=1)) ** 2 / N
    freqs = np.fft.rfftfreq(N, d.dt)
    band = freqs >= _band_start(d, f.model)
    if band.sum() < 8:
        band = freqs >= 0.75 * freqs[-1]
    # the periodogram of white noise is sigma^2 * Exp(1): its median is sigma^2 ln 2
    med = np.median(P[:, band], axis=(0, 1))
    return np.sqrt(med / math.log(2))


def ljung_box(r: np.ndarray, lags: int = LB_LAGS) -> float:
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


def nrmse(d: _Data, r: np.ndarray) -> tuple[np.ndarray, float]:
    """Per-channel RMS(residual)/RMS(measurement) (RMS over tests) and the RMS over channels."""
    per = np.sqrt(np.mean((r * d.weight) ** 2, axis=(0, 1)))
    return per, float(np.sqrt(np.mean(per**2)))


def bic(f: Fit, n_obs: int) -> float:
    return n_obs * math.log(max(f.sse, 1e-300) / n_obs) + f.n_params * math.log(n_obs)


# ------------------------------------------------------------------------------ candidates


@dataclass(frozen=True)
class Candidate:
    """A scored candidate effect: explained residual energy and its initial effect."""

    effect: FittedEffect
    explained: float  # fraction of the weighted SSE its regressor explains
    correlation: float
    evidence: str


def _linear_response_to_force(d: _Data, f: Fit, j: int, force: np.ndarray) -> np.ndarray:
    """(B, N, p) response of the linear model to a (B, N) force at output j's DOF."""
    mm = f.model
    m2 = replace(mm, phi_u=mm.phi_y[j][None, :])
    return simulate_model(m2, (), force[..., None], d.dt, d.quantity)


def _score(r: np.ndarray, x: np.ndarray, Q: np.ndarray | None) -> tuple[float, float, float]:
    """(explained SSE, coefficient, correlation) of weighted residual r on regressor x."""
    xv = x.ravel()
    if Q is not None:
        xv = xv - Q @ (Q.T @ xv)
    den = float(xv @ xv)
    if den <= 0:
        return 0.0, 0.0, 0.0
    num = float(r.ravel() @ xv)
    corr = num / math.sqrt(den * float(r.ravel() @ r.ravel()) + 1e-300)
    return num * num / den, num / den, corr


def candidates(d: _Data, f: Fit) -> list[Candidate]:
    """Every candidate effect, scored on the current residual, best first."""
    p = d.y.shape[-1]
    n = f.model.n
    w = d.weight
    rw = f.residual * w
    sse = float(np.sum(rw**2))
    Q = None
    if f.jac is not None and f.jac.size:
        Q, _ = np.linalg.qr(f.jac)
    t = np.arange(d.y.shape[1]) * d.dt
    have = {(e.kind, e.channel) for e in f.effects}
    out: list[Candidate] = []
    ydot = np.gradient(f.prediction, d.dt, axis=1)
    if d.quantity == "displacement":
        pos = f.states[:, :, :n] @ f.model.phi_y.T
        vel = f.states[:, :, n:] @ f.model.phi_y.T
    else:
        vel = f.states[:, :, n:] @ f.model.phi_y.T
        pos = f.states[:, :, :n] @ f.model.phi_y.T

    def add(kind, j, x, params_from_coef, what):
        if (kind, j) in have:
            return
        e_sse, coef, corr = _score(rw, x * w, Q)
        out.append(Candidate(FittedEffect(kind, j, params_from_coef(coef)), e_sse / sse, corr,
                             f"{what}: correlation {corr:+.2f}, explains "
                             f"{100 * e_sse / sse:.0f}% of the residual energy"))

    for j in range(p):
        only = np.zeros_like(f.residual)
        # bias: offset and drift fitted together on that channel (two regressors)
        X = np.zeros((2,) + f.residual.shape)
        X[0, ..., j] = 1.0
        X[1, ..., j] = t[None, :]
        A = (X * w).reshape(2, -1).T
        if Q is not None:
            A = A - Q @ (Q.T @ A)
        coef, *_ = np.linalg.lstsq(A, rw.ravel(), rcond=None)
        e_sse = float(np.sum((A @ coef) ** 2))
        if ("sensor_bias", j) not in have:
            out.append(Candidate(FittedEffect("sensor_bias", j, {"offset": float(coef[0]),
                                                                 "drift": float(coef[1])}),
                                 e_sse / sse, math.sqrt(max(e_sse / sse, 0.0)),
                                 f"residual mean/trend on channel {j}: explains "
                                 f"{100 * e_sse / sse:.0f}% of the residual energy"))
        only[..., j] = -ydot[..., j]
        add("sensor_delay", j, only, lambda c: {"seconds": max(float(c), 0.0)},
            f"residual vs -d(prediction)/dt on channel {j}")
        for kind, g, what, name in (
                ("coulomb_friction", np.sign(vel[..., j]), "sign of velocity", "force"),
                ("cubic_stiffness", pos[..., j] ** 3, "cubic displacement", "k3"),
                ("quadratic_damping", vel[..., j] * np.abs(vel[..., j]), "v|v|", "c2")):
            if (kind, j) in have:
                continue
            x = _linear_response_to_force(d, f, j, -g)
            if kind != "coulomb_friction":
                add(kind, j, x, lambda c, name=name: {name: max(float(c), 0.0)},
                    f"residual vs response to a {what} force at channel {j}")
                continue
            # dry friction sticks: far from linear in its force, so it is scored by a
            # one-parameter nonlinear fit (linear model held) instead of a regression
            _, coef, corr = _score(rw, x * w, Q)
            # coarse log grid first: the SSE is not convex in the force once it sticks
            u_max = float(np.max(np.abs(d.u)))
            grid = [c * u_max for c in (1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2)]
            sses = [_evaluate(d, f.model, f.effects + (FittedEffect(kind, j, {"force": g0}),)
                              ).sse for g0 in grid]
            f0 = grid[int(np.argmin(sses))]
            trial = fit(d, f.model, f.effects + (FittedEffect(kind, j, {"force": f0}),),
                        linear="none", max_nfev=10)
            gain = max(sse - trial.sse, 0.0) / sse
            out.append(Candidate(trial.effects[-1], gain, corr,
                                 f"residual vs response to a {what} force at channel {j}: "
                                 f"correlation {corr:+.2f}; a friction force "
                                 f"{trial.effects[-1].parameters['force']:.3g} explains "
                                 f"{100 * gain:.0f}% of the residual energy"))
    add("sample_offset", None, -ydot, lambda c: {"seconds": max(float(c), 0.0)},
        "residual vs -d(prediction)/dt on every channel")
    if not any(e.kind in fx.STRUCTURAL or e.kind == "implicit_integrator" for e in f.effects):
        # a simulator artifact: the same modal model stepped by MuJoCo's implicit integrator
        for sub in (1, 2):
            # a short fit scores it; the accepted candidate is refitted in full
            trial = fit(d, f.model, f.effects + (
                FittedEffect("implicit_integrator", None, {"substeps": float(sub)}),),
                max_nfev=3 * (f.n_params + 1))
            gain = max(sse - trial.sse, 0.0) / sse
            out.append(Candidate(trial.effects[-1], gain, math.sqrt(gain),
                                 f"the model stepped by an implicit integrator ({sub} step(s) "
                                 f"per sample) explains {100 * gain:.0f}% of the residual "
                                 "energy"))
    # missing mode: the strongest peak of the pooled residual spectrum
    if ("unmodeled_mode", None) not in have:
        N = rw.shape[1]
        P = np.sum(np.abs(np.fft.rfft(rw, axis=1)) ** 2, axis=(0, 2))
        freqs = np.fft.rfftfreq(N, d.dt)
        k = int(np.argmax(P[1:])) + 1
        fpk = float(freqs[k])
        xm = fx.mode_response(d.u, np.ones(d.u.shape[-1]), d.dt, fpk, 0.01)
        gains, e_sse = {}, 0.0
        for c in range(p):
            X = np.zeros_like(f.residual)
            X[..., c] = xm
            s_c, coef, _ = _score(rw, X * w, Q)
            gains[f"gain_{c}"] = coef
            e_sse += s_c
        peak = P[k] / max(np.median(P[1:]), 1e-300)
        out.append(Candidate(FittedEffect("unmodeled_mode", None, {
            "frequency_hz": fpk, "damping_ratio": 0.01, **gains}), e_sse / sse,
            math.sqrt(e_sse / sse), f"residual spectral peak at {fpk:.3g} Hz "
            f"({peak:.0f}x the median level): explains {100 * e_sse / sse:.0f}% of the "
            "residual energy"))
    out.sort(key=lambda c: -c.explained)
    return out


# ------------------------------------------------------------------------------ diagnosis


@dataclass(frozen=True)
class FoundEffect:
    kind: str
    location: str | None
    parameters: dict[str, float]
    parameters_std: dict[str, float]
    nrmse_before: float
    nrmse_after: float
    evidence: str
    bic_change: float


@dataclass(frozen=True)
class Diagnosis:
    """What :func:`diagnose` found (``as_dict`` is the pinned JSON layout plus extras)."""

    nrmse_before: float
    nrmse_after: float
    noise_floor: float
    consistent_with_noise: bool
    effects: tuple[FoundEffect, ...]
    nrmse_channels_before: dict[str, float]
    nrmse_channels_after: dict[str, float]
    ljung_box_p: float
    model_before: ModalModel
    model_after: ModalModel
    residual_before: np.ndarray
    residual_after: np.ndarray
    truth_error_before: dict | None = None
    truth_error_after: dict | None = None
    candidates: tuple[dict, ...] = ()

    def as_dict(self) -> dict:
        eff = [{"kind": e.kind, "location": e.location, "parameters": e.parameters,
                "nrmse_before": e.nrmse_before, "nrmse_after": e.nrmse_after,
                "evidence": e.evidence, "parameters_std": e.parameters_std,
                "bic_change": e.bic_change} for e in self.effects]
        out = {"nrmse_before": self.nrmse_before, "nrmse_after": self.nrmse_after,
               "noise_floor": self.noise_floor,
               "consistent_with_noise": bool(self.consistent_with_noise), "effects": eff,
               "nrmse_channels_before": self.nrmse_channels_before,
               "nrmse_channels_after": self.nrmse_channels_after,
               "ljung_box_p": self.ljung_box_p, "first_candidates": list(self.candidates),
               "model_after": _model_dict(self.model_after)}
        if self.truth_error_before is not None:
            out["truth_error_before"] = self.truth_error_before
            out["truth_error_after"] = self.truth_error_after
        return out

    def to_json(self) -> str:
        return json.dumps(self.as_dict(), indent=2, allow_nan=True) + "\n"


def _model_dict(mm: ModalModel) -> dict:
    w = np.sqrt(np.abs(mm.omega2))
    return {"frequency_hz": (w / (2 * np.pi)).tolist(),
            "damping_ratio": (np.diag(mm.Xi) / (2 * w)).tolist(), "Xi": mm.Xi.tolist()}


#: an extra mode is reported at one output when every other output sees it this much less
SINGLE_CHANNEL = 0.1


def _public(e: FittedEffect, outputs: Sequence[str],
            weight: np.ndarray) -> tuple[str | None, dict[str, float]]:
    """Location and parameters in the pinned form (gains of an extra mode renamed by output).

    An extra mode whose gain (relative to each channel's RMS) is concentrated on one output
    is located there; otherwise it is record-wide (location None).
    """
    loc = None if e.channel is None else outputs[e.channel]
    prm = dict(e.parameters)
    if e.kind == "unmodeled_mode":
        gains = {int(k.split("_")[1]): v for k, v in prm.items() if k.startswith("gain_")}
        prm = {k: v for k, v in prm.items() if not k.startswith("gain_")}
        w = np.mean(weight, axis=(0, 1))
        rel = {j: abs(g) * w[j] for j, g in gains.items()}
        top = max(rel, key=rel.get)
        if loc is None and all(r <= SINGLE_CHANNEL * rel[top] for j, r in rel.items()
                               if j != top):
            loc = outputs[top]
        prm.update({f"gain_{outputs[j]}": float(g) for j, g in gains.items()})
    return loc, prm


def _rename_gains(std: dict[str, float], outputs: Sequence[str]) -> dict[str, float]:
    return {(f"gain_{outputs[int(k[5:])]}" if k.startswith("gain_") else k): v
            for k, v in std.items()}


def _consistent(d: _Data, f: Fit) -> tuple[bool, float, float, float]:
    _, overall = nrmse(d, f.residual)
    floor = noise_floor(d, f)
    floor_overall = float(np.sqrt(np.mean(floor**2)))
    p_lb = ljung_box(f.residual * d.weight)
    ok = p_lb > LB_ALPHA and overall <= FLOOR_RATIO * floor_overall
    return ok, overall, floor_overall, p_lb


def truth_error(exp: Experiment, mm: ModalModel) -> dict | None:
    """Frequency, damping and Xi errors of ``mm`` against the truth record (None if absent)."""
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


def diagnose(exp: Experiment, *, order: int | None = None,
             max_effects: int = MAX_EFFECTS) -> Diagnosis:
    """Diagnose an experiment: linear model, residual, effects added while BIC allows.

    Parameters
    ----------
    exp : the experiment (its truth record is read only to score the modal parameters).
    order : ERA order of the initial linear model (default twice the number of outputs).
    max_effects : at most this many effects are added.
    """
    from threadpoolctl import threadpool_limits

    # one BLAS thread: the many small SVDs of the fits slow down 100x under contention
    with threadpool_limits(limits=1, user_api="blas"):
        return _diagnose(exp, order, max_effects)


def _diagnose(exp: Experiment, order: int | None, max_effects: int) -> Diagnosis:
    d = _data(exp)
    mm0 = _initial_model(exp, order)
    f = fit(d, mm0)
    first = f
    n_obs = d.y.size
    ok, overall, floor, p_lb = _consistent(d, f)
    found: list[FoundEffect] = []
    first_candidates: tuple[dict, ...] = ()
    # an effect must remove MIN_GAIN of the residual energy; once that would take the
    # residual below the noise floor no candidate can pass, so the (costly) search stops
    while (not ok and len(found) < max_effects
           and overall**2 * (1 - MIN_GAIN) > floor**2):
        cands = candidates(d, f)
        if not first_candidates:
            first_candidates = tuple(
                {"kind": c.effect.kind,
                 "location": None if c.effect.channel is None else exp.outputs[c.effect.channel],
                 "explained": c.explained} for c in cands[:6])
        accepted = False
        for c in cands[:2]:
            trial = fit(d, f.model, f.effects + (c.effect,))
            change = bic(trial, n_obs) - bic(f, n_obs)
            # BIC alone accepts tiny systematic terms on long records: ask for a visible gain
            if change < -BIC_MARGIN and trial.sse < (1 - MIN_GAIN) * f.sse:
                accepted = True
                break
        if not accepted:
            break
        before = nrmse(d, f.residual)[1]
        f = trial
        after = nrmse(d, f.residual)[1]
        e = f.effects[-1]
        loc, prm = _public(e, exp.outputs, d.weight)
        found.append(FoundEffect(e.kind, loc, prm, _rename_gains(f.effect_std[-1], exp.outputs),
                                 before, after,
                                 c.evidence, float(change)))
        ok, overall, floor, p_lb = _consistent(d, f)
    # later fits refine earlier effects: report their final values
    final = []
    for fe, e, std in zip(found, f.effects, f.effect_std, strict=True):
        loc, prm = _public(e, exp.outputs, d.weight)
        final.append(replace(fe, location=loc, parameters=prm,
                             parameters_std=_rename_gains(std, exp.outputs)))
    per0, all0 = nrmse(d, first.residual)
    per1, _ = nrmse(d, f.residual)
    return Diagnosis(
        nrmse_before=all0, nrmse_after=overall, noise_floor=floor, consistent_with_noise=ok,
        effects=tuple(final),
        nrmse_channels_before=dict(zip(exp.outputs, map(float, per0), strict=True)),
        nrmse_channels_after=dict(zip(exp.outputs, map(float, per1), strict=True)),
        ljung_box_p=p_lb, model_before=first.model, model_after=f.model,
        residual_before=first.residual, residual_after=f.residual,
        truth_error_before=truth_error(exp, first.model),
        truth_error_after=truth_error(exp, f.model), candidates=first_candidates)


def plot_residuals(dg: Diagnosis, outputs: Sequence[str], dt: float, path, test: int = -1):
    """PNG of one test's residual per channel before and after the effects were added."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .atomic import atomic_path

    r0, r1 = dg.residual_before[test], dg.residual_after[test]
    t = np.arange(r0.shape[0]) * dt
    fig, axes = plt.subplots(len(outputs), 1, figsize=(8, 1.8 * len(outputs) + 0.6),
                             sharex=True, squeeze=False)
    for j, ax in enumerate(axes[:, 0]):
        ax.plot(t, r0[:, j], lw=0.8, label="linear model")
        ax.plot(t, r1[:, j], lw=0.8, label="with effects" if dg.effects else "(no effect)")
        ax.set_ylabel(f"{outputs[j]} residual")
    axes[0, 0].legend(loc="upper right", fontsize=8)
    found = ", ".join(f"{e.kind}@{e.location or 'record'}" for e in dg.effects) or "none"
    axes[0, 0].set_title(f"NRMSE {dg.nrmse_before:.3g} -> {dg.nrmse_after:.3g} "
                         f"(noise floor {dg.noise_floor:.3g}); effects: {found}", fontsize=9)
    axes[-1, 0].set_xlabel("t, s")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


__all__ = ["Diagnosis", "FoundEffect", "ModalModel", "candidates", "diagnose", "ljung_box",
           "noise_floor", "plot_residuals", "simulate_model", "truth_error"]
