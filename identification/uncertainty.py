"""90 % intervals of the identified modal quantities by a parametric bootstrap.

Method (docs/uncertainty.md gives the reasoning and the coverage it reaches):

1. Nominal identification at a fixed order: ERA -> complex modes -> CBSI -> correction.
2. Noise level from the data alone: the residual ``markov - markov(ERA realization)`` per
   (output, input) channel. ERA at order n fits n (p + m) numbers to N p m, so the residual
   is the measurement noise, shrunk by the fraction of it the realization absorbed; its
   standard deviation is scaled back by ``sqrt(N p m / (N p m - n (p + m)))``.
3. ``n_boot`` replicates: the nominal realization's Markov parameters plus white Gaussian
   noise of that level, re-identified at the same order and block sizes by the nominal's
   estimator's SVD (on a Hankel too large for a thin SVD, one subspace iteration from the
   nominal's dominant subspace by default; ``replicate_svd="era"``: ERA's own, 3-4x
   the cost, see :data:`REPLICATE_SVDS`); each replicate's
   modes are paired to the nominal ones by eigenvalue distance and MAC (an assignment
   problem), so a noise mode cannot stand in for a physical one; a pair outside the
   tolerances is refused in the assignment itself, so a mode missing from a replicate does
   not take a neighbour's partner. A nominal mode not found among the replicate's stable
   modes is sought among its unstable underdamped pairs (frequency, damping and MPC only):
   a lightly damped mode's estimate scatters across zero damping, and dropping those draws
   would censor its damping's lower tail (the beam's 51 Hz mode, 4 of 30 replicates).
   With ``refine=True`` (``identify(refine="ml")``) the nominal's group modes are their
   maximum-likelihood estimates (:mod:`identification.modal_refinement`), the noise level
   is the refined model's residual's, the replicates re-simulate the refined model and
   refine their own group (keeping ERA's modes where the refinement refuses, as the
   nominal does), and the alternatives of 6 and 7 have their group refined too.
4. Interval per quantity from the replicates' spread. ``kind="normal"`` (default):
   ``q0 - bias +- t s`` with ``s`` the replicates' standard deviation (outliers beyond five
   robust sigmas, e.g. a mis-paired mode, left out), ``bias`` their mean minus the nominal
   value ``q0`` (the replicates are identified from the nominal model, so their offset from
   it estimates the estimator's bias) and ``t`` the Student quantile for ``B - 1`` degrees
   of freedom. With B = 50 the 5 % and 95 % sample quantiles are the 3rd and 48th order
   statistics: too noisy for a 90 % interval (measured on the 3-DOF at 1 %: coverage
   0.77 with the quantile intervals, while the replicates' standard deviation matched the
   Monte Carlo one within 5 %). ``kind="basic"`` reflects the quantiles about the nominal
   value, ``[2 q0 - q_hi, 2 q0 - q_lo]`` (Davison & Hinkley 1997, Eq. 5.6);
   ``kind="percentile"`` gives ``[q_lo, q_hi]``; both want B of several hundred.
   The half-width is ``t s sqrt(1 + 1/B)``: the centre ``2 q0 - mean`` carries the
   replicates' mean's own scatter ``s^2 / B``. Where ``|bias| > s`` the estimator is far
   from linear at this model and the bias at the truth may differ from the bias at the
   estimate by as much as the bias itself: the interval is then the hull of the corrected
   and the uncorrected one, so it always contains ``q0`` (the F-16's mode 4 was corrected
   by 7 s, away from its own estimate).
5. A mode is resolved, and has bounds, when it paired in at least ``level`` of the
   replicates: the replicates that lose a mode are its worst ones, and more than the
   interval's tail mass ``1 - level`` of them missing could hide a whole tail.
6. The model-order term (``other_orders``): the same quantities from realizations of the
   data at higher orders; where one is further than ``ORDER_SHIFT_SD`` replicate sd from
   the estimate, the interval also spans it. A mode at the noise floor that the nominal
   loses biases its neighbours, and replicates of a model without it cannot show that;
   an estimate that moves with the order does (the chain at 5 %: frequency coverage 0.84
   -> 0.88, MPC 0.84 -> 0.87; 1 % unchanged).
7. The unmodelled-dynamics term (``unmodelled=True``): the modes refitted with one pole
   per peak of the nominal fit's residual (:mod:`identification.residual_refit`) are one
   more alternative estimate, as in 6. The orders above the nominal do not realize a mode
   below the Hankel's noise floor (the truss at 5 %: not up to 144 states), the residual's
   matched filter does (truss at 5 %: frequency coverage 0.78 -> 0.90).

Everything is a pure function of its arguments and the seed. (Above 500 lines: the
replicate loop, its pairing and the interval rules are one procedure whose parts must
change together; split, each part would be read only through the others.)
"""

from __future__ import annotations

import os
import warnings
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from scipy.optimize import linear_sum_assignment
from scipy.stats import t as student_t

from .cbsi import CbsiModel, cbsi
from .correction import CorrectedModel, CorrectionWeights, correct
from .era import (
    _THIN_SVD_MAX_SIDE,
    HankelSVD,
    MarkovHankel,
    _DenseProducts,
    _FftProducts,
    _orth,
    _projected_svd,
    block_hankel,
    era,
    factorization_from_svd,
)
from .errors import IdentificationError
from .indicators import mac, mpc
from .modal import ComplexModes, _eig_modes, complex_modes_discrete
from .modal_refinement import ModalRefinement, modal_markov, refine_modes
from .output_quantity import to_displacement
from .realization import DiscreteRealization, markov_parameters
from .residual_refit import unmodelled_refit

KINDS = ("normal", "basic", "percentile")
#: The replicates' SVD where the Hankel is too large for a thin SVD: "warm" (default), one
#: subspace iteration from the nominal's dominant subspace, or "era", ERA's own (block
#: Krylov to an exact SVD's accuracy, as the nominal identification). On the truss at 5 %
#: the two differ for the modes at 57-81 Hz (warm sd 2-7x smaller on the same draws), but
#: the warm spread is the one that matched the Monte Carlo spread (ratio 0.92-1.67, median
#: 0.98 over all modes) while ERA's scattered 1.2-4.5x wider than it; ERA replicates raise
#: that cell's coverage from 0.77-0.82 to 0.81-0.84 by width, not by seeing the bias of the
#: modes next to the ones ERA loses, at 3-3.8x the bootstrap's CPU time (docs/uncertainty.md).
REPLICATE_SVDS = ("era", "warm")


@dataclass(frozen=True)
class ModalIntervals:
    """Lower/upper bounds (``level`` two-sided) of every reported quantity, nominal order.

    Shapes: n nominal (CBSI) modes in increasing Om2, p outputs, m inputs. Entries where
    too few replicates paired (``n_valid < min_valid``) are NaN.

    Attributes
    ----------
    freq_hz_lo, freq_hz_hi : (n,) natural frequency |lam| / 2 pi, Hz.
    zeta_lo, zeta_hi : (n,) damping ratio -Re(lam) / |lam|.
    mpc_lo, mpc_hi : (n,) modal phase collinearity of the complex shapes.
    phi_y_lo, phi_y_hi : (p, n) CBSI output shapes (the CBSI sign convention).
    xi_cbsi_lo, xi_cbsi_hi : (n,) CBSI diagonal damping 2 zeta omega, rad/s.
    xi_lo, xi_hi : (n, n) corrected full Xi, rad/s, in the corrected mode order; NaN when
        no correction was asked for or it failed on the nominal data.
    phi_c_lo, phi_c_hi : (p, n) corrected shapes (NaN like ``xi_lo``).
    freq_c_hz_lo, freq_c_hz_hi : (n,) undamped natural frequency sqrt(Om2) / 2 pi of the
        corrected modes, Hz, corrected mode order (NaN like ``xi_lo``).
    h2_var, phi_y_var : (p, n) replicate variances of the CBSI H2 and phi_y, the inverse
        weights of the correction (:class:`identification.CorrectionWeights`).
    noise_std : (p, m) noise standard deviation estimated from the data, output units.
    n_valid : (n,) replicates in which the mode paired; ``n_corrected`` replicates in which
        the correction succeeded.
    vd_var : (n, n) replicate variance of the correction's Vd (CBSI index), None without
        a correction.
    """

    level: float
    kind: str
    n_boot: int
    freq_hz_lo: np.ndarray
    freq_hz_hi: np.ndarray
    zeta_lo: np.ndarray
    zeta_hi: np.ndarray
    mpc_lo: np.ndarray
    mpc_hi: np.ndarray
    phi_y_lo: np.ndarray
    phi_y_hi: np.ndarray
    xi_cbsi_lo: np.ndarray
    xi_cbsi_hi: np.ndarray
    xi_lo: np.ndarray
    xi_hi: np.ndarray
    phi_c_lo: np.ndarray
    phi_c_hi: np.ndarray
    h2_var: np.ndarray
    phi_y_var: np.ndarray
    noise_std: np.ndarray
    n_valid: np.ndarray
    n_corrected: int
    vd_var: np.ndarray | None = None
    freq_c_hz_lo: np.ndarray | None = None
    freq_c_hz_hi: np.ndarray | None = None

    def weights(self, shrink: bool = False) -> CorrectionWeights:
        """Inverse-variance weights for :func:`identification.correct`; ``shrink`` adds the
        Vd variances (each Vd entry then scaled by its confidence)."""
        return CorrectionWeights(h2_var=self.h2_var, phi_y_var=self.phi_y_var,
                                 vd_var=self.vd_var if shrink else None)


@dataclass(frozen=True)
class Nominal:
    """The nominal identification the intervals are about."""

    realization: DiscreteRealization
    modes: ComplexModes
    cbsi: CbsiModel | None
    corrected: CorrectedModel | None
    correction_error: str | None
    #: the Markov parameters of the refined model (``refine=True`` and the refinement
    #: converged), else None: the realization's are the nominal model's
    fit: np.ndarray | None = None

    @property
    def refined(self) -> bool:
        """Whether the nominal's group modes are the refined ones (the replicates and the
        alternatives are then refined too)."""
        return self.fit is not None


def noise_level(markov: np.ndarray, realization: DiscreteRealization,
                fit: np.ndarray | None = None) -> np.ndarray:
    """(p, m) standard deviation of the Markov-parameter noise, from the ERA residual.

    The residual ``markov[1:] - C A^(k-1) B`` is the noise minus the part of it the
    realization of order n absorbed (n (p + m) parameters of N p m numbers); the variance is
    scaled back by that ratio of degrees of freedom. ``fit``: the realization's Markov
    parameters ``markov_parameters(realization, N)`` when the caller has them.
    """
    n_mk, p, m = markov.shape
    if fit is None:
        fit = markov_parameters(realization, n_mk)
    res = markov[1:] - fit[1:]
    dof = (n_mk - 1) * p * m
    used = realization.A.shape[0] * (p + m)
    scale = np.sqrt(dof / max(dof - used, 1))
    return np.sqrt(np.mean(res**2, axis=0)) * scale


def _displacement(modes: ComplexModes, output_quantity: str) -> ComplexModes:
    """Displacement output shapes (CBSI reads them): ``c / lam^k`` per mode."""
    if output_quantity == "displacement":
        return modes
    return to_displacement(modes, output_quantity)


def pair_to_nominal(lam: np.ndarray, c: np.ndarray, lam0: np.ndarray, c0: np.ndarray,
                    freq_tol: float = 0.2, mac_min: float = 0.5) -> np.ndarray:
    """For each nominal mode, the index of the replicate mode that matches it, or -1.

    Cost: relative eigenvalue distance plus (1 - MAC) of the complex shapes, minimized by
    the Hungarian method; a pair further than ``freq_tol`` in |lam| or below ``mac_min``
    in MAC is refused. Refused pairs cost more than any set of allowed ones, so the
    assignment first pairs as many modes as the tolerances allow: a nominal mode absent
    from the replicate is not handed a far-off replicate mode that another nominal mode
    needs (on the beam, one lost mode used to unpair its three neighbours in a cascade).
    """
    out = np.full(lam0.size, -1, dtype=int)
    if lam.size == 0:
        return out
    m = np.atleast_2d(mac(c0, c))
    rel = np.abs(lam[None, :] - lam0[:, None]) / np.abs(lam0)[:, None]
    allowed = (rel <= freq_tol) & (m >= mac_min)
    cost = rel + (1.0 - m)
    # an allowed pair costs at most freq_tol + 1 - mac_min; one refused pair must outweigh
    # every allowed pair of the assignment together
    refused = (freq_tol + 1.0 - mac_min) * (min(lam0.size, lam.size) + 1) + 1.0
    rows, cols = linear_sum_assignment(np.where(allowed, cost, refused))
    for i, j in zip(rows, cols, strict=True):
        if allowed[i, j]:
            out[i] = j
    return out


def nominal_identification(markov: np.ndarray, dt: float, order: int, collocated: dict[int, int],
                           *, rows: int | None = None, cols: int | None = None,
                           modes: np.ndarray | None = None, sensors: list[int] | None = None,
                           groups: list[list[int]] | None = None,
                           weights: CorrectionWeights | None = None,
                           seed: int = 0, output_quantity: str = "displacement",
                           realization: DiscreteRealization | None = None,
                           mass: str = "raise", refine: bool = False) -> Nominal:
    """ERA at ``order`` (or the given ``realization`` of the same data) -> the complex
    modes ``modes`` (indices, default all) -> CBSI -> the correction of ``groups`` (CBSI
    mode indices; None: no correction; ``mass`` as in :func:`identification.correct`).
    ``refine``: the modes of ``groups`` replaced by their maximum-likelihood estimates
    (:func:`refined_group_modes`) before CBSI."""
    r = realization if realization is not None else era(markov, dt=dt, order=order,
                                                        rows=rows, cols=cols, seed=seed)
    cm = complex_modes_discrete(r)
    if modes is not None:
        cm = cm.subset(np.asarray(modes, dtype=int))
    fit = None  # the refused or failed refinement keeps ERA's modes and their model
    if refine and groups:
        try:
            ref = refined_group_modes(markov, r, cm, sorted(i for g in groups for i in g))
            if ref.converged:
                cm, fit = ref.modes, ref.fit
        except IdentificationError:
            # groups that are not modes of this realization: the correction below records
            # the error, as it does without the refinement
            pass
    cm = _displacement(cm, output_quantity)
    if not collocated:
        # no driving point: no mass normalization, only frequency, damping and MPC
        return Nominal(r, cm, None, None, None, fit)
    cb = cbsi(cm, collocated=collocated)
    corrected, err = None, None
    if groups:
        try:
            corrected = correct(cb, sensors=sensors, modes=groups, weights=weights,
                                mass=mass)
        except IdentificationError as exc:
            err = str(exc)
    return Nominal(r, cm, cb, corrected, err, fit)


def refined_group_modes(markov: np.ndarray, realization: DiscreteRealization,
                        modes: ComplexModes, indices: list[int]) -> ModalRefinement:
    """The maximum-likelihood estimates of ``modes[indices]`` on ``markov``
    (:func:`identification.modal_refinement.refine_modes`, weighted by the noise level of
    the realization's residual); ``modes`` are ``realization``'s, in the measured
    quantity. Its ``modes`` are the input ones where the refinement keeps them."""
    fit = markov_parameters(realization, markov.shape[0])
    return refine_modes(markov, realization.dt, modes, indices, fit,
                        noise_level(markov, realization, fit))


def _alternative_modes(alternative: DiscreteRealization | ComplexModes,
                       output_quantity: str) -> tuple[ComplexModes, ComplexModes] | None:
    """An alternative estimate's complex modes in the measured quantity and in
    displacement (the nominal's pairing quantity); None where it has none."""
    try:
        cm = (alternative if isinstance(alternative, ComplexModes)
              else complex_modes_discrete(alternative))
        return cm, _displacement(cm, output_quantity)
    except IdentificationError:
        return None


def _refined_alternative(alternative: DiscreteRealization | ComplexModes,
                         markov: np.ndarray, dt: float, nominal: ComplexModes,
                         coupled: list[int], sigma: np.ndarray,
                         output_quantity: str) -> DiscreteRealization | ComplexModes:
    """An alternative estimate (another order's realization or modes, the unmodelled
    refit) with its modes of the nominal's ``coupled`` modes refined by maximum likelihood,
    weighted by ``sigma`` (the refined nominal model's noise level), so that the interval
    compares like with like; the alternative as it is (ERA's modes, as a refused
    refinement leaves the nominal's) where a coupled mode is missing from it or the
    refinement refuses."""
    modes = _alternative_modes(alternative, output_quantity)
    if modes is None:
        return alternative
    cm, disp = modes
    match = pair_to_nominal(disp.lam, disp.c, nominal.lam, nominal.c)
    if not coupled or np.any(match[coupled] < 0):
        return alternative
    fit = (modal_markov(cm, dt, markov.shape[0]) if isinstance(alternative, ComplexModes)
           else markov_parameters(alternative, markov.shape[0]))
    try:
        return refine_modes(markov, dt, cm, match[coupled].tolist(), fit, sigma).modes
    except IdentificationError:
        return alternative


#: Extra triplets beyond the order in the replicates' warm-started SVD.
_WARM_EXTRA = 10


def corrected_owner(corrected: CorrectedModel | None) -> np.ndarray:
    """(n_corrected,) the CBSI mode each corrected mode comes from: T mixes modes only
    within a group, so its largest entries name them, one corrected mode per CBSI mode
    (an assignment maximizing the sum of ``|T|``; the largest entry per column wherever
    those are distinct). Two close modes mixed half and half (the 100-DOF chain's pairs
    near its cut-off frequency) can have their largest entries in the same row, and the
    per-column maximum then gave one CBSI mode two corrected modes and another none.
    Empty without a model."""
    if corrected is None:
        return np.zeros(0, dtype=int)
    rows, cols = linear_sum_assignment(-np.abs(corrected.T))
    owner = np.empty(corrected.T.shape[1], dtype=int)
    owner[cols] = rows
    return owner


def _undamped(omega2: np.ndarray) -> np.ndarray:
    """Undamped natural frequencies (rad/s) of a corrected model's ``omega2``; NaN where it
    is negative (an indefinite Kh): such a mode pairs with none and has no frequency,
    without numpy's invalid-value warning on the user's console."""
    om2 = np.asarray(omega2, dtype=float)
    return np.sqrt(np.where(om2 >= 0, om2, np.nan))


def _pair_corrected(co: CorrectedModel, co0: CorrectedModel, owner0: np.ndarray,
                    coupled: list[int]) -> np.ndarray | None:
    """For each nominal corrected mode, its partner in ``co`` (a replicate's correction or
    another order's); None when a coupled one has no partner. Both models correct CBSI
    models in the nominal's mode order, so an uncoupled corrected mode is its CBSI mode in
    both (paired by that owner); only the coupled ones, which T mixes within their group,
    are paired by frequency and shape.
    Pairing every corrected mode that way threw a replicate's whole correction away when
    one far, noisy uncoupled mode missed its partner (truss at 5 %, seed 0: 21 of 30
    replicates, so the corrected quantities had no interval)."""
    owner = corrected_owner(co)
    by_owner = {int(o): j for j, o in enumerate(owner)}
    mixed = {int(i) for i in coupled}
    pm = np.array([by_owner.get(int(o), -1) if int(o) not in mixed else -1 for o in owner0])
    free0 = np.array([i for i, o in enumerate(owner0) if int(o) in mixed], dtype=int)
    free = np.array([j for j, o in enumerate(owner) if int(o) in mixed], dtype=int)
    if free0.size:
        if free.size == 0:
            return None
        sub = pair_to_nominal(_undamped(co.omega2[free]).astype(complex), co.phi_y[:, free],
                              _undamped(co0.omega2[free0]).astype(complex),
                              co0.phi_y[:, free0])
        if np.any(sub < 0):
            return None
        pm[free0] = free[sub]
    return None if np.any(pm < 0) else pm


def _corrected_at_nominal(co: CorrectedModel, co0: CorrectedModel, owner0: np.ndarray,
                          coupled: list[int], paired: np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The corrected shapes (sensors x modes), natural frequencies (modes,) in Hz and Xi
    (modes x modes) of ``co`` in the nominal corrected model's mode order and shape signs,
    as a replicate or another model order gives them: NaN for a corrected mode whose CBSI
    mode did not pair (``paired``, (n_cbsi,) bool), which is the nominal's copy and says
    nothing; None when a coupled mode has no partner (:func:`_pair_corrected`)."""
    pm = _pair_corrected(co, co0, owner0, coupled)
    if pm is None:
        return None
    s = np.sign(np.sum(co.phi_y[:, pm] * co0.phi_y, axis=0))
    s = np.where(s == 0, 1.0, s)
    real = paired[owner0]
    n = owner0.size
    phi = np.full(co0.phi_y.shape, np.nan)
    phi[:, real] = (co.phi_y[:, pm] * s)[:, real]
    freq = np.full(n, np.nan)
    freq[real] = _undamped(co.omega2[pm])[real] / (2 * np.pi)
    xi = np.full((n, n), np.nan)
    both = real[:, None] & real[None, :]
    xi[both] = (co.Xi[np.ix_(pm, pm)] * np.outer(s, s))[both]
    return phi, freq, xi


def _warm_start(r0: DiscreteRealization, rows: int, cols: int, seed: int) -> np.ndarray | None:
    """The start basis of the replicates' subspace iteration: the leading singular subspace
    of the noise-free model's Hankel ``O Ctrl`` on the side the iteration runs on (the row
    space of the controllability matrix for a tall Hankel, the column space of the
    observability matrix for a wide one), plus a few random directions for the noise; None
    when the Hankel is small enough for ERA's thin SVD."""
    n = r0.A.shape[0]
    p, m = r0.C.shape[0], r0.B.shape[1]
    if min(rows * p, cols * m) <= _THIN_SVD_MAX_SIDE:
        return None
    wide = cols * m > rows * p
    blocks, mat, step = (rows, r0.C, r0.A) if wide else (cols, r0.B.T, r0.A.T)
    out = np.empty((blocks, mat.shape[0], n))
    cur = mat
    for k in range(blocks):
        out[k] = cur
        cur = cur @ step
    basis = out.reshape(-1, n)
    extra = np.random.default_rng(seed).standard_normal((basis.shape[0], _WARM_EXTRA))
    return _orth(np.hstack([basis / np.linalg.norm(basis, axis=0), extra]))


def _cholesky_qr2(x: np.ndarray) -> np.ndarray:
    """Orthonormal basis of the columns of ``x`` by Cholesky QR twice (Fukaya et al. 2014,
    "CholeskyQR2"): orthonormal to float64 round-off when ``cond(x) < 1e7`` after the
    columns are scaled to unit norm, at a third of Householder QR's cost on a tall, thin
    ``x`` (two Gram matrices and two triangular solves). Householder QR when a Cholesky
    factorization fails (a rank-deficient ``x``)."""
    q = x / np.maximum(np.linalg.norm(x, axis=0), 1e-300)[None, :]
    try:
        for _ in range(2):
            r = sla.cholesky(q.T @ q, lower=False, check_finite=False)
            q = sla.solve_triangular(r, q.T, trans="T", lower=False, check_finite=False).T
    except (np.linalg.LinAlgError, ValueError):
        return _orth(x)
    if not np.all(np.isfinite(q)) or np.linalg.norm(q.T @ q - np.eye(q.shape[1])) > 1e-10:
        return _orth(x)
    return q


def _permuted_l(x: np.ndarray) -> np.ndarray:
    """``P L`` of ``x = P L U`` (m x min(m, n), C order): ``scipy.linalg.lu(x,
    permute_l=True)[0]`` bit for bit (the same ``getrf`` of scipy's LAPACK, called through
    its plain wrapper), but with the GIL released during the factorization, which
    ``scipy.linalg.lu`` (scipy 1.17) holds: the bootstrap's replicates run on threads."""
    m, n = x.shape
    k = min(m, n)
    lu, piv, info = sla.lapack.dgetrf(x)
    if info < 0:
        raise IdentificationError(f"LAPACK getrf: illegal argument {-info}")
    low = np.tril(lu[:, :k], -1)
    low[np.arange(k), np.arange(k)] = 1.0
    perm = np.arange(m)
    for i, j in enumerate(piv.tolist()):  # row i was swapped with row j, in turn
        perm[i], perm[j] = perm[j], perm[i]
    out = np.empty((m, k))
    out[perm] = low
    return out


def _replicate_era(noisy: np.ndarray, dt: float, order: int, rows: int, cols: int,
                   start: np.ndarray | None, seed: int):
    """ERA of one replicate at the nominal order and blocks.

    A replicate's Hankel is the nominal model's plus noise, so the nominal's dominant
    subspace is a start within the noise of the answer: one subspace iteration from it
    (Halko, Martinsson & Tropp 2011, Alg. 4.4 with q = 1) replaces the cold randomized
    range finder, whose power iterations converge slowly on a flat noise floor (13 on the
    noisy truss). The triplets satisfy the same identity ERA needs (``U^T H = diag(s) Vt``
    on the tall side), so the realization is formed exactly as :func:`era` forms it.

    Without a start (a Hankel small enough for ERA's thin SVD, e.g. 381 x 384 on the
    3-DOF), the leading ``order + _WARM_EXTRA`` eigenvectors of the short side's Gram
    matrix give the basis instead of a thin SVD of all ``min(M, N)`` triplets (about half
    its cost): the Gram squares the condition, so its basis is exact to about
    ``eps (s_1 / s_order)^2``, and one product with H and the triplets of that basis give
    ERA's to 1e-11 (measured on the 3-DOF and the chain, ``s_1 / s_order`` 3e2 and 7e2).
    Where ``s_1 / s_order`` exceeds 1e4 (the squared error would pass 1e-8) or the basis is
    more than half the side, ERA's thin SVD as before.
    """
    wide = cols * noisy.shape[2] > rows * noisy.shape[1]
    # the products with the tall side of H(0) (its transpose when H(0) is wide), as ERA's
    # randomized SVD makes them (era._DenseProducts, era._FftProducts)
    ops: _DenseProducts | _FftProducts
    if start is None:
        h = block_hankel(noisy, rows, cols)
        a = h.T if wide else h
        gram = a.T @ a
        side = gram.shape[0]
        kk = min(side, order + _WARM_EXTRA)
        w, v = (None, None) if 2 * kk > side else sla.eigh(
            gram, subset_by_index=[side - kk, side - 1], driver="evr", check_finite=False)
        if w is None or not w[-order] > 1e-8 * w[-1]:
            return era(noisy, dt=dt, order=order, rows=rows, cols=cols, seed=seed)
        ops = _DenseProducts(a)
        q = _orth(ops.mul(v[:, ::-1]))
    else:
        # The products by FFT (identification.hankel_fft), in float64: the Hankel is never
        # formed, and a product costs about a third of the dense one on the truss (2826 x
        # 2816, 114 columns). The power iteration's intermediate bases need only span the
        # product's columns well conditioned, not be orthonormal: the permuted L of an LU
        # (half a QR's flops; Halko et al. 2011, sec. 4.5) spans them as QR does, and the
        # last basis is Cholesky QR2's (orthonormal), so the triplets equal the all-QR ones
        # to 1e-8 on the truss.
        ops = MarkovHankel(noisy, rows, cols).products
        q = _cholesky_qr2(ops.mul(_permuted_l(ops.rmul(_permuted_l(ops.mul(start))))))
    # the projection q^T a (from a^T q) and its triplets by ERA's own last step: from its
    # Gram matrix on a noise floor, else by QR
    u, sv, vt = _projected_svd(q, ops)
    how = "gram" if start is None else "warm"
    svd = HankelSVD(vt.T, sv, u.T, how) if wide else HankelSVD(u, sv, vt, how)
    return factorization_from_svd(noisy, dt, rows, cols, svd, states=order).realization(order)


def _unstable_modes(r: DiscreteRealization, cm: ComplexModes) -> ComplexModes | None:
    """The underdamped conjugate pairs of ``r`` that :func:`complex_modes_discrete` left
    out as unstable (``Re lam > 0``), as modes (upper eigenvalues, ZOH input rows as there;
    displacement conversion is the caller's); None when there are none.

    The nominal selection drops them, rightly: a structure has no negative damping. A
    replicate, though, is a draw of the estimator, and the estimate of a lightly damped
    mode scatters across zero damping (the beam's 51 Hz mode: zeta 2.5e-4, the pole
    outside the unit circle in 4 of 30 replicates). Dropping those draws censors the
    damping's lower tail and takes the mode's frequency with it.
    """
    lam_u = [e.lam for e in cm.excluded if e.reason.startswith("unstable")]
    if not lam_u:
        return None
    z, w, winv = _eig_modes(np.asarray(r.A, dtype=float))
    with np.errstate(divide="ignore", invalid="ignore"):
        lam_all = np.log(z.astype(complex)) / r.dt
    idx = np.array([int(np.argmin(np.abs(lam_all - lu))) for lu in lam_u], dtype=int)
    lam = lam_all[idx]
    gain = lam / (z[idx] - 1)  # ZOH: b_d = (z - 1) / lam * b_c, as complex_modes_discrete
    return ComplexModes(lam=lam.astype(complex), b=gain[:, None] * (winv[idx] @ r.B),
                        c=(r.C @ w[:, idx]).astype(complex), d=cm.d)


#: An estimate at another model order further than this many replicate sd from the
#: nominal one widens the interval to contain it (:func:`replicate_interval`).
ORDER_SHIFT_SD = 0.5


def _values_at(alternative: DiscreteRealization | ComplexModes, nom: Nominal,
               owner0: np.ndarray, coupled: list[int], collocated: dict[int, int],
               sensors: list[int] | None, groups: list[list[int]] | None,
               weights: CorrectionWeights | None, output_quantity: str,
               mass: str = "raise") -> dict[str, np.ndarray]:
    """The nominal quantities as another realization of the same data gives them (or its
    complex modes, e.g. one order of a stabilization diagram), paired to the nominal modes;
    NaN where it does not have the mode, or the correction does not run on it. ``owner0``:
    the CBSI mode of each nominal corrected mode (:func:`corrected_owner`); ``coupled``:
    the modes of ``groups``."""
    cm0, cb0, co0 = nom.modes, nom.cbsi, nom.corrected
    n, p = cm0.n_modes, cm0.c.shape[0]
    out = {k: np.full(n, np.nan) for k in ("freq_hz", "zeta", "mpc")}
    if cb0 is not None:
        out.update(phi_y=np.full((p, n), np.nan), xi_cbsi=np.full(n, np.nan))
    if co0 is not None:
        out.update(xi=np.full((n, n), np.nan), phi_c=np.full((p, n), np.nan),
                   freq_c=np.full(n, np.nan))
    modes = _alternative_modes(alternative, output_quantity)
    if modes is None:
        return out
    cm = modes[1]
    match = pair_to_nominal(cm.lam, cm.c, cm0.lam, cm0.c)
    ok = match >= 0
    if not np.any(ok):
        return out
    lam = cm.lam[match[ok]]
    out["freq_hz"][ok] = np.abs(lam) / (2 * np.pi)
    out["zeta"][ok] = -lam.real / np.abs(lam)
    out["mpc"][ok] = np.atleast_1d(mpc(cm.c[:, match[ok]]))
    if cb0 is None:
        return out
    # unpaired modes take the nominal's data so that CBSI runs; their entries stay NaN
    lam_a, b_a, c_a = cm0.lam.copy(), cm0.b.copy(), cm0.c.copy()
    lam_a[ok], b_a[ok], c_a[:, ok] = lam, cm.b[match[ok]], cm.c[:, match[ok]]
    try:
        cb = cbsi(ComplexModes(lam=lam_a, b=b_a, c=c_a, d=cm.d), collocated=collocated)
    except IdentificationError:
        return out
    out["phi_y"][:, ok] = cb.phi_y[:, ok]
    out["xi_cbsi"][ok] = cb.xi[ok]
    if co0 is None or not np.all(ok[[i for g in (groups or []) for i in g]]):
        return out
    try:
        co = correct(cb, sensors=sensors, modes=groups, weights=weights, mass=mass)
    except IdentificationError:
        return out
    at_nominal = _corrected_at_nominal(co, co0, owner0, coupled, ok)
    if at_nominal is not None:
        out["phi_c"], out["freq_c"], out["xi"] = at_nominal
    return out


def replicate_interval(samples: np.ndarray, nominal: np.ndarray, level: float, kind: str,
                       min_valid: int, other_orders: np.ndarray | None = None,
                       shift_sd: float = ORDER_SHIFT_SD) -> tuple[np.ndarray, np.ndarray]:
    """Bounds over axis 0 of the replicates ``samples`` (NaN = replicate missing).

    ``kind="normal"``: ``q0 - bias +- t sd sqrt(1 + 1/B)`` (the module docstring), or, where
    the bias exceeds one sd, the hull of that and ``q0 +- t sd sqrt(1 + 1/B)``: the
    interval always contains the estimate ``nominal``. ``other_orders`` (K, ...): the
    estimates at other model orders (NaN: not there); one further than ``shift_sd`` sd
    from ``nominal`` says the estimate depends on the truncation, which replicates at one
    order cannot show: the interval then also contains that estimate +- the half-width.
    Entries with fewer than ``min_valid`` finite replicates are NaN.
    """
    a = (1.0 - level) / 2.0
    valid = np.sum(np.isfinite(samples), axis=0)
    if kind != "normal":
        # quantiles only where they are the bounds: per entry, nanquantile was 0.5 s of the
        # truss's 30-replicate bootstrap (8 %), for bounds "normal" then replaced
        with np.errstate(all="ignore"):
            if samples.shape[0] == 0:
                q = np.full((2,) + samples.shape[1:], np.nan)
            else:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    q = np.nanquantile(samples, [a, 1.0 - a], axis=0)
        lo, hi = q[0], q[1]
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(samples, axis=0)
            mad = 1.4826 * np.nanmedian(np.abs(samples - med), axis=0)
            keep = np.abs(samples - med) <= 5 * mad + 1e-300
            clean = np.where(keep, samples, np.nan)
            mean = np.nanmean(clean, axis=0)
            sd = np.nanstd(clean, axis=0, ddof=1)
            kept = np.sum(np.isfinite(clean), axis=0)
        t = student_t.ppf(1.0 - a, np.maximum(kept - 1, 1))
        bias = mean - nominal
        # The centre 2 q0 - mean carries the replicates' mean's own scatter, sd^2 / B.
        half = t * sd * np.sqrt(1.0 + 1.0 / np.maximum(kept, 1))
        # A bias beyond one sd says the estimator is far from linear here, so the bias at
        # the truth may differ from the bias at the estimate by as much: the interval is
        # then the hull of the corrected and the uncorrected one (it contains q0).
        large = np.abs(bias) > sd
        lo = np.where(large, np.minimum(nominal, nominal - bias), nominal - bias) - half
        hi = np.where(large, np.maximum(nominal, nominal - bias), nominal - bias) + half
        if other_orders is not None and len(other_orders):
            # A mode lost at the noise floor biases its neighbours, and replicates of a
            # model without it cannot show that; an estimate that moves when the order
            # grows does (docs/uncertainty.md, "The model-order term").
            far = np.abs(other_orders - nominal) > shift_sd * sd
            lo = np.minimum(lo, np.min(np.where(far, other_orders, np.inf), axis=0) - half)
            hi = np.maximum(hi, np.max(np.where(far, other_orders, -np.inf), axis=0) + half)
    if kind == "basic":
        lo, hi = 2 * nominal - hi, 2 * nominal - lo
    bad = valid < min_valid
    lo = np.where(bad, np.nan, lo)
    hi = np.where(bad, np.nan, hi)
    return lo, hi


def _nanvar(samples: np.ndarray) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanvar(samples, axis=0, ddof=1)


def default_workers() -> int:
    """The bootstrap's worker count when none is given: the cores this process may run on
    (``os.sched_getaffinity``; ``os.cpu_count`` where that does not exist)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def _check_workers(workers: int | None) -> int:
    if workers is None:
        return default_workers()
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise IdentificationError(f"workers must be a positive integer (1: the replicates one "
                                  f"after the other), got {workers!r}")
    return int(workers)


def _run_replicates(one: Callable[[int, np.ndarray], bool], draws: Iterable[np.ndarray],
                    workers: int) -> int:
    """``one(b, noisy)`` for every draw, in this thread (``workers`` 1) or on a pool of
    ``workers`` threads; the number of calls that returned True.

    Threads, not processes: a truss replicate spends most of its time in pocketfft and
    LAPACK, which release the GIL, and shares the nominal model without pickling it
    (docs/uncertainty.md, "The parallel bootstrap", gives the share the GIL holds). BLAS is
    pinned to one thread while the pool runs (threadpoolctl: the limit is the process's),
    so the workers do not oversubscribe the cores. At most ``2 workers`` draws are in
    flight (a truss draw is 1.2 MB). The first exception of a replicate, in replicate
    order, is raised, as in the serial loop.
    """
    if workers <= 1:
        return sum(bool(one(b, x)) for b, x in enumerate(draws))
    from concurrent.futures import ThreadPoolExecutor

    from threadpoolctl import threadpool_limits

    done = 0
    pending: deque = deque()
    with threadpool_limits(limits=1, user_api="blas"), ThreadPoolExecutor(workers) as pool:
        try:
            for b, x in enumerate(draws):
                pending.append(pool.submit(one, b, x))
                if len(pending) >= 2 * workers:
                    done += bool(pending.popleft().result())
            while pending:
                done += bool(pending.popleft().result())
        finally:
            for fut in pending:
                fut.cancel()
    return done


def modal_intervals(
    markov: np.ndarray,
    dt: float,
    order: int,
    collocated: dict[int, int],
    *,
    rows: int | None = None,
    cols: int | None = None,
    modes: np.ndarray | None = None,
    sensors: list[int] | None = None,
    groups: list[list[int]] | None = None,
    weights: CorrectionWeights | None = None,
    n_boot: int = 60,
    seed: int = 0,
    level: float = 0.9,
    kind: str = "normal",
    min_valid: int | None = None,
    output_quantity: str = "displacement",
    realization: DiscreteRealization | None = None,
    other_orders: tuple = (),
    mass: str = "raise",
    replicate_svd: str = "warm",
    unmodelled: bool = False,
    workers: int | None = None,
    refine: bool = False,
) -> ModalIntervals:
    """Intervals of frequency, damping, MPC, CBSI shapes and Xi, corrected Xi and shapes.

    Parameters
    ----------
    markov : (N, p, m) measured Markov parameters (displacement outputs), output units per
        input unit.
    dt : sampling interval, s.
    order : ERA state dimension (the nominal identification's).
    collocated : {input index: output index} for CBSI; empty (no driving point): only the
        frequency, damping and MPC bounds are computed, the rest is NaN.
    rows, cols : ERA block sizes (default ERA's); the replicates use the nominal ones.
    modes : indices of the complex modes of the nominal ERA to report (default all).
    sensors, groups : the correction's sensors and mode groups (CBSI indices); groups None
        or empty: no correction, the corrected bounds are NaN.
    weights : correction weights used in the nominal and in every replicate.
    mass : the generalized-mass rule of the correction, nominal and replicates alike
        (:func:`identification.correct`: "raise", the paper, or "shrink").
    n_boot : bootstrap replicates (50-100 give the 5 % / 95 % quantiles to a few percent).
    seed : seed of the replicate noise.
    level : two-sided coverage of the intervals, in (0, 1).
    kind : "normal" (bias-corrected mean +- t sd, default), "basic" or "percentile".
    min_valid : replicates a mode must pair in for its bounds (default ``level * n_boot``:
        a mode lost by more than the tail mass of the replicates is not resolved).
    output_quantity : what ``markov`` measures ("displacement", "velocity" or
        "acceleration"); the modes are converted to displacement shapes before CBSI, in the
        nominal and in every replicate, as the identification does.
    realization : the nominal ERA realization of ``markov`` at ``order`` when the caller
        has it (with ``rows``/``cols`` attributes, e.g. an ``EraResult``): spares one SVD.
    replicate_svd : the replicates' SVD where the Hankel is too large for a thin SVD (the
        truss's 2826 x 2828): ``"warm"`` (default), one subspace iteration from the nominal's
        dominant subspace; ``"era"``, ERA's own, as the nominal's (:data:`REPLICATE_SVDS`).
        Small Hankels (the 3-DOF, the chain) take the Gram shortcut either way.
    workers : threads the replicates run on (default :func:`default_workers`: the cores
        this process may use; at most ``n_boot``). The results do not depend on it, bit
        for bit: every replicate's noise is drawn from the one ``seed`` stream in replicate
        order and each replicate fills its own row. BLAS is pinned to one thread while more
        than one worker runs. A caller that already runs one task per core (a sweep's
        workers) passes 1.
    other_orders : realizations of ``markov`` at other model orders, or their complex
        modes (a stabilization diagram's levels above the nominal order): where one puts a
        quantity more than ``ORDER_SHIFT_SD`` replicate sd from the nominal estimate, the
        interval also spans that estimate (:func:`replicate_interval`).
    unmodelled : the unmodelled-dynamics term: where the residual of the nominal fit has a
        peak beyond white noise (dynamics the realization lacks, e.g. a mode lost at the
        noise floor), the modes refitted with a pole at each peak
        (:func:`identification.residual_refit.unmodelled_refit`) are one more alternative
        estimate, treated as ``other_orders`` are. Off by default; the harness turns it on.
    refine : the modes of ``groups`` refined by maximum likelihood
        (:func:`refined_group_modes`) in the nominal and in every replicate, so that the
        intervals are those of the refined estimator; the ``other_orders`` and unmodelled
        alternatives have their modes of the groups refined the same way. A replicate (or
        alternative) whose refinement refuses, or that misses a group mode, keeps ERA's
        modes, as the nominal estimate does where its refinement refuses.

    Returns
    -------
    ModalIntervals; bounds of every quantity in the nominal mode order.

    Raises
    ------
    IdentificationError for a bad ``level``, ``kind``, ``n_boot``, ``replicate_svd`` or
    ``workers``, and whatever the nominal identification raises.
    """
    workers = _check_workers(workers)
    if replicate_svd not in REPLICATE_SVDS:
        raise IdentificationError(
            f"replicate_svd must be one of {REPLICATE_SVDS}, got {replicate_svd!r}")
    if kind not in KINDS:
        raise IdentificationError(f"kind must be one of {KINDS}, got {kind!r}")
    if not 0.0 < float(level) < 1.0:
        raise IdentificationError(f"level must be in (0, 1), got {level!r}")
    if int(n_boot) < 2:
        raise IdentificationError(f"n_boot must be at least 2, got {n_boot!r}")
    n_boot = int(n_boot)
    # A mode is resolved when at most the interval's tail mass (1 - level) of the
    # replicates lose it: more missing replicates (they are the worst ones) could carry a
    # whole tail, and the interval of the kept ones would be too short.
    min_valid = (int(np.ceil(level * n_boot - 1e-9)) if min_valid is None
                 else int(min_valid))
    markov = np.asarray(markov, dtype=float)
    nom = nominal_identification(markov, dt, order, collocated, rows=rows, cols=cols,
                                 modes=modes, sensors=sensors, groups=groups, weights=weights,
                                 output_quantity=output_quantity, realization=realization,
                                 mass=mass, refine=refine)
    r0 = nom.realization
    # the replicates estimate as the nominal was estimated: refined only where it was
    refine = nom.refined
    # the replicates re-simulate the nominal model: the refined one where it was refined
    era_fit = markov_parameters(r0, markov.shape[0])
    clean = era_fit if nom.fit is None else nom.fit
    sigma = noise_level(markov, r0, clean)
    cb0, cm0, co0 = nom.cbsi, nom.modes, nom.corrected
    n = cm0.n_modes
    p = cm0.c.shape[0]
    rng = np.random.default_rng(seed)
    nan = np.nan
    f = np.full((n_boot, n), nan)
    z = np.full((n_boot, n), nan)
    mp = np.full((n_boot, n), nan)
    xc = np.full((n_boot, n), nan)
    py = np.full((n_boot, p, n), nan)
    h2 = np.full((n_boot, p, n), nan)
    xi = np.full((n_boot, n, n), nan)
    pc = np.full((n_boot, p, n), nan)
    vd = np.full((n_boot, n, n), nan)
    fc = np.full((n_boot, n), nan)
    # the CBSI mode each nominal corrected mode comes from (T mixes only within groups)
    owner0 = corrected_owner(co0)
    start = _warm_start(r0, r0.rows, r0.cols, seed)
    # a large Hankel: the warm start unless ERA's own SVD is asked for (see REPLICATE_SVDS)
    cold = start is not None and replicate_svd == "era"
    coupled = sorted(i for g in (groups or []) for i in g)
    def one(b: int, noisy: np.ndarray) -> bool:
        # replicate b into row b of the sample arrays (rows are disjoint: threads may run
        # replicates side by side); True when its correction ran
        try:
            rb = (era(noisy, dt=dt, order=order, rows=r0.rows, cols=r0.cols, seed=seed + b + 1)
                  if cold else
                  _replicate_era(noisy, dt, order, r0.rows, r0.cols, start, seed + b + 1))
            modes_b = complex_modes_discrete(rb)
            cm = _displacement(modes_b, output_quantity)
        except IdentificationError:
            return False
        match = pair_to_nominal(cm.lam, cm.c, cm0.lam, cm0.c)
        ok = match >= 0
        if refine and groups and np.all(ok[coupled]):
            # the replicate's own maximum-likelihood estimates of the coupled modes (the
            # refinement keeps the modes' order, so ``match`` still holds). Where it refuses,
            # the replicate keeps ERA's modes, as the pipeline's estimate does: leaving such
            # a replicate out dropped every mode's draw, and on the 3-DOF at 5 %, seed 2,
            # 11 of 30 went, so no mode was resolved and the run read "too noisy"
            try:
                ref_b = refined_group_modes(noisy, rb, modes_b, match[coupled].tolist())
            except IdentificationError:
                ref_b = None
            if ref_b is not None and ref_b.converged:
                modes_b = ref_b.modes
                cm = _displacement(modes_b, output_quantity)
        # A nominal mode unpaired among the stable ones may be there with its damping
        # estimate across zero: its frequency, damping and MPC are this replicate's draw.
        # Second stage only, so it never displaces a stable pair; CBSI and the correction
        # (whose inputs need a stable mode) treat it as unpaired.
        lam_all, mpc_all = np.full(n, np.nan + 0j), np.full(n, np.nan)
        lost = np.flatnonzero(~ok)
        seen = ok.copy()
        try:
            cu = None if lost.size == 0 else _unstable_modes(rb, modes_b)
            if cu is not None:
                cu = _displacement(cu, output_quantity)
        except IdentificationError:
            cu = None
        if cu is not None:
            mu = pair_to_nominal(cu.lam, cu.c, cm0.lam[lost], cm0.c[:, lost])
            got = mu >= 0
            seen[lost[got]] = True
            if np.any(got):
                lam_all[lost[got]] = cu.lam[mu[got]]
                mpc_all[lost[got]] = np.atleast_1d(mpc(cu.c[:, mu[got]]))
        lam_all[ok] = cm.lam[match[ok]]
        if np.any(ok):
            mpc_all[ok] = np.atleast_1d(mpc(cm.c[:, match[ok]]))
        if not np.any(seen):
            return False
        f[b, seen] = np.abs(lam_all[seen]) / (2 * np.pi)
        z[b, seen] = -lam_all[seen].real / np.abs(lam_all[seen])
        mp[b, seen] = mpc_all[seen]
        if cb0 is None or not np.any(ok):
            return False
        lam = cm.lam[match[ok]]
        # Unpaired modes take the nominal's modal data so CBSI (per mode) and a correction
        # of groups that do not contain them still run; their own entries stay NaN.
        lam_b = cm0.lam.copy()
        b_b = cm0.b.copy()
        c_b = cm0.c.copy()
        lam_b[ok] = lam
        b_b[ok] = cm.b[match[ok]]
        c_b[:, ok] = cm.c[:, match[ok]]
        try:
            cb = cbsi(ComplexModes(lam=lam_b, b=b_b, c=c_b, d=cm.d), collocated=collocated)
        except IdentificationError:
            return False
        cb_ok = ok
        xc[b, cb_ok] = cb.xi[cb_ok]
        py[b][:, cb_ok] = cb.phi_y[:, cb_ok]
        h2[b][:, cb_ok] = cb.h2[:, cb_ok]
        if co0 is None or not np.all(cb_ok[coupled]):
            return False
        try:
            co = correct(cb, sensors=sensors, modes=groups, weights=weights, mass=mass)
        except IdentificationError:
            return False
        at_nominal = _corrected_at_nominal(co, co0, owner0, coupled, cb_ok)
        if at_nominal is None:
            return False
        pc[b], fc[b], xi[b] = at_nominal
        both_cb = cb_ok[:, None] & cb_ok[None, :]
        vd[b][both_cb] = co.Vd[both_cb]
        return True

    def draws():
        # the noise of every replicate from one stream, in replicate order, whatever the
        # worker count: the samples do not depend on it
        for _ in range(n_boot):
            noisy = clean + sigma[None] * rng.standard_normal(clean.shape)
            noisy[0] = markov[0]
            yield noisy

    n_corr = _run_replicates(one, draws(), min(workers, n_boot))
    f0 = np.abs(cm0.lam) / (2 * np.pi)
    z0 = -cm0.lam.real / np.abs(cm0.lam)
    m0 = np.atleast_1d(mpc(cm0.c))
    iv = {}
    alternatives = list(other_orders)
    if unmodelled:
        # the data's evidence of dynamics the nominal lacks (identification.residual_refit)
        raw = complex_modes_discrete(r0)
        if modes is not None:
            raw = raw.subset(np.asarray(modes, dtype=int))
        refit = unmodelled_refit(markov, r0, raw, sigma, fit=era_fit)
        if refit is not None:
            alternatives.append(refit)
    if refine and groups:
        alternatives = [_refined_alternative(a, markov, dt, cm0, coupled, sigma,
                                             output_quantity) for a in alternatives]
    alt = [_values_at(a, nom, owner0, coupled, collocated, sensors, groups, weights,
                      output_quantity, mass) for a in alternatives]

    def at(key: str) -> np.ndarray | None:
        return np.stack([v[key] for v in alt]) if alt else None

    for key, samples, nominal in (("freq_hz", f, f0), ("zeta", z, z0), ("mpc", mp, m0)):
        iv[key] = replicate_interval(samples, nominal, level, kind, min_valid, at(key))
    if cb0 is not None:
        iv["phi_y"] = replicate_interval(py, cb0.phi_y, level, kind, min_valid, at("phi_y"))
        iv["xi_cbsi"] = replicate_interval(xc, cb0.xi, level, kind, min_valid, at("xi_cbsi"))
    else:
        iv["phi_y"] = (np.full((p, n), nan),) * 2
        iv["xi_cbsi"] = (np.full(n, nan),) * 2
    if co0 is not None:
        iv["xi"] = replicate_interval(xi, co0.Xi, level, kind, min_valid, at("xi"))
        iv["phi_c"] = replicate_interval(pc, co0.phi_y, level, kind, min_valid, at("phi_c"))
        iv["freq_c"] = replicate_interval(fc, _undamped(co0.omega2) / (2 * np.pi), level, kind,
                                          min_valid, at("freq_c"))
    else:
        iv["freq_c"] = (np.full(n, nan),) * 2
        iv["xi"] = (np.full((n, n), nan),) * 2
        iv["phi_c"] = (np.full((p, n), nan),) * 2
    if kind != "percentile":
        # MPC lives in [0, 1]; reflection can push a bound past 1 for a nearly real mode.
        iv["mpc"] = (np.clip(iv["mpc"][0], 0.0, 1.0), np.clip(iv["mpc"][1], 0.0, 1.0))
    return ModalIntervals(
        level=float(level), kind=kind, n_boot=n_boot,
        freq_hz_lo=iv["freq_hz"][0], freq_hz_hi=iv["freq_hz"][1],
        zeta_lo=iv["zeta"][0], zeta_hi=iv["zeta"][1],
        mpc_lo=iv["mpc"][0], mpc_hi=iv["mpc"][1],
        phi_y_lo=iv["phi_y"][0], phi_y_hi=iv["phi_y"][1],
        xi_cbsi_lo=iv["xi_cbsi"][0], xi_cbsi_hi=iv["xi_cbsi"][1],
        xi_lo=iv["xi"][0], xi_hi=iv["xi"][1],
        phi_c_lo=iv["phi_c"][0], phi_c_hi=iv["phi_c"][1],
        h2_var=_nanvar(h2), phi_y_var=_nanvar(py),
        noise_std=sigma, n_valid=np.sum(np.isfinite(f), axis=0), n_corrected=n_corr,
        vd_var=_nanvar(vd) if co0 is not None else None,
        freq_c_hz_lo=iv["freq_c"][0], freq_c_hz_hi=iv["freq_c"][1],
    )
