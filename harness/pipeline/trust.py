"""How far an identification from data can be trusted: 90 % intervals of what it reports,
the validity gates of the correction, the method reported per mode and the verdict.

Everything here reads the data and the identification only, never a truth record:

* intervals: a parametric bootstrap of the identified realization with the noise level
  the data show (:func:`identification.uncertainty.modal_intervals`; docs/uncertainty.md
  justifies the method and gives its coverage);
* gates: Eq. 22 and Eq. 29 residuals, a positive definite generalized mass and a positive
  semidefinite Xi (:func:`identification.gates.gate_correction`); a correction that fails
  one is not the result, its modes fall back to CBSI or the standard technique;
* the method per mode (:func:`identification.mode_selection.mode_methods`): "standard" for
  a real mode (MPC interval reaching 1) or a mode whose CBSI shape is too uncertain,
  "corrected" where an accepted correction coupled it, else "cbsi";
* the verdict (:func:`identification.mode_selection.data_verdict`): "too_noisy" when the
  data do not resolve their modes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import identification as idn
from identification.gates import CorrectionGate, gate_correction
from identification.mode_selection import (
    Verdict,
    data_verdict,
    mode_methods,
    shape_uncertainty,
)
from identification.stabilization import StabilizationDiagram
from identification.uncertainty import ModalIntervals, corrected_owner, modal_intervals

#: Bootstrap replicates of an identification (50-100 give the 5 % / 95 % bounds to a few
#: per cent of their width; 30 replicates cost about 8 s on the truss, see benchmarks).
N_BOOT = 30
#: Two-sided level of every reported interval.
LEVEL = 0.9
#: States above the identification's order whose estimates the intervals also span where
#: they moved (the model-order term, docs/uncertainty.md; the coverage study's ``--spread``).
ORDER_SPREAD = 12
#: The intervals' unmodelled-dynamics term (``modal_intervals(..., unmodelled=True)``: the
#: modes refitted at the residual's peaks widen the intervals they leave; docs/uncertainty.md).
UNMODELLED = True


@dataclass(frozen=True)
class Trust:
    """What the data say about an identification.

    Attributes
    ----------
    intervals : the bootstrap intervals (None when none were asked for, ``n_boot=0``).
    gate : the correction's validity gates.
    methods : (n,) reported method per CBSI mode: "standard", "cbsi" or "corrected".
    verdict : "ok" or "too_noisy", with the supported modes and the reason.
    owner : (n_corrected,) the CBSI mode each corrected mode comes from (T mixes modes
        only within a group, so its largest entry per column names it); empty without a
        corrected model.
    """

    intervals: ModalIntervals | None
    gate: CorrectionGate
    methods: tuple[str, ...]
    verdict: Verdict
    owner: np.ndarray

    def corrected_index(self, k: int) -> int | None:
        """The corrected mode that CBSI mode ``k`` became, or None."""
        hit = np.flatnonzero(self.owner == k)
        return int(hit[0]) if hit.size else None

    def reported_shapes(self, standard: np.ndarray, cbsi: idn.CbsiModel,
                        corrected: idn.CorrectedModel | None) -> np.ndarray:
        """(p, n) the shape reported per CBSI mode: the standard, CBSI or corrected one."""
        out = np.array(cbsi.phi_y, dtype=float, copy=True)
        for k, how in enumerate(self.methods):
            if how == "standard":
                out[:, k] = standard[:, k]
            elif how == "corrected" and corrected is not None:
                j = self.corrected_index(k)
                if j is not None:
                    out[:, k] = corrected.phi_y[:, j]
        return out

    def reported_xi(self, cbsi: idn.CbsiModel, corrected: idn.CorrectedModel | None
                    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """The reported modal damping matrix in CBSI mode order and its 90 % bounds: the
        corrected Xi (mapped back to the CBSI modes) when the gates accepted it, else the
        CBSI diagonal ``2 zeta omega``; bounds None without intervals."""
        n = cbsi.n_modes
        iv = self.intervals
        if self.gate.accepted and corrected is not None and self.owner.size == n:
            perm = np.argsort(self.owner)  # corrected index of each CBSI mode
            xi = corrected.Xi[np.ix_(perm, perm)]
            if iv is None:
                return xi, None, None
            return xi, iv.xi_lo[np.ix_(perm, perm)], iv.xi_hi[np.ix_(perm, perm)]
        xi = np.diag(cbsi.xi)
        if iv is None:
            return xi, None, None
        return xi, np.diag(iv.xi_cbsi_lo), np.diag(iv.xi_cbsi_hi)


def higher_orders(diagram: StabilizationDiagram | None, order: int) -> tuple[idn.ComplexModes, ...]:
    """The complex modes of a stabilization diagram's levels above ``order``, up to
    ``ORDER_SPREAD`` more states (empty without a diagram)."""
    if diagram is None:
        return ()
    return tuple(lv.modes for lv in diagram.levels if order < lv.order <= order + ORDER_SPREAD)


def assess(
    markov: np.ndarray,
    era: idn.EraResult,
    physical: np.ndarray,
    cbsi: idn.CbsiModel,
    mpc: np.ndarray,
    corrected: idn.CorrectedModel | None,
    correction_error: str | None,
    groups: list[list[int]],
    sensors: list[int],
    collocated: dict[int, int],
    output_quantity: str = "displacement",
    *,
    n_boot: int = N_BOOT,
    seed: int = 0,
    other_orders: tuple = (),
    mass: str = "raise",
    boot_workers: int | None = None,
    refine: bool = False,
) -> Trust:
    """Intervals, gates, methods and verdict of one identification.

    Parameters
    ----------
    markov : (N, p, m) the Markov parameters ERA read (measured quantity).
    era : the realization the modes come from; ``physical`` the indices of its complex
        modes that were kept, ``cbsi`` their CBSI model, ``mpc`` their MPC.
    corrected, correction_error : the correction of ``groups`` (CBSI mode indices) at
        ``sensors``, or its error.
    collocated : {input index: output index} of CBSI.
    output_quantity : what the Markov parameters measure.
    n_boot : bootstrap replicates (0: no intervals; methods and verdict from the point
        values).
    seed : seed of the bootstrap noise.
    other_orders : the complex modes (or realizations) of the same data at the orders
        above ``era.order`` (up to ``ORDER_SPREAD`` more states): the model-order term of
        the intervals (:func:`identification.uncertainty.modal_intervals`).
    mass : the generalized-mass rule ``corrected`` was made with ("raise" or "shrink",
        :func:`identification.correct`); the replicates' corrections use the same.
    boot_workers : threads of the bootstrap (default the cores available; 1 where the
        caller already runs in parallel); the intervals do not depend on it
        (:func:`identification.uncertainty.modal_intervals`, ``workers``).
    refine : ``cbsi`` holds the maximum-likelihood estimates of the grouped modes
        (``identify(..., refine="ml")``): the replicates refine theirs the same way.
    """
    iv = None
    if n_boot:
        try:
            iv = modal_intervals(markov, era.dt, era.order, collocated, rows=era.rows,
                                 cols=era.cols, modes=np.asarray(physical), sensors=sensors,
                                 groups=groups or None, n_boot=n_boot, seed=seed,
                                 level=LEVEL, output_quantity=output_quantity,
                                 realization=era, other_orders=other_orders, mass=mass,
                                 unmodelled=UNMODELLED,
                                 workers=boot_workers, refine=refine)
        except idn.IdentificationError:
            iv = None
    allowance = 0.0
    if iv is not None and corrected is not None:
        half = (iv.xi_hi - iv.xi_lo) / 2
        if np.any(np.isfinite(half)):
            # a negative eigenvalue of Xi within its noise is not evidence against it
            allowance = float(np.nanmax(np.abs(half)))
    gate = gate_correction(corrected, correction_error, attempted=bool(groups),
                           xi_psd_abs=allowance)
    owner = corrected_owner(corrected)
    coupled = sorted({int(i) for g in groups for i in g})
    uncertainty = uncertainty_c = None
    if iv is not None:
        uncertainty = shape_uncertainty(cbsi.phi_y, iv.phi_y_lo, iv.phi_y_hi)
        if corrected is not None and owner.size:
            # per CBSI mode, the uncertainty of the corrected shape it became (NaN if none)
            uc = shape_uncertainty(corrected.phi_y, iv.phi_c_lo, iv.phi_c_hi)
            uncertainty_c = np.full(cbsi.n_modes, np.nan)
            uncertainty_c[owner] = uc
    methods = mode_methods(np.asarray(mpc), coupled, mpc_hi=None if iv is None else iv.mpc_hi,
                           accepted=gate.accepted, cbsi_shape_uncertainty=uncertainty,
                           corrected_shape_uncertainty=uncertainty_c)
    f = np.sqrt(cbsi.omega2) / (2 * np.pi)
    if iv is None:
        verdict = Verdict("ok", tuple(range(cbsi.n_modes)), "no intervals were computed")
    else:
        verdict = data_verdict(f, iv.freq_hz_lo, iv.freq_hz_hi, iv.zeta_lo)
    return Trust(iv, gate, methods, verdict, owner)


def assess_without_driving_point(markov: np.ndarray, era: idn.EraResult,
                                 physical: np.ndarray, output_quantity: str = "displacement",
                                 *, n_boot: int = N_BOOT, seed: int = 0,
                                 other_orders: tuple = (),
                                 boot_workers: int | None = None) -> Trust:
    """Intervals of frequency, damping and MPC and the verdict of a record with no
    collocated pair (no CBSI, no correction: gate "none", every shape the standard one);
    ``other_orders`` and ``boot_workers`` as in :func:`assess`."""
    iv = None
    if n_boot:
        iv = modal_intervals(markov, era.dt, era.order, {}, rows=era.rows, cols=era.cols,
                             modes=np.asarray(physical), n_boot=n_boot, seed=seed, level=LEVEL,
                             output_quantity=output_quantity, realization=era,
                             other_orders=other_orders, workers=boot_workers)
    n = int(np.asarray(physical).size)
    gate = CorrectionGate("none", "no collocated input/output pair: no CBSI and no correction")
    modes = idn.complex_modes_discrete(era).subset(np.asarray(physical))
    f = np.abs(modes.lam) / (2 * np.pi)
    verdict = (Verdict("ok", tuple(range(n)), "no intervals were computed") if iv is None
               else data_verdict(f, iv.freq_hz_lo, iv.freq_hz_hi, iv.zeta_lo))
    return Trust(iv, gate, ("standard",) * n, verdict, np.zeros(0, dtype=int))
