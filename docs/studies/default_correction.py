"""The pipeline's correction, paper vs constrained, on the same identifications; and what
better eigenvalues would do for the corrected Xi.

Per trial (the sweep's trials: ``harness.studies.trials.clean_run`` + ``with_noise``, seeds
0..N-1), one identification ``identify(exp, n_boot=0, correction="paper")`` (the paper's
unweighted least squares of Eq. 22 on the auto subset), then the same CBSI model corrected
the constrained way (``harness.pipeline.identify.recorrect(ident, "constrained")``:
``auto_subset(..., join_close=True)`` + ``correct(..., mass="shrink")``), each with its
gates and per-mode methods (point values, no intervals), scored against the truth:

* ``wins``: coupled shapes better than CBSI's on the same modes (mean MAC over the coupled
  modes, the sweep's ``mac_low_corrected > mac_low_cbsi``; no corrected model = a loss);
* ``rep``, ``std``: mean MAC over every paired mode of the reported shapes
  (``Trust.reported_shapes``) and of the standard technique;
* ``xi``: coupled-block Xi error (the sweep's ``xi_error_subset_corrected``), median over
  the trials with a corrected model;
* ``gate``: trials whose correction the gates accepted, of those with a group;
* ``reported Xi``: error of the Xi the pipeline reports (the corrected one where the gates
  accepted it, else the CBSI diagonal) on the block of both variants' coupled modes.

With ``--xi`` (the truss), per trial also the constrained correction with the coupled
modes' eigenvalues (omega2 = |lam|^2, xi = -2 Re lam of CBSI) replaced by

* ``refit``: a least-squares fit on the Markov parameters (variable projection: the free
  poles are the coupled modes', the other modes' poles fixed, every mode's residue
  re-solved linearly at each step; the Hankel span of samples);
* ``exact``: the exact eigenvalues (an oracle: the bound of any eigenvalue estimate),

and the signed relative errors of the coupled modes' identified damping rates and
frequencies (bias against scatter: a bootstrap median or bias correction can remove the
first only).

    PYTHONPATH=. python docs/studies/default_correction.py --scene planar_truss_36dof \\
        --noise 0.05 --trials 50 --xi --out /tmp/dc/truss5.jsonl
    PYTHONPATH=. python docs/studies/default_correction.py --table /tmp/dc/*.jsonl
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from dataclasses import replace

import numpy as np
from scipy.optimize import least_squares
from threadpoolctl import threadpool_limits

import identification as idn
import scenes
from harness.pipeline.identify import identify, recorrect
from harness.pipeline.scoring import score_typed
from harness.studies.sweep import _base_metrics
from harness.studies.trials import clean_run, with_noise
from scenes.truth import state_space


def _exact_cbsi(scene) -> idn.CbsiModel:
    ss = state_space(scene)
    return idn.cbsi(idn.ContinuousRealization(A=ss.Ac, B=ss.Bc, C=ss.C, D=ss.Dc),
                    scene.collocated)


def _reported_xi_error(ident, exp, scene, noise, block) -> float | None:
    """Error of the reported Xi (the corrected one where the gates accepted it, else the
    CBSI diagonal) on the exact modes of ``block`` (CBSI indices)."""
    if not block:
        return None
    sc = score_typed(replace(ident, subset=tuple(block)), exp.truth, scene, noise)
    accepted = ident.corrected is not None and ident.trust.gate.accepted
    return sc.xi_error_subset.corrected if accepted else sc.xi_error_subset.cbsi


def _metrics(ident, exp, scene, noise, block=()) -> dict:
    sc = score_typed(ident, exp.truth, scene, noise)
    base, _ = _base_metrics(ident, exp, sc)
    rep = [x.mac_reported for x in sc.modes if x.mac_reported is not None]
    std = [x.mac("standard") for x in sc.modes if x.mac("standard") is not None]
    gate = ident.trust.gate
    lo, lc = base["mac_low_cbsi"], base["mac_low_corrected"]
    return {
        "groups": bool(ident.subset), "subset": list(ident.subset),
        "win": bool(lo is not None and lc is not None and lc > lo),
        "xi": base["xi_error_subset_corrected"], "xi_cbsi": base["xi_error_subset_cbsi"],
        "rep": float(np.mean(rep)) if rep else None, "std": float(np.mean(std)) if std else None,
        "status": gate.status, "failed": list(gate.failed_gates),
        "scale": list(ident.corrected.vd_scale) if ident.corrected is not None else None,
        "xi_rep": _reported_xi_error(ident, exp, scene, noise, block),
    }


def refit_poles(markov: np.ndarray, dt: float, lam: np.ndarray, free: list[int],
                n_use: int) -> np.ndarray:
    """``lam`` (n,) continuous eigenvalues, rad/s, with those at ``free`` refitted by least
    squares on the Markov parameters ``markov[1:n_use]`` (model ``Y_k = sum_j 2 Re(R_j
    z_j^(k-1))``, z = exp(lam dt), residues R_j solved linearly for every trial poles)."""
    y = markov[1:n_use].reshape(n_use - 1, -1)
    k = np.arange(n_use - 1)[:, None]
    free = list(free)

    def poles(theta):
        out = np.array(lam, dtype=complex, copy=True)
        out[free] = theta[: len(free)] + 1j * theta[len(free):]
        return out

    def resid(theta):
        zk = np.exp(poles(theta)[None, :] * dt * k)
        basis = np.hstack([zk.real, zk.imag])
        q, _ = np.linalg.qr(basis)
        r = y - q @ (q.T @ y)
        return r.ravel()

    th0 = np.concatenate([lam[free].real, lam[free].imag])
    scale = np.abs(np.concatenate([lam[free].real, lam[free].imag]))
    sol = least_squares(resid, th0, x_scale=scale, method="lm", xtol=1e-10, ftol=1e-12)
    return poles(sol.x)


def xi_ideas(ident, exp, scene, noise, exact) -> dict:
    """Constrained correction with refitted / exact eigenvalues of the coupled modes."""
    con = recorrect(ident, "constrained", exp.output_quantity)
    cb = ident.cbsi
    coupled = list(con.subset)
    if not coupled:
        return {}
    r = ident.era
    span = min(r.rows + r.cols + 1 if r.rows and r.cols else ident.markov.shape[0],
               ident.markov.shape[0])
    all_lam = ident.all_modes.lam
    # CBSI mode k <-> the realization's mode nearest in eigenvalue
    idx = [int(np.argmin(np.abs(all_lam - cb.lam[k]))) for k in coupled]
    new = refit_poles(ident.markov, r.dt, all_lam, idx, span)
    ex = [int(np.argmin(np.abs(exact.lam - cb.lam[k]))) for k in coupled]
    out: dict = {}
    groups = _groups_of(con)
    for name, lam_k in (("refit", new[idx]), ("exact", exact.lam[ex])):
        lam2 = np.array(cb.lam, copy=True)
        lam2[coupled] = lam_k
        cb2 = replace(cb, lam=lam2, omega2=np.abs(lam2) ** 2, xi=-2 * lam2.real)
        try:
            model = idn.correct(cb2, sensors=list(ident.sensors), modes=groups, mass="shrink")
        except idn.IdentificationError:
            out[name] = None
            continue
        alt = replace(con, cbsi=cb2, corrected=model, trust=None)
        sc = score_typed(alt, exp.truth, scene, noise)
        m, _ = _base_metrics(alt, exp, sc)
        out[name] = m["xi_error_subset_corrected"]
    lam_e = exact.lam[ex]
    for name, lam_k in (("ident", cb.lam[coupled]), ("refitted", new[idx])):
        out[f"err_rate_{name}"] = ((lam_k.real / lam_e.real) - 1).tolist()
        out[f"err_freq_{name}"] = ((np.abs(lam_k) / np.abs(lam_e)) - 1).tolist()
    return out


def _groups_of(ident) -> list[list[int]]:
    from harness.pipeline.identify import _auto_groups

    keep = np.asarray(ident.physical)
    return _auto_groups(ident.cbsi, ident.mpc[keep], ident.emac[keep], len(ident.sensors),
                        "constrained")


def run(scene_name: str, noise: float, trials: int, do_xi: bool, out: str,
        n_boot: int = 0) -> None:
    scene = scenes.load(scene_name)
    clean = clean_run(scene, {})
    exact = _exact_cbsi(scene) if do_xi else None
    with open(out, "a") as fh:
        for seed in range(trials):
            t0 = time.process_time()
            exp = with_noise(clean, noise, seed)
            rec: dict = {"scene": scene_name, "noise": noise, "seed": seed}
            try:
                ident = identify(exp, n_boot=0, correction="paper")
                con = recorrect(ident, "constrained", exp.output_quantity, n_boot=n_boot)
                if n_boot:
                    # both with the same intervals' definition (no model-order term)
                    ident = recorrect(ident, "paper", exp.output_quantity, n_boot=n_boot)
                block = sorted(set(ident.subset) | set(con.subset))
                rec["n_boot"] = n_boot
                rec["paper"] = _metrics(ident, exp, scene_name, noise, block)
                rec["constrained"] = _metrics(con, exp, scene_name, noise, block)
                if do_xi:
                    rec["xi_ideas"] = xi_ideas(ident, exp, scene_name, noise, exact)
            except Exception as exc:  # noqa: BLE001 - recorded
                rec["error"] = f"{type(exc).__name__}: {exc}"
            rec["cpu_s"] = round(time.process_time() - t0, 2)
            fh.write(json.dumps(rec) + "\n")
            fh.flush()


def _med(v):
    v = [x for x in v if x is not None]
    return (f"{np.median(v):.4f}", len(v)) if v else ("n/a", 0)


def _xi_reported(rec: dict, how: str) -> float | None:
    """The reported Xi's error on the joint block; where ``how`` has no corrected model the
    reported Xi is the CBSI diagonal, whose block error the constrained record holds (its
    subset is the joint block: the join only adds modes)."""
    v = rec[how].get("xi_rep")
    if v is None and rec["constrained"]["groups"]:
        v = rec["constrained"]["xi_cbsi"]
    return v


def table(paths: list[str]) -> None:
    recs = [json.loads(line) for p in paths for line in open(p)]
    cells: dict = {}
    for r in recs:
        cells.setdefault((r["scene"], r["noise"], r.get("n_boot", 0)), []).append(r)
    print("| scene | noise | trials | correction | wins vs CBSI | gate accepted | mean MAC "
          "reported (standard) | Xi blk median (scored) | Xi blk median, accepted | "
          "reported Xi, joint block |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for (sc, nz, nb), rs in sorted(cells.items()):
        ok = [r for r in rs if "error" not in r]
        for how in ("paper", "constrained"):
            ms = [r[how] for r in ok]
            wins = sum(m["win"] for m in ms)
            grp = [m for m in ms if m["groups"]]
            acc = sum(m["status"] == "accepted" for m in grp)
            rep = np.mean([m["rep"] for m in ms if m["rep"] is not None])
            std = np.mean([m["std"] for m in ms if m["std"] is not None])
            med, n = _med([m["xi"] for m in ms])
            mr, nr = _med([_xi_reported(r, how) for r in ok])
            ma, na = _med([m["xi"] for m in ms if m["status"] == "accepted"])
            tag = f"{how} (n_boot {nb})" if nb else how
            print(f"| {sc} | {nz:g} | {len(ok)}/{len(rs)} | {tag} | {wins}/{len(ok)} | "
                  f"{acc}/{len(grp)} | {rep:.4f} ({std:.4f}) | {med} ({n}) | {ma} ({na}) | "
                  f"{mr} ({nr}) |")
    xs = [r for r in recs if r.get("xi_ideas")]
    if xs:
        print()
        print("| scene | noise | eigenvalues of the coupled modes | Xi blk median (scored) |")
        print("|---|---|---|---|")
        for (sc, nz, _nb), rs in sorted(cells.items()):
            rs = [r for r in rs if r.get("xi_ideas")]
            if not rs:
                continue
            med, n = _med([r["constrained"]["xi"] for r in rs])
            print(f"| {sc} | {nz:g} | identified (constrained) | {med} ({n}) |")
            for name in ("refit", "exact"):
                med, n = _med([r["xi_ideas"].get(name) for r in rs])
                print(f"| {sc} | {nz:g} | {name} | {med} ({n}) |")
            for what in ("rate", "freq"):
                for name in ("ident", "refitted"):
                    e = np.concatenate([r["xi_ideas"][f"err_{what}_{name}"] for r in rs])
                    print(f"| {sc} | {nz:g} | {what} error {name}: mean {np.mean(e):+.4f}, "
                          f"sd {np.std(e):.4f}, median abs {np.median(np.abs(e)):.4f} | |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="planar_truss_36dof")
    ap.add_argument("--noise", nargs="*", type=float, default=[0.05])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--xi", action="store_true")
    ap.add_argument("--n-boot", type=int, default=0,
                    help="bootstrap replicates of the trust (intervals, PSD allowance, "
                         "per-mode methods); 0: point values")
    ap.add_argument("--out", default="default_correction.jsonl")
    ap.add_argument("--table", nargs="*")
    a = ap.parse_args()
    if a.table:
        table(a.table)
        return
    warnings.simplefilter("ignore", RuntimeWarning)
    with threadpool_limits(limits=1, user_api="blas"):
        for nz in a.noise:
            run(a.scene, nz, a.trials, a.xi, a.out, a.n_boot)


if __name__ == "__main__":
    main()
