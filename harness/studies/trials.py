"""One simulation per distinct simulation: the noise-free run shared by every (noise, seed).

Without process noise and damping variants, the trials of one scene differ only in the
measurement noise, which :func:`harness.simulation.mujoco_tests.simulate_batch` adds after
the simulation from ``numpy.random.default_rng(seed)``. :func:`clean_run` simulates once;
:func:`with_noise` adds one trial's noise exactly as ``simulate_batch`` does, so
``with_noise(clean_run(scene, kw), noise, seed)`` equals ``simulate_batch(scene, [seed],
noise=noise, **kw)[0]`` value for value (and a dataset written from it byte for byte).
Effects are deterministic (structural ones change the dynamics but not per seed), so they
are part of the shared run. Process noise changes the dynamics per seed: such trials are
still simulated one by one (:func:`shares_simulation` says which).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from harness.data.experiment import Experiment
from scenes import Scene


def shares_simulation(simulate_kw: Mapping) -> bool:
    """Whether the trials of these ``simulate_batch`` keywords share one noise-free run."""
    return not simulate_kw.get("process_noise") and simulate_kw.get("damping") is None


def clean_run(scene: Scene, simulate_kw: Mapping | None = None) -> Experiment:
    """The noise-free experiment every trial of ``scene`` starts from (one simulation).

    Raises
    ------
    ValueError
        When ``simulate_kw`` asks for process noise or damping variants (no shared run).
    """
    from harness.simulation.mujoco_tests import simulate_batch

    kw = dict(simulate_kw or {})
    if not shares_simulation(kw):
        raise ValueError("process noise and damping variants change the dynamics per trial: "
                         "simulate each trial (simulate_batch), there is no shared run")
    return simulate_batch(scene, [None], noise=0.0, **kw)[0]


def with_noise(clean: Experiment, noise: float, seed: int | None) -> Experiment:
    """``clean`` with the measurement noise of one trial, drawn as ``simulate_batch`` draws it.

    Parameters
    ----------
    clean : a noise-free experiment from :func:`clean_run`.
    noise : measurement noise std, fraction of each channel's RMS over the record.
    seed : the trial's seed (``numpy.random.default_rng(seed)``, one draw of shape
        (tests, samples, outputs)).
    """
    from harness.simulation.mujoco_tests import add_measurement_noise

    y = np.stack([t.y for t in clean.tests])
    y = add_measurement_noise(y, float(noise), np.random.default_rng(seed))
    tests = tuple(dataclasses.replace(t, y=y[i]) for i, t in enumerate(clean.tests))
    truth = clean.truth
    if truth is not None:
        info = dict(truth.noise)  # keeps the key order simulate_batch writes
        info["measurement_rms_fraction"] = float(noise)
        info["seed"] = seed
        truth = dataclasses.replace(truth, noise=info)
    return dataclasses.replace(clean, tests=tests, truth=truth)


__all__ = ["clean_run", "shares_simulation", "with_noise"]
