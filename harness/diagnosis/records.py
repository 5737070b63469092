"""What a fit sees of an experiment: its tests as arrays with their weights, or for a
periodic record the averaged period with the noise measured over the periods; and the input
hold a record implies."""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from harness.data.experiment import Experiment
from harness.pipeline.markov import Periodic


def keep_lines(x: np.ndarray, lines: np.ndarray | None) -> np.ndarray:
    """(B, N, k) ``x`` with only the rfft ``lines`` along axis 1 kept (None: all)."""
    if lines is None:
        return x
    X = np.fft.rfft(x, axis=1)
    X[:, ~lines] = 0.0
    return np.fft.irfft(X, n=x.shape[1], axis=1)


@dataclass(frozen=True)
class Data:
    """What the fit sees. Periodic records: one averaged period, repeated ``warmup``
    times before the scored one so the model reaches its periodic steady state; the
    residual is scored on the last period, on the excited DFT lines only."""

    u: np.ndarray  # (B, N, m)
    y: np.ndarray  # (B, N, p)
    dt: float
    quantity: str
    weight: np.ndarray  # (B, 1, p) 1 / RMS of each test's (scored) channel
    amplitude: np.ndarray  # (B,) peak |u| of each test
    tied: dict[int, int]  # collocated input -> output index (shared mode-shape row)
    hold: str = "zoh"
    start: int = 0  # first scored sample
    lines: np.ndarray | None = None  # rfft lines of the scored segment kept (None: all)
    noise_var: np.ndarray | None = None  # (p,) weighted noise variance per scored sample
    noise_dof: int = 0  # degrees of freedom of noise_var
    noise_spectrum: np.ndarray | None = None  # (B, P // 2 + 1, p) |DFT| std of the average

    def project(self, x: np.ndarray) -> np.ndarray:
        """(B, Ns, k) the scored part of a (B, N, k) signal: after ``start``, band-limited."""
        return keep_lines(x[:, self.start :], self.lines)

    @property
    def residual_scale(self) -> float:
        """Output over input RMS: the size of a residual term (they start at zero)."""
        return float(np.sqrt(np.mean(self.y_scored**2))
                     / max(np.sqrt(np.mean(self.u**2)), 1e-300))

    @property
    def n_obs(self) -> int:
        """Independent observations in the scored residual (real DFT coefficients)."""
        B, N, p = self.y.shape
        if self.lines is None:
            return B * (N - self.start) * p
        return 2 * int(np.sum(self.lines)) * B * p

    @cached_property
    def y_scored(self) -> np.ndarray:
        return self.project(self.y)


def default_hold(exp: Experiment) -> str:
    """The input between samples a record implies, from its own declared facts: ZOH for
    pulse tests (a force pulse held over one sample, as MuJoCo holds ``ctrl``), FOH for
    arbitrary excitation (a measured, band-limited force). The truth record is not read:
    a simulated record of arbitrary held forces says so with ``hold="zoh"``."""
    return "zoh" if all(t.excitation == "pulse" for t in exp.tests) else "foh"


def pulse_data(exp: Experiment, hold: str | None = None) -> Data:
    """The tests of ``exp`` as one :class:`Data` (equal lengths), weighted by each test's
    channel RMS (the harness' noise is a fraction of it)."""
    from harness.pipeline.identify import collocated_indices

    lengths = {t.y.shape[0] for t in exp.tests}
    if len(lengths) != 1:
        raise ValueError(f"diagnose needs tests of one length, got lengths {sorted(lengths)}")
    u = np.stack([t.u for t in exp.tests]).astype(float)
    y = np.stack([t.y for t in exp.tests]).astype(float)
    rms = np.sqrt(np.mean(y**2, axis=1, keepdims=True))
    if np.any(rms == 0):
        raise ValueError("an output channel is identically zero; nothing to diagnose")
    return Data(u, y, float(exp.dt), exp.output_quantity, 1.0 / rms,
                np.max(np.abs(u), axis=(1, 2)), dict(collocated_indices(exp)),
                hold or default_hold(exp))


def periodic_data(exp: Experiment, periodic: Periodic, hold: str | None,
                  warmup: int) -> Data:
    """The averaged period of every test, ``warmup`` + 1 times, scored on the last, on the
    band's lines; the noise of the average from the spread over periods."""
    from harness.pipeline.identify import collocated_indices

    P = periodic.period
    avg_u, avg_y, noise = [], [], []
    for t in exp.tests:
        total = t.y.shape[0] // P
        n_used = total - periodic.discard_periods if periodic.n_periods is None \
            else periodic.n_periods
        if n_used < 2 or periodic.discard_periods + n_used > total:
            raise ValueError(
                f"test {t.topic or t.input} holds {total} whole period(s) of {P} samples; "
                f"the diagnosis needs at least 2 after discarding {periodic.discard_periods} "
                "(the noise is the spread over periods)")
        sl = slice(periodic.discard_periods * P, (periodic.discard_periods + n_used) * P)
        uu = t.u[sl].reshape(n_used, P, -1)
        yy = t.y[sl].reshape(n_used, P, -1)
        avg_u.append(uu.mean(axis=0))
        avg_y.append(yy.mean(axis=0))
        noise.append(yy - yy.mean(axis=0))
    lines = None
    if periodic.band_hz is not None:
        f = np.fft.rfftfreq(P, exp.dt)
        lines = (f >= periodic.band_hz[0]) & (f <= periodic.band_hz[1])
        if not lines.any():
            raise ValueError(f"no DFT line of the period in band {periodic.band_hz} Hz")
    reps = warmup + 1
    u = np.stack([np.tile(a, (reps, 1)) for a in avg_u])
    y = np.stack([np.tile(a, (reps, 1)) for a in avg_y])
    d = Data(u, y, float(exp.dt), exp.output_quantity, np.ones((len(exp.tests), 1,
                                                                 y.shape[-1])),
             np.max(np.abs(u), axis=(1, 2)), dict(collocated_indices(exp)),
             hold or default_hold(exp), start=warmup * P, lines=lines)
    rms = np.sqrt(np.mean(d.y_scored**2, axis=1, keepdims=True))
    if np.any(rms == 0):
        raise ValueError("an output channel has no response in the band; nothing to diagnose")
    # variance of the average's (band-limited) noise per sample: spread over periods / n
    var, spectrum = [], []
    for b, e in enumerate(noise):
        n_used = e.shape[0]
        var.append(np.sum(keep_lines(e, lines) ** 2, axis=(0, 1)) / (P * (n_used - 1)) / n_used
                   / rms[b, 0] ** 2)
        E = np.fft.rfft(e, axis=1)
        spectrum.append(np.sqrt(np.sum(np.abs(E) ** 2, axis=0) / ((n_used - 1) * n_used)))
    dof = sum(2 * int(np.sum(lines)) * (e.shape[0] - 1) if lines is not None
              else P * (e.shape[0] - 1) for e in noise) * y.shape[-1]
    return replace(d, weight=1.0 / rms, noise_var=np.mean(var, axis=0), noise_dof=dof,
                   noise_spectrum=np.stack(spectrum))


__all__ = ["Data", "default_hold", "keep_lines", "periodic_data", "pulse_data"]
