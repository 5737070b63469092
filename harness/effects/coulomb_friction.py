"""``coulomb_friction``: dry friction of bound ``force`` at a DOF (MuJoCo joint
``frictionloss``, made hard by ``solreffriction="0.001 1"``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import Candidate, EffectKind, FittedEffect, set_attr


@dataclass(frozen=True)
class CoulombFriction(EffectKind):
    def bounds(self, name, dt, config):
        return 0.0, np.inf

    def edit_joint(self, tag, params):
        # a hard friction: MuJoCo's default solref makes frictionloss a soft constraint
        tag = set_attr(tag, "frictionloss", repr(params["force"]))
        return set_attr(tag, "solreffriction", "0.001 1")

    def friction_limit(self, params):
        return params["force"]

    def signature(self, ctx, channel):
        # dry friction sticks: far from linear in its force, so it is scored by a
        # one-parameter nonlinear fit (linear model held) instead of a regression
        j, f, d = channel, ctx.fit, ctx.data
        if (self.name, j) in ctx.have:
            return []
        x = ctx.force_response(j, -np.sign(ctx.vel[..., j]))
        if ctx.first_order:
            # a large model: the first-order signature of a friction that slips throughout
            # (its force -F sign(v)), scored only where F > 0; the fit of the candidate is
            # the full nonlinear one
            c = ctx.regressor(self.name, j, x, lambda c: {"force": float(c)},
                              f"residual vs response to a sign of velocity force at "
                              f"channel {j} (first order)")
            return [] if c is None or not c.effect.parameters["force"] > 0 else [c]
        _, _, corr = ctx.score(x * d.weight)
        # coarse log grid first: the SSE is not convex in the force once it sticks
        u_max = float(np.max(np.abs(d.u)))
        grid = [c * u_max for c in ctx.config.friction_grid]
        sses = [ctx.evaluate(f.effects + (FittedEffect(self.name, j, {"force": g0}),)).sse
                for g0 in grid]
        f0 = grid[int(np.argmin(sses))]
        trial = ctx.trial_fit(f.effects + (FittedEffect(self.name, j, {"force": f0}),),
                              linear="none", max_nfev=ctx.config.friction_nfev)
        gain = max(ctx.sse - trial.sse, 0.0) / ctx.sse
        return [Candidate(trial.effects[-1], gain, corr,
                          f"residual vs response to a sign of velocity force at channel {j}: "
                          f"correlation {corr:+.2f}; a friction force "
                          f"{trial.effects[-1].parameters['force']:.3g} explains "
                          f"{100 * gain:.0f}% of the residual energy")]


KIND = CoulombFriction("coulomb_friction", "structural", {"force": None}, needs_location=True,
                       nonnegative=("force",), per_channel=True, kernel_code=0)
