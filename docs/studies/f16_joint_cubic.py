"""F-16: the softening cubic spring at the payload, fitted jointly with the modal frequencies
and damping (the CLI's periodic search holds the linear model for structural candidates).

Run after ``modal-harness measured f16 --out runs/f16`` and
``modal-harness diagnose runs/f16/f16.mcap --period 8192 --band 2,15 --markov-dt 0.02
--json runs/f16/diagnosis.json``; about 10 min on one core. Prints the NRMSE with the
missing mode the diagnosis found, the cubic candidates' first-order scores, and the joint
fit of the best one (frequencies and damping free, 8 solver iterations).
"""

from __future__ import annotations

import json
import time

import harness
import harness.diagnosis as dz
from harness.pipeline.markov import Periodic

exp = harness.read_experiment("runs/f16/f16.mcap")
per = Periodic(period=8192, discard_periods=1, band_hz=(2.0, 15.0), markov_dt=0.02)
doc = json.loads(open("runs/f16/diagnosis.json").read())
mm0, _ = dz.periodic_model(exp, per)
d = dz.periodic_data(exp, per, None, 2)
f = dz.fit(d, dz.fit_periodic_linear(d, mm0))
prm = doc["effects"][0]["parameters"]
mode = dz.FittedEffect("unmodeled_mode", None, {
    "frequency_hz": prm["frequency_hz"], "damping_ratio": prm["damping_ratio"],
    **{f"gain_{j}": prm[f"gain_{n}"] for j, n in enumerate(exp.outputs)}})
f1 = dz.fit(d, f.model, (mode,))
print(f"with the {prm['frequency_hz']:.3f} Hz mode: NRMSE {dz.nrmse(d, f1.residual)[1]:.4f}")
cubic = [c for c in dz.candidates(d, f1) if c.effect.kind == "cubic_stiffness"]
for c in cubic:
    print(f"  cubic at {exp.outputs[c.effect.channel]}: first-order score {c.explained:.3f}")
t = time.time()
f2 = dz.fit(d, f1.model, f1.effects + (cubic[0].effect,), linear="modal", max_nfev=8)
print(f"joint fit at {exp.outputs[cubic[0].effect.channel]} ({time.time() - t:.0f} s): removes "
      f"{100 * (1 - f2.sse / f1.sse):.1f}% of the residual energy, BIC "
      f"{dz.bic(f2, d.n_obs) - dz.bic(f1, d.n_obs):+.0f}, NRMSE "
      f"{dz.nrmse(d, f2.residual)[1]:.4f}, k3 {f2.effects[-1].parameters['k3']:.4g}")
