"""The Cramer-Rao bound of the coupled-block Xi on the truss at 5 % noise, and what reaches it.

Issue 11's goal: the coupled-block Xi error median <= 0.012 on the truss at 5 % noise.
This study asks what any estimator can do with that record, then measures the pipeline.

1. **Fisher information** of the truss's two pulse tests (18 displacement sensors, 4000
   samples each, white noise of 5 % of each channel's RMS) for the exact modal model: per
   mode the pole (2 real), the discrete output column c' (18 complex) and the input row
   [1, g] (g complex; the input with the larger participation scaled to 1): 40 real
   parameters a mode, 1440 in all. The model's Markov parameters match the MuJoCo record
   to 2e-7. The bound of the 24.26 / 24.39 / 24.69 Hz modes (the correction's group) is
   the inverse information with the other 33 modes' parameters as nuisance.
2. **Propagated to Xi**: Gaussian draws of the three modes' parameters with that
   covariance, each through CBSI and the constrained correction of the 3-mode group
   (``correct(..., mass="shrink")``), scored as the sweep scores Xi (relative Frobenius
   error of the block against the exact modal damping). The median over the draws is what
   an efficient unbiased estimator of the modes, followed by the paper's correction, gets.
   The same with only the eigenvalues or only the shapes drawn splits it by source.
3. **A direct fit of the 3-mode normal-mode model** (the corrected model's form: real
   shapes, symmetric Xi) to the block's noise-free response: its truncation bias.
4. **The estimators**, on the sweep's own trials (``with_noise(clean_run(truss), 0.05,
   seed)``, ``identify(n_boot=0)``): ERA (the pipeline) and ERA followed by the
   maximum-likelihood refinement of the group's modes
   (``identification.modal_refinement.refine_modes``, as ``identify(..., refine="ml")``).

    PYTHONPATH=. python docs/studies/xi_cramer_rao.py --trials 50   # about 5 min

``--trials 0`` prints the bound alone (about 20 s).
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
from scipy.linalg import expm
from scipy.optimize import least_squares
from threadpoolctl import threadpool_limits

import identification as idn
import scenes
from harness.pipeline.identify import _auto_groups, _run_correction, identify
from harness.pipeline.scoring import _aligned_signs, _rel_fro, exact_modes, pair_modes
from harness.studies.trials import clean_run, with_noise
from identification.modal import ComplexModes, complex_modes_continuous
from identification.realization import ContinuousRealization
from identification.uncertainty import refined_group_modes
from scenes.truth import state_space

SCENE = "planar_truss_36dof"
NOISE = 0.05
GROUP = [8, 9, 10]
N_DRAWS = 2000


def exact_discrete_modes(scene):
    """(lam, c', g, pivot): the exact modes as the Fisher information parametrizes them."""
    ss = state_space(scene)
    cm = complex_modes_continuous(ContinuousRealization(A=ss.Ac, B=ss.Bc, C=ss.C, D=ss.Dc))
    z = np.exp(cm.lam * scene.dt)
    beta = cm.b * ((z - 1) / cm.lam)[:, None]
    n = cm.lam.size
    pivot = np.argmax(np.abs(beta), axis=1)
    cp = cm.c * beta[np.arange(n), pivot][None, :]
    g = beta[np.arange(n), 1 - pivot] / beta[np.arange(n), pivot]
    return cm.lam, cp, g, pivot


def response(lam, cp, g, pivot, dt, n_samples, modes):
    """(N, p, 2) Markov parameters of ``modes`` (Y_0 = 0)."""
    out = np.zeros((n_samples, cp.shape[0], 2))
    k = np.arange(n_samples - 1)
    for r in modes:
        gam = np.zeros(2, complex)
        gam[pivot[r]], gam[1 - pivot[r]] = 1.0, g[r]
        out[1:] += 2 * np.real(np.einsum("p,m,k->kpm", cp[:, r], gam,
                                         np.exp(lam[r] * dt * k)))
    return out


def fisher(lam, cp, g, pivot, dt, n_samples, sd):
    """(40 n, 40 n) Fisher information; per mode [Re lam, Im lam, Re c' (p), Im c' (p),
    Re g, Im g]; ``sd`` (tests, p) the noise standard deviations."""
    p, n = cp.shape
    npar = 4 + 2 * p
    t = np.arange(n_samples - 1) * dt
    e = np.exp(np.outer(lam * dt, np.arange(n_samples - 1)))
    info = np.zeros((n * npar, n * npar))
    for j in range(2):
        for s in range(p):
            cols, idx = [], []
            for r in range(n):
                gam = 1.0 if j == pivot[r] else g[r]
                a = cp[s, r] * gam * e[r]
                base = r * npar
                cols += [2 * np.real(a * t), 2 * np.real(1j * a * t),
                         2 * np.real(gam * e[r]), 2 * np.real(1j * gam * e[r])]
                idx += [base, base + 1, base + 2 + s, base + 2 + p + s]
                if j != pivot[r]:
                    cols += [2 * np.real(cp[s, r] * e[r]), 2 * np.real(1j * cp[s, r] * e[r])]
                    idx += [base + 2 + 2 * p, base + 3 + 2 * p]
            jb = np.array(cols)
            info[np.ix_(idx, idx)] += jb @ jb.T / sd[j, s] ** 2
    return info


def block_xi(theta, pivot, dt, collocated, exm):
    """(Xi error of the constrained correction of the group, exact indices)."""
    p = (theta[0].size - 4) // 2
    lam, b, c = [], [], []
    for th, r in zip(theta, GROUP, strict=True):
        lr = th[0] + 1j * th[1]
        gam = np.zeros(2, complex)
        gam[pivot[r]], gam[1 - pivot[r]] = 1.0, th[-2] + 1j * th[-1]
        lam.append(lr)
        b.append(gam * lr / (np.exp(lr * dt) - 1))
        c.append(th[2:2 + p] + 1j * th[2 + p:2 + 2 * p])
    modes = ComplexModes(lam=np.array(lam), b=np.array(b), c=np.array(c).T,
                         d=np.zeros((p, 2)))
    cb = idn.cbsi(modes, collocated)
    corr = idn.correct(cb, sensors=list(range(p)), modes=[[0, 1, 2]], mass="shrink")
    return _xi_error(corr, exm, GROUP)


def _xi_error(corr, exm, exact_idx):
    pc = pair_modes(corr.phi_y, np.sqrt(corr.omega2), exm)
    idx = [pc[e] for e in exact_idx]
    s = _aligned_signs(corr.phi_y[:, idx], exm.phi_s[:, exact_idx])
    x = corr.Xi[np.ix_(idx, idx)] * np.outer(s, s)
    return _rel_fro(x, exm.Xi[np.ix_(exact_idx, exact_idx)])


def bound(scene, clean, exm) -> None:
    lam, cp, g, pivot = exact_discrete_modes(scene)
    dt, n_s = scene.dt, scene.n_samples
    y = np.stack([t.y for t in clean.tests])
    model = response(lam, cp, g, pivot, dt, n_s, range(lam.size))
    for j in range(2):
        print(f"model vs MuJoCo record, test {j}: relative error "
              f"{np.linalg.norm(model[:, :, j] - y[j]) / np.linalg.norm(y[j]):.1e}")
    sd = NOISE * np.sqrt(np.mean(y ** 2, axis=1))
    info = fisher(lam, cp, g, pivot, dt, n_s, sd)
    scale = np.sqrt(np.diag(info))
    w, v = np.linalg.eigh(info / np.outer(scale, scale))
    cov = (v / w) @ v.T / np.outer(scale, scale)
    npar = info.shape[0] // lam.size
    for r in GROUP:
        sa, sw = np.sqrt(cov[r * npar, r * npar]), np.sqrt(cov[r * npar + 1, r * npar + 1])
        print(f"mode {r} ({abs(lam[r]) / 2 / np.pi:.3f} Hz): bound sd of the damping rate "
              f"{sa / abs(lam[r].real):.4f} (relative), of the frequency {sw / lam[r].imag:.1e}")
    theta0 = [np.concatenate([[lam[r].real, lam[r].imag], cp[:, r].real, cp[:, r].imag,
                              [g[r].real, g[r].imag]]) for r in GROUP]
    print(f"Xi block error of the exact modes (the truncation to the group): "
          f"{block_xi(theta0, pivot, dt, scene.collocated, exm):.4f}")
    ii = np.concatenate([np.arange(r * npar, (r + 1) * npar) for r in GROUP])
    chol = np.linalg.cholesky(cov[np.ix_(ii, ii)])
    rng = np.random.default_rng(0)
    eig = np.tile(np.r_[1.0, 1.0, np.zeros(npar - 2)], 3).astype(bool)
    for label, mask in (("every parameter", np.ones(ii.size, bool)),
                        ("eigenvalues only", eig), ("shapes only", ~eig)):
        errs = []
        for _ in range(N_DRAWS):
            d = chol @ rng.standard_normal(ii.size)
            d[~mask] = 0.0
            th = [theta0[i] + d[i * npar:(i + 1) * npar] for i in range(3)]
            try:
                errs.append(block_xi(th, pivot, dt, scene.collocated, exm))
            except idn.IdentificationError:
                errs.append(np.inf)
        errs = np.asarray(errs)
        print(f"bound, {label} drawn: median Xi block error {np.median(errs):.4f} "
              f"(90 % quantile {np.quantile(errs, 0.9):.4f}, {N_DRAWS} draws)")
    direct_fit_bias(scene, lam, cp, g, pivot, sd, exm)


def direct_fit_bias(scene, lam, cp, g, pivot, sd, exm) -> None:
    """The 3-mode normal-mode model fitted to the group's exact response: its Xi error."""
    dt, n_s, p = scene.dt, scene.n_samples, cp.shape[0]
    target = response(lam, cp, g, pivot, dt, n_s, GROUP)
    ss = state_space(scene)
    cm = complex_modes_continuous(ContinuousRealization(A=ss.Ac, B=ss.Bc, C=ss.C, D=ss.Dc))
    corr = idn.correct(idn.cbsi(cm.subset(GROUP), scene.collocated), sensors=list(range(p)),
                       modes=[[0, 1, 2]])
    iu = np.triu_indices(3)
    w = (1 / sd).T

    def resp(th):
        x = np.zeros((3, 3))
        x[iu] = th[3:9]
        x = x + x.T - np.diag(np.diag(x))
        a = np.block([[np.zeros((3, 3)), np.eye(3)], [-np.diag(th[:3]), -x]])
        b = np.vstack([np.zeros((3, 2)), th[9:15].reshape(2, 3).T])
        c = np.hstack([th[15:].reshape(p, 3), np.zeros((p, 3))])
        aug = np.zeros((8, 8))
        aug[:6, :6], aug[:6, 6:] = a * dt, b * dt
        e = expm(aug)
        out, xk = np.zeros((n_s, p, 2)), e[:6, 6:]
        for k in range(1, n_s):
            out[k] = c @ xk
            xk = e[:6, :6] @ xk
        return out

    th0 = np.concatenate([corr.omega2, corr.Xi[iu], corr.phi_u.ravel(), corr.phi_y.ravel()])
    sol = least_squares(lambda th: ((resp(th) - target) * w[None]).ravel(), th0, method="lm",
                        x_scale=np.abs(th0) + 1e-3 * np.max(np.abs(corr.phi_y)))
    x = np.zeros((3, 3))
    x[iu] = sol.x[3:9]
    x = x + x.T - np.diag(np.diag(x))
    fake = type("C", (), {"phi_y": sol.x[15:].reshape(p, 3), "omega2": sol.x[:3], "Xi": x})
    print(f"direct fit of the 3-mode normal-mode model to the group's exact response: "
          f"misfit {np.sqrt(np.mean(sol.fun ** 2)):.3f} noise sd, Xi block error "
          f"{_xi_error(fake, exm, GROUP):.4f} (its truncation bias)")


def estimators(clean, exm, trials: int) -> None:
    rows = {"ERA (the pipeline)": [], "ERA + maximum-likelihood refinement": []}
    macs = {k: [] for k in rows}
    zeta = {k: [] for k in rows}
    t_ref = 0.0
    for seed in range(trials):
        ident = identify(with_noise(clean, NOISE, seed), n_boot=0)
        keep = np.asarray(ident.physical)
        groups = _auto_groups(ident.cbsi, ident.mpc[keep], ident.emac[keep],
                              len(ident.sensors), "constrained")
        if not groups:
            continue
        sub = sorted(i for grp in groups for i in grp)
        t0 = time.process_time()
        # ident.modes are displacement shapes, the measured quantity here (the truss
        # measures displacement), as refined_group_modes needs
        ref = refined_group_modes(ident.markov, ident.era, ident.modes, sub)
        t_ref += time.process_time() - t0
        for name, modes in zip(rows, (ident.modes, ref.modes), strict=True):
            cb = idn.cbsi(modes, ident.cbsi.collocated)
            corr, _ = _run_correction(cb, list(ident.sensors), groups, "constrained")
            if corr is None:
                continue
            pairs = pair_modes(cb.phi_y, np.sqrt(cb.omega2), exm)
            inv = {k: e for e, k in pairs.items()}
            ex = [inv[k] for k in sub if k in inv]
            rows[name].append(_xi_error(corr, exm, ex))
            zeta[name] += [cb.xi[pairs[e]] / (2 * np.sqrt(cb.omega2[pairs[e]]))
                           / exm.zeta_complex[e] - 1 for e in ex]
            pc = pair_modes(corr.phi_y, np.sqrt(corr.omega2), exm)
            mac = idn.mac(exm.phi_s, corr.phi_y)
            macs[name].append(np.mean([mac[e, pc[e]] for e in ex]))
    era_x, ml_x = (np.asarray(v) for v in rows.values())
    for name in rows:
        print(f"{name}: median Xi block error {np.median(rows[name]):.4f} over "
              f"{len(rows[name])} trials, mean MAC of the coupled corrected shapes "
              f"{np.mean(macs[name]):.4f}; damping ratio of the group's modes: relative "
              f"error mean {np.mean(zeta[name]):+.4f}, sd {np.std(zeta[name]):.4f}")
    if era_x.size == ml_x.size:
        print(f"refinement better in {int(np.sum(ml_x < era_x))} of {era_x.size} trials; "
              f"{t_ref / max(era_x.size, 1):.2f} s CPU per refinement")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=50)
    a = ap.parse_args()
    warnings.simplefilter("ignore", RuntimeWarning)
    scene = scenes.load(SCENE)
    with threadpool_limits(limits=1, user_api="blas"):
        clean = clean_run(scene, {})
        exm = exact_modes(clean.truth)
        bound(scene, clean, exm)
        if a.trials:
            estimators(clean, exm, a.trials)


if __name__ == "__main__":
    main()
