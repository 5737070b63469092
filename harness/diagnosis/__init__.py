"""Diagnosis: residual of the identified linear model -> the effect it lacks -> add it.

Steps (issue 5), from the experiment's tests alone (the truth record is read only to score):

1. Linear model (:mod:`.linear`, :mod:`.model`): ERA -> CBSI -> correction of all identified
   modes gives a second-order modal model ``q'' + Xi q' + diag(omega2) q = phi_u^T u``,
   ``y = phi_y q`` (symmetric gauge: the collocated input shares its sensor's row of
   ``phi_y``). It is refined by an output-error least-squares fit on every test
   (:mod:`.fit`). The second-order structure is what makes the effects visible: a
   first-order ERA realization would absorb a channel delay into complex residues and a
   bias into a pole at z = 1.
2. Residual = measured - predicted, weighted per channel by 1 / RMS(measurement) (the noise
   of these records is a fraction of each channel's RMS; :mod:`.records`). NRMSE per channel
   is RMS(residual) / RMS(measurement); overall is the RMS over channels. Noise floor: the
   median of the residual periodogram above the structure's band (white noise has a flat
   spectrum; model error lives near the modes). Consistent with noise: a pooled Ljung-Box
   test over every (test, channel) series and NRMSE within 25 % of the noise floor
   (:mod:`.statistics`).
3. Candidates (:mod:`.search`) are scored by a Lagrange-multiplier (score) test: each effect
   kind's first-order signature (:mod:`harness.effects`: delay: -dy/dt of the prediction;
   bias: 1 and t; structural: the linear model's response to the effect force g(y_j, v_j) at
   DOF j; missing mode: one mode of the second-order model at the residual's spectral
   peak), projected off what the linear parameters can absorb (the fit's Jacobian), and
   ranked by the residual energy it explains.
4. The best candidate is added and fitted together with the linear parameters (nonlinear
   modal simulation for structural effects, :mod:`.simulate`); it is kept when BIC drops by
   more than ``bic_margin``; repeat until consistent with noise. The thresholds are
   :class:`harness.config.diagnosis.DiagnosisConfig`.

Outputs may be displacements, velocities or accelerations (``phi_y q''`` with the input's
feed-through); the input between samples is held (ZOH) or linear (FOH, measured forces).
A periodic record (``periodic=``: a multisine) is fitted as its averaged period in steady
state on the excited DFT lines, with out-of-band residual terms, and tested against the
noise measured as the spread over its periods.
"""

from __future__ import annotations

from harness.effects.base import Candidate, FittedEffect
from harness.effects.lti import HOLDS, oscillator_response

from .fit import Fit, Layout, evaluate, fit, fit_periodic_linear
from .linear import initial_model, periodic_linear_modes, periodic_model
from .model import ModalModel, frequency_response, state_matrices
from .records import Data, default_hold, periodic_data, pulse_data
from .report import Diagnosis, FoundEffect, plot_residuals
from .search import candidates, diagnose, score_candidates
from .simulate import simulate_model
from .statistics import bic, consistent, ljung_box, noise_f_test, noise_floor, nrmse, truth_error

__all__ = ["HOLDS", "Candidate", "Data", "Diagnosis", "Fit", "FittedEffect", "FoundEffect",
           "Layout", "ModalModel", "bic", "candidates", "consistent", "default_hold",
           "diagnose", "evaluate", "fit", "fit_periodic_linear", "frequency_response",
           "initial_model", "ljung_box", "noise_f_test", "noise_floor", "nrmse",
           "oscillator_response", "periodic_data", "periodic_linear_modes", "periodic_model",
           "plot_residuals", "pulse_data", "score_candidates", "simulate_model",
           "state_matrices", "truth_error"]
