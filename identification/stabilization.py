"""Stabilization diagram of ERA and a data-only choice of the physical modes.

ERA is run at a series of model orders; a pole is *stable* at an order when the previous
order has a pole of nearly the same natural frequency, damping ratio and mode shape
(Peeters & De Roeck 2001; Pappa, Elliott & Schenk 1993 for the consistent-mode indicators).
Physical modes persist over many orders, noise poles wander: the physical modes are the
chains of poles stable over several consecutive orders.

Every order is realized from ONE leading SVD of H(0) at the largest order: the balanced
realization of order r uses the first r singular triplets, and ``U_r^T H(1) V_r`` is the
leading (r, r) block of ``U^T H(1) V`` at the largest order (Juang & Pappa 1985, Eqs.
20-26), so the whole diagram costs one SVD plus one small eigenproblem per order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ._validate import positive_float
from .era import (
    EraResult,
    HankelFactorization,
    MarkovHankel,
    _check_markov,
    _default_blocks,
    factorization_from_svd,
    leading_svd,
)
from .errors import IdentificationError
from .indicators import emac_from_eig, mpc
from .modal import ComplexModes, _eig_modes, _select_modes


@dataclass(frozen=True)
class StabilizationOrder:
    """The poles of one model order and their stability against the previous order.

    Attributes
    ----------
    order : state dimension (twice the number of complex-mode pairs at most).
    modes : the complex modes of the realization (continuous time, by frequency).
    frequency : (n,) undamped natural frequencies ``|lam| / 2 pi``, Hz.
    damping : (n,) damping ratios ``-Re(lam) / |lam|``.
    mpc : (n,) modal phase collinearity of the output shapes (1 = real mode).
    emac : (n,) extended modal amplitude coherence (1 = consistent over the Hankel).
    previous : (n,) index of the matched pole at the previous order, -1 for none.
    stable_frequency, stable_damping, stable_shape : (n,) bool, each criterion against
        the matched pole (all False at the first order).
    """

    order: int
    modes: ComplexModes
    frequency: np.ndarray
    damping: np.ndarray
    mpc: np.ndarray
    emac: np.ndarray
    previous: np.ndarray
    stable_frequency: np.ndarray
    stable_damping: np.ndarray
    stable_shape: np.ndarray

    @property
    def stable(self) -> np.ndarray:
        """(n,) bool: stable in frequency, damping and shape."""
        return self.stable_frequency & self.stable_damping & self.stable_shape


@dataclass(frozen=True)
class StabilizationDiagram:
    """ERA poles over model orders.

    Attributes
    ----------
    levels : one :class:`StabilizationOrder` per realized order, increasing.
    skipped : (order, reason) of the orders asked for but not realized: a zero singular
        value, or a realization whose eigenvectors are (nearly) defective.
    dt : sampling interval, s.
    singular_values : the Hankel singular values of the one SVD.
    suggested_order : :func:`identification.suggest_order` on them.
    rows, cols, svd_method : the Hankel and the SVD used.
    freq_tol, damp_tol, mac_tol : the stability criteria (relative frequency change,
        relative damping change, 1 - MAC).
    """

    levels: tuple[StabilizationOrder, ...]
    skipped: tuple[tuple[int, str], ...]
    dt: float
    singular_values: np.ndarray
    suggested_order: int
    rows: int
    cols: int
    svd_method: str
    freq_tol: float
    damp_tol: float
    mac_tol: float

    @property
    def orders(self) -> tuple[int, ...]:
        return tuple(lv.order for lv in self.levels)

    def at(self, order: int) -> StabilizationOrder:
        """The level of model order ``order``."""
        for lv in self.levels:
            if lv.order == order:
                return lv
        raise IdentificationError(
            f"order {order} is not in the diagram (realized orders: {list(self.orders)})"
        )


def _check_orders(orders: object) -> list[int]:
    try:
        arr = np.atleast_1d(np.asarray(orders))
    except (TypeError, ValueError):
        arr = np.zeros(0)
    if arr.size == 0 or not np.issubdtype(arr.dtype, np.integer) or np.any(arr < 1):
        raise IdentificationError(
            f"orders must be a non-empty sequence of positive integers, got {orders!r}"
        )
    return sorted({int(o) for o in arr})


def _paired_mac(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """MAC of column i of ``a`` with column i of ``b`` (Ewins 1984), as
    :func:`identification.mac` but for matched pairs only."""
    num = np.abs(np.sum(a.conj() * b, axis=0)) ** 2
    den = np.sum(np.abs(a) ** 2, axis=0) * np.sum(np.abs(b) ** 2, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0, num / den, 0.0)


def _match(
    cur: ComplexModes, f: np.ndarray, z: np.ndarray, prev: StabilizationOrder | None,
    freq_tol: float, damp_tol: float, mac_tol: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Match each pole to the previous order's pole nearest in frequency, one to one.

    When two poles pick the same previous pole only the nearer keeps the match: a chain
    of stable poles then follows one mode.
    """
    n = f.size
    none = np.zeros(n, dtype=bool)
    if prev is None or n == 0 or prev.frequency.size == 0:
        return np.full(n, -1), none, none.copy(), none.copy()
    dist = np.abs(f[:, None] - prev.frequency[None, :]) / f[:, None]
    j = np.argmin(dist, axis=1)
    d = dist[np.arange(n), j]
    # per previous pole, the nearest of its rivals (the lowest index among equals) keeps
    # it: sorted by (previous pole, distance, index), the first of each run wins
    by = np.lexsort((np.arange(n), d, j))
    first = np.ones(n, dtype=bool)
    first[1:] = j[by[1:]] != j[by[:-1]]
    keep = np.zeros(n, dtype=bool)
    keep[by[first]] = True
    previous = np.where(keep, j, -1)
    ok_f = keep & (d <= freq_tol)
    zp = prev.damping[j]
    ok_d = keep & (np.abs(z - zp) <= damp_tol * np.abs(zp))
    ok_s = keep & (1.0 - _paired_mac(cur.c, prev.modes.c[:, j]) <= mac_tol)
    return previous, ok_f, ok_d, ok_s


def stabilization(
    markov: np.ndarray,
    dt: float,
    orders: Sequence[int],
    rows: int | None = None,
    cols: int | None = None,
    freq_tol: float = 0.01,
    damp_tol: float = 0.05,
    mac_tol: float = 0.02,
    seed: int = 0,
) -> StabilizationDiagram:
    """ERA stabilization diagram over ``orders`` from one SVD.

    Parameters
    ----------
    markov : (N, p, m) Markov parameters (``markov[0]`` the direct term), output units
        per input unit, as for :func:`identification.era`.
    dt : sampling interval, s.
    orders : model orders (state dimensions) to realize; sorted and made unique. Orders
        beyond the numerical rank of H(0) are realized too (on exact data the extra
        states carry round-off: their poles are not stable, the physical poles are
        unchanged to ~1e-14); orders that cannot be realized are listed in ``skipped``.
    rows, cols : block rows/columns of H(0); default as :func:`identification.era` for the
        largest order.
    freq_tol : a pole is stable in frequency when ``|f - f_prev| <= freq_tol * f``.
    damp_tol : stable in damping when ``|zeta - zeta_prev| <= damp_tol * zeta_prev``.
    mac_tol : stable in shape when ``1 - MAC(c, c_prev) <= mac_tol`` (output shapes).
    seed : seed of the randomized SVD.

    Returns
    -------
    StabilizationDiagram with one level per realized order.

    Notes
    -----
    At every order the realization is exactly the one :func:`identification.era` returns
    for that order when its SVD is the thin one; with the randomized SVD (large H(0)) the
    triplets are those of the largest order, an equally accurate basis.
    """
    y, dt = _check_markov(markov, dt)
    n_markov, p, m = y.shape
    wanted = _check_orders(orders)
    tols = [positive_float(v, name) for v, name in
            ((freq_tol, "freq_tol"), (damp_tol, "damp_tol"), (mac_tol, "mac_tol"))]
    kmax = wanted[-1]
    if rows is None or cols is None:
        r0, c0 = _default_blocks(n_markov, p, m, max(kmax, 2))
        rows = r0 if rows is None else rows
        cols = c0 if cols is None else cols
    if not all(isinstance(v, (int, np.integer)) and v >= 1 for v in (rows, cols)):
        raise IdentificationError(
            f"rows and cols must be positive integers, got {rows!r}, {cols!r}"
        )
    rows, cols = int(rows), int(cols)
    if rows + cols + 1 > n_markov:
        raise IdentificationError(
            f"a {rows} x {cols} block Hankel and its shift need {rows + cols + 1} Markov "
            f"parameters, got {n_markov}: use fewer block rows/columns"
        )
    h0 = MarkovHankel(y, rows, cols)
    if kmax > min(h0.shape):
        raise IdentificationError(
            f"order {kmax} exceeds the rank a {h0.shape[0]} x {h0.shape[1]} Hankel can have: "
            "use more block rows/columns or lower orders"
        )
    svd = leading_svd(h0, kmax, seed=seed)
    fac = factorization_from_svd(y, dt, rows, cols, svd, states=kmax)
    return diagram_from_factorization(fac, wanted, *tols)


def _modes_and_emac(r: EraResult, pair_tol: float = 1e-6) -> tuple[ComplexModes, np.ndarray]:
    """:func:`identification.complex_modes_discrete` of ``r`` and the EMAC of its modes from
    one eigendecomposition of A (EMAC reads the same eigenvectors)."""
    z, W, Winv = _eig_modes(r.A)
    bd = Winv @ r.B
    c = r.C @ W
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = np.log(z.astype(complex)) / r.dt
    gain = np.where(np.abs(z - 1) > 0, lam / (z - 1), 1.0)
    modes = _select_modes(z, lam, gain[:, None] * bd, c, np.asarray(r.D, dtype=float), pair_tol)
    if modes.n_modes == 0:
        return modes, np.zeros(0)
    which = np.argmin(np.abs(lam[:, None] - modes.lam[None, :]), axis=0)
    return modes, emac_from_eig(r, z, W, Winv, which)


def _nested_realizations(fac: HankelFactorization, top: int):
    """``order -> fac.realization_unchecked(order)`` for orders up to ``top``, equal to it
    entry for entry, with the observability ``U S^1/2`` and controllability ``S^1/2 V^T``
    matrices formed once at ``top`` and each order's as a view of their leading columns /
    rows (Juang & Pappa 1985, Eqs. 20-26: the order-r matrices are the first r columns /
    rows), instead of two (rows p, r) and (r, cols m) copies per order."""
    _, p, m = fac.markov.shape
    sq = np.sqrt(fac.svd.s[:top])
    obs = fac.svd.U[:, :top] * sq[None, :]
    ctrl = sq[:, None] * fac.svd.Vt[:top]

    def realize(order: int) -> EraResult:
        sr = sq[:order]
        return EraResult(
            A=fac.g[:order, :order] / sr[:, None] / sr[None, :], B=ctrl[:order, :m].copy(),
            C=obs[:p, :order].copy(), D=fac.markov[0].copy(), dt=fac.dt,
            singular_values=fac.svd.s.copy(), suggested_order=fac.suggested_order,
            rows=fac.rows, cols=fac.cols, svd_method=fac.svd.method,
            observability=obs[:, :order], controllability=ctrl[:order],
        )
    return realize


def diagram_from_factorization(
    fac: HankelFactorization,
    orders: Sequence[int],
    freq_tol: float = 0.01,
    damp_tol: float = 0.05,
    mac_tol: float = 0.02,
) -> StabilizationDiagram:
    """The stabilization diagram over ``orders`` from a factorization already computed
    (see :func:`stabilization` for the criteria): no SVD at all. Orders above
    ``fac.n_states`` are an error."""
    wanted = _check_orders(orders)
    tols = [positive_float(v, name) for v, name in
            ((freq_tol, "freq_tol"), (damp_tol, "damp_tol"), (mac_tol, "mac_tol"))]
    if wanted[-1] > fac.n_states:
        raise IdentificationError(
            f"order {wanted[-1]} exceeds the {fac.n_states} states of the factorization: "
            "factorize with more states or ask for lower orders"
        )
    s = fac.svd.s
    levels: list[StabilizationOrder] = []
    skipped: list[tuple[int, str]] = []
    prev: StabilizationOrder | None = None
    realize = _nested_realizations(fac, wanted[-1])
    for order in wanted:
        if not s[order - 1] > 0:
            skipped.append((order, f"singular value {order} is zero: H(0) has lower rank"))
            continue
        r = realize(order)
        try:
            modes, lv_emac = _modes_and_emac(r)
        except IdentificationError as exc:
            skipped.append((order, str(exc)))
            continue
        f = modes.natural_frequency / (2 * np.pi)
        z = modes.damping_ratio
        n = modes.n_modes
        lv_mpc = np.atleast_1d(np.asarray(mpc(modes.c), dtype=float)) if n else np.zeros(0)
        previous, ok_f, ok_d, ok_s = _match(modes, f, z, prev, *tols)
        prev = StabilizationOrder(
            order=order, modes=modes, frequency=f, damping=z, mpc=lv_mpc, emac=lv_emac,
            previous=previous, stable_frequency=ok_f, stable_damping=ok_d, stable_shape=ok_s,
        )
        levels.append(prev)
    if not levels:
        raise IdentificationError(
            f"no order could be realized: {skipped[0][1]} (order {skipped[0][0]})"
        )
    return StabilizationDiagram(
        levels=tuple(levels), skipped=tuple(skipped), dt=fac.dt, singular_values=s.copy(),
        suggested_order=fac.suggested_order, rows=fac.rows, cols=fac.cols,
        svd_method=fac.svd.method, freq_tol=tols[0], damp_tol=tols[1], mac_tol=tols[2],
    )


@dataclass(frozen=True)
class PhysicalModes:
    """The modes a stabilization diagram shows as physical, at one chosen order.

    Attributes
    ----------
    order : the chosen model order: the one with the most poles in stable chains of
        consistent (EMAC) poles, the lowest such order on a tie.
    indices : (n,) indices of those poles among the modes of that order.
    modes : those complex modes (a :class:`ComplexModes` ready for CBSI).
    frequency : (n,) Hz; damping : (n,) damping ratios; mpc, emac : (n,) at that order.
    count : (n,) consecutive orders, ending at ``order``, over which each pole was stable.
    """

    order: int
    indices: np.ndarray
    modes: ComplexModes
    frequency: np.ndarray
    damping: np.ndarray
    mpc: np.ndarray
    emac: np.ndarray
    count: np.ndarray


def _chain_counts(diagram: StabilizationDiagram) -> list[np.ndarray]:
    """Per level, per pole: consecutive stable orders ending at that pole (0 = not stable)."""
    counts: list[np.ndarray] = []
    for i, lv in enumerate(diagram.levels):
        c = np.zeros(lv.frequency.size, dtype=int)
        for k in np.flatnonzero(lv.stable):
            c[k] = 1 + (counts[i - 1][lv.previous[k]] if i > 0 else 0)
        counts.append(c)
    return counts


def physical_modes(
    diagram: StabilizationDiagram, min_count: int = 3, emac_min: float = 0.5
) -> PhysicalModes:
    """Poles stable over at least ``min_count`` consecutive orders, at one chosen order.

    A pole's count is the length of its chain of stable poles (each stable against its
    match at the previous order). Noise poles move from order to order and rarely chain;
    physical ones chain from the order where they first appear. Noise poles that do
    chain for a few orders are not consistent over the Hankel matrix: their EMAC is low
    (Pappa, Elliott & Schenk 1993 use 0.5 .. 0.8 as the bound), so poles below
    ``emac_min`` are not counted. The chosen order is the one where the most poles pass
    (the lowest on a tie), and those poles are returned. Uses the data only.

    Parameters
    ----------
    diagram : a stabilization diagram with consecutive orders close enough for a mode to
        persist (e.g. steps of 2).
    min_count : consecutive stable orders required, >= 1.
    emac_min : smallest EMAC of a physical pole, in [0, 1] (0 disables the check). EMAC
        also marks down weak true modes whose far-end Hankel blocks are noise: on the
        36-mode benchmark structure (benchmarks/bench_era.py, orders 2..120) with 1 %
        noise, 0.5 keeps 20 true modes and no noise pole, 0 keeps 33 true modes and 5
        noise poles (min_count 5); with 0.1 % noise 29 / 0 and 36 / 4.

    Returns
    -------
    PhysicalModes (possibly empty: ``indices`` of size 0, ``order`` the highest order).
    """
    if not isinstance(diagram, StabilizationDiagram):
        raise IdentificationError(
            f"physical_modes needs a StabilizationDiagram (from stabilization), got "
            f"{type(diagram).__name__}"
        )
    if not isinstance(min_count, (int, np.integer)) or min_count < 1:
        raise IdentificationError(f"min_count must be a positive integer, got {min_count!r}")
    if not 0.0 <= float(emac_min) <= 1.0:
        raise IdentificationError(f"emac_min must be in [0, 1], got {emac_min!r}")
    counts = _chain_counts(diagram)
    passing = [(c >= min_count) & (lv.emac >= emac_min)
               for c, lv in zip(counts, diagram.levels, strict=True)]
    n_phys = [int(np.sum(ok)) for ok in passing]
    best = int(np.argmax(n_phys)) if max(n_phys) > 0 else len(counts) - 1
    lv = diagram.levels[best]
    idx = np.flatnonzero(passing[best])
    md = lv.modes
    sub = md.subset(idx)
    return PhysicalModes(
        order=lv.order, indices=idx, modes=sub, frequency=lv.frequency[idx],
        damping=lv.damping[idx], mpc=lv.mpc[idx], emac=lv.emac[idx], count=counts[best][idx],
    )
