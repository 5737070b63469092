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
from scipy.optimize import least_squares

from ._validate import index_list, positive_float, real_array
from .errors import IdentificationError
from .modal import ComplexModes

#: The search stops when no step changes the weighted cost by this fraction.
TOLERANCE = 1e-10
#: At most this many steps' evaluations per refined unknown (scipy's count for MINPACK's
#: LM, which leaves out the finite-difference Jacobian's own evaluations).
MAX_EVALUATIONS_PER_UNKNOWN = 60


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
    n_evaluations : residual evaluations the search used, its finite-difference Jacobians'
        included.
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

    def columns(x: np.ndarray) -> np.ndarray:
        # (m, N - 1, 2K): per input j, the response of Re c and Im c of each mode
        lam, g = unpack(x)
        e = np.exp(np.outer(lam * dt, steps))                # (K, N - 1)
        ge = g.T[:, :, None] * e[None]                       # (m, K, N - 1)
        return np.concatenate([2 * ge.real, -2 * ge.imag], axis=1).transpose(0, 2, 1)

    def solve(a: np.ndarray) -> np.ndarray:
        # per output s the weighted least squares over every input's rows: the normal
        # equations of the stacked rows, sum_j w[s, j]^2 A_j^T A_j
        gram = np.einsum("jka,jkb->jab", a, a)               # (m, 2K, 2K)
        lhs = np.einsum("sj,jab->sab", w**2, gram)
        rhs = np.einsum("sj,jka,jks->sa", w, a, data)
        try:
            return np.linalg.solve(lhs, rhs[..., None])[..., 0].T  # (2K, p)
        except np.linalg.LinAlgError:
            # two refined poles met (singular columns): the minimum-norm columns, so the
            # search can step back out
            return (np.linalg.pinv(lhs) @ rhs[..., None])[..., 0].T

    calls = [0]

    def residual(x: np.ndarray) -> np.ndarray:
        calls[0] += 1
        a = columns(x)
        coef = solve(a)
        model = np.einsum("jka,as->jks", a, coef) * w.T[:, None, :]
        return (data - model).ravel()

    x0 = np.concatenate([lam0.real, lam0.imag] +
                        [[g0[i, j].real, g0[i, j].imag] for i, j in free])
    scale = np.concatenate([np.abs(lam0.real), np.abs(lam0.real),
                            np.ones(2 * len(free))])
    cost_start = float(np.mean(residual(x0) ** 2))

    def nominal(reason: str, nfev: int, cost: float) -> ModalRefinement:
        return ModalRefinement(modes, tuple(idx), cost_start, cost, nfev, False, reason, fit)

    try:
        sol = least_squares(residual, x0, method="lm", x_scale=scale, xtol=TOLERANCE,
                            ftol=TOLERANCE, gtol=TOLERANCE,
                            max_nfev=MAX_EVALUATIONS_PER_UNKNOWN * x0.size)
    except (np.linalg.LinAlgError, ValueError) as exc:
        return nominal(f"the search failed: {exc}", calls[0], cost_start)
    cost = float(np.mean(sol.fun ** 2))
    nfev = calls[0]
    if not sol.success:
        return nominal(f"the search did not converge: {sol.message}", nfev, cost)
    lam, g = unpack(sol.x)
    if np.any(lam.real >= 0):
        return nominal("a refined pole is not stable", nfev, cost)
    others = np.delete(modes.lam, idx)
    for r, lr in enumerate(lam):
        own = abs(lr - lam0[r])
        rivals = np.concatenate([np.delete(lam0, r), others])
        if rivals.size and own >= np.min(np.abs(rivals - lr)):
            return nominal(f"the refined pole {lr:.4g} rad/s is nearer another mode than "
                           "its own", nfev, cost)
    coef = solve(columns(sol.x))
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
