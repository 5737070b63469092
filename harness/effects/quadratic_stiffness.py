"""``quadratic_stiffness``: a force -k2 q^2 at a DOF (MuJoCo polynomial joint stiffness
``"a k2 0"``): even in the displacement (a contact, a preloaded joint), the term a cubic
spring cannot represent. Either sign is physical (it pushes one way whatever the sign of q)."""

from __future__ import annotations

from dataclasses import dataclass

from .base import EffectKind, get_attr, set_attr


@dataclass(frozen=True)
class QuadraticStiffness(EffectKind):
    def edit_joint(self, tag, params):
        a = get_attr(tag, "stiffness")
        return set_attr(tag, "stiffness", f"{a!r} {params['k2']!r} 0")

    def force(self, params, pos, vel):
        return -params["k2"] * pos**2

    def signature(self, ctx, channel):
        # first order in k2: the linear model's response to the force -q^2 at the DOF
        x = ctx.force_response(channel, -(ctx.pos[..., channel] ** 2))
        c = ctx.regressor(self.name, channel, x, lambda c: {"k2": float(c)},
                          f"residual vs response to a q^2 force at channel {channel}")
        return [] if c is None else [c]


KIND = QuadraticStiffness("quadratic_stiffness", "structural", {"k2": None},
                          needs_location=True, per_channel=True, kernel_code=3)
