"""Discrete -> continuous time and the complex modes of a realization (the paper's Eq. 8).

The discrete realization comes from pulse data held over one sample (zero-order hold), so
its eigenvalues map as ``lam = log(z) / dt`` and, mode by mode, the continuous input row is
``b_c = lam / (z - 1) * b_d`` (the ZOH integral ``int_0^dt exp(lam s) ds = (z - 1) / lam``).
Output columns are the same in both. Eigenvalues that are not an underdamped structural
mode (real, unstable, at Nyquist, unpaired) are excluded with a reason, never mixed in.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from ._validate import positive_float, real_array
from .errors import IdentificationError
from .realization import ContinuousRealization, DiscreteRealization


@dataclass(frozen=True)
class ExcludedEigenvalue:
    """An eigenvalue left out of the modal model, and why."""

    z: complex
    lam: complex
    reason: str


@dataclass(frozen=True)
class ComplexModes:
    """Underdamped complex modes of a continuous realization, one per conjugate pair.

    Attributes
    ----------
    lam : (n,) eigenvalues ``sigma + j omega`` with ``omega > 0``, rad/s, sorted by
        increasing natural frequency ``|lam|``.
    b : (n, m) modal input rows (``z' = lam z + b u``), per input unit.
    c : (p, n) modal output columns (``y = sum c z + conj``), output units.
    d : (p, m) direct term.
    excluded : eigenvalues that are not structural modes, each with its reason.
    """

    lam: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    excluded: tuple[ExcludedEigenvalue, ...] = field(default_factory=tuple)

    @property
    def n_modes(self) -> int:
        return self.lam.shape[0]

    def subset(self, idx) -> ComplexModes:
        """The modes ``idx`` (indices or a boolean mask over the modes), in that order;
        ``d`` and ``excluded`` are kept (the one way to select modes: no field is
        forgotten when a field is added)."""
        idx = np.asarray(idx)
        if idx.dtype == bool:
            if idx.shape != (self.n_modes,):
                raise ValueError(f"a mode mask needs {self.n_modes} entries, got {idx.shape}")
            idx = np.flatnonzero(idx)
        return ComplexModes(lam=self.lam[idx], b=self.b[idx], c=self.c[:, idx], d=self.d,
                            excluded=self.excluded)

    @property
    def natural_frequency(self) -> np.ndarray:
        """Undamped-equivalent natural frequency ``|lam|``, rad/s (the paper's Eq. 9)."""
        return np.abs(self.lam)

    @property
    def damping_ratio(self) -> np.ndarray:
        """``zeta = -sigma / |lam|`` (the paper's Eq. 9)."""
        return -self.lam.real / np.abs(self.lam)

    def realization(self) -> ContinuousRealization:
        """The real continuous realization of the kept modes (conjugate pairs recombined)."""
        n = self.n_modes
        A = np.zeros((2 * n, 2 * n))
        B = np.zeros((2 * n, self.b.shape[1]))
        C = np.zeros((self.c.shape[0], 2 * n))
        for i in range(n):
            # Real coordinates (Re z, Im z) of each pair: y = 2 Re(c z) = 2 Re c Re z - 2 Im c Im z.
            s, w = self.lam[i].real, self.lam[i].imag
            A[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = [[s, -w], [w, s]]
            B[2 * i] = self.b[i].real
            B[2 * i + 1] = self.b[i].imag
            C[:, 2 * i] = 2 * self.c[:, i].real
            C[:, 2 * i + 1] = -2 * self.c[:, i].imag
        return ContinuousRealization(A=A, B=B, C=C, D=self.d.copy())


#: Largest eigenvector condition number (2-norm) :func:`_eig_modes` accepts.
_MAX_EIGVEC_COND = 1e12


def _eig_modes(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eigenvalues, right eigenvectors and the inverse eigenvector matrix of A.

    A is refused when the 2-norm condition number of W exceeds ``_MAX_EIGVEC_COND``. Its
    SVD (as costly as the eigendecomposition) is computed only when the cheap upper bound
    ``||W||_F ||W^-1||_F >= cond_2(W)`` does not already clear the limit, so the decision
    is the SVD's exactly (the bound is at most ``n cond_2``: at order 104 it clears every
    W with cond_2 below 1e10; this SVD was 3 % of identify's time on the truss)."""
    w, W = sla.eig(A, check_finite=False)
    with np.errstate(all="ignore"):
        try:
            Winv = np.linalg.inv(W)
        except np.linalg.LinAlgError:
            Winv = None
        if Winv is not None and np.linalg.norm(W) * np.linalg.norm(Winv) <= _MAX_EIGVEC_COND:
            return w, W, Winv
    cond = np.linalg.cond(W)
    if not np.isfinite(cond) or cond > _MAX_EIGVEC_COND:
        raise IdentificationError(
            f"the state matrix is (nearly) defective: eigenvector condition number {cond:.1e}. "
            "Repeated eigenvalues cannot be split into modes: lower the ERA order"
        )
    return w, W, np.linalg.inv(W) if Winv is None else Winv


def complex_modes_discrete(r: DiscreteRealization, pair_tol: float = 1e-6) -> ComplexModes:
    """Complex modes of a discrete ZOH realization, in continuous time.

    Parameters
    ----------
    r : discrete realization (A, B, C, D, dt) from pulse data held over one sample.
    pair_tol : relative distance within which two eigenvalues count as a conjugate pair.

    Returns
    -------
    ComplexModes in continuous time, sorted by increasing natural frequency, with every
    eigenvalue that is not an underdamped stable pair listed in ``excluded``.
    """
    A = real_array(r.A, "A", ndim=2)
    dt = positive_float(r.dt, "dt")
    z, W, Winv = _eig_modes(A)
    bd = Winv @ real_array(r.B, "B", ndim=2)
    c = real_array(r.C, "C", ndim=2) @ W
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = np.log(z.astype(complex)) / dt
    # ZOH: b_d = (z - 1) / lam * b_c, exact per mode.
    gain = np.where(np.abs(z - 1) > 0, lam / (z - 1), 1.0)
    bc = gain[:, None] * bd
    return _select_modes(z, lam, bc, c, np.asarray(r.D, dtype=float), pair_tol)


def complex_modes_continuous(r: ContinuousRealization, pair_tol: float = 1e-6) -> ComplexModes:
    """Complex modes of a continuous realization (A, B, C, D)."""
    A = real_array(r.A, "A", ndim=2)
    lam, W, Winv = _eig_modes(A)
    b = Winv @ real_array(r.B, "B", ndim=2)
    c = real_array(r.C, "C", ndim=2) @ W
    return _select_modes(np.exp(lam), lam, b, c, np.asarray(r.D, dtype=float), pair_tol)


def _select_modes(
    z: np.ndarray,
    lam: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    d: np.ndarray,
    pair_tol: float,
) -> ComplexModes:
    excluded: list[ExcludedEigenvalue] = []
    keep: list[int] = []
    scale = max(float(np.max(np.abs(lam[np.isfinite(lam)]), initial=0.0)), 1e-300)
    # every |lam_j - conj(lam_i)| at once (row i: the partner search of eigenvalue i)
    with np.errstate(invalid="ignore"):  # rows of non-finite eigenvalues are never read
        partner_dist = np.abs(lam[None, :] - np.conj(lam)[:, None])
    used = np.zeros(lam.size, dtype=bool)
    for i in np.argsort(np.abs(lam)):
        if used[i]:
            continue
        zi, li = complex(z[i]), complex(lam[i])
        if abs(zi) == 0 or not np.isfinite(li):
            excluded.append(ExcludedEigenvalue(zi, li, "discrete eigenvalue 0: not a mode"))
            used[i] = True
            continue
        if abs(li.imag) <= pair_tol * max(abs(li), 1e-300):
            excluded.append(ExcludedEigenvalue(zi, li, "real eigenvalue: overdamped or noise"))
            used[i] = True
            continue
        if abs(zi.imag) <= pair_tol * abs(zi) and zi.real < 0:
            excluded.append(
                ExcludedEigenvalue(zi, li, "negative real discrete eigenvalue: at Nyquist")
            )
            used[i] = True
            continue
        # The partner is the eigenvalue closest to conj(lam_i).
        dist = np.where(used, np.inf, partner_dist[i])
        dist[i] = np.inf
        j = int(np.argmin(dist))
        if not np.isfinite(dist[j]) or dist[j] > pair_tol * max(abs(li), scale * 1e-12):
            excluded.append(ExcludedEigenvalue(zi, li, "no complex-conjugate partner"))
            used[i] = True
            continue
        used[[i, j]] = True
        upper = i if li.imag > 0 else j
        if lam[upper].real > 0:
            excluded.append(
                ExcludedEigenvalue(complex(z[upper]), complex(lam[upper]),
                                   "unstable (positive real part): not a structural mode")
            )
            continue
        keep.append(upper)
    keep_arr = np.array(keep, dtype=int)
    if keep_arr.size:
        keep_arr = keep_arr[np.argsort(np.abs(lam[keep_arr]), kind="stable")]
    return ComplexModes(
        lam=lam[keep_arr].astype(complex),
        b=b[keep_arr].astype(complex),
        c=c[:, keep_arr].astype(complex),
        d=d.copy(),
        excluded=tuple(excluded),
    )


def to_continuous(r: DiscreteRealization) -> ContinuousRealization:
    """Continuous realization of the underdamped modes of a discrete ZOH realization."""
    return complex_modes_discrete(r).realization()


def zoh_matrices(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretization of x' = A x + B u over ``dt`` seconds (the one place it is
    computed): ``Ad = expm(A dt)``, ``Bd = int_0^dt expm(A s) ds B``, from one exponential
    of the augmented matrix [[A, B], [0, 0]] dt."""
    n, m = B.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = A * dt
    aug[:n, n:] = B * dt
    e = sla.expm(aug)
    return e[:n, :n], e[:n, n:]


def to_discrete(r: ContinuousRealization, dt: float) -> DiscreteRealization:
    """Exact ZOH discretization: Ad = expm(A dt), Bd = int_0^dt expm(A s) ds B."""
    dt = positive_float(dt, "dt")
    Ad, Bd = zoh_matrices(r.A, r.B, dt)
    return DiscreteRealization(A=Ad, B=Bd, C=r.C.copy(), D=r.D.copy(), dt=dt)
