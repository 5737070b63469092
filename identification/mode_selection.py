"""Which modes to couple, which method to report per mode, and whether the data support
the modes at all: pure functions of what the data gave (MPC, EMAC, intervals, gates).

* :func:`auto_subset` replaces ``harness.pipeline.identify.subset_modes`` +
  ``frequency_clusters`` for ``subset="auto"``:

  - with at least as many sensors as modes and a complex mode among them, every mode is
    coupled in one group: the well-determined case (Eq. 38, exact on exact data;
    the 3-DOF paper example) or an over-determined one with nothing outside the subset
    whose phase could leak in;
  - otherwise the complex modes (MPC below ``mpc_complex`` and, given intervals, an upper
    MPC bound below ``real_mpc``), at most two thirds of the sensors, split into clusters
    of close frequencies; a group of one mode is dropped (a 1 x 1 Vd cannot carry phase
    owed to neighbours outside the subset);
  - a mode whose MPC interval reaches 1 is real and is never coupled; no group of real
    modes is ever formed, so a lone real mode is never coupled (issue 11, the chain);
  - ``join_close=True`` also joins to a group the complex modes of its frequency cluster
    whose EMAC is low (one of two close modes: the truss's 24.26 / 24.39 Hz pair at 5 %
    noise, docs/uncertainty.md section 3). Off by default here; the harness pipeline turns it
    on (``identify(..., correction="constrained")``, its default).

* :func:`mode_methods`: "standard" for a real mode (its MPC interval reaches
  ``real_mpc``) or one whose CBSI shape is too uncertain, "corrected" for a mode the
  accepted correction coupled, else "cbsi".
* :func:`data_verdict`: "too_noisy" when no mode is resolved, else "ok", with the modes
  the data support (frequency intervals narrower than the spacing to the neighbours,
  damping interval above zero).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import IdentificationError

#: MPC below which a mode counts as complex (harness.pipeline.identify.MPC_COMPLEX).
MPC_COMPLEX = 0.85
#: An MPC interval reaching this is treated as real (a real mode's MPC is 1 up to noise).
REAL_MPC = 0.995
#: EMAC below which a mode's phase is not trusted for the correction.
EMAC_MIN = 0.5
#: Relative CBSI-shape uncertainty (interval half-width norm / shape norm) above which the
#: standard technique's shape is reported instead.
MAX_SHAPE_UNCERTAINTY = 0.1
#: Relative frequency gap below which complex modes are corrected together.
CLUSTER_GAP = 0.1

METHODS = ("standard", "cbsi", "corrected")


def _vec(x: object, name: str, n: int | None = None) -> np.ndarray:
    a = np.asarray(x, dtype=float).ravel()
    if n is not None and a.size != n:
        raise IdentificationError(f"{name} has {a.size} entries, expected {n} (one per mode)")
    return a


def is_real(mpc: np.ndarray, mpc_hi: np.ndarray | None = None,
            real_mpc: float = REAL_MPC) -> np.ndarray:
    """(n,) bool: the mode is real by evidence (its MPC, or its MPC upper bound when
    given, reaches ``real_mpc``). A NaN upper bound falls back to the MPC itself."""
    m = _vec(mpc, "mpc")
    top = m if mpc_hi is None else np.where(np.isfinite(_vec(mpc_hi, "mpc_hi", m.size)),
                                            _vec(mpc_hi, "mpc_hi", m.size), m)
    return top >= real_mpc


def frequency_groups(omega: np.ndarray, zeta: np.ndarray, modes: np.ndarray,
                     gap: float = CLUSTER_GAP) -> list[list[int]]:
    """``modes`` split into clusters of close natural frequencies (neighbours join when the
    relative gap is below ``max(gap, 4 zeta)``), each sorted; the rule of
    ``harness.pipeline.identify.frequency_clusters``."""
    modes = np.asarray(modes, dtype=int)
    order = modes[np.argsort(omega[modes], kind="stable")]
    groups: list[list[int]] = []
    for k in order:
        if groups and omega[k] / omega[groups[-1][-1]] - 1.0 < max(
                gap, 4 * max(zeta[k], zeta[groups[-1][-1]])):
            groups[-1].append(int(k))
        else:
            groups.append([int(k)])
    return [sorted(g) for g in groups]


def auto_subset(
    mpc: np.ndarray,
    emac: np.ndarray,
    omega: np.ndarray,
    zeta: np.ndarray,
    n_sensors: int,
    *,
    mpc_hi: np.ndarray | None = None,
    mpc_complex: float = MPC_COMPLEX,
    real_mpc: float = REAL_MPC,
    emac_min: float = EMAC_MIN,
    gap: float = CLUSTER_GAP,
    join_close: bool = False,
) -> list[list[int]]:
    """The mode groups the correction couples (indices into the CBSI modes).

    Parameters
    ----------
    mpc, emac, omega, zeta : (n,) per CBSI mode: MPC, EMAC, natural frequency (rad/s) and
        damping ratio.
    n_sensors : sensors the correction reads.
    mpc_hi : (n,) MPC upper bounds (e.g. ``ModalIntervals.mpc_hi``), or None.
    mpc_complex, real_mpc, emac_min, gap : thresholds (module constants by default).
    join_close : also couple, into a group, the complex modes of its frequency cluster whose
        EMAC is below ``emac_min`` (:func:`_join_close_modes`: one of two close modes).

    Returns
    -------
    Disjoint groups, each of at least two modes and containing at least one complex mode;
    an empty list when nothing should be coupled.
    """
    m = _vec(mpc, "mpc")
    n = m.size
    e = _vec(emac, "emac", n)
    w = _vec(omega, "omega", n)
    z = _vec(zeta, "zeta", n)
    if n_sensors < 1:
        raise IdentificationError(f"n_sensors must be at least 1, got {n_sensors}")
    real = is_real(m, mpc_hi, real_mpc)
    trusted = e >= emac_min
    if not np.any(trusted):
        trusted = np.ones(n, dtype=bool)
    complex_ = trusted & ~real & (m < mpc_complex)
    if n <= n_sensors and np.any(~real & (m < mpc_complex)):
        # Well- or over-determined with every mode in the subset: nothing outside it can
        # leak phase into Vd, and on exact data Vd is exact (the paper's Eq. 38). EMAC is
        # not asked here: on the chain at 1 % noise it is 0 for 5 of 6 modes whose MAC
        # against the truth exceeds 0.997 (issue 11), and the modes already passed the
        # stabilization diagram.
        return [list(range(n))] if n >= 2 else []
    if not np.any(complex_):
        return []
    cand = np.flatnonzero(complex_)
    cap = max(2, (2 * n_sensors) // 3)
    if cand.size > cap:
        cand = np.sort(cand[np.argsort(m[cand], kind="stable")[:cap]])
    groups = [g for g in frequency_groups(w, z, cand, gap) if len(g) >= 2]
    if join_close:
        groups = _join_close_modes(groups, m, w, z, ~real & (m < mpc_complex), cap, gap)
    return groups


def _join_close_modes(groups: list[list[int]], mpc: np.ndarray, omega: np.ndarray,
                      zeta: np.ndarray, complex_: np.ndarray, cap: int,
                      gap: float) -> list[list[int]]:
    """Each group plus the complex modes (whatever their EMAC) that fall inside its
    frequency cluster, most complex first, up to ``cap`` modes in all.

    The EMAC of one of two close modes is low even when the mode is well identified (the
    pair beats: truss at 5 % noise, the 24.26 Hz mode of the 24.26 / 24.39 Hz pair has EMAC
    0.09-0.75, median 0.3, while its frequency and damping are within 0.2 % and 2 %), and
    leaving it out leaves its phase in its partner's H2, which the group's Vd cannot
    explain. A noise pole has an EMAC of 0-0.1 too but does not sit inside a cluster of
    trusted complex modes (there it would not have survived the stabilization diagram
    next to them); one that does can only make the correction fail its gates.
    """
    used = {i for g in groups for i in g}
    total = len(used)
    out = []
    for g in groups:
        grown = list(g)
        extra = [int(k) for k in np.flatnonzero(complex_) if k not in used and
                 frequency_groups(omega, zeta, np.array(sorted(g + [int(k)])), gap) ==
                 [sorted(g + [int(k)])]]
        for k in sorted(extra, key=lambda k: mpc[k]):
            if total >= cap:
                break
            grown.append(k)
            used.add(k)
            total += 1
        out.append(sorted(grown))
    return out


def mode_methods(
    mpc: np.ndarray,
    corrected_modes: tuple[int, ...] | list[int] = (),
    *,
    mpc_hi: np.ndarray | None = None,
    accepted: bool = True,
    real_mpc: float = REAL_MPC,
    cbsi_shape_uncertainty: np.ndarray | None = None,
    max_shape_uncertainty: float = MAX_SHAPE_UNCERTAINTY,
    corrected_shape_uncertainty: np.ndarray | None = None,
) -> tuple[str, ...]:
    """The method whose shape is reported, per CBSI mode.

    Parameters
    ----------
    mpc : (n,) MPC per mode; ``mpc_hi`` its upper bounds, if known.
    corrected_modes : CBSI indices the correction coupled.
    accepted : whether the correction passed its gates (:class:`CorrectionGate`).
    cbsi_shape_uncertainty : (n,) relative uncertainty of each CBSI shape
        (:func:`shape_uncertainty`), or None. A mode whose CBSI shape is more uncertain
        than ``max_shape_uncertainty`` is reported with the standard technique: CBSI's gauge
        comes from the collocated pair, and a mode with little amplitude there gets a noisy
        gauge (issue 11: truss mode 35 at 1 %, CBSI MAC 0.725, standard 0.995).
    corrected_shape_uncertainty : (n,) the same for the corrected shape of each CBSI mode an
        accepted correction coupled (NaN elsewhere, and where the corrected shape has no
        interval), or None. Where finite it, not the CBSI one, decides for a coupled mode:
        the correction mixes the modes of a close group, so a group's CBSI shapes can be
        uncertain (one mode's amplitude leaks into its neighbour's) while its corrected
        shapes are not (truss at 1 %, seed 0: the
        24.27 Hz mode, MPC 0.52, has CBSI shape uncertainty 0.14 against the limit 0.1 and
        corrected shape uncertainty 0.089, so it is reported with its corrected shape, MAC
        0.9999, not the standard one, 0.971). Where the correction succeeds in too few
        replicates for the corrected shape to have an interval, the CBSI rule stays.

    Returns
    -------
    (n,) of "standard" (real mode: CBSI's gauge only adds noise to it), "corrected" (coupled
    by an accepted correction and not real) or "cbsi".
    """
    real = is_real(mpc, mpc_hi, real_mpc)
    coupled = set(int(i) for i in corrected_modes) if accepted else set()
    is_coupled = np.array([i in coupled for i in range(real.size)], dtype=bool)
    untrusted = np.zeros(real.size, dtype=bool)
    if cbsi_shape_uncertainty is not None:
        u = _vec(cbsi_shape_uncertainty, "cbsi_shape_uncertainty", real.size)
        untrusted = ~(u <= max_shape_uncertainty)  # NaN (no interval): not trusted either
    if corrected_shape_uncertainty is not None:
        uc = _vec(corrected_shape_uncertainty, "corrected_shape_uncertainty", real.size)
        # where the corrected shape has no interval (the correction failed in too many
        # replicates) the CBSI shape's uncertainty still decides, as without it
        untrusted = np.where(is_coupled & np.isfinite(uc), ~(uc <= max_shape_uncertainty),
                             untrusted)
    out = []
    for i in range(real.size):
        if real[i] or untrusted[i]:
            out.append("standard")
        else:
            out.append("corrected" if is_coupled[i] else "cbsi")
    return tuple(out)


def shape_uncertainty(phi: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(n,) relative uncertainty of shapes (p, n): ``||(hi - lo) / 2|| / ||phi||`` per
    column; NaN where a bound is missing."""
    phi, lo, hi = (np.asarray(a, dtype=float) for a in (phi, lo, hi))
    half = np.linalg.norm((hi - lo) / 2.0, axis=0)
    return half / np.maximum(np.linalg.norm(phi, axis=0), 1e-300)


@dataclass(frozen=True)
class Verdict:
    """Whether the data support their modes.

    Attributes
    ----------
    verdict : "ok" or "too_noisy".
    supported : indices of the modes the data resolve.
    reason : why (per rejected mode, or for the whole record).
    """

    verdict: str
    supported: tuple[int, ...]
    reason: str


def data_verdict(
    freq_hz: np.ndarray,
    freq_lo: np.ndarray,
    freq_hi: np.ndarray,
    zeta_lo: np.ndarray,
    *,
    min_fraction: float = 0.5,
) -> Verdict:
    """"too_noisy" when the modes are not resolved by the data, else "ok".

    A mode is supported when its frequency interval is finite, narrower than the gap to
    each neighbouring mode's frequency, and its damping interval lies above zero. The
    record is too noisy when no mode is supported, or fewer than ``min_fraction`` of the
    identified modes are (most "modes" are then noise: issue 11, 31 modes on a 3-DOF).

    Parameters
    ----------
    freq_hz, freq_lo, freq_hi, zeta_lo : (n,) nominal frequency, its bounds (Hz) and the
        lower damping-ratio bound.
    """
    f = _vec(freq_hz, "freq_hz")
    n = f.size
    lo, hi, zl = _vec(freq_lo, "freq_lo", n), _vec(freq_hi, "freq_hi", n), _vec(
        zeta_lo, "zeta_lo", n)
    if n == 0:
        return Verdict("too_noisy", (), "no mode was identified")
    order = np.argsort(f, kind="stable")
    fs = f[order]
    gap = np.full(n, np.inf)
    if n > 1:
        d = np.diff(fs)
        g = np.minimum(np.concatenate([[np.inf], d]), np.concatenate([d, [np.inf]]))
        gap[order] = g
    width = hi - lo
    ok = np.isfinite(width) & (width < gap) & np.isfinite(zl) & (zl > 0)
    supported = tuple(int(i) for i in np.flatnonzero(ok))
    bad = np.flatnonzero(~ok)
    reason = "" if bad.size == 0 else (
        f"{bad.size} of {n} modes not resolved (frequency interval wider than the spacing "
        "to a neighbour, no interval, or damping interval reaching zero)")
    if not supported or len(supported) < min_fraction * n:
        return Verdict("too_noisy", supported,
                       reason or "no mode is resolved by the data")
    return Verdict("ok", supported, reason)
