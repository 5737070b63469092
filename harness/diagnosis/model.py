"""The second-order modal model of a diagnosis: its state matrices, its exact linear
simulation and its frequency response.

``q'' + Xi q' + diag(omega2) q = phi_u^T u``, ``y = phi_y q`` (symmetric gauge: the
collocated input shares its sensor's row of ``phi_y``), sampled with the input held (ZOH)
or linear (FOH) between samples. The nonlinear simulation with effects is
:mod:`harness.diagnosis.simulate`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.effects.lti import discrete, ramp_gain


@dataclass(frozen=True)
class ModalModel:
    """Second-order modal model in the symmetric (mass-normalized) gauge.

    Attributes
    ----------
    omega2 : (n,) squared undamped frequencies, (rad/s)^2.
    Xi : (n, n) symmetric modal damping matrix, rad/s.
    phi_y : (p, n) mode shapes at the outputs (displacement).
    phi_u : (m, n) mode shapes at the inputs.
    residual : (p, m, 2) or None: out-of-band residual terms ``y += R0 u + R2 dt^2 u''``
        (measured quantity). For a band-limited fit of accelerations, R0 is the mass line of
        the modes below the band and R2 the static flexibility of those above it (Ewins,
        Modal Testing, sec. 4.3); without them the F-16 driving point misfit by about half.
    xi_diagonal : the fits hold Xi diagonal. For more modes than sensors whose correction
        is not a damping matrix: there a full Xi fit of the F-16 drove one mode's damping
        negative and moved frequencies by 10 % for a 1 % lower residual.
    """

    omega2: np.ndarray
    Xi: np.ndarray
    phi_y: np.ndarray
    phi_u: np.ndarray
    residual: np.ndarray | None = None
    xi_diagonal: bool = False

    @property
    def n(self) -> int:
        return len(self.omega2)


def state_matrices(mm: ModalModel) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the first-order form x = [q, q'] of ``mm`` (x' = A x + B u)."""
    n = mm.n
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.diag(mm.omega2), -mm.Xi]])
    B = np.vstack([np.zeros((n, mm.phi_u.shape[0])), mm.phi_u.T])
    return A, B


def frequency_response(mm: ModalModel, omega: np.ndarray, dt: float,
                       quantity: str = "displacement", hold: str = "zoh") -> np.ndarray:
    """(L, p, m) periodic steady-state response of the sampled linear model (no effects) at
    ``omega`` rad/s, in the measured quantity: the transfer function of exactly the
    recursion :func:`harness.diagnosis.simulate.simulate_model` runs (ZOH or FOH), residual
    terms included (their u'' dt^2 basis is a double central difference: -sin^2(omega dt))."""
    n = mm.n
    A, B = state_matrices(mm)
    Ad, Bd = discrete(A, B, dt)
    z = np.exp(1j * omega * dt)
    drive = np.broadcast_to(Bd, (len(omega),) + Bd.shape).astype(complex)
    if hold == "foh":
        G1 = ramp_gain(A, B, dt)
        drive = drive + (z - 1)[:, None, None] * G1
    X = np.linalg.solve(z[:, None, None] * np.eye(2 * n) - Ad, drive)  # (L, 2n, m)
    if quantity == "displacement":
        H = mm.phi_y @ X[:, :n]
    elif quantity == "velocity":
        H = mm.phi_y @ X[:, n:]
    else:
        H = mm.phi_y @ (A[n:] @ X + mm.phi_u.T)  # q'' = -Omega^2 q - Xi q' + phi_u^T u
    if mm.residual is not None:
        H = H + mm.residual[None, :, :, 0] - (np.sin(omega * dt) ** 2)[:, None, None] * \
            mm.residual[None, :, :, 1]
    return H


def with_extra_modes(mm: ModalModel, effects) -> ModalModel:
    """``mm`` with the modes its ``effects`` add (an extra mode, issue 14 item 4), appended
    after its own: one more coordinate per added mode, with its ``omega2``, its row and
    column of ``Xi`` (its damping and its coupling to the model's modes), its shape entries
    at the outputs (a column of ``phi_y``) and its participation at the inputs (a column of
    ``phi_u``). ``mm`` itself when no effect adds a mode. A mode of the second-order model,
    not an output-side oscillator: coupled through ``Xi`` its residues are complex, and a
    structural effect's force at an output drives it through its shape there."""
    from harness.effects import registry

    added = []
    for e in effects:
        term = registry.get(e.kind).added_mode(e.parameters, mm)
        if term is not None:
            added.append(term)
    if not added:
        return mm
    n, k = mm.n, len(added)
    omega2 = np.concatenate([mm.omega2, [float(a[0]) for a in added]])
    Xi = np.zeros((n + k, n + k))
    Xi[:n, :n] = mm.Xi
    phi_y = np.hstack([mm.phi_y, np.column_stack([a[3] for a in added])])
    phi_u = np.hstack([mm.phi_u, np.column_stack([a[4] for a in added])])
    for i, (_, xi, coupling, _, _) in enumerate(added):
        Xi[n + i, n + i] = xi
        Xi[n + i, :n] = Xi[:n, n + i] = coupling
    return ModalModel(omega2, Xi, phi_y, phi_u, mm.residual, mm.xi_diagonal)


def base_states(states: np.ndarray, n: int) -> np.ndarray:
    """(..., 2n) the states of a model's own ``n`` modes, of the (..., 2 (n + k)) states of
    :func:`with_extra_modes`' model (positions first, then velocities)."""
    total = states.shape[-1] // 2
    if total == n:
        return states
    return np.concatenate([states[..., :n], states[..., total : total + n]], axis=-1)


def model_dict(mm: ModalModel) -> dict:
    """Frequencies (Hz), damping ratios and Xi of ``mm`` (the JSON's ``model_after``)."""
    w = np.sqrt(np.abs(mm.omega2))
    return {"frequency_hz": (w / (2 * np.pi)).tolist(),
            "damping_ratio": (np.diag(mm.Xi) / (2 * w)).tolist(), "Xi": mm.Xi.tolist()}


__all__ = ["ModalModel", "base_states", "frequency_response", "model_dict", "state_matrices",
           "with_extra_modes"]
