"""The compiled sub-step kernel of the diagnosis model with structural effects.

:func:`run_kernel` steps ``x[k+1] = Ad x + drive (+ ramp)`` over ``substeps`` sub-steps per
sample with the effect forces held over each sub-step: smooth forces Heun-averaged over its
two ends, then dry friction as the stick/slip impulse of MuJoCo's hard frictionloss. It is
the arithmetic of the reference Python loop (:func:`harness.diagnosis.simulate._python_states`)
step for step, so the two agree to rounding; with ``want_sens`` it also steps the forward
sensitivity equations (the exact derivative of the simulated states with respect to each
effect's one parameter).

Each effect acts along a row ``w`` (E, n) of output mode shapes (grounded at output j:
``phi_y[j]``; between outputs a and b: ``phi_y[a] - phi_y[b]``) and has a kernel code
(:attr:`harness.effects.base.EffectKind.kernel_code`): 0 dry friction (bound F), 1 cubic
spring ``-c d^3``, 2 quadratic damper ``-c dv|dv|``, 3 even spring ``-c d^2``, 4 linear
damper ``-c dv``, with ``d = w q``, ``dv = w q'``.

Why numba: the recursion is sequential in time and nonlinear, so it cannot be vectorized
over samples; its per-step work (a 2n x 2n product and a few scalar forces) is far too small
for numpy calls to amortize their overhead (``benchmarks/bench_diagnosis.py`` measures it).
Without numba the same function runs as plain Python (slow; the simulation then uses the
vectorized-over-tests Python loop instead).
"""

from __future__ import annotations

from functools import cache

import numpy as np

from harness.effects.lti import discrete, input_steps, ramp_gain
from harness.errors import HarnessError

from .model import ModalModel, state_matrices

#: kernel codes of the force laws
FRICTION, CUBIC, QUADRATIC_DAMPING, QUADRATIC, LINEAR_DAMPING = range(5)


class KernelError(HarnessError):
    """A structural effect the diagnosis model cannot simulate as given."""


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


def run_kernel(mm: ModalModel, W: np.ndarray, codes: np.ndarray, coef: np.ndarray,
               u: np.ndarray, dt: float, substeps: int, hold: str, want_sens: bool = False,
               kernel=None):
    """States (B, N, 2n), effect forces at the samples (B, N, E) and, with ``want_sens``,
    their derivatives (B, N, 2n, E) and (B, N, E, E) with respect to ``coef``, of the modal
    model ``mm`` with E effects along rows ``W`` (E, n) with kernel ``codes`` and one
    parameter each (``coef``), for (B, N, m) inputs ``u`` held (``hold``: "zoh"/"foh") over
    samples of ``dt`` s. ``kernel``: the function to run (default: the compiled one, or the
    same code uncompiled without numba)."""
    A, B = state_matrices(mm)
    h = dt / substeps
    G = W.T
    Ad, BdAll = discrete(A, np.hstack([B, np.vstack([np.zeros_like(G), G])]), h)
    Bd, Bg = BdAll[:, : B.shape[1]], BdAll[:, B.shape[1] :]
    drive = np.ascontiguousarray(u @ Bd.T)
    if hold == "foh":
        du = input_steps(u)
        r0 = np.ascontiguousarray(du @ Bd.T)
        r1 = np.ascontiguousarray(du @ ramp_gain(A, B, h).T)
    else:
        r0 = r1 = np.zeros((u.shape[0], 0, 2 * mm.n))
    kernel = kernel or _compiled() or _kernel
    return kernel(np.ascontiguousarray(Ad), np.ascontiguousarray(Bg),
                  np.ascontiguousarray(W, dtype=float), np.asarray(codes, np.int64),
                  np.asarray(coef, float), drive, r0, r1, int(substeps), bool(want_sens))


__all__ = ["CUBIC", "FRICTION", "KernelError", "LINEAR_DAMPING", "QUADRATIC", "QUADRATIC_DAMPING",
           "numba_available", "run_kernel"]
