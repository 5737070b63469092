"""Seeded random non-proportionally damped systems for property tests."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from .scene import JointLayout, Scene, sampling_defaults


def random_system(n: int = 6, *, seed: int = 0, full_mass: bool = False,
                  n_inputs: int = 1, n_sensors: int | None = None,
                  damping_ratio: float = 0.05, rank: int | None = None) -> Scene:
    """A random stable system with non-proportional damping.

    Parameters
    ----------
    n : number of DOFs.
    seed : seed of the ``numpy.random.Generator`` (the same seed gives the same scene).
    full_mass : a full SPD M (nested bodies, M[i, j] = sum of masses k >= max(i, j))
        instead of a diagonal one.
    n_inputs : number of force inputs, on random DOFs; every input is also a sensor.
    n_sensors : number of displacement sensors (default n), random DOFs.
    damping_ratio : largest diagonal modal damping ratio Xi_ii / (2 omega_i).
    rank : rank of D (default max(1, n // 2)); low rank = concentrated, non-proportional.
    """
    if n < 1 or not 1 <= n_inputs <= n:
        raise ValueError(f"need n >= 1 and 1 <= n_inputs <= n, got n={n}, n_inputs={n_inputs}")
    n_sensors = n if n_sensors is None else int(n_sensors)
    if not n_inputs <= n_sensors <= n:
        raise ValueError(f"need n_inputs <= n_sensors <= n, got n_sensors={n_sensors}")
    rng = np.random.default_rng(seed)
    masses = rng.uniform(0.5, 2.0, n)
    if full_mass:
        M = np.array([[masses[max(i, j):].sum() for j in range(n)] for i in range(n)])
    else:
        M = np.diag(masses)
    A = rng.standard_normal((n, n))
    K = A @ A.T + 0.5 * n * np.eye(n)
    R = rng.standard_normal((n, max(1, n // 2) if rank is None else int(rank)))
    D = R @ R.T
    w2, phi = sla.eigh(K, M)
    zeta = np.diag(phi.T @ D @ phi) / (2 * np.sqrt(w2))
    D *= damping_ratio / zeta.max()
    perm = rng.permutation(n)
    inputs = tuple(int(i) for i in perm[:n_inputs])
    sensors = tuple(sorted(int(i) for i in perm[:n_sensors]))
    collocated = {j: sensors.index(i) for j, i in enumerate(inputs)}
    dt, n_samples, substeps = sampling_defaults(M, D, K, bounds=(128, 2048))
    return Scene(
        name="random",
        description=f"random {n}-DOF system, seed {seed}, rank-{R.shape[1]} damping",
        M=M, D=0.5 * (D + D.T), K=0.5 * (K + K.T), inputs=inputs, sensors=sensors,
        collocated=collocated, dof_names=tuple(f"q{i + 1}" for i in range(n)), dt=dt,
        n_samples=n_samples, substeps=substeps, layout=JointLayout(nested=full_mass),
    )
