"""Common-basis structural identification (CBSI), the paper's Eqs. 8-15 (docs/method.md, section 2).

Each complex mode (``lam = sigma + j omega``, input row ``b``, output column ``c``) is
turned into a real modal displacement/velocity pair ``eta = v z + conj(v z)`` with a complex
gauge ``v``:

    Om2 = |lam|^2,   Xi = -2 sigma,
    B1 = 2 Re(v b),          phi_u = 2 Re(v lam b),
    phi_y = Re(j c conj(lam) / (omega v)),   H2 = -Re(j c / (omega v)).

The mode's state matrix is ``[[0, 1], [-Om2, -Xi]]``; ``Om2`` and ``Xi`` do not depend on
``v``, the shapes do. Two gauges fix ``v``:

* ``"symmetric"`` (the paper's example): at a collocated input j / output k,
  ``B1[j] = H2[k]`` and ``Xi B1[j] + phi_u[j] = phi_y[k]``. With ``v = rho exp(j theta)``
  both read ``rho^2 f(theta) = g(theta)``; eliminating ``rho^2`` leaves
  ``a + b cos 2theta + c sin 2theta = 0``, solved in closed form. Several collocated pairs:
  least squares over all conditions, started from the closed form of the first pair.
* ``"input-phase"``: the phase of ``v`` makes ``B1`` as small as possible (zero for one
  input); the scale comes from ``Xi B1[j] + phi_u[j] = phi_y[k]`` at the collocated pair.

Sign convention: ``v`` is fixed up to sign; the sign is chosen so that the mode's
``phi_y`` is positive at the (first) collocated sensor, the driving-point convention.
Modes are ordered by increasing ``Om2``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from ._validate import check_collocated_pairs, index_list
from .errors import IdentificationError
from .modal import (
    ComplexModes,
    ExcludedEigenvalue,
    complex_modes_continuous,
    complex_modes_discrete,
)
from .realization import ContinuousRealization, DiscreteRealization

GAUGES = ("symmetric", "input-phase")


@dataclass(frozen=True)
class CbsiModel:
    """The CBSI pseudo-normal-mode model, the paper's Eq. 15.

    State ``[xi_d, xi_v]``: ``xi_d' = xi_v``,
    ``xi_v' = -Om2 xi_d - Xi xi_v + phi_u^T u``, ``xi_d`` also driven by ``B1^T u``;
    ``y = phi_y xi_d + H2 xi_v + D u``.

    Attributes
    ----------
    omega2 : (n,) CBSI squared natural frequencies, (rad/s)^2, increasing.
    xi : (n,) diagonal modal damping ``2 zeta omega``, rad/s.
    phi_y : (p, n) output mode shapes (mass-normalized through the collocated pair).
    h2 : (p, n) output velocity shapes: the out-of-phase part CBSI could not absorb.
    b1 : (m, n) input displacement participations (zero for proportional damping).
    phi_u : (m, n) input mode shapes.
    lam : (n,) complex eigenvalues, rad/s.
    gauge : the gauge used; ``collocated`` the {input: output} pairs used.
    d : (p, m) direct term.
    excluded : eigenvalues ERA found that are not modes, with the reason.
    v : (n,) complex gauge per mode.
    """

    omega2: np.ndarray
    xi: np.ndarray
    phi_y: np.ndarray
    h2: np.ndarray
    b1: np.ndarray
    phi_u: np.ndarray
    lam: np.ndarray
    gauge: str
    collocated: dict[int, int]
    d: np.ndarray
    v: np.ndarray
    excluded: tuple[ExcludedEigenvalue, ...] = field(default_factory=tuple)

    @property
    def n_modes(self) -> int:
        return self.omega2.shape[0]

    def realization(self) -> ContinuousRealization:
        """The continuous state-space model of Eq. 15 (state ``[xi_d; xi_v]``)."""
        n = self.n_modes
        A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.diag(self.omega2), -np.diag(self.xi)]])
        B = np.vstack([self.b1.T, self.phi_u.T])
        C = np.hstack([self.phi_y, self.h2])
        return ContinuousRealization(A=A, B=B, C=C, D=self.d.copy())


def _mode_shapes(lam: complex, b: np.ndarray, c: np.ndarray, v: complex):
    w = lam.imag
    b1 = 2 * np.real(v * b)
    phi_u = 2 * np.real(v * lam * b)
    phi_y = np.real(1j * c * np.conj(lam) / (w * v))
    h2 = -np.real(1j * c / (w * v))
    return b1, phi_u, phi_y, h2


def _sinusoid(z: complex) -> tuple[float, float]:
    """Coefficients (p, q) with Re(z exp(j theta)) = p cos theta + q sin theta."""
    return z.real, -z.imag


def _symmetric_gauge_closed_form(lam: complex, bj: complex, ck: complex) -> complex:
    """The gauge v making one collocated pair symmetric, in closed form."""
    w = lam.imag
    # rho^2 f1 = g1 and rho^2 f2 = g2 with (theta-dependence through exp(+-j theta)):
    #   f1 = 2 Re(e^{jt} bj),             g1 = -(1/w) Re(j ck e^{-jt})
    #   f2 = 2 Re(-conj(lam) e^{jt} bj),  g2 =  (1/w) Re(j ck conj(lam) e^{-jt})
    f1 = _sinusoid(2 * bj)
    f2 = _sinusoid(-2 * np.conj(lam) * bj)
    # Re(z e^{-jt}) = Re(conj(z) e^{jt})
    g1 = _sinusoid(np.conj(-1j * ck / w))
    g2 = _sinusoid(np.conj(1j * ck * np.conj(lam) / w))

    def prod(u, v):
        # (u0 cos + u1 sin)(v0 cos + v1 sin) = a + b cos 2t + c sin 2t
        a = 0.5 * (u[0] * v[0] + u[1] * v[1])
        bb = 0.5 * (u[0] * v[0] - u[1] * v[1])
        cc = 0.5 * (u[0] * v[1] + u[1] * v[0])
        return np.array([a, bb, cc])

    a, bb, cc = prod(f1, g2) - prod(f2, g1)
    amp = np.hypot(bb, cc)
    if amp < 1e-14 * (abs(a) + 1e-300) or amp < abs(a):
        raise IdentificationError(
            "the symmetric CBSI conditions have no solution for a mode at "
            f"{abs(lam) / 2 / np.pi:.4g} Hz (the collocated input/output pair does not see it "
            "consistently): check the collocated pair, or use gauge='input-phase'"
        )
    # b cos 2t + c sin 2t = amp cos(2t - phi) = -a
    phi = np.arctan2(cc, bb)
    base = np.arccos(np.clip(-a / amp, -1.0, 1.0))
    best = None
    for t2 in (phi + base, phi - base):
        theta = t2 / 2
        ev = np.array([np.cos(theta), np.sin(theta)])
        f1v, g1v = f1 @ ev, g1 @ ev
        f2v, g2v = f2 @ ev, g2 @ ev
        # rho^2 from the better-conditioned of the two equations (f2 carries a factor |lam|).
        r1 = g1v / f1v if f1v != 0 else np.nan
        r2 = g2v / f2v if f2v != 0 else np.nan
        rho2 = r1 if abs(f1v) * abs(lam) >= abs(f2v) else r2
        weight = abs(f1v) * abs(lam) + abs(f2v)
        if np.isfinite(rho2) and rho2 > 0 and (best is None or weight > best[1]):
            best = (np.sqrt(rho2) * np.exp(1j * theta), weight)
    if best is None:
        raise IdentificationError(
            f"the symmetric CBSI gauge for the mode at {abs(lam) / 2 / np.pi:.4g} Hz needs a "
            "negative mass (rho^2 <= 0 at both roots): the collocated pair is inconsistent with "
            "a passive structure; check the input/output pairing and signs"
        )
    return complex(best[0])


def _symmetric_coefficients(lam: np.ndarray, b: np.ndarray, c: np.ndarray,
                            pairs: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    """(n, 2 P) complex ``alpha``, ``beta`` with the symmetric conditions of every mode and
    collocated pair as ``Re(alpha v + beta / v) = 0``.

    Per pair (j, k), from :func:`_mode_shapes` with ``xi = -2 Re lam``:
    ``B1[j] - H2[k] = Re(2 b_j v + j c_k / (w v))`` and
    ``xi B1[j] + phi_u[j] - phi_y[k] = Re(2 (xi + lam) b_j v - j c_k conj(lam) / (w v))``.
    """
    w = lam.imag
    xi = -2 * lam.real
    al, be = [], []
    for j, k in pairs:
        al += [2 * b[:, j], 2 * (xi + lam) * b[:, j]]
        be += [1j * c[k] / w, -1j * c[k] * np.conj(lam) / w]
    return np.stack(al, axis=1), np.stack(be, axis=1)


#: Gauss-Newton iterations of the over-determined symmetric gauge before a mode is handed
#: to MINPACK's Levenberg-Marquardt (3-8 reach round-off on the truss).
_GN_MAX_ITER = 30


def _symmetric_gauges(lam: np.ndarray, b: np.ndarray, c: np.ndarray,
                      pairs: list[tuple[int, int]]) -> np.ndarray:
    """(n,) symmetric gauges of every mode (``lam`` (n,), ``b`` (n, m), ``c`` (p, n)).

    One collocated pair: the closed form. Several: least squares over all conditions in
    ``x = (log rho, theta)``, ``v = exp(x_0 + j x_1)``, by MINPACK's Levenberg-Marquardt
    started from the closed form of the first pair. The residuals
    ``Re(alpha v + beta / v)`` have the analytic Jacobian
    ``[Re(alpha v - beta / v), Re(j alpha v - j beta / v)]``, so all modes first take plain
    Gauss-Newton steps at once. While every full step lowers the cost, Levenberg-Marquardt
    (its trust region starts at 100 |D x|) takes the same steps, so a mode whose
    Gauss-Newton path descends to round-off has the minimizer MINPACK reaches, to about
    1e-8 (MINPACK stops on the cost's relative change, which resolves x to sqrt(eps)). A
    mode where a full step raises the cost is where the two part: the problem can have two
    minima (a truss mode at 4 % scatter: LM's damped step kept the start's basin, the
    Gauss-Newton step jumped to the other), so that mode is solved by ``least_squares``
    as before, with the analytic Jacobian. The bootstrap solves this 36 modes x 31 times
    on the truss; the finite-difference LM took about 1 s of it.
    """
    v0 = np.array([_symmetric_gauge_closed_form(complex(lam[i]), b[i, pairs[0][0]],
                                                c[pairs[0][1], i])
                   for i in range(lam.size)], dtype=complex)
    if len(pairs) == 1:
        return v0
    # scale-free residuals (as the MINPACK call has them: the minimizer does not depend
    # on a per-mode scale, its stopping tests do)
    sq = np.sqrt(np.abs(lam))
    scale = np.max([np.abs(sq * b[:, j]) + np.abs(c[k]) / sq for j, k in pairs], axis=0)
    al, be = _symmetric_coefficients(lam, b, c, pairs)
    al, be = al / scale[:, None], be / scale[:, None]
    x = np.stack([np.log(np.abs(v0)), np.angle(v0)], axis=1)

    def parts(xx, rows):
        v = np.exp(xx[:, 0] + 1j * xx[:, 1])[:, None]
        return al[rows] * v, be[rows] / v

    av, bv = parts(x, slice(None))
    r = np.real(av + bv)
    cost = np.sum(r * r, axis=1)
    state = np.zeros(lam.size, dtype=int)  # 0 running, 1 converged, 2 to MINPACK
    for _ in range(_GN_MAX_ITER):
        idx = np.flatnonzero(state == 0)
        if idx.size == 0:
            break
        d = av[idx] - bv[idx]
        ja, jb = np.real(d), np.real(1j * d)
        g11, g12, g22 = np.sum(ja * ja, 1), np.sum(ja * jb, 1), np.sum(jb * jb, 1)
        ga, gb = np.sum(ja * r[idx], 1), np.sum(jb * r[idx], 1)
        det = g11 * g22 - g12**2
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            step = -np.stack([(g22 * ga - g12 * gb) / det, (g11 * gb - g12 * ga) / det],
                             axis=1)
            xn = x[idx] + step
            avn, bvn = parts(xn, idx)
            rn = np.real(avn + bvn)
            cn = np.sum(rn * rn, axis=1)
        finite = np.all(np.isfinite(step), axis=1) & np.isfinite(cn)
        size = np.max(np.abs(step), axis=1) / (1.0 + np.max(np.abs(x[idx]), axis=1))
        down = finite & (cn <= cost[idx])
        acc = idx[down]
        x[acc], av[acc], bv[acc], r[acc], cost[acc] = (xn[down], avn[down], bvn[down],
                                                       rn[down], cn[down])
        # converged: a step at round-off (taken or not: at the floor the cost is noise)
        state[idx[finite & (size <= 1e-12)]] = 1
        # a full step that raises the cost (beyond round-off): LM would damp it
        state[idx[~down & ~(finite & (size <= 1e-8))]] = 2
        state[idx[~down & finite & (size <= 1e-8)]] = 1
    out = np.exp(x[:, 0] + 1j * x[:, 1])
    for i in np.flatnonzero(state != 1):
        out[i] = _symmetric_gauge_lm(complex(lam[i]), b[i], c[:, i], pairs, complex(v0[i]),
                                     float(scale[i]))
    return out


def _symmetric_gauge_lm(lam: complex, b: np.ndarray, c: np.ndarray,
                        pairs: list[tuple[int, int]], v0: complex, scale: float) -> complex:
    """One mode's over-determined symmetric gauge by MINPACK's Levenberg-Marquardt with
    the analytic Jacobian (the fallback of :func:`_symmetric_gauges`)."""
    al, be = _symmetric_coefficients(np.array([lam]), b[None, :], c[:, None], pairs)
    al, be = al[0] / scale, be[0] / scale

    def fun(x):
        v = np.exp(x[0] + 1j * x[1])
        return np.real(al * v + be / v)

    def jac(x):
        v = np.exp(x[0] + 1j * x[1])
        d = al * v - be / v
        return np.stack([np.real(d), np.real(1j * d)], axis=1)

    sol = least_squares(fun, [np.log(abs(v0)), np.angle(v0)], jac=jac, method="lm",
                        xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return complex(np.exp(sol.x[0] + 1j * sol.x[1]))


def _input_phase_gauge(lam: complex, b: np.ndarray, c: np.ndarray, j: int, k: int) -> complex:
    # Minimize |Re(e^{jt} b)|^2 = |cos t Re b - sin t Im b|^2: smallest eigenvector.
    a, s = b.real, b.imag
    g = np.array([[a @ a, -a @ s], [-a @ s, s @ s]])
    _, vecs = np.linalg.eigh(g)
    theta = np.arctan2(vecs[1, 0], vecs[0, 0])
    e = np.exp(1j * theta)
    w = lam.imag
    # rho^2 * 2 Re(-conj(lam) e b_j) = (1/w) Re(j c_k conj(lam) / e)
    f2 = 2 * np.real(-np.conj(lam) * e * b[j])
    g2 = np.real(1j * c[k] * np.conj(lam) / e) / w
    rho2 = g2 / f2 if f2 != 0 else np.nan
    if not np.isfinite(rho2) or rho2 <= 0:
        raise IdentificationError(
            f"input-phase CBSI: the mode at {abs(lam) / 2 / np.pi:.4g} Hz cannot be "
            "mass-normalized at the collocated pair (rho^2 <= 0): check the pairing, or use "
            "gauge='symmetric'"
        )
    return complex(np.sqrt(rho2) * e)


def cbsi(
    realization: DiscreteRealization | ContinuousRealization | ComplexModes,
    collocated: dict[int, int],
    gauge: str = "symmetric",
) -> CbsiModel:
    """CBSI pseudo-normal modes of a realization (the paper's Eqs. 12-15).

    Parameters
    ----------
    realization : a discrete ZOH realization (e.g. from :func:`identification.era`; it is
        converted to continuous time), a continuous one, or its :class:`ComplexModes`.
        Outputs must be displacements.
    collocated : {input index: output index} of collocated force/displacement pairs; at
        least one is needed to mass-normalize the modes.
    gauge : "symmetric" or "input-phase".

    Returns
    -------
    CbsiModel with shapes omega2 (n,), xi (n,), phi_y (p, n), h2 (p, n), b1 (m, n),
    phi_u (m, n), modes in increasing ``omega2``.
    """
    if isinstance(realization, ComplexModes):
        modes = realization
    elif isinstance(realization, DiscreteRealization):
        modes = complex_modes_discrete(realization)
    elif isinstance(realization, ContinuousRealization):
        modes = complex_modes_continuous(realization)
    else:
        raise IdentificationError(
            "cbsi needs a DiscreteRealization (from era), a ContinuousRealization or "
            f"ComplexModes, got {type(realization).__name__}"
        )
    if gauge not in GAUGES:
        raise IdentificationError(f"gauge must be one of {GAUGES}, got {gauge!r}")
    p, m = modes.c.shape[0], modes.b.shape[1]
    if not collocated:
        raise IdentificationError(
            "CBSI needs at least one collocated input/output pair to mass-normalize the modes: "
            "pass collocated={input_index: output_index} for a force and a displacement "
            "sensor at the same DOF and direction"
        )
    if not isinstance(collocated, dict):
        raise IdentificationError(
            f"collocated must be a dict {{input index: output index}}, got {collocated!r}"
        )
    ins = index_list(list(collocated.keys()), "collocated input", m, "input")
    outs = index_list(list(collocated.values()), "collocated output", p, "output")
    pairs = [(int(j), int(k)) for j, k in zip(ins, outs, strict=True)]
    if modes.n_modes == 0:
        reasons = "; ".join(sorted({e.reason for e in modes.excluded})) or "no eigenvalues"
        raise IdentificationError(
            f"the realization has no underdamped complex modes ({reasons}): "
            "check the data and the ERA order"
        )
    check_collocated_pairs(modes.c, modes.b, modes.lam, pairs)
    n = modes.n_modes
    out = {k: np.zeros((dim, n)) for k, dim in (("b1", m), ("phi_u", m), ("phi_y", p), ("h2", p))}
    vs = np.zeros(n, dtype=complex)
    if gauge == "symmetric":
        v_all = _symmetric_gauges(np.asarray(modes.lam, dtype=complex), modes.b, modes.c, pairs)
    for i in range(n):
        lam, b, c = complex(modes.lam[i]), modes.b[i], modes.c[:, i]
        if gauge == "symmetric":
            v = complex(v_all[i])
        else:
            v = _input_phase_gauge(lam, b, c, *pairs[0])
        b1, phi_u, phi_y, h2 = _mode_shapes(lam, b, c, v)
        if phi_y[pairs[0][1]] < 0:
            v = -v
            b1, phi_u, phi_y, h2 = -b1, -phi_u, -phi_y, -h2
        vs[i] = v
        out["b1"][:, i], out["phi_u"][:, i], out["phi_y"][:, i], out["h2"][:, i] = (
            b1, phi_u, phi_y, h2)
    return CbsiModel(
        omega2=np.abs(modes.lam) ** 2,
        xi=-2 * modes.lam.real,
        phi_y=out["phi_y"],
        h2=out["h2"],
        b1=out["b1"],
        phi_u=out["phi_u"],
        lam=modes.lam.copy(),
        gauge=gauge,
        collocated=dict(pairs),
        d=modes.d.copy(),
        v=vs,
        excluded=modes.excluded,
    )
