"""A planar pin-jointed bridge truss with concentrated dashpots (for the paper's Fig. 1 truss)."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from .scene import Scene, TrussLayout, default_substeps

#: Axial stiffness EA of every member, N (puts f1 at 4.0 Hz for the default geometry).
EA_DEFAULT = 5.859e6
_GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0


def truss_layout(n_bays: int = 10, *, bay: float = 2.0, height: float = 3.0,
                 node_mass: float = 50.0, ea: float = EA_DEFAULT,
                 floor_damping: float = 0.01, dashpot: float = 600.0,
                 node_dashpot: float = 300.0) -> TrussLayout:
    """Geometry, masses and damping of the bridge truss.

    Two chords (y = 0 and y = ``height``) with ``n_bays + 1`` node columns ``bay`` apart;
    both end columns are supported, so there are ``2 (n_bays - 1)`` free nodes. Each bay
    has top and bottom chord members, a vertical, and one diagonal whose direction
    alternates bay by bay. Member stiffness is EA / L.

    Lumped masses vary +-15 % around ``node_mass`` (a golden-ratio sequence) so that no two
    modes coincide. Damping: a light Rayleigh floor (``floor_damping`` ratio at the lowest
    and highest undamped mode: grounded joint dashpots alpha*m and member damping beta*k),
    plus concentrated dashpots that make it strongly non-proportional: ``dashpot`` N s/m in
    the diagonals of bay 0 and bay ``n_bays - 3``, and ``node_dashpot`` N s/m grounding
    the x motion of the top node of column ``(n_bays - 1) // 2``.
    """
    if n_bays < 4:
        raise ValueError(f"the truss needs n_bays >= 4, got {n_bays}")
    cols = n_bays + 1
    nodes = np.array([(c * bay, r * height) for c in range(cols) for r in range(2)], float)
    fixed = (0, 1, 2 * n_bays, 2 * n_bays + 1)
    members: list[tuple[int, int]] = []
    diagonals = {}
    for c in range(cols):
        if 0 < c < n_bays:
            members.append((2 * c, 2 * c + 1))
    for c in range(n_bays):
        members += [(2 * c, 2 * c + 2), (2 * c + 1, 2 * c + 3)]
        diagonals[c] = len(members)
        members.append((2 * c, 2 * c + 3) if c % 2 == 0 else (2 * c + 1, 2 * c + 2))
    lengths = np.array([np.linalg.norm(nodes[j] - nodes[i]) for i, j in members])
    k = ea / lengths
    n_free = len(nodes) - len(fixed)
    mass = node_mass * (1.0 + 0.3 * ((np.arange(n_free) * _GOLDEN) % 1.0 - 0.5))
    bare = TrussLayout(nodes, fixed, tuple(members), k, np.zeros(len(members)), mass,
                       np.zeros(2 * n_free))
    M, _, K = bare.matrices()
    w = np.sqrt(sla.eigh(K, M, eigvals_only=True))
    # Rayleigh alpha M + beta K with ratio floor_damping at w[0] and w[-1]
    beta = 2 * floor_damping / (w[0] + w[-1])
    alpha = beta * w[0] * w[-1]
    c_members = beta * k
    for b in (0, n_bays - 3):
        c_members[diagonals[b]] += dashpot
    c_dofs = alpha * np.repeat(mass, 2)
    top = 2 * ((n_bays - 1) // 2) + 1
    c_dofs[2 * bare.free.index(top)] += node_dashpot
    return TrussLayout(nodes, fixed, tuple(members), k, c_members, mass, c_dofs)


def planar_truss(n_bays: int = 10, *, dt: float | None = None, n_samples: int = 4000,
                 substeps: int | None = None, **layout_kw) -> Scene:
    """The planar bridge truss scene: 4 (n_bays - 1) DOF (36 for the default 10 bays).

    Sensors: one per free node, x on the bottom chord and y on the top chord (18 for the
    default). Inputs: y force at the top node of column ``(n_bays - 1) // 3`` and x force at
    the bottom node of column ``n_bays - 3``; each is collocated with its sensor.
    Defaults: dt = 2 ms (500 Hz sampling; highest mode 80.8 Hz < Nyquist / 3), 4000
    samples (8 s), 16 RK4 sub-steps (omega_max * h = 0.064, error 5e-7).
    """
    layout = truss_layout(n_bays, **layout_kw)
    M, D, K = layout.matrices()
    free = layout.free
    dof_names = tuple(f"node{i}_{a}" for i in free for a in "xy")
    # bottom-chord nodes (even index) measured in x, top-chord nodes in y
    sensors = tuple(2 * k + (node % 2) for k, node in enumerate(free))
    inputs = (2 * free.index(2 * ((n_bays - 1) // 3) + 1) + 1,
              2 * free.index(2 * (n_bays - 3)))
    collocated = {j: sensors.index(i) for j, i in enumerate(inputs)}
    wmax = float(np.sqrt(sla.eigh(K, M, eigvals_only=True)[-1]))
    if dt is None:
        dt = min(0.002, 2 * np.pi / (6.0 * wmax))
    n_dof = M.shape[0]
    return Scene(
        name="planar_truss_36dof" if n_dof == 36 else f"planar_truss_{n_dof}dof",
        description=(f"planar bridge truss, {n_bays} bays, {len(free)} free nodes, "
                     "dashpots in two diagonals and at one node"),
        M=M, D=D, K=K, inputs=inputs, sensors=sensors, collocated=collocated,
        dof_names=dof_names, dt=float(dt), n_samples=int(n_samples),
        # omega_max*h = 0.064: RK4 measured 5.4e-7 relative to the exact response (1e-6 target)
        substeps=default_substeps(wmax, dt, 0.065) if substeps is None else int(substeps),
        layout=layout,
    )
