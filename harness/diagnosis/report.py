"""What a diagnosis reports: :class:`Diagnosis` (the pinned JSON form) and its residual plot."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from harness.effects.base import Effect

from .model import ModalModel, model_dict


@dataclass(frozen=True)
class FoundEffect:
    """An effect the diagnosis kept: the effect in its public form (location an output name,
    an extra mode's gains keyed by output) with its fit statistics."""

    effect: Effect
    parameters_std: dict[str, float]
    nrmse_before: float
    nrmse_after: float
    evidence: str
    bic_change: float

    @property
    def kind(self) -> str:
        return self.effect.kind

    @property
    def location(self) -> str | None:
        return self.effect.location

    @property
    def parameters(self) -> dict[str, float]:
        return self.effect.parameters

    def as_dict(self) -> dict:
        """The pinned JSON form of one effect."""
        return {"kind": self.kind, "location": self.location, "parameters": self.parameters,
                "nrmse_before": self.nrmse_before, "nrmse_after": self.nrmse_after,
                "evidence": self.evidence, "parameters_std": self.parameters_std,
                "bic_change": self.bic_change}


@dataclass(frozen=True)
class Diagnosis:
    """What :func:`harness.diagnosis.diagnose` found (``as_dict`` is the pinned JSON layout
    plus extras)."""

    nrmse_before: float
    nrmse_after: float
    noise_floor: float
    consistent_with_noise: bool
    effects: tuple[FoundEffect, ...]
    nrmse_channels_before: dict[str, float]
    nrmse_channels_after: dict[str, float]
    ljung_box_p: float | None  # None when the noise test is not Ljung-Box (periodic records)
    model_before: ModalModel
    model_after: ModalModel
    residual_before: np.ndarray
    residual_after: np.ndarray
    truth_error_before: dict | None = None
    truth_error_after: dict | None = None
    candidates: tuple[dict, ...] = ()
    noise_test: str = "ljung-box"
    noise_test_p: float = float("nan")
    notes: tuple[str, ...] = ()
    #: periodic records: (B, P // 2 + 1, p) noise std of the averaged period's DFT, and
    #: the scored lines (the residual spectrum is plotted against it)
    noise_spectrum: np.ndarray | None = None
    lines: np.ndarray | None = None
    #: every candidate fitted, per round: score, SSE gain, BIC change (why it stopped);
    #: a candidate whose fit failed carries its reason under "failure"
    trials: tuple[dict, ...] = ()
    #: NRMSE before/after on data the fit did not see
    #: (:func:`harness.diagnosis.search.heldout_nrmse`)
    heldout: dict | None = None
    #: 90 % intervals of the linear model's frequencies and damping ratios before / after
    #: (:func:`harness.diagnosis.fit.fit_modal_intervals`; None where the fit kept no Jacobian)
    modal_ci_before: dict | None = None
    modal_ci_after: dict | None = None

    def modal(self) -> dict:
        """The linear model's frequencies (Hz), damping ratios and Xi before and after the
        effects were added, with 90 % intervals of the frequencies and damping ratios where
        the fit has them (``frequency_hz_ci90``, ``damping_ratio_ci90``), and on a simulated
        record their errors against the truth."""
        out = {"before": {**model_dict(self.model_before), **(self.modal_ci_before or {})},
               "after": {**model_dict(self.model_after), **(self.modal_ci_after or {})}}
        if self.truth_error_before is not None:
            out["truth_error_before"] = self.truth_error_before
            out["truth_error_after"] = self.truth_error_after
        return out

    def std_method(self) -> str:
        """How ``parameters_std`` was computed, and what it means for this record."""
        ratio = self.nrmse_after / self.noise_floor if self.noise_floor > 0 else float("inf")
        what = ("the residual is consistent with noise" if self.consistent_with_noise else
                f"the residual is {ratio:.3g}x the noise floor, so s^2 holds model error: "
                "a local interval given the model, not one the noise alone would give")
        return ("Gauss-Newton at the solution, sqrt(diag(s^2 (J^T J)^-1)) from the SVD of the "
                "column-scaled Jacobian, s^2 = SSE / (independent observations - parameters); "
                f"NaN: not determined by the data; {what}")

    def as_dict(self) -> dict:
        """The JSON form (keys pinned: ``nrmse_before``, ``nrmse_after``, ``noise_floor``,
        ``consistent_with_noise``, ``effects``, ``trials``)."""
        out = {"nrmse_before": self.nrmse_before, "nrmse_after": self.nrmse_after,
               "noise_floor": self.noise_floor,
               "consistent_with_noise": bool(self.consistent_with_noise),
               "effects": [e.as_dict() for e in self.effects],
               "nrmse_channels_before": self.nrmse_channels_before,
               "nrmse_channels_after": self.nrmse_channels_after,
               "ljung_box_p": self.ljung_box_p, "noise_test": self.noise_test,
               "noise_test_p": self.noise_test_p, "notes": list(self.notes),
               "first_candidates": list(self.candidates), "trials": list(self.trials),
               "model_after": model_dict(self.model_after), "modal": self.modal(),
               "heldout": self.heldout, "parameters_std_method": self.std_method()}
        if self.truth_error_before is not None:
            out["truth_error_before"] = self.truth_error_before
            out["truth_error_after"] = self.truth_error_after
        return out

    def to_json(self) -> str:
        """:meth:`as_dict` as indented JSON text (NaN allowed)."""
        return json.dumps(self.as_dict(), indent=2, allow_nan=True) + "\n"


def plot_residuals(dg: Diagnosis, outputs: Sequence[str], dt: float, path, test: int = -1):
    """PNG of one test's residual per channel before and after the effects were added: in
    time, or for a periodic record as a spectrum on the scored lines against the noise
    of the averaged period (the spread over periods)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from harness.data.atomic import atomic_path

    r0, r1 = dg.residual_before[test], dg.residual_after[test]
    periodic = dg.noise_spectrum is not None
    fig, axes = plt.subplots(len(outputs), 1, figsize=(8, 1.8 * len(outputs) + 0.6),
                             sharex=True, squeeze=False)
    after = "with effects" if dg.effects else "(no effect)"
    if periodic:
        f = np.fft.rfftfreq(r0.shape[0], dt)
        keep = np.ones(f.size, bool) if dg.lines is None else dg.lines
        R0, R1 = np.abs(np.fft.rfft(r0, axis=0)), np.abs(np.fft.rfft(r1, axis=0))
        for j, ax in enumerate(axes[:, 0]):
            ax.semilogy(f[keep], R0[keep, j], lw=0.8, label="residual, linear model")
            ax.semilogy(f[keep], R1[keep, j], lw=0.8, label=f"residual, {after}")
            ax.semilogy(f[keep], dg.noise_spectrum[test][keep, j], lw=0.8, color="0.5",
                        label="noise of the average (spread over periods)")
            ax.set_ylabel(f"|DFT| {outputs[j]}")
        axes[-1, 0].set_xlabel("frequency, Hz")
    else:
        t = np.arange(r0.shape[0]) * dt
        for j, ax in enumerate(axes[:, 0]):
            ax.plot(t, r0[:, j], lw=0.8, label="linear model")
            ax.plot(t, r1[:, j], lw=0.8, label=after)
            ax.set_ylabel(f"{outputs[j]} residual")
        axes[-1, 0].set_xlabel("t, s")
    axes[0, 0].legend(loc="upper right", fontsize=7)
    found = ", ".join(f"{e.kind}@{e.location or 'record'}" for e in dg.effects) or "none"
    axes[0, 0].set_title(f"NRMSE {dg.nrmse_before:.3g} -> {dg.nrmse_after:.3g} "
                         f"(noise floor {dg.noise_floor:.3g}); effects: {found}", fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


__all__ = ["Diagnosis", "FoundEffect", "plot_residuals"]
