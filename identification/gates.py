"""Validity gates on a damping correction: is the corrected model a physical one?

A correction is presented as the result only when it passes every gate:

* Eq. 22: ``||H2 - phi_y Vd|| / ||H2||`` at the sensors used at most ``eq22_tol``. The
  over-determined least squares leaves the part of H2 no Vd explains (noise, modes outside
  the subset); when it is most of H2 the Vd is fitting noise.
* Eq. 29: ``||Vd + Vd^T - Vd Xi Vd^T|| / ||Vd||`` at most ``eq29_tol`` for a least-squares
  Vd (well- or over-determined: Eq. 29 is not enforced, only implied for exact data) and at
  most ``eq29_tol_under`` for an under-determined one, which is constructed to satisfy it
  (Eqs. 30-33): there a residual means the construction failed.
* the generalized mass of Eq. 28 positive definite (else no normal modes exist);
* the corrected Xi positive semidefinite (a passive structure dissipates energy), to
  ``xi_psd_tol`` of its largest eigenvalue magnitude.

The result is a :class:`CorrectionGate` whose ``to_json`` is the pinned ``correction``
object of scores.json (issue 11).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .correction import CorrectedModel

#: Relative Eq. 22 residual (Theta_y) above which the correction is refused. Measured
#: (docs/uncertainty.md): the 3-DOF at 5 % noise stays below 0.3; the chain's lone-mode
#: correction of issue 11 has 1.0.
EQ22_TOL = 0.5
#: Relative Eq. 29 residual of a least-squares Vd above which it is refused. Exact data
#: give round-off; the chain's lone-mode correction of issue 11 has 2.0. Noise enters the
#: symmetric part of Vd, which Eq. 29 ties to the second-order term, so the relative
#: residual of good corrections is large too (measured on the truss at 1 % noise: 0.64 and
#: 1.34 for coupled-block Xi errors of 0.03 and 0.13): a coarse gate.
EQ29_TOL = 1.5
#: Relative Eq. 29 residual an under-determined Vd must reach (it is solved for Eq. 29;
#: the Appendix's iteration stops at 1e-12 of |R0|).
EQ29_TOL_UNDER = 1e-6
#: Smallest eigenvalue of Xi allowed, relative to its largest magnitude.
XI_PSD_TOL = 1e-9

STATUSES = ("accepted", "fallback", "failed", "none")


@dataclass(frozen=True)
class CorrectionGate:
    """What the gates decided about one correction.

    Attributes
    ----------
    status : "accepted" (every gate passed: the corrected modes are the result),
        "fallback" (a gate failed or the correction raised: the modes fall back to CBSI or
        the standard technique), "failed" (the same, when the caller has no fallback), or
        "none" (no correction was attempted, e.g. no mode to couple).
    reason : why, in words ("" when accepted).
    eq22_residual, eq29_residual : relative residuals of Eqs. 22 and 29, None without a model.
    xi_min_eigenvalue : smallest eigenvalue of the corrected Xi, rad/s, None without a model.
    mh_min_eigenvalue : smallest eigenvalue of the generalized mass of Eq. 28.
    failed_gates : names of the gates that failed ("eq22", "eq29", "mass", "xi_psd",
        "error").
    """

    status: str
    reason: str
    eq22_residual: float | None = None
    eq29_residual: float | None = None
    xi_min_eigenvalue: float | None = None
    mh_min_eigenvalue: float | None = None
    failed_gates: tuple[str, ...] = ()

    @property
    def accepted(self) -> bool:
        return self.status == "accepted"

    def to_json(self) -> dict:
        """The pinned ``correction`` object: status, reason and the three numbers."""
        return {"status": self.status, "reason": self.reason,
                "eq22_residual": self.eq22_residual, "eq29_residual": self.eq29_residual,
                "xi_min_eigenvalue": self.xi_min_eigenvalue}


def _finite_or_none(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def gate_correction(
    corrected: CorrectedModel | None,
    error: str | None = None,
    *,
    attempted: bool = True,
    fallback: bool = True,
    eq22_tol: float = EQ22_TOL,
    eq29_tol: float = EQ29_TOL,
    eq29_tol_under: float = EQ29_TOL_UNDER,
    xi_psd_tol: float = XI_PSD_TOL,
    xi_psd_abs: float = 0.0,
) -> CorrectionGate:
    """Gate a correction (the model :func:`identification.correct` returned, or its error).

    Parameters
    ----------
    corrected : the corrected model, or None when the correction raised or was not run.
    error : the message of the error the correction raised, if it did.
    attempted : False when no correction was run (no modes to couple): status "none".
    fallback : whether the caller can fall back to CBSI / standard modes; decides between
        "fallback" and "failed" for a rejected correction.
    eq22_tol, eq29_tol, eq29_tol_under, xi_psd_tol : the gates' tolerances (module
        constants by default; relative, see the module docstring).
    xi_psd_abs : extra allowance, rad/s, for a negative eigenvalue of Xi that noise can
        explain, e.g. the largest half-width of the Xi intervals
        (:class:`identification.uncertainty.ModalIntervals`); the caller then reports
        :func:`psd_projection` of Xi. 0: exact positive semidefiniteness (to round-off).
        Measured: the chain at 1 % noise, all 6 modes coupled, Xi error 0.09 against CBSI's
        0.69, has a smallest eigenvalue of -2.2 rad/s of a largest 39.9.

    Returns
    -------
    CorrectionGate.
    """
    rejected = "fallback" if fallback else "failed"
    if corrected is None:
        if not attempted and error is None:
            return CorrectionGate("none", "no correction was attempted")
        return CorrectionGate(rejected, f"the correction raised: {error or 'no model'}",
                              failed_gates=("error",))
    eq22 = float(corrected.residual_theta_y)
    eq29 = float(corrected.residual_consistency)
    xi_eig = np.linalg.eigvalsh(0.5 * (corrected.Xi + corrected.Xi.T))
    xi_min = float(xi_eig[0])
    mh_min = float(corrected.definiteness.min_eig_m)
    failed: list[str] = []
    why: list[str] = []
    if not eq22 <= eq22_tol:
        failed.append("eq22")
        why.append(f"Eq. 22 residual {eq22:.3g} > {eq22_tol:g} (Vd does not explain H2)")
    tol29 = eq29_tol_under if corrected.case == "under-determined" else eq29_tol
    if not eq29 <= tol29:
        failed.append("eq29")
        why.append(f"Eq. 29 residual {eq29:.3g} > {tol29:g} ({corrected.case} Vd is not "
                   "displacement-consistent)")
    if not mh_min > 0:
        failed.append("mass")
        why.append(f"generalized mass not positive definite (min eigenvalue {mh_min:.3g})")
    scale = float(np.max(np.abs(xi_eig))) if xi_eig.size else 0.0
    if not xi_min >= -(xi_psd_tol * scale + max(float(xi_psd_abs), 0.0)):
        failed.append("xi_psd")
        why.append(f"corrected Xi not positive semidefinite (min eigenvalue {xi_min:.3g} "
                   f"rad/s, largest {scale:.3g})")
    status = "accepted" if not failed else rejected
    return CorrectionGate(status, "; ".join(why), _finite_or_none(eq22), _finite_or_none(eq29),
                          _finite_or_none(xi_min), _finite_or_none(mh_min), tuple(failed))


def psd_projection(xi: np.ndarray) -> np.ndarray:
    """The nearest (Frobenius) positive semidefinite matrix to the symmetric part of ``xi``:
    negative eigenvalues set to zero (Higham 1988). A constrained alternative to rejecting a
    slightly indefinite corrected Xi; the gate still reports the original eigenvalue."""
    s = 0.5 * (np.asarray(xi, dtype=float) + np.asarray(xi, dtype=float).T)
    w, v = np.linalg.eigh(s)
    return (v * np.maximum(w, 0.0)) @ v.T
