"""The candidate search: every effect kind's first-order signature scored on the residual
(a Lagrange-multiplier test), the best fitted with the model and kept when BIC and the
residual energy say so; repeated until the residual is noise. :func:`diagnose` runs it.

A candidate that fails (its signature or its fit raises, diverges or leaves a non-finite
residual) is recorded in ``trials`` with its reason and the search goes on: a candidate is
the search's guess, never the user's error.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.fft

from harness.config.diagnosis import DEFAULT, DiagnosisConfig
from harness.data.experiment import Experiment
from harness.effects import registry
from harness.effects.base import Candidate, Effect, FittedEffect
from harness.effects.lti import HOLDS
from harness.pipeline.markov import Periodic

from .fit import Fit, evaluate, fit, fit_modal_intervals, fit_periodic_linear, layout
from .large import LARGE_PARAMS, merge_split_modes
from .linear import initial_starts, periodic_model
from .records import Data, periodic_data, pulse_data
from .report import Diagnosis, FoundEffect
from .simulate import simulate_model
from .statistics import band_start, bic, consistent, nrmse, truth_error

#: progress callback: one line of text per step of the search (the CLI prints it on stderr)
Progress = Callable[[str], None]


def score(r: np.ndarray, x: np.ndarray, Q: np.ndarray | None) -> tuple[float, float, float]:
    """(explained SSE, coefficient, correlation) of weighted residual ``r`` on weighted
    regressor ``x``, projected off the columns of ``Q`` (what the linear parameters absorb)."""
    xv = x.ravel()
    if Q is not None:
        xv = xv - Q @ (Q.T @ xv)
    den = float(xv @ xv)
    if den <= 0:
        return 0.0, 0.0, 0.0
    num = float(r.ravel() @ xv)
    corr = num / math.sqrt(den * float(r.ravel() @ r.ravel()) + 1e-300)
    return num * num / den, num / den, corr


@dataclass(frozen=True)
class Context:
    """The current fit as the kinds' signatures see it (:class:`harness.effects.base.
    SearchContext`)."""

    data: Data
    fit: Fit
    config: DiagnosisConfig
    rw: np.ndarray
    sse: float
    t: np.ndarray
    ydot: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    have: set
    Q: np.ndarray | None
    band_start: float
    first_order: bool = False
    #: cache of :meth:`force_response`'s pulse responses (first-order contexts)
    _pulses: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def of(cls, d: Data, f: Fit, config: DiagnosisConfig = DEFAULT) -> Context:
        n = f.model.n
        rw = f.residual * d.weight
        Q = None
        if f.jac is not None and f.jac.size:
            Q, _ = np.linalg.qr(f.jac)
        # a large model (the truss: a nonlinear simulation of 72 states is ~1 s; one round's
        # dry-friction grids and trial fits were ~400 s of CPU): first-order signatures only
        first = (layout(d, f.model).size() > LARGE_PARAMS and d.hold == "zoh"
                 and d.start == 0)
        return cls(d, f, config, rw, float(np.sum(rw**2)), np.arange(d.y.shape[1]) * d.dt,
                   np.gradient(f.prediction, d.dt, axis=1),
                   f.states[:, :, :n] @ f.model.phi_y.T, f.states[:, :, n:] @ f.model.phi_y.T,
                   {(e.kind, e.channel) for e in f.effects}, Q,
                   band_start(d, f.model, config=config), first)

    def score(self, x: np.ndarray) -> tuple[float, float, float]:
        return score(self.rw, x, self.Q)

    def regressor(self, kind, channel, x, params_from_coef, what) -> Candidate | None:
        if (kind, channel) in self.have:
            return None
        e_sse, coef, corr = self.score(x * self.data.weight)
        return Candidate(FittedEffect(kind, channel, params_from_coef(coef)), e_sse / self.sse,
                         corr, f"{what}: correlation {corr:+.2f}, explains "
                         f"{100 * e_sse / self.sse:.0f}% of the residual energy")

    def force_response(self, channel: int, force: np.ndarray) -> np.ndarray:
        d, mm = self.data, self.fit.model
        if self.first_order:
            return d.project(self._convolved(channel, force))
        m2 = replace(mm, phi_u=mm.phi_y[channel][None, :], residual=None)
        return d.project(simulate_model(m2, (), force[..., None], d.dt, d.quantity,
                                        hold=d.hold, config=self.config))

    def _convolved(self, channel: int, force: np.ndarray) -> np.ndarray:
        """(B, N, p) response of the linear model to a (B, N) force at ``channel``: the
        force convolved (FFT, zero-padded to 2N: exact, not circular) with the model's
        sampled (ZOH) response to a unit force over the first sample at each channel,
        simulated once per context. The sampled model is linear and time-invariant, so this
        is :func:`simulate_model`'s response to rounding; the truss' 306 relative-force
        responses of one round took 58 s as simulations."""
        d, mm = self.data, self.fit.model
        N = d.u.shape[1]
        nfft = scipy.fft.next_fast_len(2 * N, real=True)
        if "H" not in self._pulses:
            p = mm.phi_y.shape[0]
            m2 = replace(mm, phi_u=mm.phi_y, residual=None)
            u = np.zeros((p, N, p))
            u[np.arange(p), 0, np.arange(p)] = 1.0
            h = simulate_model(m2, (), u, d.dt, d.quantity, hold=d.hold, config=self.config)
            self._pulses["H"] = scipy.fft.rfft(h, n=nfft, axis=1)  # (channel, F, p)
        G = scipy.fft.rfft(force, n=nfft, axis=1)  # (B, F)
        return scipy.fft.irfft(G[:, :, None] * self._pulses["H"][channel][None], n=nfft,
                               axis=1)[:, :N]

    def evaluate(self, effects: Sequence[FittedEffect]) -> Fit:
        return evaluate(self.data, self.fit.model, effects, config=self.config)

    def trial_fit(self, effects: Sequence[FittedEffect], **kw) -> Fit:
        return fit(self.data, self.fit.model, effects, config=self.config, **kw)

    def family(self, kind: str) -> str:
        return registry.family(kind)


def _where(channel: int | None, outputs: Sequence[str] | None) -> str | None:
    if channel is None:
        return None
    return outputs[channel] if outputs is not None else str(channel)


def _where_effect(e: FittedEffect, outputs: Sequence[str] | None) -> str | None:
    """The location of ``e`` as the report names it (a relative kind: ``"A-B"``)."""
    other = getattr(e, "other", None)
    if other is None:
        return _where(e.channel, outputs)
    return f"{_where(e.channel, outputs)}-{_where(other, outputs)}"


def _label(e: FittedEffect, outputs: Sequence[str] | None) -> str:
    """``kind at location`` (record-wide kinds: with their first parameter)."""
    where = _where_effect(e, outputs)
    if where is None and e.parameters:
        name, value = next(iter(e.parameters.items()))
        return f"{e.kind} at record ({name}={value:.4g})"
    return f"{e.kind} at {where or 'record'}"


def _failure(exc: BaseException) -> str:
    text = str(exc).splitlines()[0] if str(exc) else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def score_candidates(d: Data, f: Fit, *, config: DiagnosisConfig = DEFAULT,
                     outputs: Sequence[str] | None = None, progress: Progress | None = None
                     ) -> tuple[list[Candidate], list[dict]]:
    """(every candidate effect scored on the current residual, best first; the kinds whose
    signature failed, as ``{"kind", "location", "failure"}``). Per-channel kinds are tried
    channel by channel, then the record-wide ones, in registry order (ties: the first)."""
    ctx = Context.of(d, f, config)
    out: list[Candidate] = []
    failed: list[dict] = []
    kinds = list(registry.KINDS.values())
    plan = [(k, j) for j in range(d.y.shape[-1]) for k in kinds if k.per_channel]
    plan += [(k, None) for k in kinds if not k.per_channel]
    for k, j in plan:
        try:
            with np.errstate(all="ignore"):
                found = k.signature(ctx, j)
        except Exception as exc:  # a candidate's failure is the search's, never the user's
            failed.append({"kind": k.name, "location": _where(j, outputs),
                           "failure": _failure(exc)})
            if progress:
                progress(f"  candidate {k.name} at {_where(j, outputs) or 'record'}: failed "
                         f"({_failure(exc)})")
            continue
        for c in found:
            # a trial that blew up (an unstable friction trial on a long record) proposes
            # nothing
            if not (math.isfinite(c.explained)
                    and all(math.isfinite(v) for v in c.effect.parameters.values())):
                failed.append({"kind": c.effect.kind,
                               "location": _where(c.effect.channel, outputs),
                               "failure": "non-finite score or parameters"})
                continue
            out.append(c)
            if progress:
                progress(f"  candidate {_label(c.effect, outputs)}: score {c.explained:.3g}")
    out.sort(key=lambda c: -c.explained)
    return out, failed


def candidates(d: Data, f: Fit, *, config: DiagnosisConfig = DEFAULT) -> list[Candidate]:
    """Every candidate effect, scored on the current residual, best first."""
    return score_candidates(d, f, config=config)[0]


def guarded_fit(d: Data, f: Fit, effects: Sequence[FittedEffect], *, linear: str | None,
                config: DiagnosisConfig = DEFAULT,
                max_nfev: int | None = None) -> tuple[Fit | None, str | None]:
    """(fit of ``f``'s model with ``effects``, None) or (None, why it failed): an exception
    of the solver or of the simulation, or a non-finite residual."""
    try:
        with np.errstate(all="ignore"):
            trial = fit(d, f.model, effects, linear=linear, config=config, max_nfev=max_nfev)
    except Exception as exc:  # a candidate's failure is the search's, never the user's
        return None, _failure(exc)
    if not (math.isfinite(trial.sse) and np.all(np.isfinite(trial.model.omega2))):
        return None, "the fit diverged (non-finite residual)"
    for kind in dict.fromkeys(e.kind for e in trial.effects):
        why = registry.get(kind).check_fit(trial.effects, config, trial.model)
        if why is not None:
            return None, why
    return trial, None


def diagnose(exp: Experiment, *, order: int | None = None,
             max_effects: int | None = None, periodic: Periodic | None = None,
             hold: str | None = None, config: DiagnosisConfig = DEFAULT,
             progress: Progress | None = None) -> Diagnosis:
    """Diagnose an experiment: linear model, residual, effects added while BIC allows.

    Parameters
    ----------
    exp : the experiment (its truth record is read only to score the modal parameters).
    order : ERA order of the initial linear model (default twice the number of outputs
        plus ``config.era_extra_states``).
    max_effects : at most this many effects are added (default ``config.max_effects``).
    periodic : for periodic excitation (a multisine): the period, the leading periods to
        drop and the excited band. The linear model then starts from the periodic route's
        physical modes (:func:`harness.diagnosis.linear.periodic_linear_modes`, as many as
        are stable, not one per output), the fit is to the averaged period in its steady
        state on the band's lines, and the noise floor is the spread over periods.
    hold : input between samples, "zoh" or "foh" (default
        :func:`harness.diagnosis.records.default_hold`).
    config : the thresholds (:class:`harness.config.diagnosis.DiagnosisConfig`).
    progress : called with one line of text per step (candidate scored, fit, decision);
        the library prints nothing itself.
    """
    from threadpoolctl import threadpool_limits

    if hold is not None and hold not in HOLDS:
        raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")
    if max_effects is None:
        max_effects = config.max_effects
    # one BLAS thread: the many small SVDs of the fits slow down 100x under contention
    with threadpool_limits(limits=1, user_api="blas"):
        return _diagnose(exp, order, max_effects, periodic, hold, config, progress)


def _start(exp: Experiment, order: int | None, periodic: Periodic | None, hold: str | None,
           config: DiagnosisConfig):
    """(data, initial model, notes, both pulse starts or None) of a pulse or a periodic
    record (:func:`harness.diagnosis.linear.initial_starts`)."""
    if periodic is None:
        d = pulse_data(exp, hold)
        mm0, starts = initial_starts(exp, order, config=config)
        notes: tuple[str, ...] = ()
        if layout(d, mm0).size() > LARGE_PARAMS:
            mm0, merged = merge_split_modes(mm0)
            if merged:
                notes = ("split modes merged in the start (kept / dropped Hz): " + ", ".join(
                    f"{a:.4g} / {b:.4g}" for a, b in merged),)
            notes += (f"linear model: every mode of the identification, weak ones included "
                     f"({mm0.n} modes at "
                     f"{len(exp.outputs)} outputs), fitted as complex modes by variable "
                     "projection and matched as a second-order model with a full Xi "
                     "(harness.diagnosis.large); candidate effects are fitted with it held, "
                      "structural ones then jointly with it when that is inconclusive",)
        return d, mm0, notes, starts
    if any(t.excitation == "pulse" for t in exp.tests):
        raise ValueError("periodic= (--period) is for periodic excitation, but the file "
                         "holds pulse tests: drop --period to diagnose them as pulses")
    mm0, notes = periodic_model(exp, periodic, order, config=config)
    decay = np.diag(mm0.Xi) / 2  # zeta omega of each mode, 1/s
    seconds = config.warmup_decays / max(float(np.min(decay)), 1e-12)
    warmup = int(np.clip(math.ceil(seconds / (periodic.period * exp.dt)), 1,
                         config.max_warmup_periods))
    d = periodic_data(exp, periodic, hold, warmup)
    notes += (f"periodic: the average of the periods after discarding "
              f"{periodic.discard_periods}, {warmup} warm-up period(s), scored on "
              + ("all lines" if d.lines is None else
                 f"{int(d.lines.sum())} lines in {periodic.band_hz[0]:g}-"
                 f"{periodic.band_hz[1]:g} Hz")
              + "; noise floor: the spread over periods; noise test: F",)
    return d, fit_periodic_linear(d, mm0, config=config), notes, None


def _unphysical(mm) -> str | None:
    """What is not physical in modal model ``mm`` (a mode that is not an underdamped
    oscillation: omega2 <= 0 or damping ratio >= 1), or None."""
    w2 = np.asarray(mm.omega2, float)
    zeta = np.diag(mm.Xi) / (2 * np.sqrt(np.abs(w2)) + 1e-300)
    bad = [f"mode {i + 1} at {np.sqrt(abs(a)) / (2 * np.pi):.3g} Hz with damping ratio {z:.3g}"
           for i, (a, z) in enumerate(zip(w2, zeta, strict=True)) if a <= 0 or not z < 1]
    return ", ".join(bad) or None


def _hz(mm) -> str:
    """The natural frequencies sqrt(omega2) / 2 pi of ``mm``, sorted, as text (Hz)."""
    return ", ".join(f"{f:.3g}" for f in np.sort(np.sqrt(np.abs(mm.omega2))) / (2 * np.pi))


def _public(e: FittedEffect, outputs: Sequence[str], d: Data, std: dict,
            config: DiagnosisConfig) -> tuple[Effect, dict]:
    k = registry.get(e.kind)
    loc, prm = k.public(e, outputs, d.weight, config)
    return Effect(e.kind, loc, prm), k.public_std(std, outputs)


def _diagnose(exp: Experiment, order: int | None, max_effects: int,
              periodic: Periodic | None, hold: str | None, config: DiagnosisConfig,
              progress: Progress | None) -> Diagnosis:
    d, mm0, notes, starts = _start(exp, order, periodic, hold, config)
    notes += (f"input hold between samples: {d.hold}",)
    if progress:
        # the first fit can take minutes on a large model (a 36-DOF truss: 513 parameters on
        # 288,000 residuals), and it used to run silent
        progress(f"fitting the linear model: {layout(d, mm0).size()} parameters on "
                 f"{d.y_scored.size} residuals")
    f = fit(d, mm0, config=config)
    bent = _unphysical(f.model)
    # the other pulse start (linear.alternative_start's), from the starts made already
    alt = starts.other(mm0) if bent and starts is not None else None
    if alt is not None:
        # the other pulse start, where the two differ: dry friction at q2 of the 3-DOF
        # (seed 2) bent a mode from the strongest-p start; from the stabilization start
        # the fit reaches the minimum the other seeds reach
        f_alt = fit(d, alt, config=config)
        if not _unphysical(f_alt.model):
            notes += (f"the linear fit made {bent}; it starts from the other linear "
                      f"start ({_hz(alt)} Hz) instead",)
            f, mm0, bent = f_alt, alt, None
    if bent and not _unphysical(mm0):
        # the linear fit bent a mode to absorb an effect (one test with a sensor bias: the
        # 0.75 Hz mode became a 0.11 Hz one with damping ratio 1275, and the mode came back
        # as an "extra mode"): the search starts from the identified model instead
        notes += (f"the linear fit made {bent}; the search starts from the identified "
                  f"model",)
        f = evaluate(d, mm0, (), config=config)
    first = f
    n_obs = d.n_obs
    ok, overall, floor, p_lb = consistent(d, f, config=config)
    if progress:
        progress(f"linear model: NRMSE {overall:.4g}, noise floor {floor:.4g}")
    found: list[FoundEffect] = []
    tried: list[dict] = []
    first_candidates: tuple[dict, ...] = ()
    # an effect must remove min_gain of the residual energy; once that would take the
    # residual below the noise floor no candidate can pass, so the (costly) search stops.
    # The first search always runs when the residual is not white: a broadband model
    # error (a delayed feed-through spike of an accelerometer) inflates the floor estimate
    while (not ok and len(found) < max_effects
           and (not found or overall**2 * (1 - config.min_gain) > floor**2)):
        rnd = len(found) + 1
        if progress:
            progress(f"round {rnd}: scoring candidates")
        cands, failed = score_candidates(d, f, config=config, outputs=exp.outputs,
                                         progress=progress)
        for x in failed:
            tried.append({"round": rnd, "kind": x["kind"], "location": x["location"],
                          "explained": float("nan"), "sse_gain": float("nan"),
                          "bic_change": float("nan"), "linear_held": False, "kept": False,
                          "failure": x["failure"]})
        if not cands:
            break
        if not first_candidates:
            first_candidates = tuple(
                {"kind": c.effect.kind,
                 "location": _where_effect(c.effect, exp.outputs),
                 "explained": c.explained} for c in cands[:6])
        best = None
        # the runner-up (the best of another kind) is fitted too when its score is close:
        # a first-order score cannot separate a delay on one channel from one on all
        # (acceleration outputs), nor a missing mode from a cubic spring (the F-16)
        other = next((c for c in cands[1:] if c.effect.kind != cands[0].effect.kind), None)
        plan = [cands[0]] + ([other] if other is not None else [])
        large_model = layout(d, f.model).size() > LARGE_PARAMS
        if d.noise_var is not None or large_model:
            # held fits are short and their first-order ranking is unreliable for a
            # nonlinearity the held linear model hides (the F-16 interface: 3.9 % held, 69 %
            # joint; the truss' cubic spring at node7_y ranked third behind a refused
            # missing mode and a relative spring): the best structural candidates are all
            # fitted
            plan += [c for c in cands if registry.family(c.effect.kind) == "structural"
                     and c not in plan][: config.joint_candidates]
        # a large model: the held fits of structural candidates that pass but leave more
        # than noise, refined jointly (best two by BIC) once the plan is through. Held, the
        # truss' cubic at node7_y and its mirror node15_y remove 39.9 % each (BIC -146649,
        # -146659): only the fit with the linear part free can tell them apart
        held_ok: list = []
        work: list = [(c, None) for c in plan]
        i = 0
        while True:
            if i == len(plan) and held_ok and not (best is not None and best[3]):
                held_ok.sort(key=lambda x: x[0])
                work += [(c2, [("modal", t2.effects, config.joint_nfev)])
                         for _, c2, t2 in held_ok[: config.joint_candidates]]
                held_ok = []
            if i >= len(work):
                break
            c, queued = work[i]
            i += 1
            if (queued is None and c is other and best is not None
                    and c.explained < config.runner_up * cands[0].explained):
                continue
            if best is not None and best[3]:
                # the best fit so far leaves noise: no candidate can explain more (a bias on
                # one hammer test: the implicit integrator, runner-up at 0.96 because the
                # biased linear model is poor, cost 8 s of a 17 s diagnosis)
                break
            # a periodic record's warm-up makes one nonlinear simulation cost a fit of the
            # whole linear model (46 parameters on the F-16): with a structural effect in the
            # model the effects are fitted first with the linear model held, then, when that
            # is inconclusive, jointly with the frequencies and damping
            held = d.noise_var is not None and any(
                registry.family(e.kind) == "structural" for e in f.effects + (c.effect,))
            where = _where_effect(c.effect, exp.outputs)
            if progress:
                progress(f"round {rnd}: fitting {_label(c.effect, exp.outputs)} "
                         f"(score {c.explained:.3g})")
            attempts = queued or [("none" if held else None, f.effects + (c.effect,), None)]
            while attempts:
                linear, effects, nfev = attempts.pop(0)
                trial, why = guarded_fit(d, f, effects, linear=linear, config=config,
                                         max_nfev=nfev)
                row = {"round": rnd, "kind": c.effect.kind, "location": where,
                       "explained": c.explained,
                       "linear_held": linear == "none" or (linear is None and large_model),
                       "kept": False}
                if linear == "modal":
                    row["joint"] = True
                if trial is None:
                    tried.append({**row, "sse_gain": float("nan"), "bic_change": float("nan"),
                                  "failure": why})
                    if progress:
                        progress(f"round {rnd}: {c.effect.kind} at {where or 'record'}: fit "
                                 f"failed ({why}); the search goes on")
                    continue
                change = bic(trial, n_obs) - bic(f, n_obs)
                tried.append({**row, "sse_gain": 1 - trial.sse / f.sse,
                              "bic_change": float(change)})
                if progress:
                    progress(f"round {rnd}: {c.effect.kind} at {where or 'record'}"
                             f"{' (joint)' if linear == 'modal' else ''}: removes "
                             f"{100 * (1 - trial.sse / f.sse):.1f}% of the residual energy, "
                             f"BIC {change:+.0f}")
                # BIC alone accepts tiny systematic terms on long records: ask for a
                # visible gain
                passes = change < -config.bic_margin and trial.sse < (1 - config.min_gain) * f.sse
                noise = consistent(d, trial, config=config)[0] if passes else False
                if passes and (best is None or change < best[2]):
                    best = (c, trial, change, noise)
                if (passes and not noise and large_model and linear is None
                        and registry.family(c.effect.kind) == "structural"):
                    held_ok.append((float(change), c, trial))
                # (fit() holds a large model's linear part unless linear="modal")
                if ((linear == "none" or (linear is None and large_model)) and not passes
                        and registry.family(c.effect.kind) == "structural"):
                    # inconclusive held: frequencies and damping free, from the held fit's
                    # effect parameters (a large model: its whole linear part by the modal
                    # route in turn with the effects, harness.diagnosis.large.
                    # fit_with_effects: a cycle costs ~35 s of CPU on the truss)
                    attempts.append(("modal", trial.effects, config.joint_nfev))
        if best is None:
            break
        c, trial, change, _ = best
        next(t for t in reversed(tried) if t["bic_change"] == float(change))["kept"] = True
        before = nrmse(d, f.residual)[1]
        f = trial
        after = nrmse(d, f.residual)[1]
        eff, std = _public(f.effects[-1], exp.outputs, d, f.effect_std[-1], config)
        found.append(FoundEffect(eff, std, before, after, c.evidence, float(change)))
        ok, overall, floor, p_lb = consistent(d, f, config=config)
        if progress:
            progress(f"round {rnd}: kept {eff.kind} at {eff.location or 'record'}; NRMSE "
                     f"{before:.4g} -> {after:.4g}")
    # later fits refine earlier effects: report their final values
    final = []
    for fe, e, std in zip(found, f.effects, f.effect_std, strict=True):
        eff, std_pub = _public(e, exp.outputs, d, std, config)
        final.append(replace(fe, effect=eff, parameters_std=std_pub))
    per0, all0 = nrmse(d, first.residual)
    per1, _ = nrmse(d, f.residual)
    if progress:
        progress("held-out check: refitting without the held-out data")
    held_out = heldout_nrmse(d, first, f, config=config)
    return Diagnosis(
        nrmse_before=all0, nrmse_after=overall, noise_floor=floor, consistent_with_noise=ok,
        effects=tuple(final),
        nrmse_channels_before=dict(zip(exp.outputs, map(float, per0), strict=True)),
        nrmse_channels_after=dict(zip(exp.outputs, map(float, per1), strict=True)),
        ljung_box_p=p_lb if d.noise_var is None else None, model_before=first.model,
        model_after=f.model, residual_before=first.residual, residual_after=f.residual,
        truth_error_before=truth_error(exp, first.model),
        truth_error_after=truth_error(exp, f.model), candidates=first_candidates,
        noise_test="ljung-box" if d.noise_var is None else "F vs the spread over periods",
        noise_test_p=p_lb, notes=notes, noise_spectrum=d.noise_spectrum, lines=d.lines,
        trials=tuple(tried), heldout=held_out,
        modal_ci_before=fit_modal_intervals(d, first), modal_ci_after=fit_modal_intervals(d, f))


def _tests(d: Data, sl: slice) -> Data:
    """The tests ``sl`` of ``d``."""
    return replace(d, u=d.u[sl], y=d.y[sl], weight=d.weight[sl], amplitude=d.amplitude[sl],
                   noise_spectrum=None if d.noise_spectrum is None else d.noise_spectrum[sl])


def heldout_nrmse(d: Data, first: Fit, final: Fit, *, fraction: float = 0.6,
                  config: DiagnosisConfig = DEFAULT) -> dict:
    """NRMSE before (linear model) and after (with the effects) on data the fit did not see.

    Pulse records of two or more tests: both models are refitted (from their in-sample
    fits) on all tests but the last and scored on the last. One test: refitted on its
    first ``fraction`` of samples and scored on the rest (simulated from the start, so
    the state carries over). Periodic records: the averaged period is all there is to fit
    (the noise is measured from the spread over periods): reported as not available.
    Returns ``{"nrmse_before", "nrmse_after", "held_out"}`` (words) or ``{"note"}``.
    """
    if d.noise_var is not None:
        return {"note": "periodic record: one averaged period is fitted; no data held out"}
    B, N, _ = d.u.shape
    if B >= 2:
        train, test, what = _tests(d, slice(0, B - 1)), _tests(d, slice(B - 1, B)), \
            f"test {B} of {B} (fitted on the others)"
    else:
        cut = int(fraction * N)
        train = replace(d, u=d.u[:, :cut], y=d.y[:, :cut])
        # scored with the test's own weights (1 / RMS over the whole test), as the
        # in-sample NRMSE and the noise floor are: relative to the RMS of the later part,
        # a decayed pulse response (noise alone there) scored 1.0 before and after on
        # every clean 3-DOF record, whatever the model
        test = replace(d, start=cut)
        what = f"samples {cut}-{N} of the one test (fitted on the first {cut})"
    out = {"held_out": what}
    for key, fitted in (("nrmse_before", first), ("nrmse_after", final)):
        if key == "nrmse_after" and final is first:
            # nothing was added: the same refit (a clean 36-DOF truss: five Jacobians of 513
            # finite-difference columns each)
            out[key] = out["nrmse_before"]
            if "nrmse_before_failure" in out:
                out["nrmse_after_failure"] = out["nrmse_before_failure"]
            continue
        # from the in-sample fit, a few iterations: the held-out part moves it little
        refit, why = guarded_fit(train, fitted, fitted.effects, linear=None, config=config,
                                 max_nfev=5)
        if refit is None:
            out[key] = float("nan")
            out[f"{key}_failure"] = why
            continue
        with np.errstate(all="ignore"):
            scored = evaluate(test, refit.model, refit.effects, config=config)
        out[key] = nrmse(test, scored.residual)[1]
    return out


__all__ = ["Context", "Progress", "candidates", "diagnose", "guarded_fit", "score",
           "score_candidates"]
