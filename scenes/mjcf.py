"""MJCF models that carry a scene's physics, and the matrices read back from them.

K and D live in the model as joint stiffness/damping plus tendons (fixed tendons for
generic scenes, spatial tendons between sites for trusses); M lives as body masses.
"""

from __future__ import annotations

import numpy as np

from .scene import JointLayout, Scene, TrussLayout

INTEGRATORS = ("RK4", "Euler", "implicit", "implicitfast")


def _f(x: float) -> str:
    # repr of a Python float round-trips exactly; numpy 2 reprs would break MJCF parsing.
    return repr(float(x))


def split_psd(A: np.ndarray,
              tol: float = 1e-12) -> tuple[np.ndarray, list[tuple[np.ndarray, float]]]:
    """Write a symmetric PSD matrix as diag(g) + sum_k value_k * c_k c_k^T, with g >= 0.

    Pairwise springs (c = e_i -/+ e_j) when A is diagonally dominant (physical: springs
    between neighbours and to ground); otherwise rank-1 terms from its eigen-decomposition.

    Returns
    -------
    g : (n,) grounded part (joint stiffness or damping).
    terms : list of (coefficients (n,), value) for fixed tendons.
    """
    A = 0.5 * (A + A.T)
    n = A.shape[0]
    scale = max(float(np.max(np.abs(A))), 1e-300)
    off = A - np.diag(np.diag(A))
    g = np.diag(A) - np.sum(np.abs(off), axis=1)
    if np.all(g >= -tol * scale):
        terms = []
        for i in range(n):
            for j in range(i + 1, n):
                if A[i, j] != 0.0:
                    c = np.zeros(n)
                    c[i], c[j] = 1.0, float(np.sign(A[i, j]))
                    terms.append((c, abs(float(A[i, j]))))
        # a tiny negative g is round-off of an exactly dominant row: the tendons carry it
        return np.maximum(g, 0.0), terms
    w, V = np.linalg.eigh(A)
    if w.min() < -1e-9 * scale:
        raise ValueError("matrix is not positive semi-definite; cannot build it from springs")
    return np.zeros(n), [(V[:, k], float(w[k])) for k in range(n) if w[k] > tol * scale]


def _header(name: str, timestep: float, integrator: str) -> list[str]:
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
    return [
        f'<mujoco model="{name}">',
        '  <compiler angle="radian"/>',
        f'  <option timestep="{_f(timestep)}" integrator="{integrator}" gravity="0 0 0">',
        '    <flag contact="disable" gravity="disable"/>',
        "  </option>",
    ]


def _inertial(mass: float) -> str:
    # Rotational inertia is irrelevant (slide joints only) but must be positive.
    return f'<inertial pos="0 0 0" mass="{_f(mass)}" diaginertia="1e-3 1e-3 1e-3"/>'


def _io(scene: Scene, joint: list[str], output_quantity: str) -> list[str]:
    kind = {"displacement": "jointpos", "velocity": "jointvel"}.get(output_quantity)
    if kind is None:
        raise ValueError(
            f"MuJoCo sensors give displacement or velocity, not {output_quantity!r}; use the "
            "exact (scipy) response for acceleration"
        )
    lines = ["  <actuator>"]
    for name, dof in zip(scene.input_names, scene.inputs, strict=True):
        lines.append(
            f'    <motor name="{name}" joint="{joint[dof]}" gear="1" ctrllimited="false"/>'
        )
    lines += ["  </actuator>", "  <sensor>"]
    for name, dof in zip(scene.output_names, scene.sensors, strict=True):
        lines.append(f'    <{kind} name="{name}" joint="{joint[dof]}"/>')
    lines.append("  </sensor>")
    return lines


def _joint_body_mjcf(scene: Scene, layout: JointLayout) -> tuple[list[str], list[str], list[str]]:
    n = scene.n
    names = [f"j{i}" for i in range(n)]
    gk, tk = split_psd(scene.K)
    gd, td = split_psd(scene.D)
    if layout.nested:
        diag = np.diag(scene.M)
        masses = np.append(diag[:-1] - diag[1:], diag[-1])
        expect = np.array([[masses[max(i, j):].sum() for j in range(n)] for i in range(n)])
        if np.any(masses <= 0) or not np.allclose(expect, scene.M, rtol=1e-12, atol=0):
            raise ValueError("nested layout needs M[i, j] = sum of masses k >= max(i, j)")
    else:
        if np.any(scene.M != np.diag(np.diag(scene.M))):
            raise ValueError("a non-nested scene needs a diagonal M (body masses)")
        masses = np.diag(scene.M)
    body = []
    indent = "    "
    for i in range(n):
        pos = "0 0 0" if layout.nested and i else f"{i} 0 0"
        body.append(f'{indent}<body name="b{i}" pos="{pos}">')
        body.append(f"{indent}  {_inertial(masses[i])}")
        body.append(
            f'{indent}  <joint name="{names[i]}" type="slide" axis="1 0 0" '
            f'stiffness="{_f(gk[i])}" damping="{_f(gd[i])}" springref="0"/>'
        )
        if layout.nested:
            indent += "  "
        else:
            body.append(f"{indent}</body>")
    if layout.nested:
        for _ in range(n):
            indent = indent[:-2]
            body.append(f"{indent}</body>")
    tendons = []
    for label, terms, attr in (("k", tk, "stiffness"), ("d", td, "damping")):
        for t, (coef, value) in enumerate(terms):
            tendons.append(f'    <fixed name="{label}{t}" {attr}="{_f(value)}" springlength="0">')
            for i in np.flatnonzero(coef):
                tendons.append(f'      <joint joint="{names[i]}" coef="{_f(coef[i])}"/>')
            tendons.append("    </fixed>")
    return names, body, tendons


def _truss_mjcf(layout: TrussLayout) -> tuple[list[str], list[str], list[str]]:
    free = layout.free
    names, body = [], []
    for i in layout.fixed:
        x, y = layout.nodes[i]
        body.append(f'    <site name="n{i}" pos="{_f(x)} {_f(y)} 0" size="0.02"/>')
    for k, i in enumerate(free):
        x, y = layout.nodes[i]
        body.append(f'    <body name="node{i}" pos="{_f(x)} {_f(y)} 0">')
        body.append(f"      {_inertial(layout.node_mass[k])}")
        for a, axis in enumerate(("1 0 0", "0 1 0")):
            jn = f"node{i}_{'xy'[a]}"
            names.append(jn)
            body.append(
                f'      <joint name="{jn}" type="slide" axis="{axis}" '
                f'damping="{_f(layout.dof_damping[2 * k + a])}"/>'
            )
        body.append(f'      <site name="n{i}" size="0.02"/>')
        body.append("    </body>")
    tendons = []
    for e, (i, j) in enumerate(layout.members):
        length = np.linalg.norm(layout.nodes[j] - layout.nodes[i])
        tendons.append(
            f'    <spatial name="member{e}" stiffness="{_f(layout.member_stiffness[e])}" '
            f'damping="{_f(layout.member_damping[e])}" springlength="{_f(length)}" '
            'width="0.01">'
        )
        tendons.append(f'      <site site="n{i}"/>')
        tendons.append(f'      <site site="n{j}"/>')
        tendons.append("    </spatial>")
    return names, body, tendons


def build_mjcf(scene: Scene, *, timestep: float | None = None, integrator: str = "RK4",
               output_quantity: str = "displacement") -> str:
    """MJCF of ``scene``: bodies with slide joints, tendons, one motor per input, sensors.

    Parameters
    ----------
    timestep : integrator step h in seconds (default ``scene.dt / scene.substeps``).
    integrator : MuJoCo integrator name.
    output_quantity : "displacement" (jointpos sensors) or "velocity" (jointvel).
    """
    h = scene.dt / scene.substeps if timestep is None else float(timestep)
    if isinstance(scene.layout, TrussLayout):
        joints, body, tendons = _truss_mjcf(scene.layout)
    else:
        joints, body, tendons = _joint_body_mjcf(scene, scene.layout)
    lines = _header(scene.name, h, integrator)
    lines += ["  <worldbody>", *body, "  </worldbody>"]
    if tendons:
        lines += ["  <tendon>", *tendons, "  </tendon>"]
    lines += _io(scene, joints, output_quantity)
    lines.append("</mujoco>")
    return "\n".join(lines) + "\n"


def model_matrices(model, method: str = "fields") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """M, D, K of a compiled MuJoCo model, linearized at qpos0, qvel = 0.

    Parameters
    ----------
    model : ``mujoco.MjModel`` with only slide/hinge joints (nq == nv).
    method : "fields" assembles K = diag(joint stiffness) + J^T diag(tendon stiffness) J
        (D alike) from the model fields and tendon Jacobian J; "differences" takes central
        differences of ``qfrc_passive`` with respect to qpos and qvel.
        M comes from ``mj_fullM`` either way.
    """
    import mujoco

    if model.nq != model.nv:
        raise ValueError("model_matrices needs nq == nv (slide or hinge joints only)")
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    nv = model.nv
    M = np.zeros((nv, nv))
    mujoco.mj_fullM(model, d, M)
    if method == "fields":
        # MuJoCo 4 keeps the tendon Jacobian sparse (pattern in the model fields)
        J = np.zeros((model.ntendon, nv))
        for t in range(model.ntendon):
            adr, nnz = model.ten_J_rowadr[t], model.ten_J_rownnz[t]
            J[t, model.ten_J_colind[adr : adr + nnz]] = d.ten_J[adr : adr + nnz]
        jnt = model.dof_jntid
        K = np.diag(model.jnt_stiffness[jnt]) + J.T @ (model.tendon_stiffness[:, None] * J)
        D = np.diag(model.dof_damping) + J.T @ (model.tendon_damping[:, None] * J)
    elif method == "differences":
        K, D = np.zeros((nv, nv)), np.zeros((nv, nv))
        # relative step: round-off ~1e-16/eps, truncation ~eps^2 (the even terms cancel)
        eps = 1e-6
        for target, field_name in ((K, "qpos"), (D, "qvel")):
            for i in range(nv):
                cols = []
                for sign in (1.0, -1.0):
                    d2 = mujoco.MjData(model)
                    getattr(d2, field_name)[i] = sign * eps
                    mujoco.mj_forward(model, d2)
                    cols.append(d2.qfrc_passive.copy())
                target[:, i] = -(cols[0] - cols[1]) / (2 * eps)
    else:
        raise ValueError(f"method must be 'fields' or 'differences', got {method!r}")
    return M, 0.5 * (D + D.T), 0.5 * (K + K.T)
