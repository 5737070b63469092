"""Confidence weights of the damping correction's Eq. 22 solve (the paper's open problem).

The over-determined ``phi_y Vd = H2`` (Eq. 22) is solved column by column; each equation
can be weighted by the inverse variance of its residual (:func:`weighted_vd`), with the
variances from the bootstrap (``identification.uncertainty.ModalIntervals.weights``) or
from a first-order model of the measurement noise (:func:`first_order_weights`), and the
solved Vd can be shrunk by its own variance (:func:`shrink_vd`). docs/uncertainty.md
section 3 gives what each measured on the truss.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cbsi import CbsiModel
from .errors import IdentificationError


@dataclass(frozen=True)
class CorrectionWeights:
    """Confidence in the CBSI components the over-determined solve of Eq. 22 reads.

    Attributes
    ----------
    h2_var : (p, n) variance of each CBSI ``H2`` entry (output units x s)^2, e.g. the
        bootstrap's :attr:`identification.uncertainty.ModalIntervals.h2_var`.
    phi_y_var : (p, n) variance of each CBSI ``phi_y`` entry, or None (treated as exact).
    vd_var : (n, n) variance of each Vd entry (the bootstrap's ``ModalIntervals.vd_var``),
        or None; given, every solved Vd entry is shrunk by :func:`shrink_vd`.

    Equation ``phi_y[s] Vd[:, j] = H2[s, j]`` of Eq. 22 gets the weight
    ``1 / (h2_var[s, j] + sum_k Vd[k, j]^2 phi_y_var[s, k])``: the variance of its residual
    to first order (errors in both sides, Vd from the unweighted solve). Equal variances
    give the unweighted solution.
    """

    h2_var: np.ndarray
    phi_y_var: np.ndarray | None = None
    vd_var: np.ndarray | None = None


def shrink_vd(vd: np.ndarray, vd_var: np.ndarray) -> np.ndarray:
    """Each Vd entry scaled by its confidence ``vd^2 / (vd^2 + var)`` (the Wiener / James-Stein
    factor: the mean-square-optimal scaling of an estimate with that variance); an entry
    the noise cannot tell from zero goes to zero, a confident one is kept. Entries with a
    NaN variance are kept as they are."""
    v = np.where(np.isfinite(vd_var), np.maximum(vd_var, 0.0), 0.0)
    den = vd**2 + v
    return np.where(den > 0, vd * vd**2 / np.where(den > 0, den, 1.0), vd)


def weighted_vd(phi_y: np.ndarray, h2: np.ndarray, h2_var: np.ndarray,
                phi_y_var: np.ndarray | None = None) -> np.ndarray:
    """``Vd`` (n, n) of ``phi_y Vd = H2`` (l >= n) by inverse-variance weighted least squares.

    Parameters
    ----------
    phi_y, h2 : (l, n) CBSI shapes at the sensors and modes used.
    h2_var, phi_y_var : (l, n) their variances (see :class:`CorrectionWeights`).

    Each column of ``Vd`` is its own least-squares problem (column j reads only H2[:, j]),
    so each gets its own weights. The variances are floored at 1e-12 of their largest value
    so an entry estimated as exact cannot take all the weight.
    """
    vd0 = np.linalg.lstsq(phi_y, h2, rcond=None)[0]
    var = np.array(h2_var, dtype=float, copy=True)
    if phi_y_var is not None:
        var = var + np.asarray(phi_y_var, dtype=float) @ (vd0**2)
    if not np.all(np.isfinite(var)):
        raise IdentificationError(
            "the correction weights have non-finite variances: re-estimate them (e.g. more "
            "bootstrap replicates) or correct without weights"
        )
    top = float(np.max(var)) if var.size else 0.0
    if top <= 0.0:
        return vd0
    var = np.maximum(var, 1e-12 * top)
    out = np.empty_like(vd0)
    for j in range(h2.shape[1]):
        w = 1.0 / np.sqrt(var[:, j])
        out[:, j] = np.linalg.lstsq(phi_y * w[:, None], h2[:, j] * w, rcond=None)[0]
    return out


def first_order_weights(cb: CbsiModel, sigma: np.ndarray, dt: float) -> CorrectionWeights:
    """First-order variances of the CBSI ``H2`` and ``phi_y`` from the measurement noise.

    Parameters
    ----------
    cb : the CBSI model (symmetric gauge).
    sigma : (p, m) standard deviation of the noise on each Markov-parameter channel
        (output x input), e.g. :func:`identification.uncertainty.noise_level`; output units.
    dt : sample interval of those Markov parameters, s.

    Returns
    -------
    CorrectionWeights with ``h2_var`` and ``phi_y_var`` (p, n).

    Model: the modal output column ``c`` of mode i is, for fixed eigenvalue and input
    row ``b`` (continuous time), a linear least-squares fit of the pulse responses
    ``c exp(lam dt)^(k-1) b dt``, so to first order ``var c[s] = xi_i / (dt sum_j |b_j|^2 /
    sigma[s, j]^2)`` (the mode's energy ``|b dt|^2 / (1 - |exp(lam dt)|^2)`` over the channel
    noise, ``1 - |exp(lam dt)|^2 ~ xi dt``). CBSI takes ``H2 = -Re(j c / (omega v))`` and
    ``phi_y = Re(j c conj(lam) / (omega v))`` (the gauge ``v`` treated as exact), so
    ``var H2 = xi / (2 omega^2 dt sum_j |v b_j|^2 / sigma^2)`` and ``var phi_y = |lam|^2
    var H2``; ``v b`` is recovered from ``B1 = 2 Re(v b)``
    and ``phi_u = 2 Re(v lam b)``. No replicate noise enters the weights (the bootstrap's
    30-replicate variances scatter by about +-25 %). Ignored: the noise of the eigenvalue,
    of the gauge and the mixing of close modes.
    """
    sig = np.asarray(sigma, dtype=float)
    p, n = cb.phi_y.shape
    m = cb.b1.shape[0]
    if sig.shape != (p, m):
        raise IdentificationError(f"sigma has shape {sig.shape}, the CBSI model needs {(p, m)}")
    if not np.all(np.isfinite(sig)) or np.any(sig <= 0):
        raise IdentificationError("sigma must be finite and positive on every channel")
    w = cb.lam.imag
    zr = cb.b1 / 2.0  # Re(v b), (m, n)
    zi = (cb.lam.real * zr - cb.phi_u / 2.0) / w  # Im(v b) from phi_u = 2 Re(v lam b)
    energy = (zr**2 + zi**2).T @ (1.0 / sig.T**2)  # (n, p): sum_j |v b_j|^2 / sigma_sj^2
    with np.errstate(divide="ignore"):
        h2_var = (cb.xi / (2.0 * w**2 * dt))[None, :] / energy.T
    return CorrectionWeights(h2_var=h2_var, phi_y_var=h2_var * (np.abs(cb.lam) ** 2)[None, :])
