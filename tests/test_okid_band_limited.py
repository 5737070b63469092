"""OKID's observer order under band-limited random excitation (issue 14, item 5): a shaker
force low-passed by a 4th-order Butterworth above the modes is not refused as "not
persistently exciting"; the order is chosen among those the input supports and the
observer model's in-band frequency response is the system's."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from identification.errors import IdentificationError
from identification.okid import okid


def _record(cutoff_hz: float, dt: float = 0.002, n: int = 40_000, seed: int = 0):
    rng = np.random.default_rng(seed)
    w, z = 2 * np.pi * np.array([2.0, 5.0]), 0.02
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-np.diag(w**2), -np.diag(2 * z * w)]])
    B = np.vstack([np.zeros((2, 1)), [[1.0], [0.7]]])
    C = np.array([[1.0, 0.5, 0, 0], [0.3, -1.0, 0, 0]])
    Ad = scipy.linalg.expm(A * dt)
    Bd = np.linalg.solve(A, (Ad - np.eye(4)) @ B)
    b, a = scipy.signal.butter(4, cutoff_hz, fs=1 / dt)
    u = scipy.signal.lfilter(b, a, rng.normal(size=n))[:, None]
    x, y = np.zeros(4), np.empty((n, 2))
    for k in range(n):
        y[k] = C @ x
        x = Ad @ x + Bd @ u[k]
    y = y + 0.01 * np.std(y, axis=0) * rng.normal(size=y.shape)
    return u, y, (Ad, Bd, C), dt


def _observer_frf(res, f_hz: float, dt: float, m: int = 1) -> np.ndarray:
    """H(z) = (I - sum_j Yy_j z^-j)^-1 (D + sum_j Yu_j z^-j) of the observer (ARX) model."""
    obs = res.observer_markov
    z = np.exp(2j * np.pi * f_hz * dt)
    num = obs[0][:, :m].astype(complex)
    den = np.eye(obs.shape[1], dtype=complex)
    for j in range(1, obs.shape[0]):
        num = num + obs[j][:, :m] * z**-j
        den = den - obs[j][:, m:] * z**-j
    return np.linalg.solve(den, num)


def test_band_limited_random_force_is_identified_in_band():
    u, y, (Ad, Bd, C), dt = _record(cutoff_hz=10.0)
    res = okid(u, y, 100)
    assert res.input_condition < 1e8
    for f_hz in (1.0, 3.5, 8.0):  # in band, off the resonances
        H_true = C @ np.linalg.solve(np.exp(2j * np.pi * f_hz * dt) * np.eye(4) - Ad, Bd)
        err = np.linalg.norm(_observer_frf(res, f_hz, dt) - H_true) / np.linalg.norm(H_true)
        assert err < 0.05, (f_hz, err)


def test_a_given_observer_order_the_input_cannot_support_is_still_refused():
    u, y, _, _ = _record(cutoff_hz=10.0, n=8000)
    with pytest.raises(IdentificationError, match="persistently exciting"):
        okid(u, y, 100, observer_order=150)
