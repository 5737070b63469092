"""Maximum-likelihood refinement of chosen complex modes on the Markov parameters.

ERA's estimates are consistent but not efficient: on the truss at 5 % noise the damping
of the close 24 Hz modes scatters about 3 times the Cramer-Rao bound of the record
(docs/uncertainty.md, "The Cramer-Rao bound of the Xi goal"), and the corrected Xi of
their block inherits it (Eqs. 18-22 keep the identified eigenvalues and build Vd from the
identified shapes). Under white measurement noise of standard deviation ``sigma[s, j]``
per output s and input j, the maximum-likelihood modal model minimizes

    sum_{k >= 1, s, j} (Y_k[s, j] - sum_r 2 Re(c_r[s] g_r[j] z_r^(k-1)))^2 / sigma[s, j]^2,

the Markov parameters of a modal model (``z_r = exp(lam_r dt)``; ``c_r g_r^T`` the
rank-one residue of mode r in discrete time, ``g_r = b_r (z_r - 1) / lam_r`` the ZOH input
row). That is the inverse-variance weighting the paper's conclusion asks for, applied to
the data equations rather than to Eq. 22.

The refined modes' poles and input rows are the nonlinear unknowns; their output columns
are linear given those and are projected out per output (variable projection, Golub &
Pereyra 1973), so the search runs over ``2 + 2 (m - 1)`` real numbers per refined mode
(each mode's input row is scaled to 1 at its largest entry, the gauge ``c g^T`` leaves
free). The other modes are held at the nominal realization's response (``fit`` minus the
refined modes' own part), so the refinement is local to the modes asked for, e.g. a close
group the correction couples. Unlike :mod:`identification.residual_refit`, whose residues
are free per output and input (it estimates poles the realization lacks), the residues
here keep the modal model's rank one: sharing each mode's input row across the outputs is
what makes the estimate efficient (a refit with free residues was 2.3x worse than ERA on
the same modes, docs/uncertainty.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validate import index_list, positive_float, real_array
from .errors import IdentificationError
from .levenberg_marquardt import levenberg_marquardt
from .modal import ComplexModes

#: The search stops when a step lowers the weighted cost by at most this fraction (or no
#: step lowers it).
TOLERANCE = 1e-10
#: At most this many Levenberg-Marquardt steps (the truss's close group takes 4-6).
MAX_ITERATIONS = 100


@dataclass(frozen=True)
class ModalRefinement:
    """The refined modes and what the search did.

    Attributes
    ----------
    modes : all the modes, those in ``refined`` replaced by their maximum-likelihood
        estimates (continuous time, the input's ``lam``, ``b``, ``c`` convention).
    refined : indices into ``modes`` of the refined modes.
    cost_start, cost : mean squared weighted residual (about 1 for a model that fits to
        the noise level), at the nominal modes and at the refined ones.
    n_evaluations : residual evaluations the search used (each accepted one also gives
        the normal equations of the next step, from its analytic Jacobian).
    converged : the search met its tolerance, every refined pole stayed stable and
        nearest to its own nominal pole, and the modes kept their frequency order; when
        False, ``modes`` are the nominal ones.
    reason : why the nominal modes were kept ("" when ``converged``).
    fit : (N, p, m) Markov parameters of the model: the held modes' response (``fit``
        of :func:`refine_modes` less the refined modes' nominal part) plus the refined
        modes'; ``fit`` itself when the nominal modes were kept. A parametric bootstrap of
        the refined estimate re-simulates this.
    """

    modes: ComplexModes
    refined: tuple[int, ...]
    cost_start: float
    cost: float
    n_evaluations: int
    converged: bool
    reason: str = ""
    fit: np.ndarray | None = None


def _modal_response(c: np.ndarray, g: np.ndarray, lam: np.ndarray, dt: float,
                    n: int) -> np.ndarray:
    """(n, p, m) Markov parameters of modes with output columns c (p, r), discrete input
    rows g (r, m) and poles lam (r,); ``Y_0 = 0``."""
    k = np.arange(n - 1)
    e = np.exp(np.outer(lam * dt, k))                       # (r, n - 1): z^(k-1), k >= 1
    out = np.zeros((n, c.shape[0], g.shape[1]))
    out[1:] = 2 * np.real(np.einsum("pr,rm,rk->kpm", c, g, e))
    return out


def _discrete_rows(modes: ComplexModes, dt: float) -> np.ndarray:
    z = np.exp(modes.lam * dt)
    return modes.b * ((z - 1) / modes.lam)[:, None]


def modal_markov(modes: ComplexModes, dt: float, n: int) -> np.ndarray:
    """(n, p, m) Markov parameters of the modes alone (ZOH pulse response; ``Y_0`` = the
    modes' direct term), for a model known by its modes only (a stabilization level)."""
    out = _modal_response(modes.c, _discrete_rows(modes, dt), modes.lam, dt, n)
    out[0] = modes.d
    return out


def refine_modes(markov: np.ndarray, dt: float, modes: ComplexModes, refine: list[int],
                 fit: np.ndarray, noise_std: np.ndarray) -> ModalRefinement:
    """Maximum-likelihood estimates of the modes ``refine``, the others held.

    Parameters
    ----------
    markov : (N, p, m) measured Markov parameters (the quantity ``modes`` describe), output
        units per input unit; ``markov[0]`` (the direct term) is not fitted.
    dt : sampling interval, s.
    modes : the nominal complex modes of the realization ``fit`` came from (continuous
        time; ``complex_modes_discrete`` of it, or a subset).
    refine : indices into ``modes`` of the modes to refine (e.g. a correction group).
    fit : (N, p, m) the nominal realization's Markov parameters
        (``markov_parameters(realization, N)``): what the modes not refined contribute is
        this minus the refined modes' own response.
    noise_std : (p, m) noise standard deviation per output and input
        (:func:`identification.uncertainty.noise_level`); only its ratios matter.

    Returns
    -------
    ModalRefinement. The nominal modes come back (``converged=False``, with the reason)
    when the search fails or does not converge, a refined pole leaves the stable
    half-plane, it moves nearer another nominal pole than its own, or the refined modes
    change the modes' frequency order: the data do not support the refined estimate then,
    and the nominal one is the safe answer.

    Raises
    ------
    IdentificationError for ``modes`` that are not ComplexModes, arrays of the wrong shape
    or with NaN/inf, a non-positive ``dt`` or noise level, indices that are not distinct
    modes, or a mode to refine that no input excites (its input row is zero).
    """
    dt = positive_float(dt, "dt")
    if not isinstance(modes, ComplexModes):
        raise IdentificationError(
            f"modes must be ComplexModes, got {type(modes).__name__}: pass "
            "complex_modes_discrete(realization) of the realization fit comes from")
    markov = real_array(markov, "markov")
    fit = real_array(fit, "fit")
    if markov.ndim != 3 or markov.shape[0] < 3:
        raise IdentificationError(
            f"markov must be (N, p, m) with N >= 3 Markov parameters, got {markov.shape}")
    n, p, m = markov.shape
    if fit.shape != markov.shape:
        raise IdentificationError(
            f"fit must have the Markov parameters' shape {markov.shape}, got {fit.shape}: "
            "pass markov_parameters(realization, N) of the realization the modes come from")
    if modes.c.shape[0] != p or modes.b.shape[1] != m:
        raise IdentificationError(
            f"the modes have {modes.c.shape[0]} outputs and {modes.b.shape[1]} inputs, the "
            f"Markov parameters {p} and {m}: refine the modes of this record's realization")
    sigma = real_array(noise_std, "noise_std")
    if sigma.shape != (p, m):
        raise IdentificationError(
            f"noise_std must be ({p}, {m}), one noise level per output and input "
            f"(noise_level of the record), got shape {sigma.shape}")
    if np.any(sigma <= 0):
        bad = tuple(int(i) for i in np.argwhere(sigma <= 0)[0])
        raise IdentificationError(
            f"noise_std must be positive, got {float(sigma[bad]):.3g} at (output, input) {bad}: a "
            "channel without noise has no likelihood weight; estimate it with noise_level")
    idx = index_list(refine, "refine", modes.n_modes, "mode").tolist()
    lam0 = modes.lam[idx]
    g_all = _discrete_rows(modes, dt)[idx]                   # (K, m)
    if not np.all(np.isfinite(g_all)) or np.any(np.max(np.abs(g_all), axis=1) == 0):
        raise IdentificationError(
            "a mode to refine has no finite, nonzero input row (no input excites it): "
            "leave it out of refine")
    held = fit - _modal_response(modes.c[:, idx], g_all, lam0, dt, n)
    w = 1.0 / sigma                                          # (p, m)
    data = ((markov - held)[1:] * w).transpose(2, 0, 1)      # (m, N - 1, p), weighted
    n_k = len(idx)
    pivot = np.argmax(np.abs(g_all), axis=1)
    g0 = g_all / g_all[np.arange(n_k), pivot][:, None]
    free = [(i, j) for i in range(n_k) for j in range(m) if j != pivot[i]]
    steps = np.arange(n - 1)

    def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lam = x[:n_k] + 1j * x[n_k:2 * n_k]
        g = g0.copy()
        for t, (i, j) in enumerate(free):
            g[i, j] = x[2 * n_k + 2 * t] + 1j * x[2 * n_k + 2 * t + 1]
        return lam, g

    def columns(lam: np.ndarray, g: np.ndarray) -> np.ndarray:
        # (m, N - 1, 2K): per input j, the response of Re c and Im c of each mode
        e = np.exp(np.outer(lam * dt, steps))                # (K, N - 1)
        ge = g.T[:, :, None] * e[None]                       # (m, K, N - 1)
        return np.concatenate([2 * ge.real, -2 * ge.imag], axis=1).transpose(0, 2, 1)

    def normal_solve(a: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        # per output s the weighted least squares over every input's rows: the normal
        # equations of the stacked rows, sum_j w[s, j]^2 A_j^T A_j; rhs (s, 2K, q)
        gram = np.einsum("jka,jkb->jab", a, a)               # (m, 2K, 2K)
        lhs = np.einsum("sj,jab->sab", w**2, gram)
        try:
            return np.linalg.solve(lhs, rhs)
        except np.linalg.LinAlgError:
            # two refined poles met (singular columns): the minimum-norm columns, so the
            # search can step back out
            return np.linalg.pinv(lhs) @ rhs

    def solve(a: np.ndarray) -> np.ndarray:
        rhs = np.einsum("sj,jka,jks->sa", w, a, data)
        return normal_solve(a, rhs[..., None])[..., 0].T     # (2K, p)

    calls = [0]

    def evaluate(x: np.ndarray) -> tuple[float, tuple]:
        # the weighted cost at x, and what the normal equations there reuse
        calls[0] += 1
        lam, g = unpack(x)
        # a trial step far into the right half-plane overflows: an inf or NaN cost, which
        # the search refuses like any step that does not lower the cost
        with np.errstate(over="ignore", invalid="ignore"):
            a = columns(lam, g)
            if not np.all(np.isfinite(a)):
                return np.inf, None
            coef = solve(a)
            model = np.einsum("jka,as->jks", a, coef) * w.T[:, None, :]
            r = (data - model).ravel()
            return float(r @ r), (r, lam, g, a, coef)

    k_dt = dt * steps

    def model_derivatives(lam: np.ndarray, g: np.ndarray, a: np.ndarray,
                          coef: np.ndarray) -> np.ndarray:
        # (n_x, rows) = -J^T: Kaufman's variable-projection Jacobian (Golub & Pereyra 2003,
        # Sec. 3), the part of d(model)/dx at the projected-out columns orthogonal to the
        # columns, per output. MINPACK's LM with finite differences (one residual per
        # unknown, and a QR of the 144000 x 12 Jacobian per step) took about 3x as long
        # for the same minima (benchmarks/bench_refine.py: 5.5-6.4 u -> 1.6-2.1 u).
        res = coef[:n_k] + 1j * coef[n_k:]                   # (K, p) complex output columns
        e = np.exp(np.outer(lam * dt, steps))                # (K, N - 1)
        d = np.zeros((n_x, m, n - 1, p))
        # d/d Re lam_i of g_ij e_i c_is is dt k g_ij e_i c_is; d/d Im lam_i is i times it
        q = (g.T[:, :, None, None] * (e * k_dt)[None, :, :, None]
             * res[None, :, None, :])                        # (m, K, N - 1, p)
        d[:n_k] = 2 * q.real.transpose(1, 0, 2, 3)
        d[n_k:2 * n_k] = -2 * q.imag.transpose(1, 0, 2, 3)
        for t, (i, j) in enumerate(free):
            r = e[i][:, None] * res[i][None, :]              # (N - 1, p)
            d[2 * n_k + 2 * t, j] = 2 * r.real
            d[2 * n_k + 2 * t + 1, j] = -2 * r.imag
        d *= w.T[None, :, None, :]
        # project out the columns, per output s: d - Phi_s (Phi_s^T Phi_s)^-1 Phi_s^T d
        # (tensordot per input: einsum over the six indices at once was 5x slower)
        rhs = sum(np.tensordot(a[j], d[:, j], axes=([0], [1])) * w[:, j]
                  for j in range(m))                         # (2K, n_x, p)
        y = normal_solve(a, rhs.transpose(2, 0, 1))          # (p, 2K, n_x)
        for j in range(m):
            d[:, j] -= (np.tensordot(a[j], y, axes=([1], [1]))
                        * w[:, j][None, :, None]).transpose(2, 0, 1)
        return d.reshape(n_x, -1)

    def normal(x: np.ndarray, state: tuple) -> tuple[np.ndarray, np.ndarray]:
        r, lam, g, a, coef = state
        d = model_derivatives(lam, g, a, coef)               # J = -d^T
        return d @ d.T, -(d @ r)

    x0 = np.concatenate([lam0.real, lam0.imag] +
                        [[g0[i, j].real, g0[i, j].imag] for i, j in free])
    n_x = x0.size
    start = evaluate(x0)
    cost_start = start[0] / data.size

    def nominal(reason: str, nfev: int, cost: float) -> ModalRefinement:
        return ModalRefinement(modes, tuple(idx), cost_start, cost, nfev, False, reason, fit)

    if not np.isfinite(cost_start):
        return nominal("the weighted residual is not finite at ERA's modes", calls[0],
                       cost_start)
    try:
        # the search's first evaluation is the start's, already made for cost_start
        x, state, iterations = levenberg_marquardt(
            lambda v: start if v is x0 else evaluate(v), normal, x0,
            max_iter=MAX_ITERATIONS, ftol=TOLERANCE)
    except (np.linalg.LinAlgError, ValueError) as exc:
        return nominal(f"the search failed: {exc}", calls[0], cost_start)
    cost = float(state[0] @ state[0]) / data.size
    nfev = calls[0]
    if iterations >= MAX_ITERATIONS:
        return nominal(f"the search did not converge in {MAX_ITERATIONS} steps", nfev, cost)
    lam, g = unpack(x)
    if np.any(lam.real >= 0):
        return nominal("a refined pole is not stable", nfev, cost)
    others = np.delete(modes.lam, idx)
    for r, lr in enumerate(lam):
        own = abs(lr - lam0[r])
        rivals = np.concatenate([np.delete(lam0, r), others])
        if rivals.size and own >= np.min(np.abs(rivals - lr)):
            return nominal(f"the refined pole {lr:.4g} rad/s is nearer another mode than "
                           "its own", nfev, cost)
    coef = state[4]                                          # at x: the evaluate state
    c_new = (coef[:n_k] + 1j * coef[n_k:]).T                # (p, K)
    z = np.exp(lam * dt)
    lam_all, b_all, c_all = modes.lam.copy(), modes.b.copy(), modes.c.copy()
    lam_all[idx] = lam
    b_all[idx] = g * (lam / (z - 1))[:, None]
    c_all[:, idx] = c_new
    if np.any(np.argsort(np.abs(lam_all), kind="stable")
              != np.argsort(np.abs(modes.lam), kind="stable")):
        return nominal("the refined modes change the modes' frequency order", nfev, cost)
    refined = ComplexModes(lam=lam_all, b=b_all, c=c_all, d=modes.d, excluded=modes.excluded)
    model = held + _modal_response(c_new, g, lam, dt, n)
    return ModalRefinement(refined, tuple(idx), cost_start, cost, nfev, True, "", model)


__all__ = ["ModalRefinement", "modal_markov", "refine_modes"]
