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

Outputs may be displacements, velocities or accelerations (``phi_y q''`` with the input's
feed-through); the input between samples is held (ZOH) or linear (FOH, measured forces).
A periodic record (``periodic=``: a multisine) is fitted as its averaged period in steady
state on the excited DFT lines, with out-of-band residual terms, and tested against the
noise measured as the spread over its periods.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.stats

import identification as idn
from harness import effects as fx
from harness.data.experiment import Experiment
from harness.pipeline.markov import Periodic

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
#: how the input behaves between samples (see :func:`simulate_model`)
HOLDS = ("zoh", "foh")
#: an added effect must also remove this fraction of the residual energy
MIN_GAIN = 0.08
#: residual spectral peaks tried as a missing mode, at least this far apart (relative)
MODE_PEAKS = 3
PEAK_SEPARATION = 0.03
#: damping ratios tried for a missing mode's regressor
MODE_DAMPING_GRID = (0.003, 0.01, 0.03)
#: a runner-up candidate scoring at least this fraction of the best is fitted as well
RUNNER_UP = 0.5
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
    residual : (p, m, 2) or None: out-of-band residual terms ``y += R0 u + R2 dt^2 u''``
        (measured quantity). For a band-limited fit of accelerations, R0 is the mass line of
        the modes below the band and R2 the static flexibility of those above it (Ewins,
        Modal Testing, sec. 4.3); without them the F-16 driving point misfit by about half.
    xi_diagonal : the fits hold Xi diagonal. For more modes than sensors whose correction
        is not a damping matrix: there a full Xi fit of the F-16 drove one mode's damping
        negative and moved frequencies by 10 % for a 1 % lower residual.
    """

    omega2: np.ndarray
    Xi: np.ndarray
    phi_y: np.ndarray
    phi_u: np.ndarray
    residual: np.ndarray | None = None
    xi_diagonal: bool = False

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
    residual: bool = False  # the model carries out-of-band residual terms
    xi_diagonal: bool = False  # Xi held diagonal (not identifiable: more modes than sensors)

    def _xi_index(self) -> tuple[np.ndarray, np.ndarray]:
        n = self.n
        return (np.arange(n), np.arange(n)) if self.xi_diagonal else np.triu_indices(n)

    def size(self) -> int:
        return self.n + len(self._xi_index()[0]) + self.p * self.n + \
            (self.m - len(self.tied)) * self.n + (2 * self.p * self.m if self.residual else 0)

    def pack(self, mm: ModalModel) -> np.ndarray:
        iu = self._xi_index()
        free_u = [j for j in range(self.m) if j not in self.tied]
        extra = [mm.residual.ravel()] if self.residual else []
        return np.concatenate([mm.omega2, mm.Xi[iu], mm.phi_y.ravel(),
                               mm.phi_u[free_u].ravel(), *extra])

    def scales(self, mm: ModalModel, residual_scale: float = 1.0) -> np.ndarray:
        """Typical size of each packed parameter (the solver's ``x_scale``): |omega2|, the
        geometric mean of the two modes' diagonal damping for Xi entries, each mode's RMS
        shape for its shape entries. One scale for all would let a trust-region step of
        the size of omega2 (~1e3) move a mode shape of 0.03 (it did, on the F-16)."""
        iu = self._xi_index()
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
        n, p, m = self.n, self.p, self.m
        k = 0
        omega2 = v[k : k + n]
        k += n
        Xi = np.zeros((n, n))
        iu = self._xi_index()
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


def _ramp_gain(A: np.ndarray, B: np.ndarray, h: float) -> np.ndarray:
    """Gamma1 = int_0^h e^(A (h - s)) B s / h ds: the state response to an input ramping
    from 0 to 1 over a step (first-order hold: x+ = Ad x + Gamma0 u_k + Gamma1 (u_k+1 - u_k))."""
    ns, nb = A.shape[0], B.shape[1]
    Mx = np.zeros((ns + 2 * nb, ns + 2 * nb))
    Mx[:ns, :ns], Mx[:ns, ns : ns + nb] = A * h, B * h
    Mx[ns : ns + nb, ns + nb :] = np.eye(nb)
    return scipy.linalg.expm(Mx)[:ns, ns + nb :]


def _input_steps(u: np.ndarray) -> np.ndarray:
    """(B, N, m) u[k+1] - u[k], the last step flat (the input is not known past the record)."""
    du = np.zeros_like(u)
    du[:, :-1] = np.diff(u, axis=1)
    return du


def _state_matrices(mm: ModalModel) -> tuple[np.ndarray, np.ndarray]:
    n = mm.n
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.diag(mm.omega2), -mm.Xi]])
    B = np.vstack([np.zeros((n, mm.phi_u.shape[0])), mm.phi_u.T])
    return A, B


def _linear_states(A: np.ndarray, B: np.ndarray, u: np.ndarray, dt: float,
                   hold: str = "zoh") -> np.ndarray:
    """(B, N, ns) states x[k] (x[0] = 0) of the discretized system, by modal filters.

    ``hold``: "zoh" (the input held over each sample, as MuJoCo applies ``ctrl``) or "foh"
    (linear between samples: a measured, band-limited force).
    """
    Ad, Bd = _discrete(A, B, dt)
    drive = u @ Bd.T
    if hold == "foh":
        drive = drive + _input_steps(u) @ _ramp_gain(A, B, dt).T
    return _discrete_states(Ad, drive)


def _discrete_states(Ad: np.ndarray, drive: np.ndarray) -> np.ndarray:
    """(B, N, ns) states of x[k+1] = Ad x[k] + drive[k], x[0] = 0 (drive (B, N, ns)).

    In the eigenbasis of Ad every state is a first-order recursion, run by
    ``scipy.signal.lfilter`` (compiled) instead of a Python loop over samples.
    """
    import scipy.signal

    lam, V = np.linalg.eig(Ad)
    if np.linalg.cond(V) > 1e8:  # defective: fall back to the plain recursion
        x = np.zeros((drive.shape[0], Ad.shape[0]))
        out = np.empty(drive.shape)
        for k in range(drive.shape[1]):
            out[:, k] = x
            x = x @ Ad.T + drive[:, k]
        return out
    g = drive @ np.linalg.inv(V).T  # (B, N, ns) modal drive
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
    return _discrete_states(Ad, u @ Bd.T)


def oscillator_response(u: np.ndarray, dt: float, frequency_hz: float, damping_ratio: float,
                        quantity: str = "displacement", hold: str = "zoh") -> np.ndarray:
    """(B, N) response of x'' + 2 z w x' + w^2 x = sum of the (B, N, m) held inputs (unit
    modal mass), sensed as ``quantity``: the regressor of an extra mode.

    Frequency in Hz; the displacement is :func:`harness.effects.mode_response`'s exactly.
    """
    w = 2 * np.pi * frequency_hz
    A = np.array([[0.0, 1.0], [-w * w, -2 * damping_ratio * w]])
    f = np.sum(np.asarray(u, float), axis=-1, keepdims=True)
    x = _linear_states(A, np.array([[0.0], [1.0]]), f, dt, hold)
    if quantity == "displacement":
        return x[..., 0]
    if quantity == "velocity":
        return x[..., 1]
    return f[..., 0] + x @ A[1]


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
                   return_state: bool = False, hold: str = "zoh"):
    """(B, N, p) outputs of the modal model plus effects for (B, N, m) inputs.

    Linear part exact (matrix exponential) for the input ``hold`` ("zoh": held over each
    sample; "foh": linear between samples); structural effect forces enter each of
    ``substeps`` sub-steps as a held force, Heun-averaged over its two ends.
    With ``return_state`` also the (B, N, 2n) modal states at the samples.
    """
    if hold not in HOLDS:
        raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")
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
        states = _linear_states(A, B, u, dt, hold)
    else:
        if substeps is None:
            friction = any(e.kind == "coulomb_friction" for e in structural)
            substeps = SUBSTEPS if friction else SUBSTEPS_SMOOTH
        h = dt / substeps
        G = np.vstack([mm.phi_y[e.channel] for e in structural]).T  # (n, E)
        Ad, BdAll = _discrete(A, np.hstack([B, np.vstack([np.zeros_like(G), G])]), h)
        Bd, Bg = BdAll[:, : B.shape[1]], BdAll[:, B.shape[1] :]
        drive = u @ Bd.T
        # first-order hold: sub-step i of a sample sees the input ramp's part
        # u_k + (u_k+1 - u_k) i / S, plus the ramp within the sub-step
        ramp = None
        if hold == "foh":
            du, G1 = _input_steps(u), _ramp_gain(A, B, h)
            ramp = [du @ ((i * Bd + G1) / substeps).T for i in range(substeps)]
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

        # force of the effects at each sample (acceleration outputs see it directly);
        # friction: the force of the last sub-step before the sample
        effect_force = np.zeros((nb, N, ne))
        f_dry = np.zeros((nb, len(dry)))
        for k in range(N):
            states[:, k] = x
            if smooth:
                effect_force[:, k] = forces(x)
            if dry and k:
                effect_force[:, k, [i for i, _ in dry]] = f_dry
            dk = drive[:, k]
            for i in range(substeps):
                # Heun: the force at both ends of the sub-step, averaged (second order)
                base = x @ AdT + dk if ramp is None else x @ AdT + dk + ramp[i][:, k]
                if smooth:
                    f0 = forces(x)
                    f1 = forces(base + f0 @ BgT)
                    base = base + (0.5 * (f0 + f1)) @ BgT
                # dry friction as MuJoCo's hard frictionloss: the force that stops the DOF
                # over the sub-step if it is within +-F (stick), else +-F against it (slip)
                f_dry = np.zeros((nb, len(dry)))
                for c, ((i, F), g) in enumerate(zip(dry, dv_df, strict=True)):
                    v_trial = base @ Cpv[:, ne + i]
                    f = np.clip(-v_trial / g, -F, F)
                    f_dry[:, c] = f
                    base = base + f[:, None] * Bg[:, i]
                x = base
    if quantity == "displacement":
        y = states[:, :, :n] @ Cq.T
    elif quantity == "velocity":
        y = states[:, :, n:] @ Cq.T
    elif quantity == "acceleration":
        # the sampled acceleration under a held input: phi_y q'' at t_k with u[k] (the
        # feed-through C_a B of the discrete model), plus the effect forces at the sample
        qdd = u @ mm.phi_u - states[:, :, :n] * mm.omega2 - states[:, :, n:] @ mm.Xi.T
        if structural:
            qdd = qdd + effect_force @ G.T
        y = qdd @ Cq.T
    else:
        raise ValueError(f"output quantity must be displacement, velocity or acceleration, "
                         f"not {quantity!r}")
    if mm.residual is not None:
        udd = np.gradient(np.gradient(u, axis=1), axis=1)  # u'' dt^2
        y = y + u @ mm.residual[:, :, 0].T + udd @ mm.residual[:, :, 1].T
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
            xm = oscillator_response(u, dt, prm["frequency_hz"],
                                     max(prm["damping_ratio"], 0.0), quantity, hold)
            cols = range(y.shape[-1]) if j is None else (j,)
            for c in cols:
                y[..., c] += prm[f"gain_{c}"] * xm
    return (y, states) if return_state else y


# ------------------------------------------------------------------------------ the data


def _keep_lines(x: np.ndarray, lines: np.ndarray | None) -> np.ndarray:
    """(B, N, k) ``x`` with only the rfft ``lines`` along axis 1 kept (None: all)."""
    if lines is None:
        return x
    X = np.fft.rfft(x, axis=1)
    X[:, ~lines] = 0.0
    return np.fft.irfft(X, n=x.shape[1], axis=1)


@dataclass(frozen=True)
class _Data:
    """What the fit sees. Periodic records: one averaged period, repeated ``warmup``
    times before the scored one so the model reaches its periodic steady state; the
    residual is scored on the last period, on the excited DFT lines only."""

    u: np.ndarray  # (B, N, m)
    y: np.ndarray  # (B, N, p)
    dt: float
    quantity: str
    weight: np.ndarray  # (B, 1, p) 1 / RMS of each test's (scored) channel
    amplitude: np.ndarray  # (B,) peak |u| of each test
    tied: dict[int, int]  # collocated input -> output index (shared mode-shape row)
    hold: str = "zoh"
    start: int = 0  # first scored sample
    lines: np.ndarray | None = None  # rfft lines of the scored segment kept (None: all)
    noise_var: np.ndarray | None = None  # (p,) weighted noise variance per scored sample
    noise_dof: int = 0  # degrees of freedom of noise_var
    noise_spectrum: np.ndarray | None = None  # (B, P // 2 + 1, p) |DFT| std of the average

    def project(self, x: np.ndarray) -> np.ndarray:
        """(B, Ns, k) the scored part of a (B, N, k) signal: after ``start``, band-limited."""
        return _keep_lines(x[:, self.start :], self.lines)

    @property
    def residual_scale(self) -> float:
        """Output over input RMS: the size of a residual term (they start at zero)."""
        return float(np.sqrt(np.mean(self.y_scored**2))
                     / max(np.sqrt(np.mean(self.u**2)), 1e-300))

    @property
    def n_obs(self) -> int:
        """Independent observations in the scored residual (real DFT coefficients)."""
        B, N, p = self.y.shape
        if self.lines is None:
            return B * (N - self.start) * p
        return 2 * int(np.sum(self.lines)) * B * p

    @cached_property
    def y_scored(self) -> np.ndarray:
        return self.project(self.y)


def default_hold(exp: Experiment) -> str:
    """ZOH for pulse tests and harness simulations (MuJoCo holds ``ctrl`` over a sample),
    FOH for measured arbitrary excitation (a sampled, band-limited force)."""
    pulse = all(t.excitation == "pulse" for t in exp.tests)
    return "zoh" if pulse or exp.truth is not None else "foh"


def _data(exp: Experiment, hold: str | None = None) -> _Data:
    from harness.pipeline.identify import collocated_indices

    lengths = {t.y.shape[0] for t in exp.tests}
    if len(lengths) != 1:
        raise ValueError(f"diagnose needs tests of one length, got lengths {sorted(lengths)}")
    u = np.stack([t.u for t in exp.tests]).astype(float)
    y = np.stack([t.y for t in exp.tests]).astype(float)
    # weights: the harness' noise is a fraction of each test's channel RMS
    rms = np.sqrt(np.mean(y**2, axis=1, keepdims=True))
    if np.any(rms == 0):
        raise ValueError("an output channel is identically zero; nothing to diagnose")
    return _Data(u, y, float(exp.dt), exp.output_quantity, 1.0 / rms,
                 np.max(np.abs(u), axis=(1, 2)), dict(collocated_indices(exp)),
                 hold or default_hold(exp))


def _periodic_data(exp: Experiment, periodic: Periodic, hold: str | None,
                   warmup: int) -> _Data:
    """The averaged period of every test, ``warmup`` + 1 times, scored on the last, on the
    band's lines; the noise of the average from the spread over periods."""
    from harness.pipeline.identify import collocated_indices

    P = periodic.period
    avg_u, avg_y, noise = [], [], []
    for t in exp.tests:
        total = t.y.shape[0] // P
        n_used = total - periodic.discard_periods if periodic.n_periods is None \
            else periodic.n_periods
        if n_used < 2 or periodic.discard_periods + n_used > total:
            raise ValueError(
                f"test {t.topic or t.input} holds {total} whole period(s) of {P} samples; "
                f"the diagnosis needs at least 2 after discarding {periodic.discard_periods} "
                "(the noise is the spread over periods)")
        sl = slice(periodic.discard_periods * P, (periodic.discard_periods + n_used) * P)
        uu = t.u[sl].reshape(n_used, P, -1)
        yy = t.y[sl].reshape(n_used, P, -1)
        avg_u.append(uu.mean(axis=0))
        avg_y.append(yy.mean(axis=0))
        noise.append(yy - yy.mean(axis=0))
    lines = None
    if periodic.band_hz is not None:
        f = np.fft.rfftfreq(P, exp.dt)
        lines = (f >= periodic.band_hz[0]) & (f <= periodic.band_hz[1])
        if not lines.any():
            raise ValueError(f"no DFT line of the period in band {periodic.band_hz} Hz")
    reps = warmup + 1
    u = np.stack([np.tile(a, (reps, 1)) for a in avg_u])
    y = np.stack([np.tile(a, (reps, 1)) for a in avg_y])
    d = _Data(u, y, float(exp.dt), exp.output_quantity, np.ones((len(exp.tests), 1,
                                                                   y.shape[-1])),
              np.max(np.abs(u), axis=(1, 2)), dict(collocated_indices(exp)),
              hold or default_hold(exp), start=warmup * P, lines=lines)
    rms = np.sqrt(np.mean(d.y_scored**2, axis=1, keepdims=True))
    if np.any(rms == 0):
        raise ValueError("an output channel has no response in the band; nothing to diagnose")
    # variance of the average's (band-limited) noise per sample: spread over periods / n
    var, spectrum = [], []
    for b, e in enumerate(noise):
        n_used = e.shape[0]
        var.append(np.sum(_keep_lines(e, lines) ** 2, axis=(0, 1)) / (P * (n_used - 1)) / n_used
                   / rms[b, 0] ** 2)
        E = np.fft.rfft(e, axis=1)
        spectrum.append(np.sqrt(np.sum(np.abs(E) ** 2, axis=0) / ((n_used - 1) * n_used)))
    dof = sum(2 * int(np.sum(lines)) * (e.shape[0] - 1) if lines is not None
              else P * (e.shape[0] - 1) for e in noise) * y.shape[-1]
    return replace(d, weight=1.0 / rms, noise_var=np.mean(var, axis=0), noise_dof=dof,
                   noise_spectrum=np.stack(spectrum))


def _initial_model(exp: Experiment, order: int | None,
                   periodic: Periodic | None = None) -> ModalModel:
    """Second-order model of the strongest underdamped ERA modes (at most one per output).

    ERA is asked for four states more than two per output so that record-wide artifacts
    (a bias is a real pole at z = 1, a drift a double one) do not crowd out a structural
    mode; the modes kept are the ``p`` with the largest pulse amplitude |c| |b|.
    """
    from harness.pipeline.identify import collocated_indices, identify

    p = len(exp.outputs)
    idf = identify(exp, order=order or 2 * p + 4, emac_min=0.0, periodic=periodic)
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
    """A fitted model: modal model, effects, weighted residual, SSE, parameter std.

    ``residual`` and ``prediction`` are the scored part (``_Data.project``); ``states``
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


def _effect_bounds(effects: Sequence[FittedEffect], p: int,
                   dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Physical bounds of the effect parameters (non-negative forces, delays < 10 samples)."""
    lo, hi = [], []
    for e in effects:
        for name in _effect_names(e, p):
            if name == "seconds":
                lo.append(0.0), hi.append(10 * dt)
            elif name in ("force", "c2"):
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
    yp, st = simulate_model(mm, effects, d.u, d.dt, d.quantity, return_state=True,
                            hold=d.hold)
    yp = d.project(yp)
    r = d.y_scored - yp
    sse = float(np.sum((r * d.weight) ** 2))
    k = _layout(d, mm).size() + len(_effect_vector(effects, d.y.shape[-1]))
    return Fit(mm, tuple(effects), r, yp, st, sse, k, jac, tuple(effect_std))


def _layout(d: _Data, mm: ModalModel) -> Layout:
    return Layout(mm.n, d.y.shape[-1], d.u.shape[-1], d.tied, mm.residual is not None,
                  mm.xi_diagonal)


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
    n_modal = mm.n + len(lay._xi_index()[0])
    n_lin = {"all": len(v_all), "modal": n_modal, "none": 0}[linear]
    v_lin = v_all[:n_lin]
    v_eff = _effect_vector(effects, p)

    def split(v):
        m2 = lay.unpack(np.concatenate([v[:n_lin], v_all[n_lin:]])) if n_lin else mm
        return m2, _effects_from(v[n_lin:], effects, p)

    def fun(v):
        m2, e2 = split(v)
        with np.errstate(all="ignore"):
            yp = simulate_model(m2, e2, d.u, d.dt, d.quantity, hold=d.hold)
            r = ((d.y_scored - d.project(yp)) * d.weight).ravel()
        # an unstable trial step: a large finite residual sends the solver back
        return np.where(np.isfinite(r), r, 1e6)

    lo_e, hi_e = _effect_bounds(effects, p, d.dt)
    margin = 1e-9 * np.clip(hi_e - lo_e, 0, 1)
    v_eff = np.clip(v_eff, lo_e + margin, hi_e - margin)
    v0 = np.concatenate([v_lin, v_eff])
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
        max_nfev = 6 * (len(v0) + 1) if structural else 40 * max(len(v0), 1)
    res = scipy.optimize.least_squares(fun, v0, x_scale=scale, method="trf", max_nfev=max_nfev,
                                       bounds=(lo, hi))
    m2, e2 = split(res.x)
    # parameter std from the Gauss-Newton covariance s^2 (J^T J)^-1
    n_obs = res.fun.size
    s2 = 2 * res.cost / max(n_obs - len(res.x), 1)
    try:
        # in the solver's scaled coordinates: parameters differ by 1e12 in size (k3 vs a
        # mode shape), and pinv's cut-off would otherwise drop the small ones
        Js = res.jac * scale
        cov = s2 * np.linalg.pinv(Js.T @ Js)
        std = np.sqrt(np.clip(np.diag(cov), 0, None)) * scale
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


def frequency_response(mm: ModalModel, omega: np.ndarray, dt: float,
                       quantity: str = "displacement", hold: str = "zoh") -> np.ndarray:
    """(L, p, m) periodic steady-state response of the sampled linear model (no effects) at
    ``omega`` rad/s, in the measured quantity: the transfer function of exactly the
    recursion :func:`simulate_model` runs (ZOH or FOH), residual terms included (their
    u'' dt^2 basis is a double central difference: -sin^2(omega dt))."""
    n = mm.n
    A, B = _state_matrices(mm)
    Ad, Bd = _discrete(A, B, dt)
    z = np.exp(1j * omega * dt)
    drive = np.broadcast_to(Bd, (len(omega),) + Bd.shape).astype(complex)
    if hold == "foh":
        G1 = _ramp_gain(A, B, dt)
        drive = drive + (z - 1)[:, None, None] * G1
    X = np.linalg.solve(z[:, None, None] * np.eye(2 * n) - Ad, drive)  # (L, 2n, m)
    if quantity == "displacement":
        H = mm.phi_y @ X[:, :n]
    elif quantity == "velocity":
        H = mm.phi_y @ X[:, n:]
    else:
        H = mm.phi_y @ (A[n:] @ X + mm.phi_u.T)  # q'' = -Omega^2 q - Xi q' + phi_u^T u
    if mm.residual is not None:
        H = H + mm.residual[None, :, :, 0] - (np.sin(omega * dt) ** 2)[:, None, None] * \
            mm.residual[None, :, :, 1]
    return H


def fit_periodic_linear(d: _Data, mm: ModalModel) -> ModalModel:
    """Output-error fit of the linear model to the averaged period on the scored lines, in
    the frequency domain (the steady state is exact there, and one evaluation is a few
    small solves instead of a simulation of the warm-up). Its result starts the
    time-domain fit, which then takes a few iterations instead of hundreds."""
    lay = _layout(d, mm)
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
        if np.any(np.linalg.eigvals(_state_matrices(m2)[0]).real >= 0):
            # the steady state of an unstable model exists on paper only: send it back
            return np.full(2 * Y.size, 1e6)
        H = frequency_response(m2, omega, d.dt, d.quantity, d.hold)
        E = (Y - np.einsum("lpm,blm->blp", H, U)) * w
        return np.concatenate([E.real.ravel(), E.imag.ravel()])

    res = scipy.optimize.least_squares(fun, lay.pack(mm), x_scale=lay.scales(mm, d.residual_scale),
                                       method="trf", max_nfev=200 * (lay.size() + 1))
    return lay.unpack(res.x)


# ------------------------------------------------------------------------------ statistics


def _band_start(d: _Data, mm: ModalModel) -> float:
    f_max = float(np.sqrt(np.max(np.abs(mm.omega2)))) / (2 * np.pi)
    nyq = 0.5 / d.dt
    return min(max(2.5 * f_max, 0.4 * nyq), 0.75 * nyq)


def noise_floor(d: _Data, f: Fit) -> np.ndarray:
    """(p,) noise std per channel (relative to the channel RMS): periodic records, from
    the spread over periods; otherwise from the flat top of the weighted residual
    periodogram."""
    if d.noise_var is not None:
        return np.sqrt(d.noise_var)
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
    """(B, Ns, p) scored response of the linear model to a (B, N) force at output j's DOF."""
    mm = f.model
    m2 = replace(mm, phi_u=mm.phi_y[j][None, :], residual=None)
    return d.project(simulate_model(m2, (), force[..., None], d.dt, d.quantity, hold=d.hold))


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
    pos = f.states[:, :, :n] @ f.model.phi_y.T
    vel = f.states[:, :, n:] @ f.model.phi_y.T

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
        X = np.zeros((2,) + d.y.shape)
        X[0, ..., j] = 1.0
        X[1, ..., j] = t[None, :]
        A = (np.stack([d.project(x) for x in X]) * w).reshape(2, -1).T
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
            if kind == "cubic_stiffness":  # hardening or softening
                add(kind, j, x, lambda c, name=name: {name: float(c)},
                    f"residual vs response to a {what} force at channel {j}")
                continue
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
    # missing mode: the strongest peaks of the pooled residual spectrum, each with the
    # damping (of a small grid) that explains most; a strong nonlinear mode can top the
    # spectrum while a missing linear mode sits next to it (the F-16: 7.28 and 6.6 Hz)
    N = rw.shape[1]
    P = np.sum(np.abs(np.fft.rfft(rw, axis=1)) ** 2, axis=(0, 2))
    freqs = np.fft.rfftfreq(N, d.dt)
    known = [e.parameters["frequency_hz"] for e in f.effects if e.kind == "unmodeled_mode"]
    # above the structure's band the residual is taken for noise (the floor): no mode there
    top = np.inf if d.lines is not None else _band_start(d, f.model)
    peaks: list[int] = []
    for k in np.argsort(-P[1:]) + 1:
        if freqs[k] >= top:
            continue
        fk = freqs[k]
        if len(peaks) == MODE_PEAKS:
            break
        if all(abs(fk - freqs[j]) > PEAK_SEPARATION * fk for j in peaks) and \
                all(abs(fk - fm) > PEAK_SEPARATION * fk for fm in known):
            peaks.append(int(k))
    for k in peaks:
        fpk = float(freqs[k])
        best = None
        for zeta in MODE_DAMPING_GRID:
            xm = oscillator_response(d.u, d.dt, fpk, zeta, d.quantity, d.hold)
            gains, e_sse = {}, 0.0
            for c in range(p):
                X = np.zeros(d.y.shape)
                X[..., c] = xm
                s_c, coef, _ = _score(rw, d.project(X) * w, Q)
                gains[f"gain_{c}"] = coef
                e_sse += s_c
            if best is None or e_sse > best[0]:
                best = (e_sse, zeta, gains)
        e_sse, zeta, gains = best
        scored = P[1:] if d.lines is None else P[d.lines]
        peak = P[k] / max(np.median(scored), 1e-300)
        out.append(Candidate(FittedEffect("unmodeled_mode", None, {
            "frequency_hz": fpk, "damping_ratio": zeta, **gains}), e_sse / sse,
            math.sqrt(e_sse / sse), f"residual spectral peak at {fpk:.3g} Hz "
            f"({peak:.0f}x the median level): explains {100 * e_sse / sse:.0f}% of the "
            "residual energy"))
    # a trial that blew up (an unstable friction trial on a long record) proposes nothing
    out = [c for c in out if math.isfinite(c.explained)
           and all(math.isfinite(v) for v in c.effect.parameters.values())]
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
    ljung_box_p: float | None  # None when the noise test is not Ljung-Box (periodic records)
    model_before: ModalModel
    model_after: ModalModel
    residual_before: np.ndarray
    residual_after: np.ndarray
    truth_error_before: dict | None = None
    truth_error_after: dict | None = None
    candidates: tuple[dict, ...] = ()
    noise_test: str = "ljung-box"
    noise_test_p: float = float("nan")
    notes: tuple[str, ...] = ()
    #: periodic records: (B, P // 2 + 1, p) noise std of the averaged period's DFT, and
    #: the scored lines (the residual spectrum is plotted against it)
    noise_spectrum: np.ndarray | None = None
    lines: np.ndarray | None = None
    #: every candidate fitted, per round: score, SSE gain, BIC change (why it stopped)
    trials: tuple[dict, ...] = ()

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
               "ljung_box_p": self.ljung_box_p, "noise_test": self.noise_test,
               "noise_test_p": self.noise_test_p, "notes": list(self.notes),
               "first_candidates": list(self.candidates), "trials": list(self.trials),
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


def noise_f_test(d: _Data, f: Fit) -> float:
    """p-value of "the residual is the averaging noise" (periodic records): the residual
    variance per degree of freedom over the noise variance from the spread over periods,
    an F(n_obs - n_params, noise_dof) ratio."""
    dof1 = max(d.n_obs - f.n_params, 1)
    # the noise of each channel's band, in the residual's (weighted) units
    expected = float(np.sum(d.noise_var)) * d.y.shape[0] * (d.y.shape[1] - d.start)
    ratio = f.sse / expected * d.n_obs / dof1
    return float(scipy.stats.f.sf(ratio, dof1, d.noise_dof))


def _consistent(d: _Data, f: Fit) -> tuple[bool, float, float, float]:
    """(consistent, NRMSE, noise floor, p-value of the noise test): Ljung-Box whiteness,
    or for periodic records the F test against the noise measured over periods (their
    noise need not be white, and band-limiting colours it)."""
    _, overall = nrmse(d, f.residual)
    floor = noise_floor(d, f)
    floor_overall = float(np.sqrt(np.mean(floor**2)))
    p = ljung_box(f.residual * d.weight) if d.noise_var is None else noise_f_test(d, f)
    ok = p > LB_ALPHA and overall <= FLOOR_RATIO * floor_overall
    return ok, overall, floor_overall, p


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
             max_effects: int = MAX_EFFECTS, periodic: Periodic | None = None,
             hold: str | None = None) -> Diagnosis:
    """Diagnose an experiment: linear model, residual, effects added while BIC allows.

    Parameters
    ----------
    exp : the experiment (its truth record is read only to score the modal parameters).
    order : ERA order of the initial linear model (default twice the number of outputs).
    max_effects : at most this many effects are added.
    periodic : for periodic excitation (a multisine): the period, the leading periods to
        drop and the excited band. The linear model then starts from the periodic study's
        physical modes (``harness.studies.measured.periodic_study``, as many as are stable, not
        one per output), the fit is to the averaged period in its steady state on the
        band's lines, and the noise floor is the spread over periods.
    hold : input between samples, "zoh" or "foh" (default :func:`default_hold`).
    """
    from threadpoolctl import threadpool_limits

    if hold is not None and hold not in HOLDS:
        raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")
    # one BLAS thread: the many small SVDs of the fits slow down 100x under contention
    with threadpool_limits(limits=1, user_api="blas"):
        return _diagnose(exp, order, max_effects, periodic, hold)


#: warm-up of a periodic fit: the slowest mode decays by exp(-WARMUP_DECAYS) before scoring
WARMUP_DECAYS = 8.0


def _periodic_model(exp: Experiment, periodic: Periodic,
                    order: int | None = None) -> tuple[ModalModel, tuple[str, ...]]:
    """The periodic study's physical modes (or, with ``order``, every mode of ERA at that
    order) as a second-order model: the corrected one when its Xi is a damping matrix
    (positive semi-definite), else the CBSI one (diagonal Xi)."""
    from harness.studies.measured import periodic_study

    p, m = len(exp.outputs), len(exp.inputs)
    residual = np.zeros((p, m, 2)) if periodic.band_hz is not None else None
    if order is not None:
        mm = replace(_initial_model(exp, order, periodic), residual=residual)
        return mm, (f"linear model: the {mm.n} strongest modes of ERA at order {order} "
                    "(Markov parameters by the FRF route)",)
    res = periodic_study(exp, period=periodic.period, discard_periods=periodic.discard_periods,
                         n_periods=periodic.n_periods, band_hz=periodic.band_hz,
                         markov_dt=periodic.markov_dt, name="diagnose")
    cb, cm = res.cbsi, res.corrected
    phys = (cm is not None and len(cm.omega2) == len(cb.omega2)
            and np.linalg.eigvalsh(cm.Xi)[0] >= 0)
    if phys:
        mm = ModalModel(np.asarray(cm.omega2, float), np.asarray(cm.Xi, float),
                        np.real(cm.phi_y), np.real(cm.phi_u), residual)
    else:
        mm = ModalModel(np.asarray(cb.omega2, float), np.diag(cb.xi), np.real(cb.phi_y),
                        np.real(cb.phi_u), residual, xi_diagonal=len(cb.omega2) > p)
    f_hz = np.sqrt(mm.omega2) / (2 * np.pi)
    note = (f"linear model: {mm.n} physical modes of the periodic study "
            f"({', '.join(f'{f:.3f}' for f in np.sort(f_hz))} Hz), "
            + ("corrected Xi" if phys else "CBSI (diagonal) Xi: the correction was not "
               "a damping matrix" + (", Xi held diagonal (more modes than sensors)"
                                     if mm.xi_diagonal else ""))
            + ("; with out-of-band residual terms (mass line, static flexibility)"
               if residual is not None else ""))
    return mm, (note,)


def _diagnose(exp: Experiment, order: int | None, max_effects: int,
              periodic: Periodic | None, hold: str | None) -> Diagnosis:
    if periodic is None:
        d = _data(exp, hold)
        mm0 = _initial_model(exp, order)
        notes: tuple[str, ...] = ()
    else:
        if any(t.excitation == "pulse" for t in exp.tests):
            raise ValueError("periodic= (--period) is for periodic excitation, but the file "
                             "holds pulse tests: drop --period to diagnose them as pulses")
        mm0, notes = _periodic_model(exp, periodic, order)
        decay = np.diag(mm0.Xi) / 2  # zeta omega of each mode, 1/s
        seconds = WARMUP_DECAYS / max(float(np.min(decay)), 1e-12)
        warmup = int(np.clip(math.ceil(seconds / (periodic.period * exp.dt)), 1, 20))
        d = _periodic_data(exp, periodic, hold, warmup)
        notes += (f"periodic: the average of the periods after discarding "
                  f"{periodic.discard_periods}, {warmup} warm-up period(s), scored on "
                  + ("all lines" if d.lines is None else
                     f"{int(d.lines.sum())} lines in {periodic.band_hz[0]:g}-"
                     f"{periodic.band_hz[1]:g} Hz")
                  + "; noise floor: the spread over periods; noise test: F",)
    notes += (f"input hold between samples: {d.hold}",)
    if periodic is not None:
        mm0 = fit_periodic_linear(d, mm0)
    f = fit(d, mm0)
    first = f
    n_obs = d.n_obs
    ok, overall, floor, p_lb = _consistent(d, f)
    found: list[FoundEffect] = []
    tried: list[dict] = []
    first_candidates: tuple[dict, ...] = ()
    # an effect must remove MIN_GAIN of the residual energy; once that would take the
    # residual below the noise floor no candidate can pass, so the (costly) search stops.
    # The first search always runs when the residual is not white: a broadband model
    # error (a delayed feed-through spike of an accelerometer) inflates the floor estimate
    while (not ok and len(found) < max_effects
           and (not found or overall**2 * (1 - MIN_GAIN) > floor**2)):
        cands = candidates(d, f)
        if not first_candidates:
            first_candidates = tuple(
                {"kind": c.effect.kind,
                 "location": None if c.effect.channel is None else exp.outputs[c.effect.channel],
                 "explained": c.explained} for c in cands[:6])
        best = None
        # the runner-up (the best of another kind) is fitted too when its score is close:
        # a first-order score cannot separate a delay on one channel from one on all
        # (acceleration outputs), nor a missing mode from a cubic spring (the F-16)
        other = next((c for c in cands[1:] if c.effect.kind != cands[0].effect.kind), None)
        for i, c in enumerate([cands[0]] + ([other] if other is not None else [])):
            if i and (best is not None and c.explained < RUNNER_UP * cands[0].explained):
                break
            # a periodic record's warm-up makes one nonlinear simulation take 2-3 s (F-16:
            # 24 576 samples): with a structural effect in the model only the effects are
            # fitted, the linear model held (with it, ~30 min per candidate)
            held = d.noise_var is not None and any(
                e.kind in fx.STRUCTURAL for e in f.effects + (c.effect,))
            trial = fit(d, f.model, f.effects + (c.effect,), linear="none" if held else None)
            change = bic(trial, n_obs) - bic(f, n_obs)
            tried.append({"round": len(found) + 1, "kind": c.effect.kind,
                          "location": None if c.effect.channel is None
                          else exp.outputs[c.effect.channel],
                          "explained": c.explained, "sse_gain": 1 - trial.sse / f.sse,
                          "bic_change": float(change), "linear_held": bool(held),
                          "kept": False})
            # BIC alone accepts tiny systematic terms on long records: ask for a visible gain
            if (change < -BIC_MARGIN and trial.sse < (1 - MIN_GAIN) * f.sse
                    and (best is None or change < best[2])):
                best = (c, trial, change)
        if best is None:
            break
        c, trial, change = best
        next(t for t in reversed(tried) if t["bic_change"] == float(change))["kept"] = True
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
        ljung_box_p=p_lb if d.noise_var is None else None, model_before=first.model,
        model_after=f.model, residual_before=first.residual, residual_after=f.residual,
        truth_error_before=truth_error(exp, first.model),
        truth_error_after=truth_error(exp, f.model), candidates=first_candidates,
        noise_test="ljung-box" if d.noise_var is None else "F vs the spread over periods",
        noise_test_p=p_lb, notes=notes, noise_spectrum=d.noise_spectrum, lines=d.lines,
        trials=tuple(tried))


def plot_residuals(dg: Diagnosis, outputs: Sequence[str], dt: float, path, test: int = -1):
    """PNG of one test's residual per channel before and after the effects were added: in
    time, or for a periodic record as a spectrum on the scored lines against the noise
    of the averaged period (the spread over periods)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from harness.data.atomic import atomic_path

    r0, r1 = dg.residual_before[test], dg.residual_after[test]
    periodic = dg.noise_spectrum is not None
    fig, axes = plt.subplots(len(outputs), 1, figsize=(8, 1.8 * len(outputs) + 0.6),
                             sharex=True, squeeze=False)
    after = "with effects" if dg.effects else "(no effect)"
    if periodic:
        f = np.fft.rfftfreq(r0.shape[0], dt)
        keep = np.ones(f.size, bool) if dg.lines is None else dg.lines
        R0, R1 = np.abs(np.fft.rfft(r0, axis=0)), np.abs(np.fft.rfft(r1, axis=0))
        for j, ax in enumerate(axes[:, 0]):
            ax.semilogy(f[keep], R0[keep, j], lw=0.8, label="residual, linear model")
            ax.semilogy(f[keep], R1[keep, j], lw=0.8, label=f"residual, {after}")
            ax.semilogy(f[keep], dg.noise_spectrum[test][keep, j], lw=0.8, color="0.5",
                        label="noise of the average (spread over periods)")
            ax.set_ylabel(f"|DFT| {outputs[j]}")
        axes[-1, 0].set_xlabel("frequency, Hz")
    else:
        t = np.arange(r0.shape[0]) * dt
        for j, ax in enumerate(axes[:, 0]):
            ax.plot(t, r0[:, j], lw=0.8, label="linear model")
            ax.plot(t, r1[:, j], lw=0.8, label=after)
            ax.set_ylabel(f"{outputs[j]} residual")
        axes[-1, 0].set_xlabel("t, s")
    axes[0, 0].legend(loc="upper right", fontsize=7)
    found = ", ".join(f"{e.kind}@{e.location or 'record'}" for e in dg.effects) or "none"
    axes[0, 0].set_title(f"NRMSE {dg.nrmse_before:.3g} -> {dg.nrmse_after:.3g} "
                         f"(noise floor {dg.noise_floor:.3g}); effects: {found}", fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


__all__ = ["Diagnosis", "FoundEffect", "ModalModel", "candidates", "diagnose", "ljung_box",
           "noise_floor", "plot_residuals", "simulate_model", "truth_error"]
