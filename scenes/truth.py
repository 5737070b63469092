"""Exact modal truth and exact state space of a scene (pure numpy / scipy)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from .scene import OUTPUT_QUANTITIES, Scene


@dataclass(frozen=True, eq=False)
class Truth:
    """Exact modal quantities of M q'' + D q' + K q = f.

    Attributes
    ----------
    omega2 : (n,) undamped squared natural frequencies, (rad/s)^2, increasing.
    phi : (n, n) undamped mode shapes, columns, mass-normalized (phi^T M phi = I); the
        largest-magnitude component of each column is positive.
    Xi : (n, n) modal damping matrix phi^T D phi, 1/s (full: D is non-proportional).
    eigenvalues : (n,) complex eigenvalues, one per mode (positive imaginary part), sorted
        by increasing natural frequency |lambda|, rad/s.
    psi : (n, n) complex mode shapes (columns) over all DOFs, unit norm, largest component
        real and positive.
    mpc : (n,) modal phase collinearity (Pappa et al.) of psi at the scene's sensors;
        1 = real (classical) mode, small = strongly complex.
    sensors : DOF indices the MPC was computed at.
    """

    omega2: np.ndarray
    phi: np.ndarray
    Xi: np.ndarray
    eigenvalues: np.ndarray
    psi: np.ndarray
    mpc: np.ndarray
    sensors: tuple[int, ...]

    @property
    def frequencies_hz(self) -> np.ndarray:
        """Damped-system natural frequencies |lambda| / 2 pi, Hz."""
        return np.abs(self.eigenvalues) / (2 * np.pi)

    @property
    def damping_ratios(self) -> np.ndarray:
        """-Re(lambda) / |lambda| per complex mode."""
        return -self.eigenvalues.real / np.abs(self.eigenvalues)

    @property
    def psi_sensors(self) -> np.ndarray:
        """(p, n) complex mode shapes at the sensors."""
        return self.psi[list(self.sensors)]


def mpc(psi: np.ndarray) -> np.ndarray:
    """Modal phase collinearity of complex mode shapes (Pappa, Elliott & Schenk 1993).

    Parameters
    ----------
    psi : (p,) or (p, n) complex mode shape(s), columns.

    Returns
    -------
    (n,) MPC in [0, 1] (a float for a single vector).
    """
    v = np.asarray(psi, dtype=complex)
    single = v.ndim == 1
    v = v.reshape(v.shape[0], -1)
    # With the eigenvalues l1 >= l2 of [[Sxx, Sxy], [Sxy, Syy]] (the principal axes of the
    # cloud of components in the complex plane), MPC = ((l1 - l2) / (l1 + l2))^2.
    re, im = v.real, v.imag
    sxx = np.sum(re * re, axis=0)
    syy = np.sum(im * im, axis=0)
    sxy = np.sum(re * im, axis=0)
    total = sxx + syy
    out = np.ones(v.shape[1])
    nz = total > 0
    out[nz] = ((sxx[nz] - syy[nz]) ** 2 + 4 * sxy[nz] ** 2) / total[nz] ** 2
    return float(out[0]) if single else out


def _largest_positive(v: np.ndarray) -> np.ndarray:
    # Fix the arbitrary scale/phase of eigenvectors so the truth is reproducible.
    idx = np.argmax(np.abs(v), axis=0)
    ref = v[idx, np.arange(v.shape[1])]
    return v * (np.abs(ref) / ref)[None, :]


def compute_truth(M: np.ndarray, D: np.ndarray, K: np.ndarray,
                  sensors: tuple[int, ...] | None = None) -> Truth:
    """Exact modal truth of (M, D, K); MPC at ``sensors`` (all DOFs if None).

    Raises
    ------
    ValueError
        If M is not symmetric positive definite or a mode is overdamped (no complex pair).
    """
    M, D, K = (np.asarray(a, dtype=float) for a in (M, D, K))
    n = M.shape[0]
    sensors = tuple(range(n)) if sensors is None else tuple(sensors)
    try:
        omega2, phi = sla.eigh(K, M)
    except np.linalg.LinAlgError as exc:
        raise ValueError(f"M must be symmetric positive definite ({exc})") from None
    phi = _largest_positive(phi).real
    Xi = phi.T @ D @ phi
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(M, K), -np.linalg.solve(M, D)]])
    lam, V = np.linalg.eig(A)
    upper = lam.imag > 1e-12 * np.max(np.abs(lam))
    if upper.sum() != n:
        raise ValueError(
            f"{n - upper.sum()} of {n} modes are overdamped (real eigenvalues); the modal "
            "truth needs n complex pairs: reduce the damping"
        )
    lam, V = lam[upper], V[:n, upper]
    order = np.argsort(np.abs(lam))
    lam, V = lam[order], V[:, order]
    V = _largest_positive(V / np.linalg.norm(V, axis=0))
    return Truth(omega2=omega2, phi=phi, Xi=0.5 * (Xi + Xi.T), eigenvalues=lam, psi=V,
                 mpc=mpc(V[list(sensors)]), sensors=sensors)


@dataclass(frozen=True, eq=False)
class StateSpace:
    """Exact state space of a scene's test set-up, state x = [q; q'].

    Continuous: x' = Ac x + Bc u, y = C x + Dc u.  Discrete (ZOH, input held over each
    sample): x[k+1] = Ad x[k] + Bd u[k], y[k] = C x[k] + Dc u[k].
    ``Bf_c`` / ``Bf_d`` are the same for a generalized force on every DOF (process noise).
    """

    Ac: np.ndarray
    Bc: np.ndarray
    C: np.ndarray
    Dc: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    Bf_c: np.ndarray
    Bf_d: np.ndarray
    Df: np.ndarray
    dt: float


def state_space(scene: Scene, dt: float | None = None,
                output_quantity: str = "displacement") -> StateSpace:
    """Exact continuous and ZOH-discrete state space of ``scene``'s inputs and sensors.

    Parameters
    ----------
    dt : sampling interval in seconds (default ``scene.dt``).
    output_quantity : "displacement", "velocity" or "acceleration" at the sensors.
    """
    dt = scene.dt if dt is None else float(dt)
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")
    if output_quantity not in OUTPUT_QUANTITIES:
        raise ValueError(f"output_quantity must be one of {OUTPUT_QUANTITIES}, got "
                         f"{output_quantity!r}")
    n = scene.n
    Minv = np.linalg.inv(scene.M)
    Ac = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ scene.K, -Minv @ scene.D]])
    Bf_c = np.vstack([np.zeros((n, n)), Minv])
    H = scene.H
    Z = np.zeros_like(H)
    if output_quantity == "displacement":
        C, Df = np.hstack([H, Z]), np.zeros((H.shape[0], n))
    elif output_quantity == "velocity":
        C, Df = np.hstack([Z, H]), np.zeros((H.shape[0], n))
    else:
        C, Df = H @ Ac[n:], H @ Minv
    # ZOH: expm of the augmented matrix gives e^{A dt} and int_0^dt e^{A s} ds B at once.
    aug = np.zeros((3 * n, 3 * n))
    aug[: 2 * n, : 2 * n] = Ac
    aug[: 2 * n, 2 * n :] = Bf_c
    E = sla.expm(aug * dt)
    Ad, Bf_d = E[: 2 * n, : 2 * n], E[: 2 * n, 2 * n :]
    B = scene.B
    return StateSpace(Ac=Ac, Bc=Bf_c @ B, C=C, Dc=Df @ B, Ad=Ad, Bd=Bf_d @ B,
                      Bf_c=Bf_c, Bf_d=Bf_d, Df=Df, dt=dt)


def markov_parameters(scene: Scene, dt: float | None = None, n: int | None = None,
                      output_quantity: str = "displacement") -> np.ndarray:
    """Exact Markov parameters (n, p, m): markov[0] = D, markov[k] = C Ad^(k-1) Bd.

    They are the sampled response y[k] to a unit force pulse held for one sample (ZOH)
    at each input, so ``markov[:, :, j]`` equals the noise-free impulse test of input j.
    """
    n = scene.n_samples if n is None else int(n)
    ss = state_space(scene, dt, output_quantity)
    out = np.empty((n, ss.C.shape[0], ss.Bd.shape[1]))
    out[0] = ss.Dc
    X = ss.Bd.copy()
    for k in range(1, n):
        out[k] = ss.C @ X
        X = ss.Ad @ X
    return out
