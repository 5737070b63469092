"""The default 300-DOF chain and issue 12's 95 % goal (docs/scaling.md, "the 19 modes
lost"): which normal modes the reported shapes miss, what the correction of subgroups
gives, and the family of passive systems that reproduce the end-force record.

Three parts, each printed:

1. ``identify`` of the noise-free chain (``n_boot=0``, exact simulation): the exact normal
   modes left unpaired with the reported shapes, per mode the best MAC any CBSI, standard
   or corrected shape has with it, and the Hungarian partner's frequency error;
2. the correction of one group of all modes and of the modes above 28, 30, 30.5 and
   31 Hz, from that identification and from the exact complex modes without the hidden one
   (the mode the end force cannot excite), each with its gates and pairing;
3. the family: the 299 excited exact modes plus a hidden mode whose outer product is the
   completeness residual, its eigenvalue scaled by ``f x`` / ``zeta x`` and its real and
   imaginary parts rotated by ``t``; per member the pencil from the receptance's moments
   (Lancaster), whether it is passive and how many of the chain's normal modes its normal
   modes pair. Every member has the same end-force receptance column (checked for the
   first and the last member at 24 frequencies).

Part 1 also prints H(0)'s trailing singular values, ERA one order higher, the modes near
the cut-off and the completeness residual of ERA's modes; part 3 the share of each normal
mode the hidden mode carries.

Run: ``PYTHONPATH=. python docs/studies/chain300_hidden_mode.py [--skip-identify]
[--grid coarse|fine]`` (about 30 s for parts 1-2, 200 s for the fine grid, one BLAS
thread).
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np
import scipy.linalg
from threadpoolctl import threadpool_limits

import identification as idn
import scenes
from harness.pipeline.scoring import ExactModes, exact_modes, pair_modes
from identification.gates import gate_correction
from identification.modal import complex_modes_continuous
from identification.realization import ContinuousRealization
from identification.uncertainty import corrected_owner
from scenes.truth import compute_truth

BANDS_HZ = (None, 28.0, 30.0, 30.5, 31.0)


def unit_mass_modes(scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eigenvalues (n,), displacement shapes of unit modal mass (n, n) and the CBSI-style
    ComplexModes of the scene's exact model with its one input."""
    n, drive = scene.M.shape[0], scene.inputs[0]
    inv_m = np.linalg.inv(scene.M)
    state = np.block([[np.zeros((n, n)), np.eye(n)], [-inv_m @ scene.K, -inv_m @ scene.D]])
    force = np.zeros((2 * n, 1))
    force[n:, 0] = inv_m[:, drive]
    modes = complex_modes_continuous(ContinuousRealization(
        state, force, np.hstack([np.eye(n), np.zeros((n, n))]), np.zeros((n, 1))))
    shapes = modes.c
    modal_mass = (2 * modes.lam * np.einsum("ik,ij,jk->k", shapes, scene.M, shapes)
                  + np.einsum("ik,ij,jk->k", shapes, scene.D, shapes))
    return modes.lam, shapes / np.sqrt(modal_mass), modes


def pencil(shapes: np.ndarray, lam: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M, D, K) from the moments sum 2 Re(lam^j u u^T) of a complete set of eigenpairs."""
    def moment(weights: np.ndarray) -> np.ndarray:
        s = 2 * np.real((shapes * weights) @ shapes.T)
        return 0.5 * (s + s.T)

    mass = np.linalg.inv(moment(lam))
    stiff = np.linalg.inv(-moment(1 / lam))
    damp = -mass @ moment(lam**2) @ mass
    return 0.5 * (mass + mass.T), 0.5 * (damp + damp.T), stiff


def scored_correction(cb: idn.CbsiModel, group: list[int], exact: ExactModes) -> str:
    """The correction of ``group``: its gates and the exact modes paired when its shapes
    replace the CBSI ones of the group."""
    try:
        cm = idn.correct(cb, sensors=list(range(cb.phi_y.shape[0])), modes=[group],
                         mass="shrink")
    except idn.IdentificationError as exc:
        return f"raised: {exc}"
    gate = gate_correction(cm, None)
    shapes, freq = cb.phi_y.copy(), np.sqrt(cb.omega2)
    for j, k in enumerate(corrected_owner(cm)):
        if k in group:
            shapes[:, k], freq[k] = cm.phi_y[:, j], np.sqrt(cm.omega2[j])
    return (f"paired {len(pair_modes(shapes, freq, exact))}, gate {gate.status} "
            f"{list(gate.failed_gates)}, Eq. 22 {gate.eq22_residual:.3g}, Eq. 29 "
            f"{gate.eq29_residual:.3g}, Xi min {gate.xi_min_eigenvalue:.3g} rad/s")


def corrections(cb: idn.CbsiModel, exact: ExactModes, label: str) -> None:
    f_hz = np.sqrt(cb.omega2) / (2 * np.pi)
    print(f"{label}: CBSI pairs {len(pair_modes(cb.phi_y, np.sqrt(cb.omega2), exact))}")
    for band in BANDS_HZ:
        group = [int(i) for i in np.flatnonzero(f_hz >= (band or 0.0))]
        print(f"  group {'all' if band is None else f'>= {band} Hz'} ({len(group)} modes): "
              f"{scored_correction(cb, group, exact)}")


def lost_modes(exp, exact: ExactModes) -> None:
    from harness.pipeline.identify import identify

    ident = identify(exp, n_boot=0)
    cb, tr = ident.cbsi, ident.trust
    rep = tr.reported_shapes(ident.standard, cb, ident.corrected)
    paired = pair_modes(rep, np.sqrt(cb.omega2), exact)
    print(f"identify: order {ident.era.A.shape[0]}, {cb.n_modes} modes, reported shapes pair "
          f"{len(paired)}, gate {tr.gate.status} {list(tr.gate.failed_gates)}")
    mac_c, mac_s = idn.mac(exact.phi_s, cb.phi_y), idn.mac(exact.phi_s, ident.standard)
    cm = idn.correct(cb, sensors=list(ident.sensors), modes=[list(range(cb.n_modes))],
                     mass="shrink")
    mac_k = idn.mac(exact.phi_s, cm.phi_y)
    f_hz = np.sqrt(exact.omega2) / (2 * np.pi)
    for e in sorted(set(range(exact.omega2.size)) - set(paired)):
        print(f"  lost normal mode {e}: {f_hz[e]:.4f} Hz, Xi_ee {exact.Xi[e, e]:.3f} rad/s, "
              f"best MAC CBSI {mac_c[e].max():.3f}, standard {mac_s[e].max():.3f}, "
              f"corrected (all) {mac_k[e].max():.3f}")
    corrections(cb, exact, "from the identification")
    era_states(ident, exact)


def era_states(ident, exact: ExactModes) -> None:
    """H(0)'s trailing singular values, ERA one order higher, the modes near the cut-off
    and the completeness residual of ERA's modes."""
    from identification.era import factorize

    fac = factorize(ident.markov, ident.era.dt, rows=ident.era.rows, cols=ident.era.cols)
    s = fac.svd.s / fac.svd.s[0]
    print("H(0) singular values 593..601 / the first: "
          + ", ".join(f"{v:.1e}" for v in s[592:601]))
    order = ident.era.A.shape[0] + 2
    try:
        modes = idn.complex_modes_discrete(fac.realization(order))
        cb = idn.cbsi(modes, collocated={0: ident.cbsi.collocated[0]})
        print(f"ERA at order {order}: {modes.n_modes} modes, CBSI pairs "
              f"{len(pair_modes(cb.phi_y, np.sqrt(cb.omega2), exact))}")
    except idn.IdentificationError as exc:
        print(f"ERA at order {order}: {exc}")
    f_hz = np.sort(ident.modes.natural_frequency) / (2 * np.pi)
    print("ERA modes above 31.79 Hz: " + ", ".join(f"{f:.5f}" for f in f_hz[f_hz > 31.79]))
    m = ident.modes
    residue = m.c * np.asarray(m.b).reshape(m.n_modes, -1)[:, 0][None, :]
    u = residue / np.sqrt(residue[ident.cbsi.collocated[0]])[None, :]
    w = np.linalg.eigvalsh(2 * np.real(u @ u.T))
    big = w[np.argsort(-np.abs(w))[:8]]
    print("completeness residual of ERA's modes, largest eigenvalues: "
          + ", ".join(f"{v:.2e}" for v in np.sort(big)))


def family(scene, exact: ExactModes, grid: str) -> None:
    lam, u, _ = unit_mass_modes(scene)
    drive = scene.inputs[0]
    hidden = int(np.argmin(np.abs(u[drive]) / np.abs(u).max(axis=0)))
    seen = np.delete(np.arange(lam.size), hidden)
    w, v = np.linalg.eigh(2 * np.real(u[:, seen] @ u[:, seen].T))
    print(f"hidden mode {abs(lam[hidden]) / 2 / np.pi:.4f} Hz, amplitude at the drive "
          f"{np.abs(u[drive, hidden]) / np.abs(u[:, hidden]).max():.1e} of its peak; "
          f"completeness residual eigenvalues {w[0]:.3e}, {w[-1]:.3e}, next "
          f"{np.sort(np.abs(w))[-3]:.1e}")
    f_c = np.abs(lam) / (2 * np.pi)
    near = np.flatnonzero(f_c > 31.79)
    print("exact complex modes above 31.79 Hz: " + ", ".join(f"{f_c[i]:.5f}" for i in near))
    # share of each normal mode (state [phi; 0]) carried by the hidden mode and its conjugate
    n = lam.size
    vecs = np.r_[u, u * lam[None, :]]
    vecs = np.c_[vecs, vecs.conj()]
    t_ = compute_truth(scene.M, scene.D, scene.K, tuple(range(n)))
    coeff = np.linalg.solve(vecs, np.r_[t_.phi, np.zeros((n, n))])
    part = np.real(vecs[:n, [hidden, n + hidden]] @ coeff[[hidden, n + hidden]])
    share = np.linalg.norm(part, axis=0) / np.linalg.norm(t_.phi, axis=0)
    amp = np.abs(u[drive]) / np.abs(u).max(axis=0)
    print(f"share of each normal mode carried by the hidden mode: median {np.median(share):.3f}, "
          f"modes 263..299 odd {share[263::2].min():.2f}..{share[263::2].max():.2f}; second "
          f"smallest complex-mode amplitude at the drive {np.sort(amp)[1]:.1e}")
    p, q = np.sqrt(-w[0] / 2) * v[:, 0], np.sqrt(w[-1] / 2) * v[:, -1]
    coef = np.linalg.lstsq(np.c_[p, q], np.real(u[:, hidden]), rcond=None)[0]
    sign = np.sign(coef[0])
    print(f"the chain's own rotation t = {np.arcsinh(coef[1] * sign):.4f}")
    wn, zeta = abs(lam[hidden]), -lam[hidden].real / abs(lam[hidden])
    if grid == "fine":
        axes = (np.linspace(0.96, 1.04, 9), (0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0),
                np.linspace(-1.2, 0.4, 17))
    else:
        axes = (np.linspace(0.98, 1.02, 3), (0.5, 1.0, 2.0), np.linspace(-1.2, 0.0, 7))
    unit = np.zeros(lam.size)
    unit[drive] = 1.0
    omegas = 2 * np.pi * np.linspace(0.5, 33.0, 24)

    def receptance(m, d, k):
        return np.array([np.linalg.solve(-x * x * m + 1j * x * d + k, unit) for x in omegas])

    reference = receptance(scene.M, scene.D, scene.K)
    counts, members = [], list(itertools.product(*axes))
    for i, (fx, zx, t) in enumerate(members):
        z = zeta * zx
        lam_h = complex(-z * wn * fx, wn * fx * np.sqrt(1 - z * z))
        u_h = sign * ((np.cosh(t) * p + np.sinh(t) * q) + 1j * (np.sinh(t) * p + np.cosh(t) * q))
        m, d, k = pencil(np.c_[u[:, seen], u_h], np.r_[lam[seen], lam_h])
        if i in (0, len(members) - 1):
            diff = np.abs(receptance(m, d, k) - reference).max() / np.abs(reference).max()
            print(f"  member f x{fx:.3f} zeta x{zx:.2f} t {t:+.2f}: end-force receptance "
                  f"differs from the chain's by {diff:.1e} of its peak")
        ed = np.linalg.eigvalsh(d)
        if (np.linalg.eigvalsh(m)[0] <= 0 or np.linalg.eigvalsh(k)[0] <= 0
                or ed[0] < -1e-6 * np.abs(ed).max()):
            continue
        om2, phi = scipy.linalg.eigh(k, m)
        off = np.linalg.norm(m - np.diag(np.diag(m))) / np.linalg.norm(np.diag(m))
        rank = int(np.sum(np.abs(ed) > 1e-6 * np.abs(ed).max()))
        counts.append((len(pair_modes(phi, np.sqrt(om2), exact)), np.trace(d), off, rank,
                       fx, zx, t))
    c = np.array([row[0] for row in counts])
    print(f"{len(members)} members, {c.size} passive; their normal modes pair {c.min()}..{c.max()} "
          f"(median {np.median(c):g}); below 285: {int(np.sum(c < 285))}, at or above: "
          f"{int(np.sum(c >= 285))}")
    for what, col in (("smallest trace D", 1), ("most nearly diagonal M", 2)):
        row = min(counts, key=lambda r: r[col])
        print(f"  passive member with the {what}: f x{row[4]:.3f} zeta x{row[5]:.2f} "
              f"t {row[6]:+.2f}, pairs {row[0]}, trace D {row[1]:.1f}, off-diagonal M "
              f"{row[2]:.2e}, rank D {row[3]}")
    print(f"  the chain: trace D {np.trace(scene.D):.1f}, rank D "
          f"{np.linalg.matrix_rank(scene.D)}; ranks of D over the passive members: "
          f"{sorted({row[3] for row in counts})}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--skip-identify", action="store_true", help="parts 2 (exact) and 3 only")
    ap.add_argument("--grid", choices=("coarse", "fine"), default="fine")
    args = ap.parse_args()
    scene = scenes.load("chain", n=300)
    n = scene.M.shape[0]
    t = compute_truth(scene.M, scene.D, scene.K, tuple(range(n)))
    exact = ExactModes(t.omega2, t.phi, t.Xi, np.zeros(n), np.zeros(n))
    with threadpool_limits(limits=1):
        if not args.skip_identify:
            from harness.simulation.mujoco_tests import simulate_experiment

            exp = simulate_experiment(scene, method="exact")
            exact = exact_modes(exp.truth)
            lost_modes(exp, exact)
        lam, u, modes = unit_mass_modes(scene)
        hidden = int(np.argmin(np.abs(u[scene.inputs[0]]) / np.abs(u).max(axis=0)))
        cb = idn.cbsi(modes.subset(np.delete(np.arange(lam.size), hidden)),
                      collocated={0: scene.inputs[0]})
        corrections(cb, exact, "from the exact complex modes without the hidden one")
        family(scene, exact, args.grid)


if __name__ == "__main__":
    main()
