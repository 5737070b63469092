"""Experiment arrays -> Markov parameters (N, p, m), the input of ERA.

Pulse tests give them directly: a force pulse of amplitude ``a`` held over the first
sample makes ``y[k] = a * markov[k][:, j]``. Repeated pulse tests of the same input
(e.g. several amplitudes) are combined by least squares, ``sum(a_i y_i) / sum(a_i^2)``,
which averages their noise. Tests with arbitrary excitation go through OKID, or, when the
caller says the excitation is periodic (:class:`Periodic`: period and band, given on the API or
the command line because MCAP format v1 has no field for them), through the FRF route (H1 over
periods, inverse FFT: :func:`identification.frf.markov_from_periodic`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.data.experiment import Experiment, ExperimentError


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
                f"test {k} has excitation {test.excitation!r}: use markov_estimate, "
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


@dataclass(frozen=True)
class Periodic:
    """How the arbitrary-excitation tests are periodic: selects the FRF route.

    Attributes
    ----------
    period : samples per period of the excitation (e.g. 8192 for the F-16 multisine).
    discard_periods : leading periods dropped as start-up transient.
    band_hz : ``(f_lo, f_hi)`` excited band in Hz; lines outside are zeroed (measured data:
        input noise gives every line some power, see ``markov_from_periodic``).
    markov_dt : sampling interval of the Markov parameters in s, a multiple of ``dt`` that
        divides the period (coarser for a low band); default ``dt``.
    n_periods : periods used after the discarded ones (default all).
    """

    period: int
    discard_periods: int = 1
    band_hz: tuple[float, float] | None = None
    markov_dt: float | None = None
    n_periods: int | None = None


@dataclass(frozen=True)
class MarkovEstimate:
    """Markov parameters with the sampling interval and route they came from.

    Attributes
    ----------
    markov : (N, p, m), ``markov[0]`` the direct term; output units per input unit.
    dt : their sampling interval in s (the experiment's, or ``Periodic.markov_dt``).
    route : "pulse", "okid" or "frf".
    frf : the :class:`identification.frf.FrfMarkov` of the FRF route (H1 estimate, lines
        used), else None.
    """

    markov: np.ndarray
    dt: float
    route: str
    frf: object = None


def markov_estimate(exp: Experiment, n_markov: int | None = None,
                    periodic: Periodic | None = None) -> MarkovEstimate:
    """Markov parameters of any experiment: pulses directly, arbitrary excitation through the
    FRF route when ``periodic`` is given, else through OKID.

    Parameters
    ----------
    exp : the experiment.
    n_markov : Markov parameters wanted (default: pulse tests all samples; OKID
        min(400, N/4); FRF the whole period at ``markov_dt``).
    periodic : the excitation's period and band (FRF route), or None.
    """
    if all(t.excitation == "pulse" for t in exp.tests):
        if periodic is not None:
            raise ExperimentError(
                "periodic= was given but every test is a pulse test: the FRF route is for "
                "tests marked 'arbitrary'"
            )
        return MarkovEstimate(markov_from_pulses(exp, n_markov), exp.dt, "pulse")
    records = [(t.u, t.y) for t in exp.tests]
    if periodic is None:
        from identification.okid import okid

        n = n_markov or min(400, min(t.y.shape[0] for t in exp.tests) // 4)
        return MarkovEstimate(okid(records, n_markov=n).markov, exp.dt, "okid")
    from identification.frf import markov_from_periodic

    fm = markov_from_periodic(
        records, period=periodic.period, n_markov=n_markov,
        n_periods=periodic.n_periods, discard_periods=periodic.discard_periods, dt=exp.dt,
        band_hz=periodic.band_hz, markov_dt=periodic.markov_dt)
    return MarkovEstimate(fm.markov, fm.dt, "frf", fm)
