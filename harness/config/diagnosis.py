"""The tuned thresholds of the diagnosis (:mod:`harness.diagnosis`), once, with their meaning.

Every value was tuned on the 3-DOF spring-mass records of ``tests/test_diagnose.py`` (1 %
noise, pulses of 1 and 3) and the F-16 GVT record (``harness.studies.measured``); a study may
pass another instance (``dataclasses.replace(DEFAULT, ...)``) to any function that takes
``config=``.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DiagnosisConfig:
    """Thresholds of the residual tests, the fits and the candidate search.

    Attributes
    ----------
    lb_lags : Ljung-Box lags per (test, channel) series.
    lb_alpha : p-value of the noise test (Ljung-Box or F) below which the residual is not noise.
    floor_ratio : an NRMSE above this multiple of the noise floor is not noise.
    bic_margin : BIC decrease an added effect must buy (strong evidence, Kass & Raftery 1995).
    min_gain : an added effect must also remove this fraction of the residual energy (BIC
        alone accepts tiny systematic terms on long records).
    max_effects : at most this many effects are added.
    runner_up : the best candidate of another kind is fitted as well when it scores at least
        this fraction of the best (a first-order score cannot separate a delay on one channel
        from one on all, nor a missing mode from a cubic spring on the F-16).
    substeps : integrator sub-steps per sample of the nonlinear modal simulation (dry
        friction: its stick/slip switches need them).
    substeps_smooth : ... for smooth effect forces (cubic, v|v|).
    era_extra_states : ERA order of the pulse start is 2 p + this: record-wide artifacts (a
        bias is a real pole at z = 1, a drift a double one) do not crowd out a mode.
    split_tol, split_mac : poles of one ERA order closer than ``split_tol`` (relative
        frequency) with output shapes of MAC >= ``split_mac`` are one mode split by a
        nonlinearity (dry friction on the chain: 5.08 and 5.62 Hz for 5.53): merged.
    start_orders : ERA orders of the pulse start's stabilization route (2 p +
        ``era_extra_states``, then every 4 states more).
    start_freq_tol : a start pole must stand at a lower order within this relative frequency
    start_min_weight : ... and have at least this fraction of the largest pulse amplitude.
    firm_freq_tol, firm_damp_tol : a pole this close in frequency and damping (relative) at
        every order is kept beyond one mode per sensor.
    start_min_drive : a start pole whose residue at the driving point is below this
        fraction of its largest is not physical (not driven where it is seen).
    start_extra_modes : firm poles kept beyond one mode per sensor (6: every one the
        start's highest ERA order, 2 p + era_extra_states + 8, can hold).
    start_sse_ratio : where the stabilization start and the strongest-p start differ, the
        stabilization start is used unless its weighted SSE (as identified) is over this
        multiple of the other's.
    mode_peaks : residual spectral peaks tried as a missing mode.
    peak_separation : ... at least this far apart (relative frequency).
    mode_damping_grid : damping ratios tried for a missing mode's regressor.
    mode_damping_bounds : (lo, hi) damping ratio of a fitted missing mode.
    single_channel : an extra mode is located at one output when every other output sees it
        (relative to its RMS) at most this fraction as strongly.
    delay_max_samples : a fitted delay is bounded by this many samples.
    friction_grid : dry friction forces tried (fractions of the peak input) before its
        one-parameter fit: the SSE is not convex in the force once the DOF sticks.
    friction_nfev : solver evaluations of the friction candidate's score fit.
    implicit_substeps : implicit-integrator sub-steps per sample tried as a simulator artifact.
    warmup_decays : periodic fit warm-up: the slowest mode decays by exp(-warmup_decays).
    max_warmup_periods : ... but at most this many periods.
    band_start_modes : the noise floor is read above this multiple of the highest mode ...
    band_start_nyquist : (lo, hi) ... clipped to this fraction of the Nyquist frequency.
    min_floor_lines : fewer periodogram lines above the band: the top quarter is used.
    nfev_linear : solver evaluations per parameter of a fit without structural effects.
    nfev_structural : ... with structural effects (each evaluation is a nonlinear simulation).
    nfev_trial : ... of the short fit that scores the implicit-integrator candidate.
    nfev_periodic : ... of the frequency-domain fit of a periodic record's linear model.
    joint_candidates : on a periodic record (structural candidates fitted with the linear
        model held), the best this many structural candidates are fitted, and each whose
        held fit is inconclusive is refitted jointly with the frequencies and damping.
    joint_nfev : solver iterations of that joint fit (each a finite-difference Jacobian).
    continuation_samples : a time-domain fit with structural effects of a record longer than
        this is first fitted on prefixes of this many samples (then 3x as many, ...).
    residual_cap : a weighted residual (units of the channel RMS) beyond this is a diverged
        trial: capped so the solver steps back instead of overflowing.
    """

    lb_lags: int = 20
    lb_alpha: float = 1e-3
    floor_ratio: float = 1.25
    bic_margin: float = 10.0
    min_gain: float = 0.08
    max_effects: int = 3
    runner_up: float = 0.5
    substeps: int = 8
    substeps_smooth: int = 4
    era_extra_states: int = 4
    split_tol: float = 0.2
    split_mac: float = 0.8
    start_orders: int = 3
    start_freq_tol: float = 0.05
    start_min_weight: float = 0.01
    firm_freq_tol: float = 0.01
    firm_damp_tol: float = 0.1
    start_min_drive: float = 0.05
    start_extra_modes: int = 6
    start_sse_ratio: float = 2.0
    mode_peaks: int = 3
    peak_separation: float = 0.03
    mode_damping_grid: tuple[float, ...] = (0.003, 0.01, 0.03)
    mode_damping_bounds: tuple[float, float] = (1e-4, 0.5)
    single_channel: float = 0.1
    delay_max_samples: float = 10.0
    friction_grid: tuple[float, ...] = (1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2)
    friction_nfev: int = 10
    implicit_substeps: tuple[int, ...] = (1, 2)
    warmup_decays: float = 8.0
    max_warmup_periods: int = 20
    band_start_modes: float = 2.5
    band_start_nyquist: tuple[float, float] = (0.4, 0.75)
    min_floor_lines: int = 8
    nfev_linear: int = 40
    nfev_structural: int = 6
    nfev_trial: int = 3
    nfev_periodic: int = 200
    joint_candidates: int = 2
    joint_nfev: int = 8
    continuation_samples: int = 5000
    residual_cap: float = 1e6


#: the thresholds every diagnosis function uses unless given another instance
DEFAULT = DiagnosisConfig()

__all__ = ["DEFAULT", "DiagnosisConfig"]
