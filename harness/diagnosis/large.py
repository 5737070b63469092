"""The linear model of a large structure (more modes than the pulse start can hold, e.g. the
36-mode planar truss sensed at 18 outputs): every mode the identification finds, as a
second-order model fitted to the identified complex modes in the modal domain.

Why a separate route: the time-domain output-error fit of :func:`harness.diagnosis.fit.fit`
differentiates by finite differences, one simulation per linear parameter. With all 36 truss
modes and a full damping matrix (the truss' damping is strongly non-proportional: with Xi
held diagonal even the truth's modes misfit a clean 1 % record at NRMSE 0.054) that is 1350
parameters on 288,000 residuals: a dense Jacobian of 3 GB, and the 513-parameter version had
not finished one fit in 49 minutes. Here the residual is instead the mismatch of the model's
complex modes (its poles and its residues ``c b^T``) with the identified ones, each weighted
by the energy it would carry in the weighted time-domain residual of the record's pulse
tests: 36 x (2 + 2 x 18 x 2) real residuals, and a Jacobian whose columns come from one
eigen-decomposition each (:func:`_jacobian`: first-order eigen-perturbation, closed form).
On a clean truss record the identified complex modes predict the record at the noise (NRMSE
0.01009 at a floor of 0.01003, 1 % noise, seed 100), so a second-order model matching them
does too.
"""

from __future__ import annotations

import numpy as np

import identification as idn
from identification.levenberg_marquardt import from_residual
from identification.levenberg_marquardt import levenberg_marquardt as _levenberg_marquardt

from .model import ModalModel, state_matrices

#: a linear model with more parameters than this (:meth:`harness.diagnosis.fit.Layout.size`)
#: is not fitted in the time domain: a finite-difference Jacobian of it is out of reach
#: (the 3-DOF: 18, the 6-DOF chain: <= 150; the truss' 18-mode start: 513, all 36: 1350)
LARGE_PARAMS = 400


def mode_weights(lam: np.ndarray, W: np.ndarray, N: int, dt: float) -> tuple[np.ndarray,
                                                                               np.ndarray]:
    """(residue weight (n,), pole weight per unit residue (n,)) of complex modes ``lam``
    (rad/s) observed over ``N`` samples of ``dt`` s: the square roots of the energies of
    ``z^k`` and of ``k dt z^k`` (z = exp(lam dt)) over the record, so that a residue error
    dR and a pole error dlam weigh as the pulse-response errors they cause."""
    k = np.arange(N)[:, None]
    a2 = np.abs(np.exp(lam * dt))[None, :] ** (2 * k)
    e0 = np.sum(a2, axis=0)
    e1 = np.sum((k * dt) ** 2 * a2, axis=0)
    return np.sqrt(2 * e0), np.sqrt(2 * e1)


def complex_modes_of(mm: ModalModel) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                np.ndarray] | None:
    """(lam (n,), residues (n, p, m), V, Winv) of the oscillatory eigenvalues of ``mm``
    (Im > 0, sorted by |lam|), or None when the model has not ``n`` such pairs."""
    A, B = state_matrices(mm)
    C = np.hstack([mm.phi_y, np.zeros_like(mm.phi_y)])
    lam, V = np.linalg.eig(A)
    keep = np.flatnonzero(lam.imag > 0)
    if keep.size != mm.n:
        return None
    keep = keep[np.argsort(np.abs(lam[keep]))]
    try:
        Winv = np.linalg.inv(V)
    except np.linalg.LinAlgError:
        return None
    R = (C @ V[:, keep]).T[:, :, None] * (Winv[keep] @ B)[:, None, :]
    return lam[keep], R, V, Winv


def _jacobian(lay, v: np.ndarray, wl: np.ndarray, wR: np.ndarray) -> np.ndarray | None:
    """Jacobian of :func:`match_modes`' residual at ``v`` in closed form: first-order
    perturbation of the eigen-decomposition ``A V = V Lam`` (distinct eigenvalues).

    For ``dA``: ``G = V^-1 dA V``, ``dlam_i = G_ii``, ``dV = V F`` and ``d(V^-1) = -F V^-1``
    with ``F_ki = G_ki / (lam_i - lam_k)`` (``F_ii = 0``: a normalization the residues do
    not see). The residue ``R_i = (C v_i) (w_i B)`` then changes by
    ``(C V F)_i (w_i B) - (C v_i) (F V^-1 B)_i`` plus the direct ``dC``, ``dB`` terms. Every
    ``dA`` of omega2 or Xi is one or two outer products ``a b^T`` (one entry of A's velocity
    rows), so all columns come from a few matrix products."""
    mm = lay.unpack(v)
    n, p, m = lay.n, lay.p, lay.m
    A, B = state_matrices(mm)
    C = np.hstack([mm.phi_y, np.zeros_like(mm.phi_y)])
    lam_all, V = np.linalg.eig(A)
    keep = np.flatnonzero(lam_all.imag > 0)
    if keep.size != n:
        return None
    keep = keep[np.argsort(np.abs(lam_all[keep]))]
    Winv = np.linalg.inv(V)
    CV, WB = C @ V, Winv @ B  # (p, 2n), (2n, m)
    diff = lam_all[None, :] - lam_all[:, None]  # [k, i] = lam_i - lam_k
    with np.errstate(divide="ignore"):
        M = np.where(np.eye(2 * n, dtype=bool), 0.0, 1.0 / np.where(diff == 0, np.inf, diff))
    # M[k, i] = 1 / (lam_i - lam_k); rows i of F use M[i, k] = 1 / (lam_k - lam_i)
    iu = lay.xi_index()
    # the outer products a b^T of each omega2 / Xi parameter: (P, 2, 2n) each
    k_idx = np.arange(n)
    a_list = [-Winv[:, n + k_idx].T[:, None, :].repeat(2, axis=1)]
    b_list = [np.stack([V[k_idx, :], np.zeros((n, 2 * n))], axis=1)]
    r, c = iu
    a2 = np.stack([-Winv[:, n + r].T, -Winv[:, n + c].T], axis=1)
    b2 = np.stack([V[n + c, :], np.where((r != c)[:, None], V[n + r, :], 0.0)], axis=1)
    a_list.append(a2)
    b_list.append(b2)
    a = np.concatenate(a_list)  # (P, 2, 2n)
    b = np.concatenate(b_list)
    P1 = a.shape[0]
    dlam = np.zeros((P1, n), complex)
    dR = np.zeros((P1, n, p, m), complex)
    Mk = M[:, keep]  # (2n, n)
    for t in range(2):
        at, bt = a[:, t, :], b[:, t, :]  # (P, 2n)
        dlam += at[:, keep] * bt[:, keep]
        # (C V F)_i = b_i (C diag(a) M)_i
        cvf = np.einsum("pk,Pk,ki->Pip", CV, at, Mk) * bt[:, keep][:, :, None]
        # (F V^-1 B)_i = a_i (M diag(b) V^-1 B)_i
        fwb = np.einsum("ik,Pk,km->Pim", M[keep], bt, WB) * at[:, keep][:, :, None]
        dR += cvf[:, :, :, None] * WB[keep][None, :, None, :] \
            - CV[:, keep].T[None, :, :, None] * fwb[:, :, None, :]
    # shapes: phi_y[q, k] enters C (row q) and, at a tied input j, B (phi_u[j] = phi_y[q])
    free_u = [j for j in range(m) if j not in lay.tied]
    P2 = p * n + len(free_u) * n
    dR2 = np.zeros((P2, n, p, m), complex)
    Vk = V[:n][:, keep]  # (n, n): V[k, i]
    Wk = Winv[keep][:, n:]  # (n, n): Winv[i, n + k]
    for q in range(p):
        cols = q * n + np.arange(n)
        dR2[cols, :, q, :] += Vk[:, :, None] * WB[keep][None, :, :]
        for j, qq in lay.tied.items():
            if qq == q:
                dR2[cols, :, :, j] += (Wk.T[:, :, None] * CV[:, keep].T[None, :, :])
    for f, j in enumerate(free_u):
        cols = p * n + f * n + np.arange(n)
        dR2[cols, :, :, j] += Wk.T[:, :, None] * CV[:, keep].T[None, :, :]
    dlam = np.concatenate([dlam, np.zeros((P2, n), complex)])
    dR = np.concatenate([dR, dR2])
    de = np.concatenate([dlam * wl[None], (dR * wR[None]).reshape(len(dR), -1)], axis=1)
    return np.concatenate([de.real, de.imag], axis=1).T


def match_modes(mm0: ModalModel, lam_t: np.ndarray, R_t: np.ndarray, tied: dict[int, int],
                channel_weight: np.ndarray, N: int, dt: float, *,
                max_nfev: int = 60) -> ModalModel:
    """The second-order model nearest to ``target``'s complex modes, from ``mm0``.

    Parameters
    ----------
    mm0 : start (as many modes as ``target``; the CBSI model of them).
    lam_t, R_t : (n,) target poles (continuous time, rad/s) and (n, p, m) residues
        ``c b^T`` (displacement outputs per unit input) of the complex modes.
    tied : collocated input -> output index (the input's shape is that output's row).
    channel_weight : (p, m) weight of a unit response at output p to input j in the
        weighted time-domain residual (the root sum of squares over that input's tests of
        amplitude / channel RMS).
    N, dt : samples per test and the sample time, s (the energy of each mode's error).
    max_nfev : solver iterations (each one Jacobian).

    The residual per target mode i: ``(R_model - R_target) * channel_weight * w0_i`` and
    ``(lam_model - lam_target) * |R_target * channel_weight| * w1_i``
    (:func:`mode_weights`), real and imaginary parts. Xi is fitted full.
    """
    from .fit import Layout

    p, m = mm0.phi_y.shape[0], mm0.phi_u.shape[0]
    lay = Layout(mm0.n, p, m, dict(tied))
    lam_t, R_t = np.asarray(lam_t, complex), np.asarray(R_t, complex)
    w0, w1 = mode_weights(lam_t, channel_weight, N, dt)
    wR = w0[:, None, None] * channel_weight[None]
    wl = w1 * np.sqrt(np.sum(np.abs(R_t * channel_weight[None]) ** 2, axis=(1, 2)))
    n_res = 2 * (lam_t.size + R_t.size)
    cap = 1e6 * float(np.sqrt(np.sum(np.abs(R_t * wR) ** 2)))

    def fun(v):
        got = complex_modes_of(lay.unpack(v))
        if got is None or got[0].size != lam_t.size:
            return np.full(n_res, cap)
        lam, R = got[0], got[1]
        e = np.concatenate([((lam - lam_t) * wl), ((R - R_t) * wR).ravel()])
        out = np.concatenate([e.real, e.imag])
        return np.where(np.isfinite(out), out, cap)

    def jac(v):
        J = _jacobian(lay, v, wl, wR)
        if J is None or not np.all(np.isfinite(J)):
            return np.zeros((n_res, v.size))
        return J

    v, _, _ = _levenberg_marquardt(*from_residual(fun, jac), lay.pack(mm0), max_iter=max_nfev)
    return lay.unpack(v)


def levenberg_marquardt(fun, jac, v: np.ndarray, **kw):
    """:func:`identification.levenberg_marquardt.levenberg_marquardt`, which lived here,
    in either form this name has had.

    * ``levenberg_marquardt(evaluate, normal, v, *, max_iter, ...) -> (v, state,
      iterations)``: the routine itself (``evaluate(v) -> (cost, state)``,
      ``normal(v, state) -> (J^T J, J^T r)``; the form since the 2026-12-22 first session).
    * ``levenberg_marquardt(fun, jac, v, *, max_iter, ftol=1e-10, max_tries=12) -> (v,
      iterations)``: the form before, minimizing ``|fun(v)|^2`` with the Jacobian
      ``jac(v)`` (its steps are the routine's: damping 1e-3, /3 after a step taken, x4
      after one refused; a failed linear solve multiplies it by 4 too, where this form
      used 10).

    The two are told apart by ``fun(v)``, computed once: a (cost, state) tuple is the
    first form, a residual array the second.
    """
    first = fun(v)
    pending = [first]

    def once(x):
        # the routine's first call is at v: its value is the one computed here
        return pending.pop() if pending and x is v else fun(x)

    if isinstance(first, tuple):
        return _levenberg_marquardt(once, jac, v, **kw)
    v, _, it = _levenberg_marquardt(*from_residual(once, jac), v, **kw)
    return v, it


def split_groups(freq: np.ndarray, shapes: np.ndarray, strength: np.ndarray,
                 candidates: np.ndarray, tol: float, mac_min: float) -> list[list[int]]:
    """The modes ``candidates`` in groups of one split mode, strongest group first: each
    mode, strongest first, joins the first group whose head (its strongest mode) is within
    ``tol`` of its frequency (relative to the head's) and whose output shape it shares
    (:func:`identification.mac` >= ``mac_min``); otherwise it heads a new group.

    Parameters
    ----------
    freq : (n,) natural frequencies (any unit: ``tol`` is relative).
    shapes : (p, n) output shapes, real or complex.
    strength : (n,) amplitude of each mode (|c| |b|, or |phi_y| |phi_u|).
    candidates : indices of the modes to group.

    Returns
    -------
    Groups of indices, each its head first and the rest by decreasing strength. The one
    pairing rule of the large start (:func:`merge_split_modes`) and the pulse start's
    stabilization orders (:func:`harness.diagnosis.linear._merged_poles`).
    """
    order = candidates[np.argsort(-strength[candidates])]
    groups: list[list[int]] = []
    for i in order:
        for g in groups:
            j = g[0]
            if abs(freq[i] - freq[j]) <= tol * freq[j] and \
                    float(idn.mac(shapes[:, i], shapes[:, j])) >= mac_min:
                g.append(int(i))
                break
        else:
            groups.append([int(i)])
    return groups


def merge_split_modes(mm: ModalModel, *, tol: float = 0.01, mac: float = 0.98
                      ) -> tuple[ModalModel, tuple[tuple[float, float], ...]]:
    """(``mm`` with each split mode merged into its stronger copy, (frequency kept,
    frequency dropped) Hz of each merged pair).

    A nonlinearity splits a mode of a large model into two poles of one output shape: on
    the truss with a cubic spring at node7_y (k3 = 3e16, 1 %, seed 1) 4.0019 / 4.0035 Hz
    (shape MAC 0.994, the copy 7x weaker and damped 6x more) and 8.202 / 8.248 Hz (MAC
    1.000), and the held model then absorbs part of the spring. The truss' own close modes
    have other shapes (24.27 / 24.39 Hz: MAC 0.000) or lie further apart (65.6 / 66.9 Hz:
    MAC 0.83, 1.9 %), so the test is tighter than the pulse start's
    (``config.split_tol``, ``config.split_mac``): within ``tol`` in frequency and MAC of
    the output shapes >= ``mac``. The weaker mode (|phi_y| |phi_u| of its column) is
    dropped with its rows and columns of Xi; the fit that follows refits the rest."""
    w = np.sqrt(np.abs(mm.omega2))
    strength = np.linalg.norm(mm.phi_y, axis=0) * np.linalg.norm(mm.phi_u, axis=0)
    groups = split_groups(w, mm.phi_y, strength, np.arange(mm.n), tol, mac)
    keep = np.ones(mm.n, bool)
    merged = []
    for g in groups:
        for j in sorted(g[1:]):
            keep[j] = False
            merged.append((float(w[g[0]] / (2 * np.pi)), float(w[j] / (2 * np.pi))))
    if keep.all():
        return mm, ()
    k = np.flatnonzero(keep)
    return ModalModel(mm.omega2[k].copy(), mm.Xi[np.ix_(k, k)].copy(), mm.phi_y[:, k].copy(),
                      mm.phi_u[:, k].copy(), None if mm.residual is None else
                      mm.residual.copy(), mm.xi_diagonal), tuple(merged)


def _pole_regressors(lam: np.ndarray, u: np.ndarray, dt: float):
    """(Z (B, N, n, m) complex, S (B, N, n, m) complex): the ZOH-sampled responses
    ``z[k+1] = a z[k] + g u[k]`` (a = exp(lam dt), g = (a - 1) / lam) of each pole to each
    input of each test, and their derivatives d z / d lam (
    ``s[k+1] = a s[k] + dt a z[k] + g' u[k]``, g' = (dt a - g) / lam)."""
    import scipy.signal

    a = np.exp(lam * dt)
    g = (a - 1) / lam
    gp = (dt * a - g) / lam
    B, N, m = u.shape
    n = lam.size
    Z = np.zeros((B, N, n, m), complex)
    S = np.zeros((B, N, n, m), complex)
    for b in range(B):
        for j in range(m):
            uj = u[b, :, j]
            if not np.any(uj):
                continue
            for i in range(n):
                z = scipy.signal.lfilter([0.0, 1.0], [1.0, -a[i]], g[i] * uj)
                Z[b, :, i, j] = z
                S[b, :, i, j] = scipy.signal.lfilter([0.0, 1.0], [1.0, -a[i]],
                                                     dt * a[i] * z + gp[i] * uj)
    return Z, S


def vp_fit(y: np.ndarray, u: np.ndarray, weight: np.ndarray, dt: float, lam0: np.ndarray, *,
           max_iter: int = 8, rtol: float = 1e-6):
    """Output-error fit of a complex modal model ``y = sum_i 2 Re(R_i z_i)`` (``z_i`` the
    ZOH response of pole ``lam_i``, ``R_i`` (p, m) complex residues) to (B, N, p) pulse
    tests by variable projection: for given poles the residues are the weighted linear
    least-squares solution, output by output (``weight`` (B, 1, p)); the poles take
    Levenberg-Marquardt steps on the projected residual with Kaufman's Jacobian
    ``-P_perp dZ/dlam x`` (Golub & Pereyra 2003), formed from Gram matrices of the
    regressors per test (the weight is constant over a test's samples), never as a
    (B N p) x 2n matrix.

    Returns (lam (n,), residues (n, p, m), weighted SSE, iterations).
    """
    B, N, p = y.shape
    m = u.shape[-1]
    n = lam0.size
    K = 2 * n * m
    w2 = weight[:, 0, :] ** 2  # (B, p)
    yy = np.sum(y**2, axis=1)  # (B, p)

    def grams(lam, want_s=True):
        Z, S = _pole_regressors(lam, u, dt)
        # real regressors: 2 Re(R z) = [2 Re z, -2 Im z] . [Re R, Im R]
        X = np.concatenate([2 * Z.real, -2 * Z.imag], axis=-1).reshape(B, N, K)
        Xt = X.transpose(0, 2, 1)
        gzz, gzy = Xt @ X, Xt @ y
        out = {"gzz": gzz, "gzy": gzy}
        if want_s:
            # d/dsigma = d/dlam, d/domega = j d/dlam: per mode [sigma cols | omega cols]
            Ss = np.concatenate([2 * S.real, -2 * S.imag], axis=-1)  # (B, N, n, 2m)
            So = np.concatenate([-2 * S.imag, -2 * S.real], axis=-1)
            D = np.stack([Ss, So], axis=3).reshape(B, N, 2 * K)  # (i, type, j, ri)
            Dt = D.transpose(0, 2, 1)
            out.update(gzs=Xt @ D, gss=Dt @ D, gsy=Dt @ y)
        return out

    def solve(G):
        xs, sse = np.zeros((p, K)), 0.0
        for q in range(p):
            A = np.einsum("b,bkl->kl", w2[:, q], G["gzz"])
            rhs = w2[:, q] @ G["gzy"][:, :, q]
            A = A + 1e-12 * np.trace(A) / K * np.eye(K)
            x = np.linalg.solve(A, rhs)
            xs[q] = x
            sse += float(w2[:, q] @ yy[:, q] - 2 * x @ rhs + x @ A @ x)
        return xs, sse

    def as_imr(xs):
        # X's columns are (i, ri, j): mode, real/imaginary part, input
        return xs.reshape(p, n, 2, m)

    def pack(lam):
        return np.column_stack([lam.real, lam.imag]).ravel()

    def unpack(v):
        return v[0::2] + 1j * v[1::2]

    def evaluate(v):
        G = grams(unpack(v), True)
        xs, sse = solve(G)
        return sse, (G, xs, sse)

    def normal(v, state):
        G, xs, _ = state
        c = as_imr(xs)  # (p, n, m, 2)
        H = np.zeros((2 * n, 2 * n))
        g = np.zeros(2 * n)
        for q in range(p):
            # D's columns are (i, t, ri, j): mode, sigma/omega, part, input
            Cq = np.zeros((n, 2, 2, m, n, 2))
            for t in range(2):
                Cq[np.arange(n), t, :, :, np.arange(n), t] = c[q]
            Cq = Cq.reshape(2 * K, 2 * n)
            xq = xs[q]
            A = np.einsum("b,bkl->kl", w2[:, q], G["gzz"])
            A = A + 1e-12 * np.trace(A) / K * np.eye(K)
            ZD = np.einsum("b,bkl->kl", w2[:, q], G["gzs"]) @ Cq  # (K, 2n)
            DD = Cq.T @ np.einsum("b,bkl->kl", w2[:, q], G["gss"]) @ Cq
            H += DD - ZD.T @ np.linalg.solve(A, ZD)
            g += Cq.T @ (w2[:, q] @ G["gsy"][:, :, q]) - ZD.T @ xq
        # g is minus the gradient's half (the projected residual's correlation with the
        # pole derivatives): the routine's g is the gradient's
        return H, -g

    def stable(v):
        lam = unpack(v)
        return bool(np.all(lam.real < 0) and np.all(lam.imag > 0))

    v, (_, xs, sse), it = _levenberg_marquardt(evaluate, normal,
                                               pack(np.asarray(lam0, complex)),
                                               max_iter=max_iter, ftol=rtol, max_tries=10,
                                               down=10.0, up=10.0, feasible=stable)
    lam = unpack(v)
    c = as_imr(xs)
    R = np.transpose(c[:, :, 0] + 1j * c[:, :, 1], (1, 0, 2))  # (n, p, m)
    return lam, R, sse, it


def supported(d) -> bool:
    """Whether :func:`fit_linear` can fit ``d``: pulse-type tests (the whole record scored,
    no band), the input held over each sample, displacement outputs."""
    return (d.noise_var is None and d.lines is None and d.start == 0 and d.hold == "zoh"
            and d.quantity == "displacement")


def channel_weights(d) -> np.ndarray:
    """(p, m) weight of a unit residue at output p for input j in the weighted residual:
    the root sum of squares over the tests of (peak |u_j|) x (1 / channel RMS)."""
    peak = np.max(np.abs(d.u), axis=1)  # (B, m)
    return np.sqrt(np.einsum("bj,bp->pj", peak**2, d.weight[:, 0, :] ** 2))


def fit_linear(d, mm: ModalModel, *, vp_iter: int = 4, match_iter: int = 60) -> ModalModel:
    """The linear model of a large structure fitted to pulse record ``d`` (:func:`supported`)
    from ``mm``: its complex modes refitted to the record by variable projection
    (:func:`vp_fit`: the poles from ``mm``'s, the residues the exact weighted least-squares
    ones), then the second-order model matched to them (:func:`match_modes`, from ``mm``).

    Measured on a clean truss record (36 modes, 18 outputs, 1 % noise, seed 100): the ERA
    modes predict it at NRMSE 0.01009 with Ljung-Box p 1e-13 (the residues are off); with
    the residues of the projection 0.00997, p 0.19; the second-order model matched to them
    0.01001, p 0.085 (floor 0.01003): consistent with noise.
    """
    got = complex_modes_of(mm)
    if got is None:
        raise ValueError("the linear model has a mode that is not an underdamped "
                         "oscillation; its complex modes cannot start the fit")
    lam, R, _, _ = vp_fit(d.y, d.u, d.weight, d.dt, got[0], max_iter=vp_iter)
    return match_modes(mm, lam, R, d.tied, channel_weights(d), d.y.shape[1], d.dt,
                       max_nfev=match_iter)


def fit_with_effects(d, mm: ModalModel, effects, fit_held, *, cycles: int = 8,
                     rtol: float = 0.005, match_iter: int = 10):
    """The linear model of a large structure refitted with effects (the joint fit of a
    structural candidate): block-coordinate descent between the effects with the linear
    model held (``fit_held(d, mm, effects) -> Fit``) and the linear model alone, fitted by
    :func:`fit_linear` to the record with the effects' contribution (their simulation
    minus the linear one, at the current model) taken out. At most ``cycles`` cycles; stops
    when a cycle lowers the weighted SSE by less than ``rtol`` of it (or not at all).
    Returns the :class:`harness.diagnosis.fit.Fit` of the last cycle that lowered it.

    Why not a joint Jacobian: the linear part has 1350 parameters (36 modes, full Xi), and
    a finite-difference column is one nonlinear simulation (about 1 s on the truss). Held,
    a cubic spring at node7_y (k3 = 3e16, 1 %, seed 1) fits at k3 1.38e16 and removes 40 %
    of the residual energy (the linear model absorbed the rest); over four cycles k3 goes
    2.10, 2.49, 2.72, 2.84e16 and the residual 0.0146, 0.0117, 0.0106, 0.0102 (floor
    0.0100), about 35 s of CPU per cycle."""
    from dataclasses import replace

    from .simulate import simulate_model

    trial = fit_held(d, mm, effects)
    for _ in range(cycles):
        with np.errstate(all="ignore"):
            delta = (simulate_model(mm, trial.effects, d.u, d.dt, d.quantity, hold=d.hold)
                     - simulate_model(mm, (), d.u, d.dt, d.quantity, hold=d.hold))
        if not np.all(np.isfinite(delta)):
            break
        mm2 = fit_linear(replace(d, y=d.y - delta), mm, vp_iter=3, match_iter=match_iter)
        nxt = fit_held(d, mm2, trial.effects)
        if not nxt.sse < trial.sse:
            break
        done = trial.sse - nxt.sse <= rtol * trial.sse
        trial, mm = nxt, mm2
        if done:
            break
    return trial


__all__ = ["LARGE_PARAMS", "channel_weights", "complex_modes_of", "fit_linear",
           "fit_with_effects", "levenberg_marquardt", "match_modes", "merge_split_modes",
           "mode_weights", "split_groups", "supported", "vp_fit"]
