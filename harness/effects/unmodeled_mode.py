"""``unmodeled_mode``: an extra lightly damped mode driven by the input, seen at one channel
or at all (at logging); in the diagnosis an output-side oscillator with a gain per channel."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .base import Candidate, EffectKind, FittedEffect
from .lti import mode_response, oscillator_response


@dataclass(frozen=True)
class UnmodeledMode(EffectKind):
    def fit_names(self, p, channel):
        cols = range(p) if channel is None else (channel,)
        return ("frequency_hz", "damping_ratio", *(f"gain_{j}" for j in cols))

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

    def output(self, y, u, t, dt, channel, params, quantity, hold):
        xm = oscillator_response(u, dt, params["frequency_hz"],
                                 max(params["damping_ratio"], 0.0), quantity, hold)
        cols = range(y.shape[-1]) if channel is None else (channel,)
        for c in cols:
            y[..., c] += params[f"gain_{c}"] * xm
        return y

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
            out.append(Candidate(FittedEffect(self.name, None, {
                "frequency_hz": fpk, "damping_ratio": zeta, **gains}), e_sse / ctx.sse,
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
        """Gains renamed by output; the location is the output where the mode is strongest
        (its gain relative to each channel's RMS), never None: an extra mode is one
        physical mode, seen most at one place."""
        prm = dict(e.parameters)
        gains = {int(k.split("_")[1]): v for k, v in prm.items() if k.startswith("gain_")}
        prm = {k: v for k, v in prm.items() if not k.startswith("gain_")}
        w = np.mean(weight, axis=(0, 1))
        rel = {j: abs(g) * w[j] for j, g in gains.items()}
        top = max(rel, key=rel.get)
        loc = outputs[top] if e.channel is None else outputs[e.channel]
        prm.update({f"gain_{outputs[j]}": float(g) for j, g in gains.items()})
        return loc, prm

    def public_std(self, std, outputs):
        return {(f"gain_{outputs[int(k[5:])]}" if k.startswith("gain_") else k): v
                for k, v in std.items()}


KIND = UnmodeledMode("unmodeled_mode", "output",
                     {"frequency_hz": None, "damping_ratio": 0.01, "gain": 0.05},
                     nonnegative=("frequency_hz", "damping_ratio"))
