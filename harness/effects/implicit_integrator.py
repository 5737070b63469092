"""``implicit_integrator``: the structure stepped by MuJoCo's implicit integrator at a coarse
step (``substeps`` per sample): a simulator artifact, not physics."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .base import Candidate, EffectKind, FittedEffect


@dataclass(frozen=True)
class ImplicitIntegrator(EffectKind):
    def check(self, params):
        super().check(params)
        s = params["substeps"]
        if s < 1 or s != int(s):
            raise ValueError("effect implicit_integrator: substeps must be a positive integer")

    def fit_names(self, p, channel):
        return ()  # the sub-steps are a discrete choice, tried, not fitted

    def integrator(self, params):
        return "implicit", int(params["substeps"])

    def discrete_map(self, mm, dt, params):
        """MuJoCo's ``implicit`` step treats the damping implicitly and the stiffness
        explicitly: v+ = v + h (I + h Xi)^-1 (phi_u^T u - Omega^2 q - Xi v), q+ = q + h v+
        (unit modal mass), the input held over the step; the sub-steps of one sample
        compose into one map."""
        substeps = int(params["substeps"])
        n = len(mm.omega2)
        h = dt / substeps
        Minv = np.linalg.inv(np.eye(n) + h * mm.Xi)
        Av = np.hstack([-h * Minv @ np.diag(mm.omega2), np.eye(n) - h * Minv @ mm.Xi])
        A1 = np.vstack([np.hstack([np.eye(n), np.zeros((n, n))]) + h * Av, Av])
        Bv = h * Minv @ mm.phi_u.T
        B1 = np.vstack([h * Bv, Bv])
        Ad = np.linalg.matrix_power(A1, substeps)
        Bd = sum(np.linalg.matrix_power(A1, k) for k in range(substeps)) @ B1
        return Ad, Bd

    def signature(self, ctx, channel):
        f = ctx.fit
        if any(ctx.family(e.kind) in ("structural", "integrator") for e in f.effects):
            return []
        out = []
        for sub in ctx.config.implicit_substeps:
            # a short fit scores it; the accepted candidate is refitted in full
            trial = ctx.trial_fit(f.effects + (
                FittedEffect(self.name, None, {"substeps": float(sub)}),),
                max_nfev=ctx.config.nfev_trial * (f.n_params + 1))
            gain = max(ctx.sse - trial.sse, 0.0) / ctx.sse
            out.append(Candidate(trial.effects[-1], gain, math.sqrt(gain),
                                 f"the model stepped by an implicit integrator ({sub} step(s) "
                                 f"per sample) explains {100 * gain:.0f}% of the residual "
                                 "energy"))
        return out


KIND = ImplicitIntegrator("implicit_integrator", "integrator", {"substeps": 1.0})
