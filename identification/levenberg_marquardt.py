"""Levenberg-Marquardt on the normal equations, for least-squares fits that form ``J^T J``
and ``J^T r`` themselves (Levenberg 1944, Marquardt 1963).

Shared by the unmodelled-dynamics refit (:func:`identification.residual_refit.refit_with_peaks`,
poles by variable projection with Kaufman's Jacobian) and the large-structure diagnosis
(:func:`harness.diagnosis.large.vp_fit` and :func:`harness.diagnosis.large.match_modes`).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.linalg


def levenberg_marquardt(evaluate: Callable[[np.ndarray], tuple[float, Any]],
                        normal: Callable[[np.ndarray, Any], tuple[np.ndarray, np.ndarray]],
                        v: np.ndarray, *, max_iter: int, ftol: float = 1e-10,
                        max_tries: int | None = 12, mu: float = 1e-3, down: float = 3.0,
                        up: float = 4.0, mu_max: float = np.inf,
                        feasible: Callable[[np.ndarray], bool] | None = None,
                        bounds: tuple[np.ndarray, np.ndarray] | None = None
                        ) -> tuple[np.ndarray, Any, int]:
    """Minimize a least-squares cost by Levenberg-Marquardt steps on the normal equations
    ``(H + mu diag(H)) dv = -g`` (Marquardt's scaling; ``H = J^T J``, ``g = J^T r``).

    Parameters
    ----------
    evaluate : ``evaluate(v) -> (cost, state)``: the cost (the sum of squares) at ``v`` and
        what computing it left that ``normal`` needs (the residual, Gram matrices, a
        factorization). Its exceptions propagate.
    normal : ``normal(v, state) -> (H, g)`` at an accepted point.
    v : (n,) start.
    max_iter : most iterations (one ``normal`` each).
    ftol : stop when an accepted step lowers the cost by at most this fraction of it.
    max_tries : most trial steps per iteration (None: as many as ``mu_max`` allows).
    mu, down, up : the damping's start, and its divisor after an accepted step (never
        below 1e-9) and factor after a refused one.
    mu_max : no trial step once the damping has reached this.
    feasible : ``feasible(v) -> bool``; a trial point it refuses counts as refused.
    bounds : (lo, hi), (n,) each: a trial point is ``clip(v + dv, lo, hi)``.

    Returns
    -------
    (v, state, iterations): the last accepted point and its ``evaluate`` state.

    A step that lowers the cost is taken; one that does not, that ``feasible`` refuses or
    whose linear solve fails multiplies ``mu`` by ``up``. The iterations stop after
    ``max_iter``, when no trial step of an iteration is accepted, or after a step within
    ``ftol``. The step is solved with ``H`` scaled to a unit diagonal (a zero diagonal
    entry scaled by 1), by Cholesky.

    Why not ``scipy.optimize.least_squares``: its trust-region step takes an SVD of the
    Jacobian every iteration; for the truss' 2664 x 1350 one in
    :func:`harness.diagnosis.large.match_modes` that was 4 s of an iteration's 4.7 s. The
    normal equations cost one product and one Cholesky (the residual there is a modal
    mismatch, well conditioned after the diagonal scaling), and a caller whose ``H`` is
    formed from Gram matrices (variable projection) never forms ``J`` at all.
    """
    if max_tries is None and not np.isfinite(mu_max):
        raise ValueError("levenberg_marquardt: give max_tries or a finite mu_max, or an "
                         "iteration could try steps forever")
    cost, state = evaluate(v)
    it = 0
    while it < max_iter:
        it += 1
        H, g = normal(v, state)
        dg = np.diag(H).copy()
        dg[dg <= 0] = 1.0
        s = 1 / np.sqrt(dg)
        Hs = H * np.outer(s, s)  # unit diagonal: mu is relative to each column's size
        accepted = done = False
        tries = 0
        while (max_tries is None or tries < max_tries) and mu < mu_max:
            tries += 1
            try:
                with warnings.catch_warnings():
                    # a gauge direction the residual does not see makes J^T J singular; the
                    # damping mu I keeps the step finite and small along it
                    warnings.simplefilter("ignore", scipy.linalg.LinAlgWarning)
                    step = -s * scipy.linalg.solve(Hs + mu * np.eye(len(s)), s * g,
                                                   assume_a="pos")
            except (np.linalg.LinAlgError, ValueError):
                mu *= up
                continue
            v_try = v + step if bounds is None else np.clip(v + step, bounds[0], bounds[1])
            if feasible is not None and not feasible(v_try):
                mu *= up
                continue
            cost_try, state_try = evaluate(v_try)
            if cost_try < cost:
                done = cost - cost_try <= ftol * cost
                v, state, cost = v_try, state_try, cost_try
                mu = max(mu / down, 1e-9)
                accepted = True
                break
            mu *= up
        if not accepted or done:
            break
    return v, state, it


def from_residual(fun: Callable[[np.ndarray], np.ndarray],
                  jac: Callable[[np.ndarray], np.ndarray]
                  ) -> tuple[Callable[[np.ndarray], tuple[float, np.ndarray]],
                             Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]]:
    """(evaluate, normal) of :func:`levenberg_marquardt` for the residual ``fun(v)`` (m,)
    and its Jacobian ``jac(v)`` (m, n): the cost ``|r|^2`` (the state is ``r``) and the
    normal equations ``(J^T J, J^T r)``."""

    def evaluate(v: np.ndarray) -> tuple[float, np.ndarray]:
        r = np.asarray(fun(v), float)
        return float(r @ r), r

    def normal(v: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        J = np.asarray(jac(v), float)
        return J.T @ J, J.T @ r

    return evaluate, normal


__all__ = ["from_residual", "levenberg_marquardt"]
