"""``cubic_stiffness``: a force -k3 q^3 to ground at a DOF (MuJoCo polynomial joint
stiffness ``"a 0 k3"``)."""

from __future__ import annotations

from dataclasses import dataclass

from .base import EffectKind, get_attr, set_attr


@dataclass(frozen=True)
class CubicStiffness(EffectKind):
    def edit_joint(self, tag, params):
        a = get_attr(tag, "stiffness")
        return set_attr(tag, "stiffness", f"{a!r} 0 {params['k3']!r}")

    def force(self, params, pos, vel):
        return -params["k3"] * pos**3

    def signature(self, ctx, channel):
        x = ctx.force_response(channel, -(ctx.pos[..., channel] ** 3))
        # hardening or softening: the sign is free
        c = ctx.regressor(self.name, channel, x, lambda c: {"k3": float(c)},
                          f"residual vs response to a cubic displacement force at channel "
                          f"{channel}")
        return [] if c is None else [c]


KIND = CubicStiffness("cubic_stiffness", "structural", {"k3": None}, needs_location=True,
                      nonnegative=("k3",), per_channel=True, kernel_code=1)
