"""Exact discrete-time linear systems (ZOH/FOH) and the signal operations of the effects.

Shared by the effect injection (at logging) and the diagnosis model, so neither imports the
other: a delay by cubic-spline interpolation, the response of one extra mode, and the
matrix-exponential discretizations the modal model is simulated with.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

#: how the input behaves between samples
HOLDS = ("zoh", "foh")


def discrete(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH discretization (Ad, Bd) of x' = A x + B u at step h seconds
    (:func:`identification.modal.zoh_matrices`)."""
    from identification.modal import zoh_matrices

    return zoh_matrices(np.asarray(A, dtype=float), np.asarray(B, dtype=float), float(h))


def ramp_gain(A: np.ndarray, B: np.ndarray, h: float) -> np.ndarray:
    """Gamma1 = int_0^h e^(A (h - s)) B s / h ds: the state response to an input ramping
    from 0 to 1 over a step (first-order hold: x+ = Ad x + Gamma0 u_k + Gamma1 (u_k+1 - u_k))."""
    ns, nb = A.shape[0], B.shape[1]
    Mx = np.zeros((ns + 2 * nb, ns + 2 * nb))
    Mx[:ns, :ns], Mx[:ns, ns : ns + nb] = A * h, B * h
    Mx[ns : ns + nb, ns + nb :] = np.eye(nb)
    return scipy.linalg.expm(Mx)[:ns, ns + nb :]


def input_steps(u: np.ndarray) -> np.ndarray:
    """(B, N, m) u[k+1] - u[k], the last step flat (the input is not known past the record)."""
    du = np.zeros_like(u)
    du[:, :-1] = np.diff(u, axis=1)
    return du


def discrete_states(Ad: np.ndarray, drive: np.ndarray) -> np.ndarray:
    """(B, N, ns) states of x[k+1] = Ad x[k] + drive[k], x[0] = 0 (drive (B, N, ns)).

    In the eigenbasis of Ad every state is a first-order recursion, run by
    ``scipy.signal.lfilter`` (compiled) instead of a Python loop over samples.
    """
    import scipy.signal

    lam, V = np.linalg.eig(Ad)
    if np.linalg.cond(V) > 1e8:  # defective: fall back to the plain recursion
        x = np.zeros((drive.shape[0], Ad.shape[0]))
        out = np.empty(drive.shape)
        for k in range(drive.shape[1]):
            out[:, k] = x
            x = x @ Ad.T + drive[:, k]
        return out
    g = drive @ np.linalg.inv(V).T  # (B, N, ns) modal drive
    z = np.empty(g.shape, dtype=complex)
    for i, li in enumerate(lam):
        # z[k+1] = li z[k] + g[k]  ->  z = filter(g) delayed by one sample
        zi = scipy.signal.lfilter([1.0], [1.0, -li], g[:, :, i], axis=1)
        z[:, 0, i] = 0.0
        z[:, 1:, i] = zi[:, :-1]
    return np.real(z @ V.T)


def linear_states(A: np.ndarray, B: np.ndarray, u: np.ndarray, dt: float,
                  hold: str = "zoh") -> np.ndarray:
    """(B, N, ns) states x[k] (x[0] = 0) of x' = A x + B u sampled at dt seconds.

    ``hold``: "zoh" (the input held over each sample, as MuJoCo applies ``ctrl``) or "foh"
    (linear between samples: a measured, band-limited force).
    """
    Ad, Bd = discrete(A, B, dt)
    drive = u @ Bd.T
    if hold == "foh":
        drive = drive + input_steps(u) @ ramp_gain(A, B, dt).T
    return discrete_states(Ad, drive)


def oscillator_response(u: np.ndarray, dt: float, frequency_hz: float, damping_ratio: float,
                        quantity: str = "displacement", hold: str = "zoh") -> np.ndarray:
    """(B, N) response of x'' + 2 z w x' + w^2 x = sum of the (B, N, m) held inputs (unit
    modal mass), sensed as ``quantity``: the regressor of an extra mode.

    Frequency in Hz; the displacement is :func:`mode_response`'s exactly.
    """
    w = 2 * np.pi * frequency_hz
    A = np.array([[0.0, 1.0], [-w * w, -2 * damping_ratio * w]])
    f = np.sum(np.asarray(u, float), axis=-1, keepdims=True)
    x = linear_states(A, np.array([[0.0], [1.0]]), f, dt, hold)
    if quantity == "displacement":
        return x[..., 0]
    if quantity == "velocity":
        return x[..., 1]
    return f[..., 0] + x @ A[1]


def mode_response(u: np.ndarray, b: np.ndarray, dt: float, frequency_hz: float,
                  damping_ratio: float) -> np.ndarray:
    """(B, N) exact ZOH response of x'' + 2 z w x' + w^2 x = u @ b (unit modal mass)."""
    w = 2 * np.pi * frequency_hz
    A = np.array([[0.0, 1.0], [-w * w, -2 * damping_ratio * w]])
    E = scipy.linalg.expm(np.block([[A, np.array([[0.0], [1.0]])], [np.zeros((1, 3))]]) * dt)
    Ad, bd = E[:2, :2], E[:2, 2]
    f = np.asarray(u, float) @ np.asarray(b, float)
    x = np.zeros((f.shape[0], 2))
    out = np.empty(f.shape)
    for k in range(f.shape[1]):
        out[:, k] = x[:, 0]
        x = x @ Ad.T + f[:, k, None] * bd
    return out


def delay_signal(y: np.ndarray, dt: float, seconds: float) -> np.ndarray:
    """y read ``seconds`` late: y(t - seconds) along axis -2 (rest before the record).

    Whole samples shift exactly; the fraction is a cubic-spline interpolation with the
    system at rest (y = 0) before t = 0, as for a test started from rest.
    """
    from scipy.interpolate import CubicSpline

    y = np.asarray(y, float)
    if seconds == 0:
        return y.copy()
    n = y.shape[-2]
    pad = 4
    yy = np.concatenate([np.zeros(y.shape[:-2] + (pad, y.shape[-1])), y], axis=-2)
    t = (np.arange(n + pad) - pad) * dt
    spline = CubicSpline(t, yy, axis=-2)
    tq = np.arange(n) * dt - seconds
    out = spline(np.maximum(tq, t[0]))
    out[..., tq < t[0], :] = 0.0
    return out


__all__ = ["HOLDS", "delay_signal", "discrete", "discrete_states", "input_steps",
           "linear_states", "mode_response", "oscillator_response", "ramp_gain"]
