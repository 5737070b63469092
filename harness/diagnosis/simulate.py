"""The modal model plus effects simulated for given inputs: the prediction every fit scores.

Each effect kind supplies its own term (:class:`harness.effects.base.EffectKind`): a smooth
structural force or a dry friction bound at a DOF, the discrete map of an integrator, or an
output transform. This module applies them; it names no kind.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from harness.config.diagnosis import DEFAULT, DiagnosisConfig
from harness.effects import registry
from harness.effects.base import FittedEffect
from harness.effects.lti import (
    HOLDS,
    discrete,
    discrete_states,
    input_steps,
    linear_states,
    ramp_gain,
)

from .kernel import KernelError, numba_available, run_kernel
from .model import ModalModel, base_states, state_matrices, with_extra_modes

#: simulation engines: "auto" (the compiled kernel when numba is importable and every
#: structural kind has a kernel code, else the Python loop), "python", "kernel"
ENGINES = ("auto", "python", "kernel")


def simulate_model(mm: ModalModel, effects: Sequence[FittedEffect], u: np.ndarray, dt: float,
                   quantity: str = "displacement", substeps: int | None = None,
                   return_state: bool = False, hold: str = "zoh", *,
                   config: DiagnosisConfig = DEFAULT, engine: str = "auto"):
    """(B, N, p) outputs of the modal model plus effects for (B, N, m) inputs.

    Linear part exact (matrix exponential) for the input ``hold`` ("zoh": held over each
    sample; "foh": linear between samples); structural effect forces enter each of
    ``substeps`` sub-steps as a held force, Heun-averaged over its two ends.
    With ``return_state`` also the (B, N, 2n) modal states at the samples. ``engine``
    (:data:`ENGINES`) runs the sub-step recursion in the compiled kernel
    (:mod:`harness.diagnosis.kernel`) or the Python loop: the two agree to rounding.
    """
    if hold not in HOLDS:
        raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    u = np.asarray(u, float)
    nb, N, _ = u.shape
    # an extra mode is a mode of the model with its own state (issue 14 item 4): the
    # recursion runs the enlarged model; the states returned are the model's own modes'
    n_own = mm.n
    mm = with_extra_modes(mm, effects)
    n = mm.n
    A, B = state_matrices(mm)
    kinds = [registry.get(e.kind) for e in effects]
    structural = [e for e, k in zip(effects, kinds, strict=True) if k.family == "structural"]
    maps = [k.discrete_map(mm, dt, e.parameters) for e, k in zip(effects, kinds, strict=True)
            if k.family == "integrator"]
    Cq = mm.phi_y
    states = np.empty((nb, N, 2 * n))
    if maps and not structural:
        Ad, Bd = maps[0]
        states = discrete_states(Ad, u @ Bd.T)
    elif not structural:
        states = linear_states(A, B, u, dt, hold)
    else:
        states, effect_force, G = _nonlinear_states(mm, structural, u, dt, substeps, hold,
                                                    config, engine)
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
    states = base_states(states, n_own) if return_state else states
    if not np.all(np.isfinite(y)):  # an unstable trial model: no output effects on inf
        y = np.full_like(y, np.nan)
        return (y, states) if return_state else y
    t = np.arange(N) * dt
    for e, k in zip(effects, kinds, strict=True):
        y = k.output(y, u, t, dt, e.channel, e.parameters, quantity, hold)
    return (y, states) if return_state else y


def force_rows(mm: ModalModel, structural: Sequence[FittedEffect]) -> np.ndarray:
    """(E, n) the mode-shape row each structural effect's force acts along: ``phi_y[j]``
    at output j (grounded), ``phi_y[a] - phi_y[b]`` between outputs a and b (relative kinds:
    force +f at a, -f at b; their ``RelativeEffect.other`` is b). KernelError naming the fix
    for a bad output index or a relative/grounded mismatch; also for a missing parameter."""
    p = mm.phi_y.shape[0]
    W = np.empty((len(structural), mm.n))
    for r, e in enumerate(structural):
        k = registry.get(e.kind)
        missing = [name for name in k.defaults if name not in e.parameters]
        if missing:
            raise KernelError("effect parameters missing: " + ", ".join(
                f"{e.kind} needs {name!r}" for name in missing))
        other = getattr(e, "other", None)
        if e.channel is None or not 0 <= e.channel < p:
            raise KernelError(f"effect {e.kind} needs an output index in 0..{p - 1}, "
                              f"got {e.channel!r}")
        if k.relative:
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


def use_kernel(structural: Sequence[FittedEffect], engine: str) -> bool:
    """Whether the recursion of ``structural`` effects runs in the kernel under ``engine``."""
    coded = all(registry.get(e.kind).kernel_code is not None for e in structural)
    if engine == "kernel" and not coded:
        raise KernelError("effect kinds without a kernel code: " + ", ".join(
            e.kind for e in structural if registry.get(e.kind).kernel_code is None))
    return engine == "kernel" or (engine == "auto" and coded and numba_available())


def _nonlinear_states(mm: ModalModel, structural: Sequence[FittedEffect], u: np.ndarray,
                      dt: float, substeps: int | None, hold: str, config: DiagnosisConfig,
                      engine: str = "auto"):
    """(states, effect force at the samples (B, N, E), force influence G (n, E)) of the
    modal model with structural effects, sub-stepped (see :func:`simulate_model`)."""
    kinds = [registry.get(e.kind) for e in structural]
    limits = [k.friction_limit(e.parameters) for e, k in zip(structural, kinds, strict=True)]
    W = force_rows(mm, structural)
    if substeps is None:
        friction = any(F is not None for F in limits)
        substeps = config.substeps if friction else config.substeps_smooth
    if use_kernel(structural, engine):
        codes = np.array([k.kernel_code for k in kinds], np.int64)
        coef = np.array([float(e.parameters[next(iter(k.defaults))])
                         for e, k in zip(structural, kinds, strict=True)])
        states, effect_force, _, _ = run_kernel(mm, W, codes, coef, u, dt, int(substeps), hold)
        return states, effect_force, W.T
    return _python_states(mm, structural, kinds, limits, W, u, dt, int(substeps), hold)


def _python_states(mm, structural, kinds, limits, W, u, dt, substeps, hold):
    """The reference Python loop of :func:`_nonlinear_states` (vectorized over tests)."""
    nb, N, _ = u.shape
    n = mm.n
    A, B = state_matrices(mm)
    states = np.empty((nb, N, 2 * n))
    h = dt / substeps
    G = W.T  # (n, E)
    Ad, BdAll = discrete(A, np.hstack([B, np.vstack([np.zeros_like(G), G])]), h)
    Bd, Bg = BdAll[:, : B.shape[1]], BdAll[:, B.shape[1] :]
    drive = u @ Bd.T
    # first-order hold: sub-step i of a sample sees the input ramp's part
    # u_k + (u_k+1 - u_k) i / S, plus the ramp within the sub-step
    ramp = None
    if hold == "foh":
        du, G1 = input_steps(u), ramp_gain(A, B, h)
        ramp = [du @ ((i * Bd + G1) / substeps).T for i in range(substeps)]
    x = np.zeros((nb, 2 * n))
    AdT, BgT = Ad.T, Bg.T
    # positions and velocities of the effect DOFs in one product per sub-step
    Cpv = np.vstack([np.hstack([W, np.zeros_like(W)]), np.hstack([np.zeros_like(W), W])]).T
    ne = len(structural)

    smooth = [i for i, F in enumerate(limits) if F is None]
    dry = [(i, F) for i, F in enumerate(limits) if F is not None]
    # velocity change at a friction DOF per unit force held over a sub-step
    dv_df = [float(Bg[:, i] @ Cpv[:, ne + i]) for i, _ in dry]

    def forces(x):
        pv = x @ Cpv
        f = np.zeros((x.shape[0], ne))
        for i in smooth:
            f[:, i] = kinds[i].force(structural[i].parameters, pv[:, i], pv[:, ne + i])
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
    return states, effect_force, G


__all__ = ["ENGINES", "force_rows", "simulate_model", "use_kernel"]
