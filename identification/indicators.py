"""Mode indicators and the paper's baseline: MAC, MPC, EMAC, the "standard technique" real
mode, and the choice of the modal subset to correct from MPC."""

from __future__ import annotations

import numpy as np

from ._validate import complex_array
from .era import EraResult
from .errors import IdentificationError
from .modal import ComplexModes


def mac(a: np.ndarray, b: np.ndarray) -> np.ndarray | float:
    """Modal assurance criterion ``|a^H b|^2 / ((a^H a)(b^H b))`` (Ewins 1984).

    Parameters
    ----------
    a : (p,) or (p, na) mode shapes (real or complex), one per column.
    b : (p,) or (p, nb) mode shapes.

    Returns
    -------
    float for two vectors, else the (na, nb) MAC matrix, each entry in [0, 1].
    """
    av = complex_array(a, "a")
    bv = complex_array(b, "b")
    vec = av.ndim == 1 and bv.ndim == 1
    a2 = av.reshape(av.shape[0], -1)
    b2 = bv.reshape(bv.shape[0], -1)
    if a2.shape[0] != b2.shape[0]:
        raise IdentificationError(
            f"mac: the shapes have {a2.shape[0]} and {b2.shape[0]} components: "
            "compare shapes at the same sensors"
        )
    na = np.sum(np.abs(a2) ** 2, axis=0)
    nb = np.sum(np.abs(b2) ** 2, axis=0)
    if np.any(na == 0) or np.any(nb == 0):
        raise IdentificationError("mac: a mode shape is all zeros")
    m = np.abs(a2.conj().T @ b2) ** 2 / np.outer(na, nb)
    m = np.clip(m, 0.0, 1.0)
    return float(m[0, 0]) if vec else m


def mpc(psi: np.ndarray) -> np.ndarray | float:
    """Modal phase collinearity (Pappa, Elliott & Schenk 1993), 1 for a real (mono-phase)
    mode, 0 for a circular one.

    With ``Sxx = Re.Re``, ``Syy = Im.Im``, ``Sxy = Re.Im`` and ``l1 >= l2`` the eigenvalues
    of ``[[Sxx, Sxy], [Sxy, Syy]]``: ``MPC = ((l1 - l2) / (l1 + l2))^2``. It is invariant to
    the scale and phase of ``psi``.

    Parameters
    ----------
    psi : (p,) complex mode shape, or (p, n) one per column.
    """
    z = complex_array(psi, "psi")
    vec = z.ndim == 1
    z2 = z.reshape(z.shape[0], -1)
    re, im = z2.real, z2.imag
    sxx = np.sum(re * re, axis=0)
    syy = np.sum(im * im, axis=0)
    sxy = np.sum(re * im, axis=0)
    tot = sxx + syy
    if np.any(tot == 0):
        raise IdentificationError("mpc: a mode shape is all zeros")
    # (l1 - l2)^2 = (sxx - syy)^2 + 4 sxy^2 without forming the eigenvalues.
    out = ((sxx - syy) ** 2 + 4 * sxy**2) / tot**2
    return float(out[0]) if vec else out


def standard_real_mode(psi: np.ndarray, reference: int | None = None) -> np.ndarray:
    """The paper's "standard technique": real mode from a complex one (docs/method.md, section 7).

    Each component keeps its magnitude; its sign comes from rounding its phase, relative
    to the reference component (default: the largest), to 0 or pi.

    Parameters
    ----------
    psi : (p,) or (p, n) complex shapes.
    reference : component whose phase is the reference; default the largest per mode.
    """
    z = complex_array(psi, "psi")
    vec = z.ndim == 1
    z2 = z.reshape(z.shape[0], -1)
    ref = np.argmax(np.abs(z2), axis=0) if reference is None else np.full(z2.shape[1], reference)
    phase = np.angle(z2 / z2[ref, np.arange(z2.shape[1])])
    sign = np.where(np.abs(phase) <= np.pi / 2, 1.0, -1.0)
    out = np.abs(z2) * sign
    return out[:, 0] if vec else out


def emac(r: EraResult, modes: ComplexModes, decay_floor: float = 1e-3) -> np.ndarray:
    """Extended modal amplitude coherence (Pappa, Elliott & Schenk 1993), per mode, in [0, 1].

    A physical mode identified by ERA propagates consistently through the Hankel matrix:
    its shape in block row k of the observability matrix equals its first-row shape times
    ``z^k``, and likewise for the controllability matrix. The original compares the last
    block row/column; with a long Hankel a well-damped mode has decayed to round-off
    there, so the comparison is made at the last block where ``|z|^k >= decay_floor``.
    For each component the amplitude ratio (<= 1) times a phase weight
    ``max(0, 1 - |phase error| / (pi/4))`` is averaged with weights ``|shape|^2``;
    EMAC = output EMAC x input EMAC. Exact data give 1; noise modes score low.

    Parameters
    ----------
    r : the ERA result (it carries the observability and controllability matrices).
    modes : the complex modes of ``r`` (from :func:`identification.complex_modes_discrete`).
    decay_floor : smallest decay ``|z|^k`` at which a mode is compared.

    Returns
    -------
    (n_modes,) EMAC per mode, in the order of ``modes``.
    """
    if r.observability.size == 0:
        raise IdentificationError("emac needs an EraResult from identification.era")
    z, W = np.linalg.eig(r.A)
    Winv = np.linalg.inv(W)
    lam_all = np.log(z.astype(complex)) / r.dt
    lam = np.asarray(modes.lam)
    if lam.size == 0:
        return np.zeros(0)
    # The eigenvalue of each mode (nearest: modes come from the same A).
    k = np.argmin(np.abs(lam_all[:, None] - lam[None, :]), axis=0)
    return emac_from_eig(r, z, W, Winv, k, decay_floor)


def emac_from_eig(
    r: EraResult, z: np.ndarray, W: np.ndarray, Winv: np.ndarray, which: np.ndarray,
    decay_floor: float = 1e-3,
) -> np.ndarray:
    """EMAC (see :func:`emac`) of the eigenvectors ``which`` of an eigendecomposition
    ``A = W diag(z) Winv`` of ``r.A`` already computed, all modes at once.

    Parameters
    ----------
    r : the ERA result (observability and controllability matrices).
    z, W, Winv : eigenvalues, right eigenvectors and their inverse.
    which : (n,) indices of the eigenvalues to score.
    decay_floor : as for :func:`emac`.
    """
    p, m = r.C.shape[0], r.B.shape[1]
    which = np.asarray(which, dtype=int)
    zk = z[which]
    n_rows, n_cols = r.observability.shape[0] // p, r.controllability.shape[1] // m
    decay = np.abs(zk)
    inside = (decay > 0) & (decay < 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        reach_f = np.log(decay_floor) / np.log(np.where(inside, decay, 0.5))
    # As int() in the per-mode form: truncation of a positive number.
    reach = np.where(inside, np.floor(reach_f), 10**9).astype(np.int64)
    kr = np.minimum(n_rows - 1, reach)
    kc = np.minimum(n_cols - 1, reach)
    # Only block 0 and block k of each mode are read: (p, order) and (order, m) slices,
    # not the whole (rows p, order) x (order, n) products.
    order = r.A.shape[0]
    obs_b = r.observability.reshape(n_rows, p, order)
    ctrl_b = r.controllability.reshape(order, n_cols, m)
    w = W[:, which]  # (order, n)
    wi = Winv[which]  # (n, order)
    out_a = np.einsum("npo,on->np", obs_b[kr], w)  # block kr: c z^kr
    out_p = (obs_b[0] @ w).T * (zk**kr)[:, None]
    in_a = np.einsum("no,onm->nm", wi, ctrl_b[:, kc, :])  # block kc: b z^kc
    in_p = (wi @ ctrl_b[:, 0, :]) * (zk**kc)[:, None]
    return _coherence(out_a, out_p) * _coherence(in_a, in_p)


def _coherence(actual: np.ndarray, predicted: np.ndarray) -> np.ndarray:
    """Row-wise amplitude-and-phase coherence of (n, q) arrays, in [0, 1]."""
    amp_a, amp_p = np.abs(actual), np.abs(predicted)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where((amp_a > 0) & (amp_p > 0), np.minimum(amp_a / amp_p, amp_p / amp_a), 0.0)
        dphi = np.abs(np.angle(actual / predicted))
    weight = np.clip(1 - np.nan_to_num(dphi, nan=np.pi) / (np.pi / 4), 0.0, 1.0)
    w = amp_p**2
    tot = w.sum(axis=1)
    num = np.sum(ratio * weight * w, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(tot > 0, num / np.where(tot > 0, tot, 1.0), 0.0)


def select_modes_by_mpc(
    mpc_values: np.ndarray, count: int | None = None, threshold: float | None = None
) -> np.ndarray:
    """The modal subset to correct: the most complex modes by MPC (the paper's Table 1).

    Parameters
    ----------
    mpc_values : (n,) MPC of each mode.
    count : take the ``count`` modes of lowest MPC (the paper's "12 modes").
    threshold : or take every mode with MPC below ``threshold``.
    Exactly one of ``count`` and ``threshold`` is given.

    Returns
    -------
    Sorted mode indices.
    """
    v = np.asarray(mpc_values, dtype=float)
    if (count is None) == (threshold is None):
        raise IdentificationError("select_modes_by_mpc: give exactly one of count and threshold")
    if count is not None:
        if not 1 <= count <= v.size:
            raise IdentificationError(f"count must be in 1..{v.size}, got {count}")
        return np.sort(np.argsort(v, kind="stable")[:count])
    sel = np.flatnonzero(v < threshold)
    return sel
