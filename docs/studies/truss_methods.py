"""The method per mode on the truss at 1 % noise through the harness pipeline (issue 11):
mean MAC against the exact normal modes of the standard, CBSI and reported shapes, where
the reported shape per mode comes from identification.mode_selection.mode_methods with the
bootstrap intervals of identification.uncertainty (20 replicates on the harness's own ERA).

    PYTHONPATH=. python docs/studies/truss_methods.py
"""

from __future__ import annotations

import time
import warnings

import numpy as np
from threadpoolctl import threadpool_limits

import harness
import identification as idn
from harness.pipeline.scoring import exact_modes, pair_modes
from identification.gates import gate_correction
from identification.mode_selection import (
    auto_subset,
    data_verdict,
    mode_methods,
    shape_uncertainty,
)
from identification.uncertainty import modal_intervals


def main() -> None:
    warnings.simplefilter("ignore", RuntimeWarning)
    t0 = time.perf_counter()
    with threadpool_limits(limits=1, user_api="blas"):
        res = harness.run("planar_truss_36dof", noise=0.01, seed=0)
        ident = res.identification
        print(f"harness.run: {time.perf_counter() - t0:.1f} s", flush=True)
        r, cb = ident.era, ident.cbsi
        t1 = time.perf_counter()
        iv = modal_intervals(ident.markov, r.dt, r.A.shape[0], cb.collocated, rows=r.rows,
                             cols=r.cols, modes=ident.physical, n_boot=20, seed=0)
        print(f"intervals (20 replicates): {time.perf_counter() - t1:.1f} s", flush=True)
    w = np.sqrt(cb.omega2)
    mp = ident.mpc[ident.physical]
    groups = auto_subset(mp, ident.emac[ident.physical], w, cb.xi / (2 * w),
                         len(ident.sensors), mpc_hi=iv.mpc_hi)
    co, err = None, None
    if groups:
        try:
            co = idn.correct(cb, sensors=list(ident.sensors), modes=groups)
        except idn.IdentificationError as exc:
            err = str(exc)
    gate = gate_correction(co, err, attempted=bool(groups))
    print("groups", groups, "(today's subset", ident.subset, ")")
    print("gate", gate.to_json())
    u = shape_uncertainty(cb.phi_y, iv.phi_y_lo, iv.phi_y_hi)
    coupled = sorted(i for g in groups for i in g)
    meth = mode_methods(mp, coupled, mpc_hi=iv.mpc_hi, accepted=gate.accepted,
                        cbsi_shape_uncertainty=u)
    print("methods", {m: meth.count(m) for m in sorted(set(meth))})
    v = data_verdict(np.abs(cb.lam) / 2 / np.pi, iv.freq_hz_lo, iv.freq_hz_hi, iv.zeta_lo)
    print("verdict", v.verdict, f"{len(v.supported)} of {cb.n_modes} modes supported")
    std = np.real(ident.standard)
    rep = cb.phi_y.copy()
    if co is not None and gate.accepted:
        owner = np.argmax(np.abs(co.T), axis=0)
        for kc in range(co.n_modes):
            if owner[kc] in coupled and meth[owner[kc]] == "corrected":
                rep[:, owner[kc]] = co.phi_y[:, kc]
    for i, m in enumerate(meth):
        if m == "standard":
            rep[:, i] = std[:, i]
    ex = exact_modes(res.experiment.truth)
    pairs = pair_modes(cb.phi_y, w, ex)
    macs: dict[str, list[float]] = {"standard": [], "cbsi": [], "reported": []}
    for e, k in pairs.items():
        for name, shapes in (("standard", std), ("cbsi", cb.phi_y), ("reported", rep)):
            macs[name].append(float(idn.mac(shapes[:, k], ex.phi_s[:, e])))
    print("mean MAC over", len(pairs), "paired modes:",
          {n: round(float(np.mean(x)), 4) for n, x in macs.items()})


if __name__ == "__main__":
    main()
