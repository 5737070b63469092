"""State-space realizations: the discrete one ERA returns and its continuous-time form."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import IdentificationError


@dataclass(frozen=True)
class DiscreteRealization:
    """x[k+1] = A x[k] + B u[k],  y[k] = C x[k] + D u[k].

    Attributes
    ----------
    A : (s, s) state matrix, s the state dimension (the ERA order).
    B : (s, m) input matrix for a unit pulse held over one sample (ZOH).
    C : (p, s) output matrix.
    D : (p, m) direct term (``markov[0]``).
    dt : sampling interval in seconds.
    singular_values : Hankel singular values ERA saw (all it computed), or empty.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float
    singular_values: np.ndarray = field(default_factory=lambda: np.zeros(0))
    suggested_order: int | None = None

    @property
    def order(self) -> int:
        return self.A.shape[0]


@dataclass(frozen=True)
class ContinuousRealization:
    """dx/dt = A x + B u,  y = C x + D u  (outputs in the measured quantity)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray

    @property
    def order(self) -> int:
        return self.A.shape[0]


def markov_parameters(r: DiscreteRealization, n_samples: int) -> np.ndarray:
    """Pulse response of a discrete realization, shape (n_samples, p, m).

    ``markov[0] = D`` and ``markov[k] = C A^(k-1) B``: the convention ERA consumes.
    """
    if n_samples < 1:
        raise IdentificationError(f"n_samples must be at least 1, got {n_samples}")
    p, m = r.D.shape
    out = np.empty((n_samples, p, m))
    out[0] = r.D
    x = r.B.copy()
    for k in range(1, n_samples):
        out[k] = r.C @ x
        x = r.A @ x
    return out
