"""The paper's 3-DOF system (Alvin, Peterson & Park 1997, Eq. 34)."""

from __future__ import annotations

import numpy as np

from .scene import JointLayout, Scene


def spring_mass_3dof() -> Scene:
    """M = I, the paper's D and K; force at q2, displacement sensors at q1..q3.

    Units are the paper's (consistent, dimensionless). The input at q2 and the sensor at
    q2 are collocated. Defaults: dt = 0.1, 512 samples (about 7 decay times of the
    slowest mode), 10 RK4 sub-steps (omega_max * h = 0.047).
    """
    M = np.eye(3)
    D = np.array([[2.0, -0.1, -0.1], [-0.1, 0.2, -0.1], [-0.1, -0.1, 1.1]])
    K = np.array([[4.0, -2.0, 0.0], [-2.0, 4.0, -2.0], [0.0, -2.0, 22.0]])
    return Scene(
        name="spring_mass_3dof",
        description="the paper's 3-DOF spring-mass system (Eq. 34), force at q2",
        M=M, D=D, K=K, inputs=(1,), sensors=(0, 1, 2), collocated={0: 1},
        dof_names=("q1", "q2", "q3"), dt=0.1, n_samples=512, substeps=10,
        layout=JointLayout(),
    )
