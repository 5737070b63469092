"""Velocity and acceleration outputs -> displacement outputs of a continuous realization.

CBSI (the paper's Eqs. 8-15) reads mode shapes as *displacement* output columns. A test sensed
in velocity or acceleration is identified in the measured quantity (ERA on its own Markov
parameters, the acceleration feed-through ``D`` kept so that ERA sees a clean sum of
exponentials from ``markov[1]`` on) and converted afterwards. With ``x' = A x + B u`` and
displacement ``y_d = C_d x`` (no feed-through: a force does not move a mass instantly, and
``C_d B = 0`` for a second-order structure),

    velocity      y_v = y_d'  = C_d A x            =>  C_d = C_v A^-1,
    acceleration  y_a = y_d'' = C_d A^2 x + C_d A B u  =>  C_d = C_a A^-2,

and the direct term of the displacement realization is zero (dropped). In modal coordinates
``A = diag(lam)`` so the conversion is per mode: ``c_d = c_v / lam``, ``c_d = c_a / lam^2``.

A rigid-body mode (eigenvalue zero) has no displacement that a velocity or an acceleration
determines (the integration constants are lost), so it is refused with an error.
"""

from __future__ import annotations

import dataclasses
from typing import overload

import numpy as np

from .errors import IdentificationError
from .modal import ComplexModes
from .realization import ContinuousRealization

#: Measured quantities and the power of ``A`` (or ``lam``) that turns them into displacement.
QUANTITY_POWER = {"displacement": 0, "velocity": 1, "acceleration": 2}
#: An eigenvalue below this fraction of the largest |eigenvalue| is taken as a rigid-body mode.
RIGID_TOL = 1e-6


def _power(quantity: str) -> int:
    if quantity not in QUANTITY_POWER:
        raise IdentificationError(
            f"output quantity must be one of {tuple(QUANTITY_POWER)}, got {quantity!r}"
        )
    return QUANTITY_POWER[quantity]


def _check_rigid(lam: np.ndarray, quantity: str, rigid_tol: float) -> None:
    mag = np.abs(np.asarray(lam, dtype=complex))
    if mag.size == 0:
        return
    top = float(mag.max())
    small = np.flatnonzero(mag <= rigid_tol * max(top, np.finfo(float).tiny))
    if top == 0 or small.size:
        raise IdentificationError(
            f"the realization has {max(small.size, 1)} eigenvalue(s) at or near zero "
            f"(|lam| <= {rigid_tol:g} x {top:.3g} rad/s): a rigid-body mode, whose displacement "
            f"a {quantity} does not determine. Remove the rigid-body poles (identify a "
            "restrained structure, or exclude them from the modes) before converting"
        )


@overload
def to_displacement(r: ContinuousRealization, quantity: str,
                    rigid_tol: float = RIGID_TOL) -> ContinuousRealization: ...
@overload
def to_displacement(r: ComplexModes, quantity: str,
                    rigid_tol: float = RIGID_TOL) -> ComplexModes: ...


def to_displacement(r, quantity, rigid_tol=RIGID_TOL):
    """The same system with displacement outputs.

    Parameters
    ----------
    r : continuous realization (``identification.to_continuous(discrete)`` or
        ``ComplexModes.realization()``), outputs in ``quantity``; or the complex modes
        themselves (converted per mode, ``c / lam**k``).
    quantity : "displacement" (returned unchanged), "velocity" or "acceleration": what the
        outputs of ``r`` measure (output units per input unit, e.g. m/s^2 per N).
    rigid_tol : eigenvalues with ``|lam| <= rigid_tol * max |lam|`` (rad/s) count as rigid-body
        modes and are refused.

    Returns
    -------
    The same type as ``r``: ``A``, ``B`` (``lam``, ``b``) unchanged, ``C_d = C A^-k``
    (``c_d = c / lam^k``) with k = 1 for velocity and 2 for acceleration, ``D = 0`` (outputs
    per input unit in displacement units, e.g. m per N).

    Raises
    ------
    IdentificationError
        Unknown quantity, a rigid-body (zero or near-zero) eigenvalue, a singular ``A``.
    """
    k = _power(quantity)
    if isinstance(r, ComplexModes):
        if k == 0:
            return r
        _check_rigid(r.lam, quantity, rigid_tol)
        c = r.c / r.lam[None, :] ** k
        return dataclasses.replace(r, c=c, d=np.zeros_like(np.asarray(r.d, dtype=float)))
    if not isinstance(r, ContinuousRealization):
        raise IdentificationError(
            "to_displacement needs a ContinuousRealization (identification.to_continuous of "
            f"the ERA result) or ComplexModes, got {type(r).__name__}"
        )
    if k == 0:
        return r
    A = np.asarray(r.A, dtype=float)
    _check_rigid(np.linalg.eigvals(A), quantity, rigid_tol)
    # C_d = C A^-k, solved rather than inverted: A^T C_d^T = C^T, k times.
    c = np.asarray(r.C, dtype=float)
    for _ in range(k):
        try:
            c = np.linalg.solve(A.T, c.T).T
        except np.linalg.LinAlgError as exc:
            raise IdentificationError(
                f"A is singular ({exc}): a rigid-body mode, whose displacement a {quantity} "
                "does not determine"
            ) from exc
    return ContinuousRealization(A=A.copy(), B=np.asarray(r.B, dtype=float).copy(), C=c,
                                 D=np.zeros_like(np.asarray(r.D, dtype=float)))
