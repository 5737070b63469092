"""Which estimate of the truss's weak modes carries the lost-mode bias (docs/uncertainty.md,
"The unmodelled-dynamics term"): per mode, the median frequency error over the Monte Carlo
sd of the nominal ERA (ERA at 2n, ERA's default blocks), for

* ERA at 2n on a differently sized Hankel (candidate (a), a Hankel-span term): half the
  block columns, about half the block rows, twice the block columns, the first half of the
  record;
* ERA at more states from one SVD (the model-order term's estimates, to 2n + 72);
* the refit with a pole at each peak of the nominal fit's residual
  (``identification.residual_refit.unmodelled_refit``, the term kept).

Modes paired to the exact ones by the coverage study's rule (``interval_coverage._exact_index``);
"(k)": trials in which the estimate lacks the mode. Trials are interval_coverage.py's
(seeds 0, 1, ...).

    PYTHONPATH=. python docs/studies/unmodelled_bias.py --trials 6
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
from interval_coverage import _exact_index
from lost_mode_bias import scene_setup
from threadpoolctl import threadpool_limits

import identification as idn
from identification.era import factorize
from identification.residual_refit import unmodelled_refit
from identification.uncertainty import noise_level


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="planar_truss_36dof")
    ap.add_argument("--noise", type=float, default=0.05)
    ap.add_argument("--trials", type=int, default=6)
    a = ap.parse_args()
    warnings.simplefilter("ignore", RuntimeWarning)
    t_start = time.perf_counter()
    with threadpool_limits(limits=1, user_api="blas"):
        scene, mk, _, _, lam_t, c_t, rms = scene_setup(a.scene)
        n, dt, order = scene.n, scene.dt, 2 * scene.n
        f_t = np.abs(lam_t) / (2 * np.pi)
        r0 = idn.era(mk, dt=dt, order=order)
        rows, cols = r0.rows, r0.cols
        hankels = {"ERA 2n": dict(), f"cols {cols // 2}": dict(rows=rows, cols=cols // 2),
                   f"rows {rows // 2}": dict(rows=rows // 2, cols=cols),
                   f"cols {2 * cols}": dict(rows=rows, cols=min(2 * cols, mk.shape[0] - rows - 2)),
                   "first half": "half"}
        higher = (12, 24, 48, 72)
        labels = list(hankels) + [f"2n+{k}" for k in higher] + ["refit"]
        err = {k: np.full((a.trials, n), np.nan) for k in labels}
        cpu = {k: 0.0 for k in labels}

        def put(key: str, t: int, cm: idn.ComplexModes) -> None:
            k = _exact_index(cm.lam, cm.c, lam_t, c_t)
            err[key][t, k[k >= 0]] = np.abs(cm.lam[k >= 0]) / (2 * np.pi) - f_t[k[k >= 0]]

        for t in range(a.trials):
            x = mk + a.noise * rms * np.random.default_rng(t).standard_normal(mk.shape)
            x[0] = mk[0]
            for key, kw in hankels.items():
                c0 = time.process_time()
                r = (idn.era(x[: mk.shape[0] // 2], dt=dt, order=order) if kw == "half"
                     else idn.era(x, dt=dt, order=order, **kw))
                cpu[key] += time.process_time() - c0
                put(key, t, idn.complex_modes_discrete(r))
                if key == "ERA 2n":
                    nominal = r
            fac = factorize(x, dt, rows=rows, cols=cols, states=order + max(higher))
            for k in higher:
                put(f"2n+{k}", t, idn.complex_modes_discrete(fac.realization(order + k)))
            cm = idn.complex_modes_discrete(nominal)
            c0 = time.process_time()
            alt = unmodelled_refit(x, nominal, cm, noise_level(x, nominal))
            cpu["refit"] += time.process_time() - c0
            put("refit", t, cm if alt is None else alt)
    sd = np.nanstd(err["ERA 2n"], axis=0, ddof=1)
    took = time.perf_counter() - t_start
    print(f"{a.scene}, noise {a.noise:g}, {a.trials} trials, {took:.0f} s; "
          "CPU s per trial: " + ", ".join(f"{k} {cpu[k] / a.trials:.2f}" for k in hankels)
          + f", refit {cpu['refit'] / a.trials:.2f}")
    print("| mode | exact Hz | sd Hz | " + " | ".join(labels) + " |")
    print("|---" * (len(labels) + 3) + "|")
    for j in range(n):
        cells = []
        for key in labels:
            e = err[key][:, j]
            miss = int(np.sum(np.isnan(e)))
            med = np.nanmedian(e) / sd[j] if miss < e.size else np.nan
            cells.append(f"{med:+.1f}" + (f" ({miss})" if miss else ""))
        print(f"| {j} | {f_t[j]:.2f} | {sd[j]:.3f} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
