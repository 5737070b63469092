"""``quadratic_damping``: a force -c2 v|v| at a DOF (MuJoCo polynomial joint damping
``"a c2 0"``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import EffectKind, get_attr, set_attr


@dataclass(frozen=True)
class QuadraticDamping(EffectKind):
    def bounds(self, name, dt, config):
        return 0.0, np.inf

    def edit_joint(self, tag, params):
        a = get_attr(tag, "damping")
        return set_attr(tag, "damping", f"{a!r} {params['c2']!r} 0")

    def force(self, params, pos, vel):
        return -params["c2"] * vel * np.abs(vel)

    def signature(self, ctx, channel):
        v = ctx.vel[..., channel]
        x = ctx.force_response(channel, -(v * np.abs(v)))
        c = ctx.regressor(self.name, channel, x, lambda c: {"c2": float(c)},
                          f"residual vs response to a v|v| force at channel {channel}")
        # scored only where its sign is physical: a damper that feeds energy in (c2 < 0)
        # ranked first once, clipped to 0, and gained nothing
        return [] if c is None or c.effect.parameters["c2"] < 0 else [c]


KIND = QuadraticDamping("quadratic_damping", "structural", {"c2": None}, needs_location=True,
                        nonnegative=("c2",), per_channel=True, kernel_code=2)
