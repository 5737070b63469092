"""``unmodeled_mode``: an extra lightly damped mode driven by the input, seen at one channel
or at all (injected at logging); in the diagnosis one physical mode of the second-order
model (issue 14 item 4).

In the diagnosis model the mode is appended to the modal model
(:func:`harness.diagnosis.model.with_extra_modes`) with its own state: one frequency
(``frequency_hz``), one damping (``damping_ratio``), its shape at every output
(``gain_<j>``, the symmetric gauge of :class:`harness.diagnosis.model.ModalModel`), its
participation at the inputs (a collocated input shares its output's shape entry,
``tie_<i>`` = that output, not fitted; any other input has its own ``input_<i>``) and its
damping coupling to each mode of the model (``xi_<k>``, rad/s: the off-diagonal terms of
``Xi``). Coupled, its residues are complex: an in-band mode of a non-proportionally damped
structure is one mode, not a cancelling pair of output-side oscillators (measured before:
gains +24 and -24 on every output at one frequency). An effect without ``tie_``/``input_``
entries (the form before) is driven by every input with unit participation, which is the
output-side oscillator of that form exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .base import Candidate, EffectKind, FittedEffect
from .lti import mode_response, oscillator_response

#: the driving-point residue of a candidate mode is at least this fraction of its largest
#: residue when it is put in the symmetric gauge (a mode seen away from the driving point
#: only has a tiny shape there and a large one elsewhere)
_MIN_DRIVE = 1e-3


def _indexed(params, prefix: str) -> dict[int, float]:
    """{index: value} of the ``<prefix><index>`` entries of ``params``."""
    return {int(k[len(prefix):]): v for k, v in params.items() if k.startswith(prefix)}


@dataclass(frozen=True)
class UnmodeledMode(EffectKind):
    def fit_names(self, p, channel):
        cols = range(p) if channel is None else (channel,)
        return ("frequency_hz", "damping_ratio", *(f"gain_{j}" for j in cols))

    def parameter_names(self, e, p):
        extra = sorted((k for k in e.parameters if k.startswith("input_")),
                       key=lambda k: int(k[6:]))
        extra += sorted((k for k in e.parameters if k.startswith("xi_")),
                        key=lambda k: int(k[3:]))
        return self.fit_names(p, e.channel) + tuple(extra)

    def bounds(self, name, dt, config):
        if name == "damping_ratio":
            return config.mode_damping_bounds
        if name == "frequency_hz":
            return 1e-6, 0.5 / dt
        return -np.inf, np.inf

    def at_logging(self, y, u, t, dt, channel, params):
        # the mode is driven by every input alike; its modal response is scaled so its
        # peak is ``gain`` times the peak of the clean outputs it is added to
        x = mode_response(u, np.ones(u.shape[-1]), dt, params["frequency_hz"],
                          params["damping_ratio"])
        cols = slice(None) if channel is None else slice(channel, channel + 1)
        scale = params["gain"] * np.max(np.abs(y[..., cols])) / max(np.max(np.abs(x)), 1e-300)
        y[..., cols] += scale * x[..., None]
        return y

    def added_mode(self, params, mm):
        w = 2 * np.pi * params["frequency_hz"]
        p, m = mm.phi_y.shape[0], mm.phi_u.shape[0]
        shape = np.zeros(p)
        for j, g in _indexed(params, "gain_").items():
            shape[j] = g
        ties, own = _indexed(params, "tie_"), _indexed(params, "input_")
        drive = np.ones(m) if not ties and not own else np.zeros(m)
        for i, j in ties.items():
            drive[i] = shape[int(j)]
        for i, b in own.items():
            drive[i] = b
        coupling = np.zeros(mm.n)
        for k, x in _indexed(params, "xi_").items():
            if k < mm.n:
                coupling[k] = x
        return w * w, 2 * max(params["damping_ratio"], 0.0) * w, coupling, shape, drive

    def signature(self, ctx, channel):
        # the strongest peaks of the pooled residual spectrum, each with the damping (of a
        # small grid) that explains most; a strong nonlinear mode can top the spectrum
        # while a missing linear mode sits next to it (the F-16: 7.28 and 6.6 Hz)
        d, f, cfg, rw = ctx.data, ctx.fit, ctx.config, ctx.rw
        p = d.y.shape[-1]
        N = rw.shape[1]
        P = np.sum(np.abs(np.fft.rfft(rw, axis=1)) ** 2, axis=(0, 2))
        freqs = np.fft.rfftfreq(N, d.dt)
        known = [e.parameters["frequency_hz"] for e in f.effects if e.kind == self.name]
        # above the structure's band the residual is taken for noise (the floor): no mode
        top = np.inf if d.lines is not None else ctx.band_start
        peaks: list[int] = []
        for k in np.argsort(-P[1:]) + 1:
            if freqs[k] >= top:
                continue
            fk = freqs[k]
            if len(peaks) == cfg.mode_peaks:
                break
            if all(abs(fk - freqs[j]) > cfg.peak_separation * fk for j in peaks) and \
                    all(abs(fk - fm) > cfg.peak_separation * fk for fm in known):
                peaks.append(int(k))
        out = []
        for k in peaks:
            fpk = float(freqs[k])
            best = None
            for zeta in cfg.mode_damping_grid:
                xm = oscillator_response(d.u, d.dt, fpk, zeta, d.quantity, d.hold)
                gains, e_sse = {}, 0.0
                for c in range(p):
                    X = np.zeros(d.y.shape)
                    X[..., c] = xm
                    s_c, coef, _ = ctx.score(d.project(X) * d.weight)
                    gains[f"gain_{c}"] = coef
                    e_sse += s_c
                if best is None or e_sse > best[0]:
                    best = (e_sse, zeta, gains)
            e_sse, zeta, gains = best
            scored = P[1:] if d.lines is None else P[d.lines]
            peak = P[k] / max(np.median(scored), 1e-300)
            r = np.array([gains[f"gain_{c}"] for c in range(p)])
            prm = physical_mode(fpk, zeta, r, d.tied, d.u.shape[-1],
                                0 if f.model.xi_diagonal else f.model.n)
            out.append(Candidate(FittedEffect(self.name, None, prm), e_sse / ctx.sse,
                math.sqrt(e_sse / ctx.sse), f"residual spectral peak at {fpk:.3g} Hz "
                f"({peak:.0f}x the median level): explains {100 * e_sse / ctx.sse:.0f}% of "
                "the residual energy"))
        return out

    def check_fit(self, effects, config, mm=None):
        # two extra modes at one frequency are one mode fitted twice: their gains cancel
        # (+24 and -24 on every output, measured) and neither is physical
        f = sorted(e.parameters["frequency_hz"] for e in effects if e.kind == self.name)
        for a, b in zip(f, f[1:], strict=False):
            if b - a <= config.peak_separation * b:
                return (f"two extra modes at {a:.4g} and {b:.4g} Hz: one mode fitted twice "
                        f"(a cancelling pair)")
        # an extra mode at a structural mode of the model is that mode again (a one-test
        # record's sensor bias was taken for a damped copy of the 0.750 Hz mode at 0.749 Hz)
        if mm is not None:
            for fs in np.sqrt(np.abs(mm.omega2)) / (2 * np.pi):
                for fe in f:
                    if abs(fe - fs) <= config.peak_separation * fs:
                        return (f"an extra mode at {fe:.4g} Hz is the model's structural mode "
                                f"at {fs:.4g} Hz")
        return None

    def public(self, e, outputs, weight, config):
        """Shape entries renamed by output (``gain_<output>``); the location is the output
        where the mode is strongest (its shape entry relative to each channel's RMS), never
        None: an extra mode is one physical mode, seen most at one place. The participation
        of an input not collocated with an output (``input_<index>``) and the damping
        coupling to mode k of the model (``xi_<k>``, rad/s) are reported as fitted; the
        ties to collocated outputs are not parameters."""
        gains = _indexed(e.parameters, "gain_")
        prm = {k: float(v) for k, v in e.parameters.items()
               if not k.startswith(("gain_", "tie_"))}
        w = np.mean(weight, axis=(0, 1))
        rel = {j: abs(g) * w[j] for j, g in gains.items()}
        top = max(rel, key=rel.get)
        loc = outputs[top] if e.channel is None else outputs[e.channel]
        prm.update({f"gain_{outputs[j]}": float(g) for j, g in gains.items()})
        return loc, prm

    def public_std(self, std, outputs):
        return {(f"gain_{outputs[int(k[5:])]}" if k.startswith("gain_") else k): v
                for k, v in std.items()}


def physical_mode(frequency_hz: float, damping_ratio: float, residue: np.ndarray,
                  tied: dict[int, int], m: int, n_coupled: int) -> dict[str, float]:
    """Parameters of an extra mode (symmetric gauge) whose response to the sum of the
    inputs has residue ``residue[j]`` at output j (the regressor of the search).

    With a collocated input (``tied``: input -> output), its shape entry at that output
    ``b = sqrt(r_drive)`` is also its participation there, and ``gain_j = r_j / b``
    elsewhere, so the residues are those asked for. A driving-point residue below
    ``_MIN_DRIVE`` of the largest (a mode seen away from the driving point only) is raised
    to it: the fit then moves the shape. Inputs not collocated get participation ``b``;
    ``n_coupled`` couplings ``xi_k`` start at zero. Without a collocated input the form
    before (unit participation at every input, ``gain_j = r_j``) is returned.
    """
    r = np.asarray(residue, float)
    prm = {"frequency_hz": float(frequency_hz), "damping_ratio": float(damping_ratio)}
    if not tied:
        return {**prm, **{f"gain_{j}": float(v) for j, v in enumerate(r)}}
    top = float(np.max(np.abs(r))) if r.size else 0.0
    j0 = tied[min(tied)]
    b = math.sqrt(max(float(r[j0]), _MIN_DRIVE * top, 1e-300))
    gains = r / b
    gains[j0] = b
    prm.update({f"gain_{j}": float(v) for j, v in enumerate(gains)})
    for i in range(m):
        if i in tied:
            prm[f"tie_{i}"] = float(tied[i])
        else:
            prm[f"input_{i}"] = b
    prm.update({f"xi_{k}": 0.0 for k in range(n_coupled)})
    return prm


KIND = UnmodeledMode("unmodeled_mode", "output",
                     {"frequency_hz": None, "damping_ratio": 0.01, "gain": 0.05},
                     nonnegative=("frequency_hz", "damping_ratio"))
