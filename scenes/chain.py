"""A chain of masses with springs between neighbours and local dashpots."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .scene import JointLayout, Scene, sampling_defaults


def _per_element(value: float | Sequence[float], count: int, label: str) -> np.ndarray:
    a = np.broadcast_to(np.asarray(value, dtype=float), (count,)).copy() if np.ndim(value) == 0 \
        else np.asarray(value, dtype=float)
    if a.shape != (count,) or np.any(a < 0) or not np.all(np.isfinite(a)):
        raise ValueError(f"{label} must be a non-negative number or {count} of them")
    return a


def chain(n: int = 6, *, mass: float | Sequence[float] = 1.0,
          stiffness: float | Sequence[float] = 1.0e4, ends: str = "left",
          dampers: Sequence[int] | None = None, damping: float = 20.0,
          end_damper: float = 5.0, proportional: float = 0.0,
          inputs: Sequence[int] | None = None, sensors: Sequence[int] | None = None,
          dt: float | None = None) -> Scene:
    """n masses in a line; springs to ground at one or both ends and between neighbours.

    Parameters
    ----------
    n : number of masses (DOFs).
    mass : kg, one value or n values.
    stiffness : N/m of the springs, one value or one per spring (n springs for
        ``ends="left"``, n + 1 for ``ends="both"``); spring 0 ties mass 0 to ground.
    dampers : indices of the springs that have a dashpot of ``damping`` N s/m in parallel
        (default: spring 0 and spring n // 2).
    end_damper : N s/m, a dashpot from the last mass to ground.
    proportional : beta of an extra stiffness-proportional damping beta*K, s.
    inputs, sensors : DOF indices (default: force at the last mass, sensors at all).

    Local dashpots make the damping non-proportional by construction.
    """
    if n < 1:
        raise ValueError(f"chain needs n >= 1 masses, got {n}")
    if ends not in ("left", "both"):
        raise ValueError(f"ends must be 'left' or 'both', got {ends!r}")
    n_springs = n + (ends == "both")
    dampers = tuple(sorted({0, n // 2})) if dampers is None else tuple(dampers)
    m = _per_element(mass, n, "mass")
    if np.any(m <= 0):
        raise ValueError("masses must be positive")
    k = _per_element(stiffness, n_springs, "stiffness")
    c = np.zeros(n_springs)
    for s in dampers:
        if not 0 <= s < n_springs:
            raise ValueError(f"damper index {s} is not a spring (0..{n_springs - 1})")
        c[s] += damping

    def assemble(values: np.ndarray) -> np.ndarray:
        # spring s joins DOF s-1 and DOF s (ground when out of range)
        A = np.zeros((n, n))
        for s, v in enumerate(values):
            dofs = [i for i in (s - 1, s) if 0 <= i < n]
            g = np.zeros(n)
            g[dofs[-1]] = 1.0
            if len(dofs) == 2:
                g[dofs[0]] = -1.0
            A += v * np.outer(g, g)
        return A

    K = assemble(k)
    D = assemble(c) + proportional * K
    D[n - 1, n - 1] += end_damper
    inputs = (n - 1,) if inputs is None else tuple(inputs)
    sensors = tuple(range(n)) if sensors is None else tuple(sensors)
    collocated = {j: sensors.index(i) for j, i in enumerate(inputs) if i in sensors}
    # omega_max * h = 0.04 measured: RK4 within 2e-7 of the exact response (n = 3 .. 30)
    d_t, n_samples, substeps = sampling_defaults(np.diag(m), D, K, dt=dt, omega_h=0.04)
    return Scene(
        name="chain",
        description=f"chain of {n} masses, dashpots at springs {tuple(dampers)} and the end",
        M=np.diag(m), D=D, K=K, inputs=inputs, sensors=sensors, collocated=collocated,
        dof_names=tuple(f"q{i + 1}" for i in range(n)), dt=d_t, n_samples=n_samples,
        substeps=substeps, layout=JointLayout(),
    )
