"""Compiled nonlinear simulation of the diagnosis model, with effect-parameter sensitivities.

:func:`simulate_model_compiled` is a drop-in for :func:`harness.diagnosis.simulate_model`
(same arguments, same return): the sub-stepped recursion of the modal model with structural
effect forces runs in one numba kernel instead of a Python loop over samples and sub-steps.
The kernel repeats the Python loop's arithmetic step for step (same discretization from
``_discrete``/``_ramp_gain``, Heun average of the smooth forces over each sub-step, then the
stick/slip impulse of dry friction), so the two agree to rounding (the tests hold them to
1e-10 relative). Where numba is missing, or no effect is structural, the Python function runs.

Effect forces, acting on the structure along a row ``w`` of output mode shapes (a grounded
effect at output j: ``w = phi_y[j]``; a relative one between outputs a and b:
``w = phi_y[a] - phi_y[b]``, force +f at a and -f at b; the position and velocity it sees
are ``d = w q``, ``dv = w q'``):

=============================  ==========  =======================
kind                           parameter   force f(d, dv)
=============================  ==========  =======================
coulomb_friction               force       stick/slip, |f| <= force
cubic_stiffness                k3          -k3 d^3
quadratic_damping              c2          -c2 dv |dv|
quadratic_stiffness            k2          -k2 d^2  (even term)
relative_cubic_stiffness       k3          -k3 d^3
relative_quadratic_stiffness   k2          -k2 d^2
relative_quadratic_damping     c2          -c2 dv |dv|
relative_damping               c1          -c1 dv
=============================  ==========  =======================

The relative kinds take a :class:`RelativeEffect` (a :class:`FittedEffect` with the second
output index ``other``). Forces are in the model's modal-mass units (the symmetric gauge of
``ModalModel``), positions in output units.

Sensitivities (:func:`simulate_with_sensitivity`): the derivative of the output with respect
to each structural effect's parameter, by the forward sensitivity equations of the discrete
recursion run in the same kernel (the exact derivative of the simulated output, stick/slip
branches included), so a fit of the effect parameters needs no finite differences.

Why numba: the recursion is sequential in time and nonlinear, so it cannot be vectorized
over samples; its per-step work (a 2n x 2n product and a few scalar forces) is far too
small for numpy calls to amortize their overhead. ``benchmarks/bench_diagnosis.py`` measures
the kernel against the Python loop in one run.

Over 500 lines because the kernel is written as scalar loops (numba's fast form), which the
sensitivity columns double; it is one function so that numba compiles (and caches) one thing.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cache

import numpy as np

from harness import effects as fx
from harness.diagnosis import (
    HOLDS,
    SUBSTEPS,
    SUBSTEPS_SMOOTH,
    FittedEffect,
    ModalModel,
    _discrete,
    _input_steps,
    _ramp_gain,
    _state_matrices,
    oscillator_response,
)
from harness.diagnosis import simulate_model as simulate_model_python
from harness.errors import HarnessError

#: kind -> (kernel code, parameter name, relative); code 0 is dry friction (an impulse)
KERNEL_KINDS: dict[str, tuple[int, str, bool]] = {
    "coulomb_friction": (0, "force", False),
    "cubic_stiffness": (1, "k3", False),
    "quadratic_damping": (2, "c2", False),
    "quadratic_stiffness": (3, "k2", False),
    "relative_cubic_stiffness": (1, "k3", True),
    "relative_quadratic_stiffness": (3, "k2", True),
    "relative_quadratic_damping": (2, "c2", True),
    "relative_damping": (4, "c1", True),
}
#: the kinds this module adds, as the fit's ``_EFFECT_PARAMS`` entries (to merge there)
EFFECT_PARAMS = {k: (v[1],) for k, v in KERNEL_KINDS.items() if k not in fx.STRUCTURAL}
#: structural kinds (the Python loop's and the new ones)
KERNEL_STRUCTURAL = tuple(KERNEL_KINDS)


class KernelError(HarnessError):
    """A structural effect the kernel cannot simulate as given."""


@dataclass(frozen=True)
class RelativeEffect(FittedEffect):
    """An effect between two outputs: force +f at ``channel``, -f at ``other``, driven by
    the difference of their positions and velocities."""

    other: int | None = None


# ------------------------------------------------------------------------------ the kernel


def _kernel(Ad, Bg, W, codes, coef, drive, r0, r1, substeps, want_sens):  # pragma: no cover
    """States, effect forces at the samples, and their parameter sensitivities.

    Ad (ns, ns), Bg (ns, E): one sub-step's state map and response to a unit force held over
    it along W (E, n); drive (B, N, ns) the held input's part of a sub-step; r0, r1
    (B, N or 0, ns) the first-order hold's ramp parts (sub-step i adds (i r0 + r1) / S).
    Returns states (B, N, ns), force (B, N, E) and, with ``want_sens``, their derivatives
    (B, N, ns, E) and (B, N, E, E) with respect to ``coef``. A state that turns non-finite
    ends its test: the rest is NaN (the Python loop's output is all-NaN then as well).
    """
    nb, N, ns = drive.shape
    n = ns // 2
    ne = W.shape[0]
    P = ne if want_sens else 0
    foh = r0.shape[1] == N and N > 0
    states = np.empty((nb, N, ns))
    force = np.zeros((nb, N, ne))
    dstates = np.zeros((nb, N, ns, P))
    dforce = np.zeros((nb, N, ne, P))
    # velocity change of a friction DOF per unit force held over a sub-step
    gvel = np.zeros(ne)
    for e in range(ne):
        for j in range(n):
            gvel[e] += W[e, j] * Bg[n + j, e]
    x = np.zeros(ns)
    xn = np.zeros(ns)
    pt = np.zeros(ns)
    S = np.zeros((ns, P))
    Sn = np.zeros((ns, P))
    dpt = np.zeros((ns, P))
    fs = np.zeros((2, ne))
    dfs = np.zeros((2, ne, P))
    fdry = np.zeros(ne)
    dfdry = np.zeros((ne, P))
    for b in range(nb):
        x[:] = 0.0
        S[:, :] = 0.0
        fdry[:] = 0.0
        dfdry[:, :] = 0.0
        for k in range(N):
            states[b, k] = x
            if P:
                dstates[b, k] = S
            for e in range(ne):
                if codes[e] == 0 and k > 0:
                    force[b, k, e] = fdry[e]
                    for c in range(P):
                        dforce[b, k, e, c] = dfdry[e, c]
            for i in range(substeps):
                # the linear part of the sub-step: xn = Ad x + drive (+ ramp), Sn = Ad S
                for r in range(ns):
                    acc = drive[b, k, r]
                    if foh:
                        acc += (i * r0[b, k, r] + r1[b, k, r]) / substeps
                    for j in range(ns):
                        acc += Ad[r, j] * x[j]
                    xn[r] = acc
                    for c in range(P):
                        acc = 0.0
                        for j in range(ns):
                            acc += Ad[r, j] * S[j, c]
                        Sn[r, c] = acc
                # Heun: smooth forces at both ends of the sub-step (stage 0 at x, stage 1
                # at the Euler end point xn + Bg f0), averaged
                pt[:] = x
                dpt[:, :] = S
                for stage in range(2):
                    for e in range(ne):
                        code = codes[e]
                        fs[stage, e] = 0.0
                        for c in range(P):
                            dfs[stage, e, c] = 0.0
                        if code == 0:
                            continue
                        d = 0.0
                        dv = 0.0
                        for j in range(n):
                            d += W[e, j] * pt[j]
                            dv += W[e, j] * pt[n + j]
                        ce = coef[e]
                        if code == 1:
                            basis, gp, gv = -d * d * d, -3.0 * ce * d * d, 0.0
                        elif code == 2:
                            basis, gp, gv = -dv * abs(dv), 0.0, -2.0 * ce * abs(dv)
                        elif code == 3:
                            basis, gp, gv = -d * d, -2.0 * ce * d, 0.0
                        else:
                            basis, gp, gv = -dv, 0.0, -ce
                        fs[stage, e] = ce * basis
                        for c in range(P):
                            wd = 0.0
                            wv = 0.0
                            for j in range(n):
                                wd += W[e, j] * dpt[j, c]
                                wv += W[e, j] * dpt[n + j, c]
                            dfs[stage, e, c] = gp * wd + gv * wv
                        if P:
                            dfs[stage, e, e] += basis
                    if stage == 0:
                        if i == 0:  # the force at the sample (acceleration outputs)
                            for e in range(ne):
                                if codes[e] != 0:
                                    force[b, k, e] = fs[0, e]
                                    for c in range(P):
                                        dforce[b, k, e, c] = dfs[0, e, c]
                        for r in range(ns):
                            acc = xn[r]
                            for e in range(ne):
                                acc += Bg[r, e] * fs[0, e]
                            pt[r] = acc
                            for c in range(P):
                                acc = Sn[r, c]
                                for e in range(ne):
                                    acc += Bg[r, e] * dfs[0, e, c]
                                dpt[r, c] = acc
                for r in range(ns):
                    acc = 0.0
                    for e in range(ne):
                        acc += Bg[r, e] * (0.5 * (fs[0, e] + fs[1, e]))
                    xn[r] += acc
                    for c in range(P):
                        acc = 0.0
                        for e in range(ne):
                            acc += Bg[r, e] * (0.5 * (dfs[0, e, c] + dfs[1, e, c]))
                        Sn[r, c] += acc
                # dry friction as MuJoCo's hard frictionloss: the force that stops the DOF
                # over the sub-step if within +-F (stick), else +-F against it (slip);
                # clip as numpy does: min(max(a, -F), F)
                for e in range(ne):
                    if codes[e] != 0:
                        continue
                    F = coef[e]
                    v = 0.0
                    for j in range(n):
                        v += W[e, j] * xn[n + j]
                    a = -v / gvel[e]
                    f = a
                    branch = 0
                    if f < -F:
                        f, branch = -F, -1
                    if f > F:
                        f, branch = F, 1
                    fdry[e] = f
                    for c in range(P):
                        if branch == 0:
                            dv = 0.0
                            for j in range(n):
                                dv += W[e, j] * Sn[n + j, c]
                            dfdry[e, c] = -dv / gvel[e]
                        else:
                            dfdry[e, c] = branch * (1.0 if c == e else 0.0)
                    for r in range(ns):
                        xn[r] += f * Bg[r, e]
                        for c in range(P):
                            Sn[r, c] += dfdry[e, c] * Bg[r, e]
                x[:] = xn
                S[:, :] = Sn
            finite = True
            for r in range(ns):
                if not np.isfinite(x[r]):
                    finite = False
            if not finite:
                states[b, k + 1 :] = np.nan
                force[b, k + 1 :] = np.nan
                dstates[b, k + 1 :] = np.nan
                dforce[b, k + 1 :] = np.nan
                break
    return states, force, dstates, dforce


@cache
def _compiled():
    """The numba-compiled kernel (compiled on first call, cached on disk), or None."""
    try:
        import numba
    except ImportError:
        return None
    # fastmath off: the kernel must repeat the Python loop's arithmetic to rounding
    return numba.njit(cache=True, fastmath=False, nogil=True)(_kernel)


def numba_available() -> bool:
    """Whether the compiled kernel can run (numba importable)."""
    return _compiled() is not None


# ------------------------------------------------------------------------------ the model


def _rows(mm: ModalModel, structural: Sequence[FittedEffect]) -> np.ndarray:
    """(E, n) the mode-shape row each effect's force acts along."""
    p = mm.phi_y.shape[0]
    W = np.empty((len(structural), mm.n))
    for r, e in enumerate(structural):
        other = getattr(e, "other", None)
        relative = KERNEL_KINDS[e.kind][2]
        if e.channel is None or not 0 <= e.channel < p:
            raise KernelError(f"effect {e.kind} needs an output index in 0..{p - 1}, "
                              f"got {e.channel!r}")
        if relative:
            if other is None or not 0 <= other < p or other == e.channel:
                raise KernelError(f"effect {e.kind} acts between two outputs: give a "
                                  f"RelativeEffect whose 'other' (got {other!r}) is an output "
                                  f"index in 0..{p - 1} other than its channel {e.channel}")
            W[r] = mm.phi_y[e.channel] - mm.phi_y[other]
        else:
            if other is not None:
                raise KernelError(f"effect {e.kind} is grounded; a force between two outputs "
                                  f"is its relative_ kind")
            W[r] = mm.phi_y[e.channel]
    return W


def _run(mm: ModalModel, structural: Sequence[FittedEffect], u: np.ndarray, dt: float,
         substeps: int | None, hold: str, want_sens: bool, kernel):
    """The kernel's states, forces (and sensitivities) and the force rows W."""
    A, B = _state_matrices(mm)
    if substeps is None:
        friction = any(KERNEL_KINDS[e.kind][0] == 0 for e in structural)
        substeps = SUBSTEPS if friction else SUBSTEPS_SMOOTH
    h = dt / substeps
    W = _rows(mm, structural)
    G = W.T
    # the same discretization as the Python loop, so both step the same matrices
    Ad, BdAll = _discrete(A, np.hstack([B, np.vstack([np.zeros_like(G), G])]), h)
    Bd, Bg = BdAll[:, : B.shape[1]], BdAll[:, B.shape[1] :]
    drive = np.ascontiguousarray(u @ Bd.T)
    if hold == "foh":
        du = _input_steps(u)
        r0 = np.ascontiguousarray(du @ Bd.T)
        r1 = np.ascontiguousarray(du @ _ramp_gain(A, B, h).T)
    else:
        r0 = r1 = np.zeros((u.shape[0], 0, 2 * mm.n))
    codes = np.array([KERNEL_KINDS[e.kind][0] for e in structural], np.int64)
    missing = [(e.kind, KERNEL_KINDS[e.kind][1]) for e in structural
               if KERNEL_KINDS[e.kind][1] not in e.parameters]
    if missing:
        raise KernelError("effect parameters missing: " + ", ".join(
            f"{kind} needs {name!r}" for kind, name in missing))
    coef = np.array([float(e.parameters[KERNEL_KINDS[e.kind][1]]) for e in structural])
    out = kernel(np.ascontiguousarray(Ad), np.ascontiguousarray(Bg), W, codes, coef, drive,
                 r0, r1, int(substeps), bool(want_sens))
    return (*out, W)


def _sensed(mm: ModalModel, states: np.ndarray, force: np.ndarray, W: np.ndarray,
            u: np.ndarray | None, quantity: str) -> np.ndarray:
    """(..., p) the output ``quantity`` of (..., 2n) states; acceleration: phi_y q'' with
    the held input's feed-through (``u``; None for a sensitivity) and the effect forces
    (..., E) along W at the sample, as :func:`simulate_model` senses them."""
    n = mm.n
    if quantity == "displacement":
        return states[..., :n] @ mm.phi_y.T
    if quantity == "velocity":
        return states[..., n:] @ mm.phi_y.T
    if quantity == "acceleration":
        qdd = -states[..., :n] * mm.omega2 - states[..., n:] @ mm.Xi.T + force @ W
        if u is not None:
            qdd = qdd + u @ mm.phi_u
        return qdd @ mm.phi_y.T
    raise ValueError(f"output quantity must be displacement, velocity or acceleration, "
                     f"not {quantity!r}")


def _check(effects: Sequence[FittedEffect], hold: str) -> tuple[list, list]:
    if hold not in HOLDS:
        raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")
    structural = [e for e in effects if e.kind in KERNEL_KINDS]
    others = [e for e in effects if e.kind not in KERNEL_KINDS]
    if structural and any(e.kind == "implicit_integrator" for e in others):
        # the Python loop ignores the integrator when a structural effect is present
        others = [e for e in others if e.kind != "implicit_integrator"]
    return structural, others


def _output_effects(y: np.ndarray, dy: np.ndarray | None, effects: Sequence[FittedEffect],
                    u: np.ndarray, dt: float, quantity: str, hold: str) -> None:
    """Apply the output-side effects in place, in order, as :func:`simulate_model` does;
    the delays act on the sensitivities too (they are linear in the output)."""
    t = np.arange(y.shape[1]) * dt
    for e in effects:
        prm, j = e.parameters, e.channel
        if e.kind == "sensor_bias":
            y[..., j] += prm["offset"] + prm["drift"] * t
        elif e.kind == "sensor_delay":
            y[..., j : j + 1] = fx.delay_signal(y[..., j : j + 1], dt, prm["seconds"])
            if dy is not None:
                dy[:, :, j] = fx.delay_signal(dy[:, :, j], dt, prm["seconds"])
        elif e.kind == "sample_offset":
            y[...] = fx.delay_signal(y, dt, prm["seconds"])
            if dy is not None:
                shape = dy.shape
                dy[...] = fx.delay_signal(dy.reshape(*shape[:2], -1), dt,
                                          prm["seconds"]).reshape(shape)
        elif e.kind == "unmodeled_mode":
            xm = oscillator_response(u, dt, prm["frequency_hz"],
                                     max(prm["damping_ratio"], 0.0), quantity, hold)
            for c in range(y.shape[-1]) if j is None else (j,):
                y[..., c] += prm[f"gain_{c}"] * xm
        else:
            raise KernelError(f"effect kind {e.kind!r} is not simulated by the kernel")


def _simulate(mm, effects, u, dt, quantity, substeps, hold, want_sens, kernel):
    structural, others = _check(effects, hold)
    u = np.asarray(u, float)
    states, force, dstates, dforce, W = _run(mm, structural, u, dt, substeps, hold,
                                             want_sens, kernel)
    y = _sensed(mm, states, force, W, u, quantity)
    dy = None
    if want_sens:
        # (B, N, ns, P) -> (B, N, P, ns): the sensitivity columns sensed like states
        dy = np.moveaxis(_sensed(mm, np.moveaxis(dstates, 3, 2), np.moveaxis(dforce, 3, 2), W,
                                 None, quantity), 2, 3)
    if mm.residual is not None:
        udd = np.gradient(np.gradient(u, axis=1), axis=1)  # u'' dt^2
        y = y + u @ mm.residual[:, :, 0].T + udd @ mm.residual[:, :, 1].T
    if not np.all(np.isfinite(y)):  # an unstable trial model: no output effects on inf
        y = np.full_like(y, np.nan)
        dy = None if dy is None else np.full_like(dy, np.nan)
    else:
        _output_effects(y, dy, others, u, dt, quantity, hold)
    return y, states, dy


def simulate_model_compiled(mm: ModalModel, effects: Sequence[FittedEffect], u: np.ndarray,
                            dt: float, quantity: str = "displacement",
                            substeps: int | None = None, return_state: bool = False,
                            hold: str = "zoh"):
    """(B, N, p) outputs of the modal model plus effects for (B, N, m) inputs: the compiled
    :func:`harness.diagnosis.simulate_model` (same arguments and return, see there).

    Runs the numba kernel when an effect is structural and numba is importable; otherwise
    the Python function (without structural effects it needs no loop; without numba it is
    the reference loop). The kinds this module adds (see the table at the top) run in the
    kernel, or, without numba, in the same kernel as plain (slow) Python.
    """
    structural, _ = _check(effects, hold)
    kernel = _compiled()
    if not structural or (kernel is None
                          and all(e.kind in fx.STRUCTURAL and getattr(e, "other", None) is None
                                  for e in structural)):
        return simulate_model_python(mm, effects, u, dt, quantity, substeps, return_state, hold)
    y, states, _ = _simulate(mm, effects, u, dt, quantity, substeps, hold, False,
                             kernel or _kernel)
    return (y, states) if return_state else y


def simulate_with_sensitivity(mm: ModalModel, effects: Sequence[FittedEffect], u: np.ndarray,
                              dt: float, quantity: str = "displacement",
                              substeps: int | None = None,
                              hold: str = "zoh") -> tuple[np.ndarray, np.ndarray]:
    """Outputs and their derivatives with respect to the structural effects' parameters.

    Returns
    -------
    y : (B, N, p) as :func:`simulate_model_compiled`.
    dy : (B, N, p, E) d y / d theta_e, one column per structural effect in the order they
        appear in ``effects`` (theta_e its one parameter: force, k3, c2, k2 or c1; output
        units per parameter unit). The exact derivative of the discrete recursion (the
        sensitivity equations stepped beside the states); delays act on it as on y. NaN
        where y is.
    """
    y, _, dy = _simulate(mm, effects, u, dt, quantity, substeps, hold, True,
                         _compiled() or _kernel)
    return y, dy


# ------------------------------------------------------------------------------ fitting


def effect_residual_jacobian(d, mm: ModalModel, effects: Sequence[FittedEffect]):
    """Weighted residual of a record and its Jacobian with respect to the structural
    effects' parameters, in the fit's form (``r = ((y - project(y_model)) * weight).ravel()``).

    ``d``: the fit's data (``harness.diagnosis._Data``: u, y_scored, project, weight). Returns
    r (M,) and J = dr/dtheta (M, E), columns as in :func:`simulate_with_sensitivity`; one
    simulation instead of 1 + E for a finite-difference Jacobian.
    """
    y, dy = simulate_with_sensitivity(mm, effects, d.u, d.dt, d.quantity, hold=d.hold)
    r = ((d.y_scored - d.project(y)) * d.weight).ravel()
    B, N, p, E = dy.shape
    dyp = d.project(dy.reshape(B, N, p * E)).reshape(B, -1, p, E)
    return r, -(dyp * d.weight[..., None]).reshape(-1, E)


def fit_effects_held(d, mm: ModalModel, effects: Sequence[FittedEffect], *,
                     jac: str = "analytic", max_nfev: int | None = None):
    """Least-squares fit of the structural effects' parameters with the linear model held.

    ``jac``: "analytic" (the sensitivities, one simulation per Jacobian) or "2-point"
    (scipy's finite differences, as :func:`harness.diagnosis.fit` does). Parameters start at
    their given values, bounded as the fit bounds them (friction force and c2 >= 0), scaled
    by their start. Returns the fitted effects and scipy's result (``nfev``, ``njev``,
    ``cost``; ``x`` in the scaled coordinates).
    """
    import scipy.optimize

    structural = [i for i, e in enumerate(effects) if e.kind in KERNEL_KINDS]
    names = [KERNEL_KINDS[effects[i].kind][1] for i in structural]
    v0 = np.array([effects[i].parameters[k] for i, k in zip(structural, names, strict=True)])
    lo = np.array([0.0 if k in ("force", "c2") else -np.inf for k in names])
    v0 = np.maximum(v0, lo + 1e-12 * np.abs(v0))

    def with_(v):
        out = list(effects)
        for i, k, x in zip(structural, names, v, strict=True):
            out[i] = replace(effects[i], parameters={**effects[i].parameters, k: float(x)})
        return out

    def guard(a):  # an unstable trial step: a large finite residual sends the solver back
        return np.where(np.isfinite(a), a, 1e6)

    # the solver works on z = theta / scale: scipy's gtol test reads the gradient unscaled
    # by x_scale, and dr/dk3 ~ 1e-10 (k3 ~ 1e9) stopped the fit at its start ("gtol
    # termination" after one evaluation; harness.diagnosis.fit(linear="none") does so)
    scale = np.abs(v0) + 1e-3 * (np.max(np.abs(v0)) if v0.size else 1.0)

    def fun(z):
        with np.errstate(all="ignore"):
            yp = simulate_model_compiled(mm, with_(z * scale), d.u, d.dt, d.quantity,
                                         hold=d.hold)
            return guard(((d.y_scored - d.project(yp)) * d.weight).ravel())

    def jacobian(z):
        with np.errstate(all="ignore"):
            return guard(effect_residual_jacobian(d, mm, with_(z * scale))[1] * scale)

    res = scipy.optimize.least_squares(fun, v0 / scale,
                                       jac=jacobian if jac == "analytic" else jac,
                                       method="trf", bounds=(lo / scale, np.inf),
                                       max_nfev=max_nfev or 40 * max(len(v0), 1))
    return tuple(with_(res.x * scale)), res


__all__ = ["EFFECT_PARAMS", "KERNEL_KINDS", "KERNEL_STRUCTURAL", "KernelError", "RelativeEffect",
           "effect_residual_jacobian", "fit_effects_held", "numba_available",
           "simulate_model_compiled", "simulate_with_sensitivity"]
