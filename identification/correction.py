"""Damping correction of the CBSI model: the paper's Eqs. 16-33 and its Appendix.

The corrected displacement basis is ``eta_hat = xi_d + Vd xi_v`` (Eq. 16). ``Vd`` must
satisfy the constraints of Eq. 22 at the sensors used,

    Theta_u = B1 + phi_u Vd^T = 0,      Theta_y = H2 - phi_y Vd = 0,

and the displacement consistency criterion of Eq. 29, ``Vd + Vd^T - Vd Xi Vd^T = 0``.

* l >= n sensors (well- or over-determined): ``Vd`` is the least-squares solution of
  ``phi_y Vd = H2`` (Sec. IV.B).
* l < n (under-determined): ``Vd = Vp + Q Sn^T`` (Eq. 30-31) with ``Sn`` found by the
  Appendix's two-stage SQP so that Eq. 32 holds (docs/method.md section 5, including the minus
  sign of ``Sn0``).

Then the generalized matrices of Eq. 28, the eigenproblem of Eq. 23 with ``T^T Mh T = I``,
and Eq. 25: ``Om2``, the full ``Xi = T^T Dh T``, ``phi_y = phi_y~ T``,
``phi_u^T = T^-1 S phi_u~^T`` with ``S = I - Vd Xi~ + Vd Om2~ Vd`` (Eq. 21).

A modal subset couples only the chosen modes: ``Vd`` is zero outside their block, so the
other modes come out exactly as CBSI gives them.

``correct(..., mass="shrink")`` keeps the generalized mass positive definite by scaling a
group's least-squares Vd toward CBSI (:func:`mass_bound`); the confidence weights of the
Eq. 22 solve are in :mod:`identification.correction_weights`. (Just over 500 lines: the
Appendix's SQP and the two normal-mode forms belong with the solve they serve.)
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg as sla

from ._validate import index_list, symmetrize
from .cbsi import CbsiModel
from .correction_weights import (  # noqa: F401 - re-exported: identification.correction.*
    CorrectionWeights,
    first_order_weights,
    shrink_vd,
    weighted_vd,
)
from .errors import IdentificationError

#: Default of ``correct(..., mass="shrink", mass_margin=...)``: the shrunk Vd sits at this
#: fraction of the largest admissible scale (at the bound itself Mh is singular and Xi
#: unbounded). Measured on the truss at 5 % noise, the 11 of 50 trials whose correction
#: raised (docs/uncertainty.md section 3): their coupled shapes beat CBSI in 11 of 11 for
#: 0.5, 0.75, 0.9 and 0.999 alike; their median coupled-block Xi error was 0.188, 0.116,
#: 0.068 and 0.553 (CBSI 0.34). Not tuned further: a constant of the method.
MASS_MARGIN = 0.9


@dataclass(frozen=True)
class SqpReport:
    """How the under-determined solve went (the Appendix's two-stage iteration)."""

    outer_iterations: int
    inner_iterations: int
    residual_r: float
    null_space_dim: int


@dataclass(frozen=True)
class Definiteness:
    """Smallest eigenvalues of the generalized matrices of Eq. 28 and what they imply."""

    min_eig_k: float
    min_eig_m: float
    min_eig_d: float
    k_positive_definite: bool
    m_positive_definite: bool
    d_positive_semidefinite: bool


def mass_bound(omega2: np.ndarray, xi: np.ndarray, Vd: np.ndarray, tol: float = 1e-6) -> float:
    """The largest ``a`` in [0, 1] for which ``a Vd`` has a positive definite generalized mass.

    Parameters
    ----------
    omega2, xi : (k,) CBSI squared frequencies (rad/s)^2 and damping rates (rad/s) of the
        modes of ``Vd``; Vd : (k, k), s.
    tol : bisection tolerance on ``a``.

    ``Mh^-1(a) = I - a (Xi Vd^T + Vd Xi) + a^2 Vd (Xi^2 - Om2) Vd^T`` (Eq. 28) is I at
    ``a = 0`` (CBSI) and continuous in ``a``; returns 1 when ``Vd`` itself is admissible,
    else the first boundary crossing from 0, by bisection.
    """
    X = np.diag(np.asarray(xi, dtype=float))
    lin = X @ Vd.T + Vd @ X
    quad = Vd @ (X @ X - np.diag(np.asarray(omega2, dtype=float))) @ Vd.T
    eye = np.eye(Vd.shape[0])

    def pd(a: float) -> bool:
        return bool(np.linalg.eigvalsh(eye - a * lin + a * a * quad)[0] > 0)

    if pd(1.0):
        return 1.0
    # the smallest eigenvalue is continuous in a; the first crossing lies where a grid of
    # 64 points first fails, then bisection inside that cell
    grid = np.linspace(0.0, 1.0, 65)
    first = next(k for k in range(1, grid.size) if not pd(float(grid[k])))
    lo, hi = float(grid[first - 1]), float(grid[first])
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if pd(mid) else (lo, mid)
    return lo


@dataclass(frozen=True)
class CorrectedModel:
    """Normal modes and the full modal damping matrix after the correction (Eqs. 24-25).

    Attributes
    ----------
    omega2 : (n,) squared natural frequencies, (rad/s)^2, increasing.
    Xi : (n, n) full modal damping matrix ``Phi^T D Phi`` in the mass-normalized basis, rad/s.
    phi_y : (p, n) normal mode shapes at every output (not only the sensors used).
    phi_u : (m, n) normal mode shapes at the inputs.
    Vd : (n, n) perturbation matrix of Eq. 16, seconds; indexed like the CBSI modes.
    T : (n, n) eigenvectors of Eq. 23 (CBSI-mode index x corrected-mode index).
    Kh, Mh, Dh : (n, n) generalized matrices of Eq. 28.
    case : "well-determined", "over-determined" or "under-determined".
    sensors, modes : the output indices and CBSI mode indices used.
    residual_theta_y : ||H2 - phi_y Vd|| / ||H2|| at the sensors and modes used (Eq. 22).
    residual_theta_u : ||B1 + phi_u Vd^T|| / ||B1|| over the modes used (Eq. 22).
    residual_consistency : ||Vd + Vd^T - Vd Xi Vd^T|| / ||Vd|| (Eq. 29).
    definiteness : the definiteness of Kh, Mh, Dh.
    sqp : the SQP report for the under-determined case, else None.
    residual_xi_symmetry : ||Xi - Xi^T|| / ||Xi|| before symmetrizing (form "state"): how
        far the transformed model is from a symmetric second-order one.
    vd_scale : per mode group, the factor its least-squares Vd was scaled by to keep the
        generalized mass positive definite (``correct(..., mass="shrink")``); 1.0 where it
        was not scaled, empty for a model made with ``mass="raise"``.
    """

    omega2: np.ndarray
    Xi: np.ndarray
    phi_y: np.ndarray
    phi_u: np.ndarray
    Vd: np.ndarray
    T: np.ndarray
    Kh: np.ndarray
    Mh: np.ndarray
    Dh: np.ndarray
    case: str
    sensors: tuple[int, ...]
    modes: tuple[int, ...]
    residual_theta_y: float
    residual_theta_u: float
    residual_consistency: float
    definiteness: Definiteness
    sqp: SqpReport | None = None
    residual_xi_symmetry: float = 0.0
    vd_scale: tuple[float, ...] = ()

    @property
    def n_modes(self) -> int:
        return self.omega2.shape[0]


def generalized_matrices(
    omega2: np.ndarray, xi: np.ndarray, Vd: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Kh, Mh, Dh of the paper's Eq. 28 for diagonal CBSI ``omega2``, ``xi`` and ``Vd``."""
    n = omega2.shape[0]
    I = np.eye(n)
    Om2 = np.diag(omega2)
    X = np.diag(xi)
    X2mO = X @ X - Om2
    Kh = np.linalg.inv(np.diag(1.0 / omega2) - Vd @ Vd.T)
    Mh = np.linalg.inv(I - X @ Vd.T - Vd @ X + Vd @ X2mO @ Vd.T)
    inner = X + Vd @ (X @ X @ X - Om2 @ X - X @ Om2) @ Vd.T - Vd @ X2mO - X2mO @ Vd.T
    Dh = Mh @ inner @ Mh
    return symmetrize(Kh), symmetrize(Mh), symmetrize(Dh)


def consistency_residual(Vd: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """Left side of the displacement consistency criterion, Eq. 29."""
    return Vd + Vd.T - Vd @ np.diag(xi) @ Vd.T


def _sqp_scalar(b: np.ndarray, N2: np.ndarray, s: float, tol: float, max_iter: int):
    """min |x|^2/2 s.t. 2 b.x - x.N2.x + s = 0 by SQP (the paper's Eqs. A3-A5)."""
    r = b.shape[0]
    x = np.zeros(r)
    lam = 0.0
    scale = max(abs(s), 1e-300)
    for it in range(1, max_iter + 1):
        phi = 2 * b @ x - x @ N2 @ x + s
        grad = 2 * (b - N2 @ x)
        W = np.eye(r) + 2 * lam * N2
        kkt = np.zeros((r + 1, r + 1))
        kkt[:r, :r] = W
        kkt[:r, r] = -grad
        kkt[r, :r] = -grad
        rhs = np.concatenate([-x, [phi]])
        try:
            sol = np.linalg.solve(kkt, rhs)
        except np.linalg.LinAlgError:
            return x, it, False
        dx, lam = sol[:r], float(sol[r])
        x = x + dx
        phi_new = 2 * b @ x - x @ N2 @ x + s
        if abs(phi_new) <= tol * scale and np.linalg.norm(dx) <= 1e-10 * max(
            np.linalg.norm(x), 1e-300
        ) + 1e-14:
            return x, it, True
    return x, max_iter, abs(2 * b @ x - x @ N2 @ x + s) <= 1e-8 * scale


def underdetermined_vd(
    phi_y: np.ndarray,
    h2: np.ndarray,
    xi: np.ndarray,
    tol: float = 1e-12,
    max_outer: int = 200,
    max_inner: int = 100,
) -> tuple[np.ndarray, SqpReport]:
    """``Vd`` for fewer independent sensors than modes (Eqs. 30-33 and the Appendix).

    Parameters
    ----------
    phi_y, h2 : (l, n) CBSI shapes at the sensors used, ``l < n``.
    xi : (n,) CBSI diagonal damping.
    tol : stop when ``||R|| <= tol * max(||R0||, ||Vp||)``.

    Returns
    -------
    Vd (n, n) satisfying Eq. 22 at the sensors and Eq. 32 (``||R||`` below the bound), and
    the iteration report. Eq. 32 is the null-space part of Eq. 29; the full Eq. 29 follows
    on consistent (e.g. exact) data, not in general: on the F-16 record the iteration
    converges and Eq. 29's relative residual is 1.65. Check it with
    :func:`identification.gates.gate_correction`.

    Raises
    ------
    IdentificationError if an inner SQP or the outer iteration does not converge.
    """
    l, n = phi_y.shape
    X = np.diag(xi)
    u, sv, vt = np.linalg.svd(phi_y)
    rank = int(np.sum(sv > max(l, n) * np.finfo(float).eps * sv[0]))
    Q = vt[rank:].T  # null(phi_y), n x r
    r = Q.shape[1]
    Vp = np.linalg.pinv(phi_y, rcond=max(l, n) * np.finfo(float).eps) @ h2
    G = np.eye(n) - Vp @ X
    try:
        Ginv = np.linalg.inv(G)
    except np.linalg.LinAlgError:
        raise IdentificationError(
            "I - Vp Xi is singular: the minimum-norm Vd cannot seed the under-determined "
            "correction; use more sensors or a modal subset"
        ) from None
    Sn = -Ginv @ Vp @ Q
    N2 = Q.T @ Ginv.T @ X @ Ginv @ Q
    GQ = Ginv @ Q

    def residual(S):
        return S.T @ Q + Q.T @ S - S.T @ X @ S

    R = residual(Sn)
    bound = tol * max(np.linalg.norm(R), np.linalg.norm(Vp), 1e-300)
    inner_total = 0
    for outer in range(1, max_outer + 1):
        if np.linalg.norm(R) <= bound:
            return Vp + Q @ Sn.T, SqpReport(outer - 1, inner_total, float(np.linalg.norm(R)), r)
        N1 = Q.T @ Ginv.T @ (Q - X @ Sn)
        svals, P = np.linalg.eigh(0.5 * (R + R.T))  # Eq. A1
        Snn = np.zeros((r, r))
        for i in range(r):
            if abs(svals[i]) <= 1e-300:
                continue
            x, its, ok = _sqp_scalar(N1 @ P[:, i], N2, float(svals[i]), 1e-13, max_inner)
            inner_total += its
            if not ok:
                raise IdentificationError(
                    "the under-determined damping correction did not converge: the SQP for "
                    f"projection {i} of Eq. 32 has no solution near x = 0 (outer iteration "
                    f"{outer}, |R| = {np.linalg.norm(R):.3e}). Use more sensors, fewer coupled "
                    "modes (modes=...), or the over-determined case"
                )
            Snn += np.outer(x, P[:, i])  # Eq. A6
        Sn = Sn + GQ @ Snn  # Eq. A7
        R = residual(Sn)
    raise IdentificationError(
        f"the under-determined damping correction did not converge in {max_outer} outer "
        f"iterations (|R| = {np.linalg.norm(R):.3e} > {bound:.1e}): use more sensors, fewer "
        "coupled modes (modes=...), or the over-determined case"
    )


def _definiteness(Kh: np.ndarray, Mh: np.ndarray, Dh: np.ndarray) -> Definiteness:
    ek = float(np.linalg.eigvalsh(Kh)[0])
    em = float(np.linalg.eigvalsh(Mh)[0])
    ed = float(np.linalg.eigvalsh(Dh)[0])
    tol_d = 1e-9 * max(np.abs(np.linalg.eigvalsh(Dh)).max(), 1e-300)
    return Definiteness(ek, em, ed, ek > 0, em > 0, ed >= -tol_d)


def _normal_modes_from_state_matrix(
    cb: CbsiModel, Vd: np.ndarray, Mh: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Om2, T and Xi from the transformed state matrix (the paper's Eqs. 18-20, 23, 25).

    ``Psi A Psi^-1`` has the block form ``[[0, I], [-Mh^-1 Kh, -Mh^-1 Dh]]`` for any Vd
    (Eq. 20), so its lower partitions give ``Mh^-1 Kh`` and ``Mh^-1 Dh`` without Eq. 28.
    Eq. 28 equals them only where Eq. 29 holds; off it, its terms of order
    ``Vd (Xi^2 - Om2)`` amplify the violation by ``omega^2`` (measured on the truss: a 2 %
    consistency residual scrambled the diagonal of Xi by 40 %), while the similarity keeps
    the identified eigenvalues exactly. T is scaled so that ``T^T Mh T`` has a unit
    diagonal; the returned Xi is the symmetric part, with its relative asymmetry.
    """
    n = cb.n_modes
    I = np.eye(n)
    Om2, X = np.diag(cb.omega2), np.diag(cb.xi)
    psi = np.block([[I, Vd], [-Vd @ Om2, I - Vd @ X]])  # Eq. 18
    a = np.block([[np.zeros((n, n)), I], [-Om2, -X]])
    at = psi @ a @ np.linalg.inv(psi)
    mk, md = -at[n:, :n], -at[n:, n:]
    w, T = np.linalg.eig(mk)  # Eq. 23
    if np.max(np.abs(w.imag)) > 1e-8 * np.max(np.abs(w)):
        raise IdentificationError(
            "the corrected stiffness-to-mass matrix has complex eigenvalues: Vd couples the "
            "modes inconsistently. Couple fewer modes (modes=...) or use more sensors"
        )
    order = np.argsort(w.real)
    omega2, T = w.real[order], T.real[:, order]
    # diag(T^T Mh T) without the n^3 loop of a three-operand einsum (0.22 s at 298 modes)
    T = T / np.sqrt(np.abs(np.sum(T * (Mh @ T), axis=0)))[None, :]
    xi = np.linalg.solve(T, md @ T)  # Eq. 25
    asym = float(np.linalg.norm(xi - xi.T) / max(np.linalg.norm(xi), 1e-300))
    return omega2, T, symmetrize(xi), asym


def _mode_groups(modes: object, n: int) -> list[np.ndarray]:
    """``modes`` as disjoint groups of mode indices (one group for a flat list or None)."""
    if modes is None:
        return [np.arange(n)]
    items = list(modes)  # type: ignore[call-overload]
    if items and all(isinstance(g, (list, tuple, np.ndarray)) for g in items):
        groups = [np.sort(index_list(g, "modes group", n, "mode")) for g in items]
        flat = np.concatenate(groups)
        if len(set(flat.tolist())) != flat.size:
            raise IdentificationError(f"mode groups overlap: {[g.tolist() for g in groups]}")
        return groups
    return [np.sort(index_list(items, "modes", n, "mode"))]


def correct(
    cb: CbsiModel,
    sensors: list[int] | None = None,
    modes: list[int] | list[list[int]] | None = None,
    tol: float = 1e-12,
    form: str = "state",
    weights: CorrectionWeights | None = None,
    mass: str = "raise",
    mass_margin: float = MASS_MARGIN,
) -> CorrectedModel:
    """Correct the CBSI pseudo-normal modes for non-proportional damping.

    Parameters
    ----------
    cb : the CBSI model.
    sensors : output indices whose phase information is used (Eq. 22); default all.
    modes : CBSI mode indices to couple; default all. The other modes are kept as CBSI
        gives them (``Vd`` is zero in their rows and columns), as in the paper's Eq. 41.
        A list of index lists couples each group within itself only (``Vd`` block
        diagonal): separate clusters of close complex modes, each solved on its own, so
        the least squares of one cluster cannot absorb the phase of another.
    tol : convergence bound of the under-determined iteration, relative.
    form : "state" (default): Om2, T and Xi from the lower partitions of the transformed
        state matrix, as Eqs. 23 and 25 state; "eq28": from the generalized matrices of
        Eq. 28 (``Kh T = Mh T Om2``, ``Xi = T^T Dh T``, docs/method.md sections 3-4). The two agree
        where Eq. 29 holds; off it (over-determined, noisy data) "state" is the robust one.
    weights : variances of the CBSI components (:class:`CorrectionWeights`, all outputs and
        CBSI modes); the well- and over-determined solves of Eq. 22 are then weighted by
        their inverse (:func:`weighted_vd`). None: unweighted, as in the paper.
    mass : "raise" (default, the paper): a generalized mass that is not positive definite
        is an error. "shrink": a group whose Vd makes it indefinite has its Vd scaled by
        ``mass_margin`` times :func:`mass_bound` (the largest factor along the segment from
        CBSI, Vd = 0, to the least-squares Vd with a positive definite mass): the solution
        of Eq. 22 constrained to a physical mass along that segment. The factors are in
        ``CorrectedModel.vd_scale``. Measured on the truss at 5 % noise (docs/uncertainty.md):
        11 of 50 corrections raise; shrunk, all 11 give better coupled shapes than CBSI.
    mass_margin : in (0, 1]: how far inside the bound (at the bound itself Mh is singular
        and Xi unbounded).

    Returns
    -------
    CorrectedModel: omega2 (n,), Xi (n, n), phi_y (p, n), phi_u (m, n), Vd (n, n), the
    residuals of Eqs. 22 and 29 and the definiteness of Kh, Mh, Dh.

    Raises
    ------
    IdentificationError for bad indices, a non-converging under-determined solve, or a
    generalized mass that is not positive definite (no physical normal modes).
    """
    if not isinstance(cb, CbsiModel):
        raise IdentificationError(f"correct needs a CbsiModel (from cbsi), got {type(cb).__name__}")
    if form not in ("state", "eq28"):
        raise IdentificationError(f"form must be 'state' or 'eq28', got {form!r}")
    if mass not in ("raise", "shrink"):
        raise IdentificationError(f"mass must be 'raise' or 'shrink', got {mass!r}")
    if not 0.0 < float(mass_margin) <= 1.0:
        raise IdentificationError(f"mass_margin must be in (0, 1], got {mass_margin!r}")
    if cb.gauge != "symmetric":
        # Eqs. 26-29 rest on a realization that is symmetric at the collocated pair; in the
        # input-phase gauge the exact Vd violates Eq. 29 and Mh is indefinite (measured on
        # the paper's example: consistency residual 0.73, min eig(Mh) -0.81).
        raise IdentificationError(
            f"the damping correction needs the symmetric CBSI gauge, got {cb.gauge!r}: "
            "re-run cbsi(..., gauge='symmetric')"
        )
    p, n = cb.phi_y.shape
    sens = np.arange(p) if sensors is None else index_list(sensors, "sensors", p, "output")
    groups = _mode_groups(modes, n)
    if weights is not None:
        for name, arr, shape in (("h2_var", weights.h2_var, (p, n)),
                                 ("phi_y_var", weights.phi_y_var, (p, n)),
                                 ("vd_var", weights.vd_var, (n, n))):
            if arr is not None and np.shape(arr) != shape:
                raise IdentificationError(
                    f"correction weights: {name} has shape {np.shape(arr)}, the CBSI model "
                    f"needs {shape}"
                )
    sub = np.sort(np.concatenate(groups))
    Vd = np.zeros((n, n))
    cases, reports, scales = [], [], []
    for g in groups:
        py_g = cb.phi_y[np.ix_(sens, g)]
        h2_g = cb.h2[np.ix_(sens, g)]
        if np.linalg.matrix_rank(py_g) >= g.size:
            if weights is None:
                Vd[np.ix_(g, g)] = np.linalg.lstsq(py_g, h2_g, rcond=None)[0]
            else:
                pv = None if weights.phi_y_var is None else weights.phi_y_var[np.ix_(sens, g)]
                Vd[np.ix_(g, g)] = weighted_vd(py_g, h2_g, weights.h2_var[np.ix_(sens, g)], pv)
            cases.append("well-determined" if len(sens) == g.size else "over-determined")
        else:
            Vd[np.ix_(g, g)], rep = underdetermined_vd(py_g, h2_g, cb.xi[g], tol=tol)
            reports.append(rep)
            cases.append("under-determined")
        if weights is not None and weights.vd_var is not None:
            Vd[np.ix_(g, g)] = shrink_vd(Vd[np.ix_(g, g)], np.asarray(weights.vd_var)[np.ix_(g, g)])
        if mass == "shrink":
            # Vd is block diagonal, so Mh^-1 is too: each group's mass is its own
            a = mass_bound(cb.omega2[g], cb.xi[g], Vd[np.ix_(g, g)])
            a = 1.0 if a >= 1.0 else float(mass_margin) * a
            Vd[np.ix_(g, g)] *= a
            scales.append(a)
    case = "under-determined" if "under-determined" in cases else (
        "over-determined" if "over-determined" in cases else "well-determined")
    sqp = None
    if reports:
        sqp = SqpReport(sum(r.outer_iterations for r in reports),
                        sum(r.inner_iterations for r in reports),
                        max(r.residual_r for r in reports),
                        sum(r.null_space_dim for r in reports))
    model = corrected_model(cb, Vd, sens, sub, case=case, sqp=sqp, form=form)
    return replace(model, vd_scale=tuple(scales)) if scales else model


def corrected_model(cb: CbsiModel, Vd: np.ndarray, sensors: np.ndarray, modes: np.ndarray,
                    *, case: str, sqp: SqpReport | None = None,
                    form: str = "state") -> CorrectedModel:
    """The corrected model of a given ``Vd`` (n, n), seconds: Eqs. 21-25 and 28.

    ``sensors`` and ``modes`` (sorted) are the outputs and CBSI modes the residuals of
    Eq. 22 are taken over. Raises IdentificationError when the generalized mass is not
    positive definite.
    """
    n = cb.n_modes
    sens, sub = np.asarray(sensors, dtype=int), np.asarray(modes, dtype=int)
    py = cb.phi_y[np.ix_(sens, sub)]
    h2 = cb.h2[np.ix_(sens, sub)]
    vd_s = Vd[np.ix_(sub, sub)]
    Kh, Mh, Dh = generalized_matrices(cb.omega2, cb.xi, Vd)
    definiteness = _definiteness(Kh, Mh, Dh)
    if not definiteness.m_positive_definite:
        raise IdentificationError(
            "the corrected generalized mass (Eq. 28) is not positive definite "
            f"(smallest eigenvalue {definiteness.min_eig_m:.3e}): Vd is too large for a "
            "physical model. Couple fewer modes (modes=..., e.g. the low-MPC ones) or use "
            "more sensors"
        )
    if form == "state":
        omega2, T, Xi, asym = _normal_modes_from_state_matrix(cb, Vd, Mh)
    else:
        omega2, T = sla.eigh(Kh, Mh)  # Eq. 23 with T^T Mh T = I
        Xi, asym = T.T @ Dh @ T, 0.0
    phi_y = cb.phi_y @ T  # Eq. 25
    k0 = next(iter(cb.collocated.values()))
    signs = np.where(phi_y[k0] < 0, -1.0, 1.0)
    T = T * signs
    phi_y = phi_y * signs
    Xi = Xi * np.outer(signs, signs)
    S = np.eye(n) - Vd @ np.diag(cb.xi) + Vd @ np.diag(cb.omega2) @ Vd  # Eq. 21
    phi_u = np.linalg.solve(T, S @ cb.phi_u.T).T  # Eq. 25
    theta_y = h2 - py @ vd_s
    theta_u = cb.b1[:, sub] + cb.phi_u[:, sub] @ vd_s.T
    h2n = np.linalg.norm(h2)
    b1n = np.linalg.norm(cb.b1[:, sub])
    vdn = np.linalg.norm(Vd)
    return CorrectedModel(
        omega2=omega2,
        Xi=symmetrize(Xi),
        residual_xi_symmetry=asym,
        phi_y=phi_y,
        phi_u=phi_u,
        Vd=Vd,
        T=T,
        Kh=Kh,
        Mh=Mh,
        Dh=Dh,
        case=case,
        sensors=tuple(int(i) for i in sens),
        modes=tuple(int(i) for i in sub),
        residual_theta_y=float(np.linalg.norm(theta_y) / h2n) if h2n > 0 else 0.0,
        residual_theta_u=float(np.linalg.norm(theta_u) / b1n) if b1n > 0 else float(
            np.linalg.norm(theta_u)),
        residual_consistency=float(np.linalg.norm(consistency_residual(Vd, cb.xi)) / vdn)
        if vdn > 0 else 0.0,
        definiteness=definiteness,
        sqp=sqp,
    )
