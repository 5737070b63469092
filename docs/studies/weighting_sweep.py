"""What limits the corrected Xi on the truss, and what weighting / constraints change.

Per trial (the sweep's own trials: ``harness.studies.trials.clean_run`` + ``with_noise``,
seeds 0..N-1, then ``harness.pipeline.identify.identify(n_boot=0)``), the coupled block is
corrected several ways from the same identification and scored with the sweep's metrics
(``harness.studies.sweep._base_metrics``: coupled-block Xi error, mean MAC of the coupled
shapes; "wins" = trials whose coupled shapes beat CBSI's on the same modes):

* ``unweighted``: the paper's least squares of Eq. 22 on the auto subset (the pipeline);
* ``weighted``: Eq. 22 weighted by the first-order inverse variances
  (``identification.correction.first_order_weights``);
* ``shrink``: ``correct(..., mass="shrink")`` on the auto subset;
* ``joined``, ``joined+shrink``, ``joined+weighted+shrink``: the auto subset with close
  low-EMAC modes joined (``auto_subset(..., join_close=True)``);
* oracles on the joined subset, to split the error by its source: the coupled modes'
  CBSI shapes (H2, phi_y) exact with the identified eigenvalues (``oracle_shapes``), the
  eigenvalues exact with the identified shapes (``oracle_eigs``), both exact
  (``oracle_all``: what is left is the truncation to the subset). Exact CBSI = CBSI of the
  scene's exact state space.

    PYTHONPATH=. python docs/studies/weighting_sweep.py --noise 0.05 --trials 50

About 5-25 s per trial on the truss (the identification; the corrections take ms).
"""

from __future__ import annotations

import argparse
import time
import types
import warnings
from dataclasses import replace

import numpy as np
from threadpoolctl import threadpool_limits

import identification as idn
import scenes
from harness.pipeline.identify import identify
from harness.pipeline.scoring import score_typed
from harness.studies.sweep import _base_metrics
from harness.studies.sweep_alternatives import correction_groups
from harness.studies.trials import clean_run, with_noise
from identification.correction import first_order_weights
from identification.mode_selection import auto_subset
from identification.uncertainty import noise_level
from scenes.truth import state_space

SCENE = "planar_truss_36dof"


def _exact_cbsi(scene) -> idn.CbsiModel:
    ss = state_space(scene)
    return idn.cbsi(idn.ContinuousRealization(A=ss.Ac, B=ss.Bc, C=ss.C, D=ss.Dc),
                    scene.collocated)


def _with_exact(cb, exact, modes, fields):
    """``cb`` with the given fields of ``modes`` taken from the exact CBSI model (paired by
    nearest eigenvalue, shapes sign-aligned)."""
    ks = list(modes)
    es = [int(np.argmin(np.abs(exact.lam - cb.lam[k]))) for k in ks]
    sg = np.sign(np.sum(cb.phi_y[:, ks] * exact.phi_y[:, es], axis=0))
    kw = {}
    for f in fields:
        a = np.array(getattr(cb, f), dtype=float, copy=True)
        e = getattr(exact, f)
        if a.ndim == 1:
            a[ks] = e[es]
        else:
            a[:, ks] = e[:, es] * sg
        kw[f] = a
    return replace(cb, **kw)


def _score(ident, exp, noise, model, groups):
    """(coupled-block Xi error, coupled mean MAC, CBSI's mean MAC on the same modes)."""
    if model is None:
        return None
    sub = tuple(sorted(i for g in groups for i in g))
    alt = replace(ident, corrected=model, subset=sub, correction_error=None, trust=None)
    m, _ = _base_metrics(alt, exp, score_typed(alt, exp.truth, exp.scene, noise))
    return m["xi_error_subset_corrected"], m["mac_low_corrected"], m["mac_low_cbsi"]


def _correct(cb, sens, groups, **kw):
    if not groups:
        return None
    try:
        return idn.correct(cb, sensors=sens, modes=groups, **kw)
    except idn.IdentificationError:
        return None


def trial(clean, exact, noise: float, seed: int) -> dict:
    exp = with_noise(clean, noise, seed)
    exp = types.SimpleNamespace(truth=exp.truth, scene=SCENE, exp=exp)
    ident = identify(exp.exp, n_boot=0)
    cb, sens = ident.cbsi, list(ident.sensors)
    auto = correction_groups(ident)
    om = np.sqrt(cb.omega2)
    keep = np.asarray(ident.physical)
    joined = auto_subset(ident.mpc[keep], ident.emac[keep], om, cb.xi / (2 * om), len(sens),
                         join_close=True)
    w = first_order_weights(cb, noise_level(ident.markov, ident.era), ident.era.dt)
    coupled = [i for g in joined for i in g]
    shapes = _with_exact(cb, exact, coupled, ("h2", "phi_y"))
    eigs = _with_exact(cb, exact, coupled, ("xi", "omega2"))
    every = _with_exact(cb, exact, coupled, ("h2", "phi_y", "xi", "omega2", "b1", "phi_u"))
    runs = {
        "unweighted": (cb, auto, {}),
        "weighted": (cb, auto, {"weights": w}),
        "shrink": (cb, auto, {"mass": "shrink"}),
        "joined": (cb, joined, {}),
        "joined+shrink": (cb, joined, {"mass": "shrink"}),
        "joined+weighted+shrink": (cb, joined, {"weights": w, "mass": "shrink"}),
        "oracle_shapes": (shapes, joined, {"mass": "shrink"}),
        "oracle_eigs": (eigs, joined, {"mass": "shrink"}),
        "oracle_all": (every, joined, {"mass": "shrink"}),
    }
    out = {}
    for name, (model_cb, groups, kw) in runs.items():
        out[name] = _score(ident, exp, noise, _correct(model_cb, sens, groups, **kw), groups)
    # CBSI's own block error on the joined subset (the scorer needs a corrected model)
    zero = _correct(cb, sens, joined, mass="shrink")
    if zero is not None:
        zero = idn.correction.corrected_model(cb, np.zeros_like(zero.Vd), np.asarray(sens),
                                              np.asarray(coupled), case="none")
    s = _score(ident, exp, noise, zero, joined)
    out["cbsi"] = None if s is None else (s[0], s[2], s[2])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--noise", nargs="*", type=float, default=[0.05])
    a = ap.parse_args()
    warnings.simplefilter("ignore", RuntimeWarning)
    scene = scenes.load(SCENE)
    with threadpool_limits(limits=1, user_api="blas"):
        clean = clean_run(scene, {})
        exact = _exact_cbsi(scene)
        print("| noise | correction | median Xi blk | scored | wins (coupled shapes) | s |")
        print("|---|---|---|---|---|---|")
        for noise in a.noise:
            t0 = time.perf_counter()
            rs = [trial(clean, exact, noise, s) for s in range(a.trials)]
            dt = time.perf_counter() - t0
            for name in rs[0]:
                vals = [r[name] for r in rs if r[name] is not None]
                xs = [v[0] for v in vals if v[0] is not None]
                wins = sum(1 for v in vals if v[1] is not None and v[2] is not None
                           and v[1] > v[2])
                med = f"{np.median(xs):.4f}" if xs else "n/a"
                print(f"| {noise:g} | {name} | {med} | {len(xs)}/{a.trials} | "
                      f"{wins}/{a.trials} | {dt:.0f} |", flush=True)


if __name__ == "__main__":
    main()
