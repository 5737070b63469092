"""The inverse damped vibration problem (the paper's Eqs. 4-6): physical M, D, K from modes.

Two routes, both needing a displacement sensor at every DOF (p = n) so the shapes span the
configuration space:

* from the corrected normal modes (Eq. 11 inverted): ``M = Phi^-T Phi^-1``,
  ``K = Phi^-T Om2 Phi^-1``, ``D = Phi^-T Xi Phi^-1``;
* from the complex modes normalized as in Eq. 4 (Eq. 5): ``K^-1 = -X Lam^-1 X^T``,
  ``M^-1 = X Lam X^T``, ``D = -M (X Lam^2 X^T) M``, which holds only if ``X X^T = 0``
  (Eq. 6). How far Eq. 6 is from holding measures how second-order-consistent the
  identified complex modes are.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validate import symmetrize
from .correction import CorrectedModel
from .errors import IdentificationError
from .modal import ComplexModes


@dataclass(frozen=True)
class PhysicalModel:
    """Physical matrices in the sensor coordinates (output units per DOF).

    Attributes
    ----------
    M, D, K : (n, n) mass, damping, stiffness.
    eq6_residual : ||X X^T|| / ||X Lam X^T|| for the complex-mode route (Eq. 6), or NaN.
    """

    M: np.ndarray
    D: np.ndarray
    K: np.ndarray
    eq6_residual: float = float("nan")


def _square(p: int, n: int, what: str) -> None:
    if p != n:
        raise IdentificationError(
            f"the inverse problem needs a sensor at every DOF: {what} has {p} outputs for {n} "
            "modes. Use a test with as many independent displacement sensors as modes"
        )


def physical_from_normal_modes(cm: CorrectedModel) -> PhysicalModel:
    """M, D, K from corrected normal modes (Eq. 11 inverted), with ``p == n``."""
    p, n = cm.phi_y.shape
    _square(p, n, "phi_y")
    try:
        pinv = np.linalg.inv(cm.phi_y)
    except np.linalg.LinAlgError:
        raise IdentificationError("phi_y is singular: the sensors do not span the modes") from None
    M = pinv.T @ pinv
    K = pinv.T @ np.diag(cm.omega2) @ pinv
    D = pinv.T @ cm.Xi @ pinv
    return PhysicalModel(symmetrize(M), symmetrize(D), symmetrize(K))


def normalized_complex_modes(modes: ComplexModes, collocated: dict[int, int]) -> np.ndarray:
    """Complex mode shapes X_i (p, n) normalized as in Eq. 4, from a collocated pair.

    The residue of mode i is ``c_i b_i = X_i X_i^T B_hat``; at collocated input j / output k
    it gives ``X_i[k]^2 = c_i[k] b_i[j]``, and ``X_i = c_i b_i[j] / X_i[k]``.
    """
    if not collocated:
        raise IdentificationError("normalizing complex modes needs a collocated pair")
    j, k = next(iter(collocated.items()))
    res = modes.c[k] * modes.b[:, j]
    xk = np.sqrt(res.astype(complex))
    if np.any(xk == 0):
        raise IdentificationError("a mode has zero residue at the collocated pair")
    return modes.c * (modes.b[:, j] / xk)[None, :]


def physical_from_complex_modes(modes: ComplexModes, collocated: dict[int, int]) -> PhysicalModel:
    """M, D, K from complex modes by Eq. 5, and the residual of Eq. 6."""
    p, n = modes.c.shape
    _square(p, n, "the complex modes")
    X = normalized_complex_modes(modes, collocated)
    lam = modes.lam

    def both(weights: np.ndarray) -> np.ndarray:
        # Sum over each mode and its conjugate: 2 Re(X diag(w) X^T).
        return 2 * np.real((X * weights[None, :]) @ X.T)

    minv = both(lam)
    kinv = -both(1 / lam)
    try:
        M = np.linalg.inv(minv)
        K = np.linalg.inv(kinv)
    except np.linalg.LinAlgError:
        raise IdentificationError("X Lam X^T is singular: the modes do not span the DOFs") from None
    D = -M @ both(lam**2) @ M
    eq6 = float(np.linalg.norm(both(np.ones(n))) / np.linalg.norm(minv))
    return PhysicalModel(symmetrize(M), symmetrize(D), symmetrize(K), eq6)
