"""How the bootstrap finds a nominal mode in a replicate (identification.uncertainty).

The beam (`measured beam`) lost its intervals for modes 1 and 2 for two reasons measured on
its 30 replicates: the 51 Hz mode's pole crossed the unit circle in 4 of them (zeta 2.5e-4,
the estimate's scatter larger) and was dropped as unstable, and the Hungarian assignment then
handed that missing mode the 142 Hz replicate mode, unpairing 142, 279 and 460 Hz in a
cascade (26, 26, 27, 27 of 30 paired, 27 needed).
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from identification.uncertainty import modal_intervals, pair_to_nominal


def _poles(freqs_hz: np.ndarray, zeta: float = 1e-3) -> np.ndarray:
    w = 2 * np.pi * np.asarray(freqs_hz, dtype=float)
    return -zeta * w + 1j * w


def test_a_missing_mode_does_not_unpair_its_neighbours():
    """The beam's case: one output (every MAC is 1), the first mode absent from the
    replicate, a noise mode far above; the other modes still pair to themselves."""
    lam0 = _poles([51.5, 142.2, 278.6, 460.4])
    c0 = np.ones((1, 4), dtype=complex)
    lam = np.concatenate([lam0[1:], _poles([870.0])])
    c = np.ones((1, 4), dtype=complex)
    assert pair_to_nominal(lam, c, lam0, c0).tolist() == [-1, 0, 1, 2]


@settings(max_examples=60, deadline=None)
@given(n=st.integers(2, 7), seed=st.integers(0, 2**31 - 1), data=st.data())
def test_the_modes_a_replicate_keeps_pair_to_themselves(n, seed, data):
    """Property: a replicate holding a subset of well-separated nominal modes (ratio >= 1.5,
    so no neighbour is within the 20 % tolerance), shuffled, plus noise modes far above,
    pairs each kept mode to itself and leaves each missing one unpaired."""
    rng = np.random.default_rng(seed)
    f0 = 10.0 * np.cumprod(1.5 + rng.random(n))
    lam0 = _poles(f0, zeta=0.01)
    c0 = rng.standard_normal((3, n)) + 1j * rng.standard_normal((3, n))
    kept = data.draw(st.lists(st.booleans(), min_size=n, max_size=n))
    idx = np.flatnonzero(kept)
    perm = rng.permutation(idx.size)
    n_noise = data.draw(st.integers(0, 3))
    lam = np.concatenate([lam0[idx][perm], _poles(f0[-1] * (3.0 + np.arange(n_noise)))])
    c = np.hstack([c0[:, idx][:, perm], rng.standard_normal((3, n_noise)) + 0j])
    match = pair_to_nominal(lam, c, lam0, c0)
    expect = np.full(n, -1)
    expect[idx[perm]] = np.arange(idx.size)
    assert match.tolist() == expect.tolist()


def _light_markov(n: int, dt: float) -> np.ndarray:
    """(n, 1, 1) pulse response of two modes: 5 Hz at zeta 2e-4, 13 Hz at zeta 0.01."""
    k = np.arange(1, n)
    y = np.zeros(n)
    for f, z in ((5.0, 2e-4), (13.0, 0.01)):
        w = 2 * np.pi * f
        y[1:] += 2 * np.real(np.exp((-z * w + 1j * w * np.sqrt(1 - z * z)) * dt * (k - 1)))
    return y[:, None, None]


def test_a_mode_whose_damping_scatters_across_zero_keeps_its_interval():
    """At 5 % noise the 5 Hz mode's damping estimate (2e-4) scatters across zero; the
    replicates whose pole crosses the unit circle are draws of the estimator, not a lost
    mode: the mode pairs in every replicate (it was 20 of 30), its frequency interval
    holds the truth and its damping interval reaches below zero (so the verdict does not
    count it as resolved)."""
    dt = 0.01
    mk = _light_markov(200, dt)
    noisy = mk + 0.05 * np.random.default_rng(0).standard_normal((2,) + mk.shape)[1]
    noisy[0] = 0.0
    iv = modal_intervals(noisy, dt, 4, {}, rows=60, cols=120, n_boot=30, seed=1)
    assert iv.n_valid.tolist() == [30, 30]
    assert iv.freq_hz_lo[0] < 5.0 < iv.freq_hz_hi[0]
    assert iv.zeta_lo[0] < 0.0 < 2e-4 < iv.zeta_hi[0]
    assert iv.zeta_lo[1] < 0.01 < iv.zeta_hi[1]
