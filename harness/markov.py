"""Experiment arrays -> Markov parameters (N, p, m), the input of ERA.

Pulse tests give them directly: a force pulse of amplitude ``a`` held over the first
sample makes ``y[k] = a * markov[k][:, j]``. Repeated pulse tests of the same input
(e.g. several amplitudes) are combined by least squares, ``sum(a_i y_i) / sum(a_i^2)``,
which averages their noise. Tests with arbitrary excitation go through OKID.
"""

from __future__ import annotations

import numpy as np

from .experiment import Experiment, ExperimentError


def pulse_amplitude(u: np.ndarray, j: int, where: str) -> float:
    """Amplitude of a one-sample pulse on input ``j``; an error if ``u`` is anything else."""
    a = float(u[0, j])
    rest = np.array(u, dtype=float, copy=True)
    rest[0, j] = 0.0
    if a == 0 or np.any(rest != 0):
        raise ExperimentError(
            f"{where} is marked 'pulse' but its input is not a single one-sample pulse on its "
            "input channel at t = 0: mark it 'arbitrary' (identified through OKID) or fix u"
        )
    return a


def markov_from_pulses(exp: Experiment, n_markov: int | None = None) -> np.ndarray:
    """Markov parameters (N, p, m) from the experiment's pulse tests.

    Parameters
    ----------
    exp : experiment whose tests are all ``"pulse"``, at least one per input.
    n_markov : number of samples to keep (default: the shortest test).

    Returns
    -------
    (N, p, m) array, outputs per unit input, ``markov[0]`` the direct term.
    """
    p, m = len(exp.outputs), len(exp.inputs)
    n = min(t.y.shape[0] for t in exp.tests) if n_markov is None else int(n_markov)
    num = np.zeros((n, p, m))
    den = np.zeros(m)
    for k, test in enumerate(exp.tests):
        if test.excitation != "pulse":
            raise ExperimentError(
                f"test {k} has excitation {test.excitation!r}: use markov_from_experiment, "
                "which routes arbitrary excitation through OKID"
            )
        if test.y.shape[0] < n:
            raise ExperimentError(f"test {k} has {test.y.shape[0]} samples, fewer than {n}")
        j = exp.inputs.index(test.input)
        a = pulse_amplitude(test.u, j, f"test {k} ({test.topic})")
        num[:, :, j] += a * test.y[:n]
        den[j] += a * a
    missing = [exp.inputs[j] for j in range(m) if den[j] == 0]
    if missing:
        raise ExperimentError(
            f"no pulse test excites input(s) {missing}: every input needs at least one test "
            "(or drop the input from the experiment)"
        )
    return num / den[None, None, :]


def markov_from_experiment(exp: Experiment, n_markov: int | None = None) -> np.ndarray:
    """Markov parameters from any experiment: pulses directly, arbitrary input via OKID."""
    if all(t.excitation == "pulse" for t in exp.tests):
        return markov_from_pulses(exp, n_markov)
    from identification.okid import okid

    records = [(t.u, t.y) for t in exp.tests]
    n = n_markov or min(400, min(t.y.shape[0] for t in exp.tests) // 4)
    return okid(records, n_markov=n).markov
