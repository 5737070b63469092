"""``sample_offset``: every channel read ``seconds`` late (the record shifted against its
inputs)."""

from __future__ import annotations

from dataclasses import dataclass

from .base import EffectKind
from .lti import delay_signal


@dataclass(frozen=True)
class SampleOffset(EffectKind):
    def bounds(self, name, dt, config):
        return 0.0, config.delay_max_samples * dt

    def at_logging(self, y, u, t, dt, channel, params):
        return delay_signal(y, dt, params["seconds"])

    def output(self, y, u, t, dt, channel, params, quantity, hold):
        return self.at_logging(y, u, t, dt, channel, params)

    def signature(self, ctx, channel):
        c = ctx.regressor(self.name, None, -ctx.ydot, lambda c: {"seconds": max(float(c), 0.0)},
                          "residual vs -d(prediction)/dt on every channel")
        return [] if c is None else [c]


KIND = SampleOffset("sample_offset", "output", {"seconds": None}, nonnegative=("seconds",))
