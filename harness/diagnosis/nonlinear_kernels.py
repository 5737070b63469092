"""Effect-parameter sensitivities of the compiled diagnosis model, and the fits they allow.

:func:`harness.diagnosis.simulate.simulate_model` runs its sub-stepped recursion with
structural effects in the numba kernel of :mod:`harness.diagnosis.kernel` (when numba is
importable); :func:`simulate_model_compiled` is that function with the kernel asked for.
The kernel repeats the Python loop's arithmetic step for step, so the two agree to rounding
(the tests hold them to 1e-10 relative).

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

"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from harness.config.diagnosis import DEFAULT, DiagnosisConfig
from harness.effects import registry
from harness.effects.base import FittedEffect, RelativeEffect
from harness.effects.lti import HOLDS

from .kernel import KernelError, _kernel, numba_available, run_kernel  # noqa: F401 (tests)
from .model import ModalModel, base_states, with_extra_modes
from .simulate import force_rows, simulate_model

#: kind -> (kernel code, parameter name, relative), of the registry's kinds the kernel runs;
#: code 0 is dry friction (an impulse)
KERNEL_KINDS: dict[str, tuple[int, str, bool]] = {
    name: (k.kernel_code, next(iter(k.defaults)), k.relative)
    for name, k in registry.KINDS.items() if k.kernel_code is not None}
#: structural kinds the kernel runs
KERNEL_STRUCTURAL = tuple(KERNEL_KINDS)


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
    fam = [registry.family(e.kind) for e in effects]
    structural = [e for e, f in zip(effects, fam, strict=True) if f == "structural"]
    # the model ignores the integrator when a structural effect is present
    others = [e for e, f in zip(effects, fam, strict=True) if f == "output"]
    uncoded = [e.kind for e in structural if e.kind not in KERNEL_KINDS]
    if uncoded:
        raise KernelError(f"effect kinds without a kernel code: {', '.join(uncoded)}")
    return structural, others


def _output_effects(y: np.ndarray, effects: Sequence[FittedEffect], u: np.ndarray, dt: float,
                    quantity: str, hold: str) -> np.ndarray:
    """``y`` with the output-side effects applied in order, as :func:`simulate_model` does."""
    t = np.arange(y.shape[1]) * dt
    for e in effects:
        y = registry.get(e.kind).output(y, u, t, dt, e.channel, e.parameters, quantity, hold)
    return y


def _simulate(mm, effects, u, dt, quantity, substeps, hold, want_sens, kernel,
              config: DiagnosisConfig = DEFAULT):
    structural, others = _check(effects, hold)
    u = np.asarray(u, float)
    n_own = mm.n
    mm = with_extra_modes(mm, effects)  # an extra mode's state is in the recursion
    W = force_rows(mm, structural)
    if substeps is None:
        friction = any(KERNEL_KINDS[e.kind][0] == 0 for e in structural)
        substeps = config.substeps if friction else config.substeps_smooth
    codes = np.array([KERNEL_KINDS[e.kind][0] for e in structural], np.int64)
    coef = np.array([float(e.parameters[KERNEL_KINDS[e.kind][1]]) for e in structural])
    states, force, dstates, dforce = run_kernel(mm, W, codes, coef, u, dt, int(substeps), hold,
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
    elif others:
        y = _output_effects(y, others, u, dt, quantity, hold)
        if dy is not None:
            # the output transforms are affine in the output: a sensitivity sees their
            # linear part T(z) - T(0) (a delay delays it, a bias or extra mode drops out)
            zero = _output_effects(np.zeros_like(y), others, u, dt, quantity, hold)
            dy = np.stack([_output_effects(np.ascontiguousarray(dy[..., c]), others, u, dt,
                                           quantity, hold) - zero
                           for c in range(dy.shape[-1])], axis=-1)
    return y, base_states(states, n_own), dy


def simulate_model_compiled(mm: ModalModel, effects: Sequence[FittedEffect], u: np.ndarray,
                            dt: float, quantity: str = "displacement",
                            substeps: int | None = None, return_state: bool = False,
                            hold: str = "zoh"):
    """(B, N, p) outputs of the modal model plus effects for (B, N, m) inputs:
    :func:`harness.diagnosis.simulate.simulate_model` (same arguments and return, see there)
    with its recursion in the kernel (compiled; without numba the same code as plain Python,
    slow) whenever an effect is structural."""
    return simulate_model(mm, effects, u, dt, quantity, substeps, return_state, hold,
                          engine="kernel")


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
    y, _, dy = _simulate(mm, effects, u, dt, quantity, substeps, hold, True, None)
    return y, dy


# ------------------------------------------------------------------------------ fitting


def effect_residual_jacobian(d, mm: ModalModel, effects: Sequence[FittedEffect]):
    """Weighted residual of a record and its Jacobian with respect to the structural
    effects' parameters, in the fit's form (``r = ((y - project(y_model)) * weight).ravel()``).

    ``d``: the fit's data (:class:`harness.diagnosis.records.Data`: u, y_scored, project,
    weight). Returns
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
    (scipy's finite differences, as :func:`harness.diagnosis.fit.fit` does). Parameters
    start at their given values, bounded as the kinds bound them (friction force, c2, c1
    >= 0), scaled by their start. Returns the fitted effects and scipy's result (``nfev``,
    ``njev``, ``cost``; ``x`` in the scaled coordinates).
    """
    import scipy.optimize

    structural = [i for i, e in enumerate(effects) if e.kind in KERNEL_KINDS]
    names = [KERNEL_KINDS[effects[i].kind][1] for i in structural]
    v0 = np.array([effects[i].parameters[k] for i, k in zip(structural, names, strict=True)])
    lo = np.array([0.0 if k in registry.get(effects[i].kind).nonnegative else -np.inf
                   for i, k in zip(structural, names, strict=True)])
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
    # termination" after one evaluation)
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


__all__ = ["KERNEL_KINDS", "KERNEL_STRUCTURAL", "KernelError", "RelativeEffect",
           "effect_residual_jacobian", "fit_effects_held", "numba_available",
           "simulate_model_compiled", "simulate_with_sensitivity"]
