"""Exact test systems for the identification tests: M, D, K -> exact ZOH Markov parameters.

Kept here (not in ``scenes``) so the identification tests need nothing but numpy/scipy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

import identification as idn

PAPER_M = np.eye(3)
PAPER_D = np.array([[2.0, -0.1, -0.1], [-0.1, 0.2, -0.1], [-0.1, -0.1, 1.1]])
PAPER_K = np.array([[4.0, -2.0, 0.0], [-2.0, 4.0, -2.0], [0.0, -2.0, 22.0]])


@dataclass(frozen=True)
class System:
    M: np.ndarray
    D: np.ndarray
    K: np.ndarray
    B: np.ndarray  # (n, m) force influence
    H: np.ndarray  # (p, n) displacement sensors

    def continuous(self) -> idn.ContinuousRealization:
        n = self.M.shape[0]
        minv = np.linalg.inv(self.M)
        A = np.block([[np.zeros((n, n)), np.eye(n)], [-minv @ self.K, -minv @ self.D]])
        B = np.vstack([np.zeros_like(self.B), minv @ self.B])
        C = np.hstack([self.H, np.zeros_like(self.H)])
        return idn.ContinuousRealization(A, B, C, np.zeros((self.H.shape[0], self.B.shape[1])))

    def markov(self, dt: float, n_samples: int) -> np.ndarray:
        return idn.markov_parameters(idn.to_discrete(self.continuous(), dt), n_samples)

    def normal_modes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Om2 (n,), mass-normalized Phi (n, n), Xi = Phi^T D Phi, sorted by frequency."""
        om2, phi = sla.eigh(self.K, self.M)
        return om2, phi, phi.T @ self.D @ phi


def paper_system(sensors=(0, 1, 2)) -> System:
    B = np.zeros((3, 1))
    B[1, 0] = 1.0
    return System(PAPER_M, PAPER_D, PAPER_K, B, np.eye(3)[list(sensors)])


def random_system(seed: int, n: int, m: int = 1, proportional: bool = False) -> System:
    """A random non-proportionally damped system with well separated modes.

    Frequencies 1..~6 rad/s spread out, damping ratios of a few percent, a force at DOF 0
    (collocated with sensor 0) plus m - 1 random other DOFs, sensors at every DOF.
    """
    rng = np.random.default_rng(seed)
    masses = rng.uniform(0.5, 2.0, n)
    M = np.diag(masses)
    # K from chosen modal frequencies and a random orthogonal basis in the mass metric.
    om = np.sort(rng.uniform(1.0, 1.6, n).cumprod()) * 1.0
    q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    msqrt = np.diag(np.sqrt(masses))
    K = msqrt @ q @ np.diag(om**2) @ q.T @ msqrt
    K = 0.5 * (K + K.T)
    if proportional:
        D = 0.02 * M + 0.01 * K
    else:
        g = rng.standard_normal((n, max(1, n // 2)))
        D = 0.05 * om.mean() * (g @ g.T) / n * masses.mean()
        D += 0.01 * K / om.mean()
    inputs = [0] + list(rng.choice(np.arange(1, n), size=m - 1, replace=False)) if m > 1 else [0]
    B = np.zeros((n, m))
    for j, dof in enumerate(inputs):
        B[dof, j] = 1.0
    return System(M, D, K, B, np.eye(n))


def align_signs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a`` with each column's sign flipped to best match the same column of ``b``."""
    s = np.sign(np.sum(a * b, axis=0))
    s[s == 0] = 1.0
    return a * s
