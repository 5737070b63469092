"""``sensor_delay``: one channel read ``seconds`` late (cubic-spline fractional delay)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import EffectKind
from .lti import delay_signal


@dataclass(frozen=True)
class SensorDelay(EffectKind):
    def bounds(self, name, dt, config):
        return 0.0, config.delay_max_samples * dt

    def at_logging(self, y, u, t, dt, channel, params):
        y[..., channel : channel + 1] = delay_signal(y[..., channel : channel + 1], dt,
                                                     params["seconds"])
        return y

    def output(self, y, u, t, dt, channel, params, quantity, hold):
        return self.at_logging(y, u, t, dt, channel, params)

    def signature(self, ctx, channel):
        # first order in the delay: y(t - s) = y(t) - s y'(t)
        only = np.zeros_like(ctx.fit.residual)
        only[..., channel] = -ctx.ydot[..., channel]
        c = ctx.regressor(self.name, channel, only, lambda c: {"seconds": max(float(c), 0.0)},
                          f"residual vs -d(prediction)/dt on channel {channel}")
        return [] if c is None else [c]


KIND = SensorDelay("sensor_delay", "output", {"seconds": None}, needs_location=True,
                   nonnegative=("seconds",), per_channel=True)
