"""The relative kinds: a spring or damper between two outputs' DOFs (a joint between a wing
and its payload) instead of to ground. Force +f at the first output and -f at the second,
driven by the difference of their displacements ``d`` and velocities ``dv``:

=============================  ==========  =================
kind                           parameter   force f(d, dv)
=============================  ==========  =================
relative_cubic_stiffness       k3          -k3 d^3  (either sign: hardening or softening)
relative_quadratic_stiffness   k2          -k2 d^2  (either sign)
relative_quadratic_damping     c2          -c2 dv |dv|, c2 >= 0
relative_damping               c1          -c1 dv, c1 >= 0
=============================  ==========  =================

In the diagnosis model they are :class:`harness.effects.base.RelativeEffect` records; their
public location is ``"A-B"`` (the two output names). They are diagnosis-model kinds only:
MuJoCo injection would need a tendon between the two joints, which the scenes do not have,
so injection refuses them. Four kinds in one module: they share one class and differ only in
their force law.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import Candidate, EffectKind, RelativeEffect

#: kernel code -> force law in (coefficient, d, dv); the kernel's codes
_LAWS = {
    1: lambda c, d, dv: -c * d**3,
    2: lambda c, d, dv: -c * dv * np.abs(dv),
    3: lambda c, d, dv: -c * d**2,
    4: lambda c, d, dv: -c * dv,
}


@dataclass(frozen=True)
class RelativeKind(EffectKind):
    def _name(self) -> str:
        return next(iter(self.defaults))

    def bounds(self, name, dt, config):
        return (0.0, np.inf) if name in self.nonnegative else (-np.inf, np.inf)

    def edit_joint(self, tag, params):
        raise ValueError(f"effect {self.name} acts between two DOFs and cannot be injected "
                         f"into a MuJoCo scene (it needs a tendon); it is a diagnosis kind")

    def force(self, params, pos, vel):
        return _LAWS[self.kernel_code](params[self._name()], pos, vel)

    def signature(self, ctx, channel):
        # first order in the coefficient: the linear model's response to the force pair
        # (+g at a, -g at b) of the unit-coefficient law, for every pair of outputs
        p = ctx.pos.shape[-1]
        name, out = self._name(), []
        for a in range(p):
            for b in range(a + 1, p):
                if any(k == self.name and (j in (a, b)) for k, j in ctx.have):
                    continue
                g = _LAWS[self.kernel_code](1.0, ctx.pos[..., a] - ctx.pos[..., b],
                                            ctx.vel[..., a] - ctx.vel[..., b])
                x = ctx.force_response(a, g) - ctx.force_response(b, g)
                c = ctx.regressor(self.name, a, x, lambda c: {name: float(c)},
                                  f"residual vs response to a {self.name.removeprefix('relative_')}"
                                  f" force between channels {a} and {b}")
                # a damper that feeds energy in is not a damper: scored only where its
                # sign is physical
                if c is None or (name in self.nonnegative and c.effect.parameters[name] < 0):
                    continue
                out.append(Candidate(RelativeEffect(self.name, a, c.effect.parameters, other=b),
                                     c.explained, c.correlation, c.evidence))
        return out

    def public(self, e, outputs, weight, config):
        other = getattr(e, "other", None)
        where = outputs[e.channel] if other is None else f"{outputs[e.channel]}-{outputs[other]}"
        return where, dict(e.parameters)


def _kind(name: str, param: str, code: int, nonnegative: bool) -> RelativeKind:
    return RelativeKind(name, "structural", {param: None}, needs_location=True,
                        nonnegative=(param,) if nonnegative else (), kernel_code=code,
                        relative=True)


CUBIC = _kind("relative_cubic_stiffness", "k3", 1, False)
QUADRATIC = _kind("relative_quadratic_stiffness", "k2", 3, False)
QUADRATIC_DAMPING = _kind("relative_quadratic_damping", "c2", 2, True)
DAMPING = _kind("relative_damping", "c1", 4, True)
KINDS = (CUBIC, QUADRATIC, QUADRATIC_DAMPING, DAMPING)
