"""The scene: a structure (M, D, K) plus a test set-up (inputs, sensors, sampling)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

OUTPUT_QUANTITIES = ("displacement", "velocity", "acceleration")


@dataclass(frozen=True)
class JointLayout:
    """How a generic scene becomes MJCF: one slide joint per DOF.

    ``nested=False``: every body hangs from the world (diagonal M = body masses).
    ``nested=True``: body i is the child of body i-1, all sliding along x, so DOF i is
    the motion of body i relative to body i-1 and M[i, j] = sum of masses k >= max(i, j).
    """

    nested: bool = False


@dataclass(frozen=True, eq=False)
class TrussLayout:
    """A planar pin-jointed truss: nodes, supports, members, dashpots.

    Attributes
    ----------
    nodes : (N, 2) node positions in metres (x along the span, y up).
    fixed : indices of the supported nodes (no DOF).
    members : (i, j) node pairs, one spatial tendon each.
    member_stiffness : axial stiffness EA/L of each member, N/m.
    member_damping : axial damping of each member, N s/m.
    node_mass : lumped mass of each free node, kg (order of ``free``).
    dof_damping : grounded dashpot at each DOF, N s/m (DOF order: free node-major, x then y).
    """

    nodes: np.ndarray
    fixed: tuple[int, ...]
    members: tuple[tuple[int, int], ...]
    member_stiffness: np.ndarray
    member_damping: np.ndarray
    node_mass: np.ndarray
    dof_damping: np.ndarray

    @property
    def free(self) -> tuple[int, ...]:
        return tuple(i for i in range(len(self.nodes)) if i not in self.fixed)

    def member_directions(self) -> np.ndarray:
        """(n_members, n_dof) elongation per unit DOF displacement (the member's e e^T row)."""
        free = self.free
        col = {node: 2 * k for k, node in enumerate(free)}
        G = np.zeros((len(self.members), 2 * len(free)))
        for row, (i, j) in enumerate(self.members):
            e = self.nodes[j] - self.nodes[i]
            e = e / np.linalg.norm(e)
            if i in col:
                G[row, col[i] : col[i] + 2] -= e
            if j in col:
                G[row, col[j] : col[j] + 2] += e
        return G

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Small-displacement M, D, K of the truss (SI units)."""
        G = self.member_directions()
        M = np.diag(np.repeat(np.asarray(self.node_mass, float), 2))
        K = G.T @ (np.asarray(self.member_stiffness)[:, None] * G)
        D = G.T @ (np.asarray(self.member_damping)[:, None] * G) + np.diag(self.dof_damping)
        return M, 0.5 * (D + D.T), 0.5 * (K + K.T)


@dataclass(frozen=True, eq=False)
class Scene:
    """A structure and its test set-up. Units: SI (kg, N/m, N s/m, s) unless a scene says.

    Attributes
    ----------
    name, description : identification of the scene.
    M, D, K : (n, n) mass, damping and stiffness matrices.
    inputs : DOF indices where force inputs act (m of them).
    sensors : DOF indices of the displacement sensors (p of them).
    collocated : {position in ``inputs``: position in ``sensors``} of collocated pairs.
    dof_names : name of each DOF; ``output_names`` / ``input_names`` name the channels
        in experiment files (e.g. "q2" and "f2", or "node3_x" and "f_node3_x").
    dt, n_samples, substeps : default sampling interval (s), record length and
        integrator sub-steps per sample, so a test needs no arguments.
    layout : how :func:`scenes.mjcf` builds the MuJoCo model.
    """

    name: str
    description: str
    M: np.ndarray
    D: np.ndarray
    K: np.ndarray
    inputs: tuple[int, ...]
    sensors: tuple[int, ...]
    collocated: dict[int, int]
    dof_names: tuple[str, ...]
    dt: float
    n_samples: int
    substeps: int
    layout: JointLayout | TrussLayout = field(default_factory=JointLayout)
    input_names: tuple[str, ...] = ()
    output_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        n = self.M.shape[0]
        for label in ("M", "D", "K"):
            a = np.array(getattr(self, label), dtype=float)
            if a.shape != (n, n) or not np.all(np.isfinite(a)):
                raise ValueError(f"scene {self.name}: {label} must be a finite {n}x{n} matrix")
            a.setflags(write=False)
            object.__setattr__(self, label, a)
        for label in ("inputs", "sensors"):
            idx = tuple(int(i) for i in getattr(self, label))
            if not idx or any(not 0 <= i < n for i in idx) or len(set(idx)) != len(idx):
                raise ValueError(
                    f"scene {self.name}: {label} must be distinct DOF indices in 0..{n - 1}, "
                    f"got {idx}"
                )
            object.__setattr__(self, label, idx)
        for j, k in self.collocated.items():
            if not (0 <= j < len(self.inputs) and 0 <= k < len(self.sensors)):
                raise ValueError(f"scene {self.name}: collocated pair {j}->{k} out of range")
            if self.inputs[j] != self.sensors[k]:
                raise ValueError(
                    f"scene {self.name}: collocated pair input {j} / sensor {k} are on "
                    f"different DOFs ({self.inputs[j]} vs {self.sensors[k]})"
                )
        object.__setattr__(self, "collocated", dict(self.collocated))
        if len(self.dof_names) != n:
            raise ValueError(f"scene {self.name}: need {n} dof_names")
        if not self.output_names:
            object.__setattr__(
                self, "output_names", tuple(self.dof_names[i] for i in self.sensors)
            )
        if not self.input_names:
            object.__setattr__(
                self, "input_names", tuple(_force_name(self.dof_names[i]) for i in self.inputs)
            )
        if not (self.dt > 0 and self.n_samples >= 2 and self.substeps >= 1):
            raise ValueError(f"scene {self.name}: need dt > 0, n_samples >= 2, substeps >= 1")

    @property
    def n(self) -> int:
        """Number of DOFs."""
        return self.M.shape[0]

    @property
    def B(self) -> np.ndarray:
        """(n, m) input influence: unit force at each input DOF."""
        B = np.zeros((self.n, len(self.inputs)))
        B[list(self.inputs), range(len(self.inputs))] = 1.0
        return B

    @property
    def H(self) -> np.ndarray:
        """(p, n) output selection: the DOF each sensor reads."""
        H = np.zeros((len(self.sensors), self.n))
        H[range(len(self.sensors)), list(self.sensors)] = 1.0
        return H

    @property
    def collocated_names(self) -> dict[str, str]:
        """Collocated pairs as {input name: output name}, the form experiment files use."""
        return {self.input_names[j]: self.output_names[k] for j, k in self.collocated.items()}

    def truth(self, source: str = "matrices"):
        """Exact modal truth, see :class:`scenes.truth.Truth`.

        ``source="matrices"`` uses M, D, K; ``source="mujoco"`` uses the matrices read back
        from the compiled MuJoCo model (the two agree to 1e-8 relative).
        """
        from .truth import compute_truth

        if source == "matrices":
            return compute_truth(self.M, self.D, self.K, self.sensors)
        if source == "mujoco":
            from .mjcf import model_matrices

            M, D, K = model_matrices(self.model())
            return compute_truth(M, D, K, self.sensors)
        raise ValueError(f"source must be 'matrices' or 'mujoco', got {source!r}")

    def mjcf(self, **kw) -> str:
        """MJCF text carrying this scene's physics (see :func:`scenes.mjcf.build_mjcf`)."""
        from .mjcf import build_mjcf

        return build_mjcf(self, **kw)

    def model(self, **kw):
        """Compiled ``mujoco.MjModel`` of :meth:`mjcf`."""
        import mujoco

        return mujoco.MjModel.from_xml_string(self.mjcf(**kw))

    def markov(self, dt: float | None = None, n: int | None = None,
               output_quantity: str = "displacement") -> np.ndarray:
        """Exact Markov parameters (n, p, m) of a unit force pulse held one sample (ZOH)."""
        from .truth import markov_parameters

        return markov_parameters(self, dt, n, output_quantity)

    def state_space(self, dt: float | None = None, output_quantity: str = "displacement"):
        """Exact continuous and ZOH-discrete state space, see :func:`scenes.state_space`."""
        from .truth import state_space

        return state_space(self, dt, output_quantity)


def _force_name(dof_name: str) -> str:
    # "q2" -> "f2" (the paper's notation); anything else -> "f_<dof>"
    if dof_name.startswith("q") and dof_name[1:].isdigit():
        return "f" + dof_name[1:]
    return "f_" + dof_name


def default_substeps(omega_max: float, dt: float, omega_h: float = 0.04) -> int:
    """Sub-steps per sample so that omega_max * h <= omega_h (RK4 then meets 1e-6 relative)."""
    return max(1, int(np.ceil(omega_max * dt / omega_h - 1e-9)))


def sampling_defaults(M: np.ndarray, D: np.ndarray, K: np.ndarray, *,
                      dt: float | None = None, decays: float = 3.0,
                      bounds: tuple[int, int] = (256, 8192),
                      omega_h: float | None = None) -> tuple[float, int, int]:
    """Default (dt, n_samples, substeps) of a test on (M, D, K).

    dt puts the highest natural frequency at Nyquist / 2.5 (margin for ERA); n_samples
    covers ``decays`` time constants of the slowest-decaying mode (within ``bounds``);
    substeps make RK4 meet 1e-6 relative to the exact response: its phase error in the
    top mode grows like omega_max * T * (omega_max * h)^4, so
    omega_max * h = min(0.04, (5e-7 / (2.8e-3 * omega_max * T))^(1/4)), the constant
    2.8e-3 being the worst case measured on random scenes. A scene whose top modes carry
    little of the response may pass a measured ``omega_h`` instead.
    """
    import scipy.linalg as sla

    w2 = sla.eigh(K, M, eigvals_only=True)
    wmax = float(np.sqrt(max(w2.max(), 1e-300)))
    if dt is None:
        dt = 2 * np.pi / (5.0 * wmax)
        # round down to two significant digits: a sampling rate a tester would pick
        digits = int(1 - np.floor(np.log10(dt)))
        dt = round(float(np.floor(dt * 10.0**digits)) / 10.0**digits, digits)
    n = M.shape[0]
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(M, K), -np.linalg.solve(M, D)]])
    sigma = -np.linalg.eigvals(A).real
    slow = float(np.min(sigma[sigma > 0])) if np.any(sigma > 0) else 1.0 / dt
    n_samples = int(np.clip(np.ceil(decays / (slow * dt)), *bounds))
    if omega_h is None:
        omega_h = min(0.04, (5e-7 / (2.8e-3 * wmax * n_samples * dt)) ** 0.25)
    return float(dt), n_samples, default_substeps(wmax, dt, omega_h)
