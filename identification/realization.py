"""State-space realizations: the discrete one ERA returns and its continuous-time form.

python-control interop: ``to_statespace()`` / ``from_statespace()`` convert to and from
``control.StateSpace`` (discrete: ``dt`` set to the sampling interval; continuous:
``dt = 0``), and :func:`markov_from_statespace` gives the Markov parameters ERA consumes
from a discrete ``StateSpace``. ``control`` is imported only when these are called.

Scaling: ``control.impulse_response`` of a discrete system applies a pulse of height
``1/dt`` (a unit-area impulse), so its outputs are ``markov[k] / dt``; ERA's Markov
parameters are the response to a unit pulse held over one sample, ``markov[k] = C A^(k-1) B``
and ``markov[0] = D``. :func:`markov_from_statespace` multiplies by ``dt`` to undo it.
"""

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

    def to_statespace(self):
        """This realization as a discrete ``control.StateSpace`` with ``dt`` set (seconds)."""
        import control

        return control.ss(self.A, self.B, self.C, self.D, self.dt)

    @classmethod
    def from_statespace(cls, sys) -> DiscreteRealization:
        """A discrete realization from a discrete ``control.StateSpace`` (its ``dt`` > 0)."""
        A, B, C, D, dt = _ss_matrices(sys)
        if dt is True or not dt:
            raise IdentificationError(
                f"the StateSpace has dt = {dt!r}: a discrete realization needs the sampling "
                "interval in seconds (build it with control.ss(A, B, C, D, dt), or use "
                "ContinuousRealization.from_statespace for dt = 0)"
            )
        return cls(A=A, B=B, C=C, D=D, dt=float(dt))


def _ss_matrices(sys) -> tuple:
    try:
        import control
    except ImportError as exc:  # pragma: no cover - control is a dependency
        raise IdentificationError(f"python-control is not installed ({exc})") from None
    if not isinstance(sys, control.StateSpace):
        raise IdentificationError(
            f"expected a control.StateSpace, got {type(sys).__name__}: convert a transfer "
            "function with control.ss(tf) first"
        )
    return (np.array(sys.A, dtype=float), np.array(sys.B, dtype=float),
            np.array(sys.C, dtype=float), np.array(sys.D, dtype=float), sys.dt)


def markov_from_statespace(sys, n_samples: int) -> np.ndarray:
    """Markov parameters (n_samples, p, m) of a discrete ``control.StateSpace`` through
    ``control.impulse_response``, rescaled to ERA's convention.

    python-control's discrete impulse is ``1/dt`` high, so its outputs are ``markov / dt``:
    they are multiplied by ``dt`` here, giving ``markov[0] = D`` and
    ``markov[k] = C A^(k-1) B`` (output units per input unit), what :func:`identification.era`
    takes with the same ``dt``.
    """
    import control

    _, _, _, _, dt = _ss_matrices(sys)
    if dt is True or not dt:
        raise IdentificationError(
            f"the StateSpace has dt = {dt!r}: Markov parameters need a discrete system with "
            "its sampling interval (control.c2d(sys, dt, 'zoh') converts a continuous one)"
        )
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) \
            or n_samples < 1:
        raise IdentificationError(f"n_samples must be a positive integer, got {n_samples!r}")
    resp = control.impulse_response(sys, T=np.arange(int(n_samples)) * dt, squeeze=False)
    y = np.asarray(resp.outputs, dtype=float)  # (p, m, N)
    return np.ascontiguousarray(y.transpose(2, 0, 1)) * float(dt)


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

    def to_statespace(self):
        """This realization as a continuous ``control.StateSpace`` (``dt = 0``)."""
        import control

        return control.ss(self.A, self.B, self.C, self.D)

    @classmethod
    def from_statespace(cls, sys) -> ContinuousRealization:
        """A continuous realization from a continuous ``control.StateSpace`` (``dt = 0``)."""
        A, B, C, D, dt = _ss_matrices(sys)
        if dt:
            raise IdentificationError(
                f"the StateSpace is discrete (dt = {dt!r}): use "
                "DiscreteRealization.from_statespace"
            )
        return cls(A=A, B=B, C=C, D=D)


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
