"""The linear model a diagnosis starts from: ERA -> CBSI -> correction (Alvin, Peterson &
Park 1997) of the experiment's tests, as a second-order :class:`ModalModel`."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

import identification as idn
from harness.config.diagnosis import DEFAULT, DiagnosisConfig
from harness.data.experiment import Experiment
from harness.pipeline.markov import Periodic

from .model import ModalModel


def initial_model(exp: Experiment, order: int | None, periodic: Periodic | None = None, *,
                  config: DiagnosisConfig = DEFAULT) -> ModalModel:
    """Second-order model of the strongest underdamped ERA modes (at most one per output).

    ERA is asked for ``config.era_extra_states`` states more than two per output so that
    record-wide artifacts (a bias is a real pole at z = 1, a drift a double one) do not crowd
    out a structural mode; the modes kept are the ``p`` with the largest pulse amplitude
    |c| |b|.
    """
    from harness.pipeline.identify import collocated_indices, identify

    p = len(exp.outputs)
    idf = identify(exp, order=order or 2 * p + config.era_extra_states, emac_min=0.0,
                   periodic=periodic, n_boot=0)
    modes = idf.modes
    # initial pulse-response amplitude, not energy: a lightly damped, lightly excited extra
    # mode has a large energy but a small amplitude, and it is the one the model should lack
    weight = np.linalg.norm(modes.c, axis=0) * np.linalg.norm(modes.b, axis=1)
    keep = np.sort(np.argsort(-weight)[:p])
    modes = idn.ComplexModes(lam=modes.lam[keep], b=modes.b[keep], c=modes.c[:, keep],
                             d=modes.d, excluded=modes.excluded)
    colloc = collocated_indices(exp)
    if not colloc:
        raise ValueError("diagnose needs at least one collocated input/output pair")
    try:
        cb = idn.cbsi(modes, collocated=colloc)
    except idn.IdentificationError as exc:
        raise ValueError(f"no linear model: CBSI failed: {exc}") from exc
    try:
        cm = idn.correct(cb)
        Xi, phi_y, phi_u = cm.Xi, cm.phi_y, cm.phi_u  # correct() returns Xi symmetric
        omega2 = cm.omega2
    except idn.IdentificationError:
        # an effect can distort the modes past a physical correction; the CBSI model
        # (diagonal Xi) is still a fair start for the output-error fit
        omega2, Xi, phi_y, phi_u = cb.omega2, np.diag(cb.xi), cb.phi_y, cb.phi_u
    return ModalModel(np.asarray(omega2, float), np.asarray(Xi, float),
                      np.real(np.asarray(phi_y, float)), np.real(np.asarray(phi_u, float)))


def periodic_linear_modes(exp: Experiment, periodic: Periodic):
    """(CBSI model, corrected model or None) of the physical modes of a periodic record.

    The one call to the periodic identification route
    (:func:`harness.pipeline.periodic.identify_periodic`, the one ``measured`` uses too).
    """
    from harness.pipeline.periodic import identify_periodic

    res = identify_periodic(exp, periodic)
    return res.cbsi, res.corrected


def periodic_model(exp: Experiment, periodic: Periodic, order: int | None = None, *,
                   config: DiagnosisConfig = DEFAULT) -> tuple[ModalModel, tuple[str, ...]]:
    """The periodic route's physical modes (or, with ``order``, every mode of ERA at that
    order) as a second-order model, with a note saying which: the corrected one when its Xi
    is a damping matrix (positive semi-definite), else the CBSI one (diagonal Xi)."""
    p, m = len(exp.outputs), len(exp.inputs)
    residual = np.zeros((p, m, 2)) if periodic.band_hz is not None else None
    if order is not None:
        mm = replace(initial_model(exp, order, periodic, config=config), residual=residual)
        return mm, (f"linear model: the {mm.n} strongest modes of ERA at order {order} "
                    "(Markov parameters by the FRF route)",)
    cb, cm = periodic_linear_modes(exp, periodic)
    phys = (cm is not None and len(cm.omega2) == len(cb.omega2)
            and np.linalg.eigvalsh(cm.Xi)[0] >= 0)
    if phys:
        mm = ModalModel(np.asarray(cm.omega2, float), np.asarray(cm.Xi, float),
                        np.real(cm.phi_y), np.real(cm.phi_u), residual)
    else:
        mm = ModalModel(np.asarray(cb.omega2, float), np.diag(cb.xi), np.real(cb.phi_y),
                        np.real(cb.phi_u), residual, xi_diagonal=len(cb.omega2) > p)
    f_hz = np.sqrt(mm.omega2) / (2 * np.pi)
    note = (f"linear model: {mm.n} physical modes of the periodic study "
            f"({', '.join(f'{f:.3f}' for f in np.sort(f_hz))} Hz), "
            + ("corrected Xi" if phys else "CBSI (diagonal) Xi: the correction was not "
               "a damping matrix" + (", Xi held diagonal (more modes than sensors)"
                                     if mm.xi_diagonal else ""))
            + ("; with out-of-band residual terms (mass line, static flexibility)"
               if residual is not None else ""))
    return mm, (note,)


__all__ = ["initial_model", "periodic_linear_modes", "periodic_model"]
