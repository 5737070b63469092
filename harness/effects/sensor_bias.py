"""``sensor_bias``: offset + drift * t on one output channel (at logging)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .base import Candidate, EffectKind, FittedEffect


@dataclass(frozen=True)
class SensorBias(EffectKind):
    def at_logging(self, y, u, t, dt, channel, params):
        y[..., channel] += params["offset"] + params["drift"] * t
        return y

    def output(self, y, u, t, dt, channel, params, quantity, hold):
        return self.at_logging(y, u, t, dt, channel, params)

    def signature(self, ctx, channel):
        # offset and drift fitted together on the channel (two regressors)
        if (self.name, channel) in ctx.have:
            return []
        d, j = ctx.data, channel
        X = np.zeros((2,) + d.y.shape)
        X[0, ..., j] = 1.0
        X[1, ..., j] = ctx.t[None, :]
        A = (np.stack([d.project(x) for x in X]) * d.weight).reshape(2, -1).T
        if ctx.Q is not None:
            A = A - ctx.Q @ (ctx.Q.T @ A)
        coef, *_ = np.linalg.lstsq(A, ctx.rw.ravel(), rcond=None)
        e_sse = float(np.sum((A @ coef) ** 2))
        return [Candidate(FittedEffect(self.name, j, {"offset": float(coef[0]),
                                                      "drift": float(coef[1])}),
                          e_sse / ctx.sse, math.sqrt(max(e_sse / ctx.sse, 0.0)),
                          f"residual mean/trend on channel {j}: explains "
                          f"{100 * e_sse / ctx.sse:.0f}% of the residual energy")]


KIND = SensorBias("sensor_bias", "output", {"offset": 0.0, "drift": 0.0}, needs_location=True,
                  per_channel=True)
