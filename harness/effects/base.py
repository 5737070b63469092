"""The interface every effect kind provides, and the two effect records.

* :class:`Effect` names an effect (kind, location as an output or DOF name, parameters): what
  a simulation injects, the truth record lists and a diagnosis reports.
* :class:`FittedEffect` is the same effect inside a diagnosis model: its location is an output
  index.
* :class:`Candidate` is a :class:`FittedEffect` with its first-order score.
* :class:`EffectKind` is one kind's behaviour: parameters with defaults and bounds, injection
  into a simulation (MJCF edit and/or at logging), its term in the diagnosis model (a
  structural force, a discrete-time map or an output transform), its first-order signature
  for the candidate search and its public JSON form. One module per kind implements it;
  :mod:`harness.effects.registry` lists them (see ``docs/adding-an-effect.md``).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

#: families: output-side (at logging / an output transform), structural (a force at a DOF),
#: integrator (the simulator's time stepping)
FAMILIES = ("output", "structural", "integrator")


@dataclass(frozen=True)
class Effect:
    """One undeclared effect: kind, location (output/DOF name or None), parameters."""

    kind: str
    location: str | None = None
    parameters: dict[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict:
        """The truth-record form ``{"kind", "location", "parameters"}``."""
        return {"kind": self.kind, "location": self.location,
                "parameters": {k: float(v) for k, v in self.parameters.items()}}


@dataclass(frozen=True)
class FittedEffect:
    """An effect in a diagnosis model: kind, output index (or None), its parameters."""

    kind: str
    channel: int | None
    parameters: dict[str, float]


@dataclass(frozen=True)
class RelativeEffect(FittedEffect):
    """An effect between two outputs (a relative kind): force +f at ``channel`` and -f at
    ``other``, driven by the difference of their displacements and velocities."""

    other: int | None = None


@dataclass(frozen=True)
class Candidate:
    """A scored candidate effect: the fraction of the weighted residual energy its
    regressor explains, its correlation with the residual, and the evidence in words."""

    effect: FittedEffect
    explained: float
    correlation: float
    evidence: str


class SearchContext(Protocol):
    """What a kind's :meth:`EffectKind.signature` may read and call (built by the search).

    Attributes: ``data`` (the record the fit sees, :class:`harness.diagnosis.records.Data`),
    ``fit`` (the current fit), ``config`` (:class:`harness.config.diagnosis.DiagnosisConfig`),
    ``rw`` (weighted residual), ``sse`` (its energy), ``t`` (sample times, s), ``ydot``
    (d prediction / dt), ``pos``/``vel`` ((B, N, p) model displacement and velocity at the
    outputs), ``have`` ({(kind, channel)} already in the model), ``Q`` (orthonormal basis
    of the linear parameters' Jacobian, or None), ``band_start`` (Hz: the noise floor is read
    above it), ``first_order`` (score without nonlinear trial simulations).
    """

    data: Any
    fit: Any
    config: Any
    rw: np.ndarray
    sse: float
    t: np.ndarray
    ydot: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    have: set
    Q: np.ndarray | None
    band_start: float
    #: score by first-order signatures of the linear model's response only, no nonlinear
    #: trial simulation (a large model: the 36-DOF truss, where one is ~1 s)
    first_order: bool

    def score(self, x: np.ndarray) -> tuple[float, float, float]:
        """(explained SSE, coefficient, correlation) of the residual on a weighted regressor,
        projected off what the linear parameters absorb."""

    def regressor(self, kind: str, channel: int | None, x: np.ndarray, params_from_coef,
                  what: str) -> Candidate | None:
        """A candidate scored on the unweighted (B, Ns, p) regressor ``x`` (None if present)."""

    def force_response(self, channel: int, force: np.ndarray) -> np.ndarray:
        """(B, Ns, p) scored response of the linear model to a (B, N) force at ``channel``."""

    def evaluate(self, effects: Sequence[FittedEffect]) -> Any:
        """The current linear model with ``effects``, not refitted (a Fit)."""

    def trial_fit(self, effects: Sequence[FittedEffect], **kw) -> Any:
        """A short fit of the current model with ``effects`` (a Fit)."""

    def family(self, kind: str) -> str:
        """The family of kind ``kind`` (from the registry the search uses)."""


@dataclass(frozen=True)
class EffectKind:
    """One effect kind. Subclasses override the hooks of their family.

    Attributes
    ----------
    name : the kind's name (CLI, JSON, truth record).
    family : "output", "structural" or "integrator".
    defaults : parameter names with defaults (None: required), in fit order.
    needs_location : the kind must be given an output (or DOF) name.
    nonnegative : parameters that must be >= 0.
    per_channel : its candidate signature is tried once per output channel.
    kernel_code : structural kinds whose force law the compiled kernel runs
        (:mod:`harness.diagnosis.kernel`: 0 dry friction, 1 cubic, 2 quadratic damping,
        3 even quadratic, 4 linear damping), in their first parameter; None: the Python
        loop runs the kind's :meth:`force`.
    relative : the force acts between two outputs (a :class:`RelativeEffect`), not to ground.
    """

    name: str
    family: str
    defaults: Mapping[str, float | None]
    needs_location: bool = False
    nonnegative: tuple[str, ...] = ()
    per_channel: bool = False
    kernel_code: int | None = None
    relative: bool = False

    # ------------------------------------------------------------------ parameters
    def check(self, params: dict[str, float]) -> None:
        """Refuse parameters outside the kind's domain (ValueError naming the fix)."""
        for name in self.nonnegative:
            if params[name] < 0:
                raise ValueError(f"effect {self.name}: {name} must be >= 0, got {params[name]}")

    def fit_names(self, p: int, channel: int | None) -> tuple[str, ...]:
        """Names of the fitted parameters (in fit order) for ``p`` outputs."""
        return tuple(self.defaults)

    def parameter_names(self, e: FittedEffect, p: int) -> tuple[str, ...]:
        """Names of ``e``'s fitted parameters (in fit order): :meth:`fit_names`, unless the
        fitted set depends on the effect itself (an extra mode's input participations)."""
        return self.fit_names(p, e.channel)

    def bounds(self, name: str, dt: float, config) -> tuple[float, float]:
        """Physical (lo, hi) bounds of fitted parameter ``name`` (dt in seconds)."""
        return -np.inf, np.inf

    # ------------------------------------------------------------------ injection
    def edit_joint(self, tag: str, params: dict[str, float]) -> str:
        """The MJCF ``<joint .../>`` tag of the effect's DOF with the effect added."""
        return tag

    def integrator(self, params: dict[str, float]) -> tuple[str, int] | None:
        """(MuJoCo integrator, sub-steps per sample) the simulation must use, or None."""
        return None

    def at_logging(self, y: np.ndarray, u: np.ndarray, t: np.ndarray, dt: float,
                   channel: int | None, params: dict[str, float]) -> np.ndarray:
        """(B, N, p) clean outputs with the effect applied at logging (before the noise)."""
        return y

    # ------------------------------------------------------------------ diagnosis model
    def force(self, params: dict[str, float], pos: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """Smooth structural force on the structure at the DOF for its displacement and
        velocity there (structural kinds; dry friction is :meth:`friction_limit`)."""
        return np.zeros_like(vel)

    def friction_limit(self, params: dict[str, float]) -> float | None:
        """Dry friction force bound (stick/slip, MuJoCo's hard frictionloss), or None."""
        return None

    def discrete_map(self, mm, dt: float,
                     params: dict[str, float]) -> tuple[np.ndarray, np.ndarray] | None:
        """(Ad, Bd) per sample of the modal model ``mm`` (``omega2``, ``Xi``, ``phi_u``) as
        the simulator steps it, or None (integrator kinds)."""
        return None

    def added_mode(self, params: dict[str, float], mm) -> tuple | None:
        """The mode this effect adds to the modal model ``mm`` (a ``ModalModel``), or None:
        ``(omega2, Xi diagonal entry, (n,) Xi coupling to mm's modes, (p,) shape at the
        outputs, (m,) participation at the inputs)`` (rad/s units as ``ModalModel``)."""
        return None

    def output(self, y: np.ndarray, u: np.ndarray, t: np.ndarray, dt: float,
               channel: int | None, params: dict[str, float], quantity: str,
               hold: str) -> np.ndarray:
        """(B, N, p) predicted outputs with the effect's output transform applied."""
        return y

    # ------------------------------------------------------------------ search and report
    def check_fit(self, effects: Sequence[FittedEffect], config, mm=None) -> str | None:
        """Why a fitted model ``mm`` (a ``ModalModel``; None: not known) with ``effects`` is
        not physical for this kind (the search then refuses the fit, recording the reason in
        ``trials``), or None."""
        return None

    def signature(self, ctx: SearchContext, channel: int | None) -> list[Candidate]:
        """Candidates of this kind scored on the current residual (first order)."""
        return []

    def public(self, e: FittedEffect, outputs: Sequence[str], weight: np.ndarray,
               config) -> tuple[str | None, dict[str, float]]:
        """(location, parameters) in the pinned JSON form."""
        return (None if e.channel is None else outputs[e.channel]), dict(e.parameters)

    def public_std(self, std: dict[str, float], outputs: Sequence[str]) -> dict[str, float]:
        """Parameter standard deviations keyed as :meth:`public` keys the parameters."""
        return dict(std)


# ---------------------------------------------------------------------------- MJCF helpers


def set_attr(tag: str, attr: str, value: str) -> str:
    """``tag`` with attribute ``attr`` set to ``value`` (added when absent)."""
    pat = re.compile(rf'\s{attr}="([^"]*)"')
    if pat.search(tag):
        return pat.sub(f' {attr}="{value}"', tag, count=1)
    return tag.replace("/>", f' {attr}="{value}"/>', 1)


def get_attr(tag: str, attr: str) -> float:
    """First number of attribute ``attr`` of ``tag`` (0 when absent)."""
    m = re.search(rf'\s{attr}="([^"]*)"', tag)
    return float(m.group(1).split()[0]) if m else 0.0


__all__ = ["FAMILIES", "Candidate", "Effect", "EffectKind", "FittedEffect", "RelativeEffect",
           "SearchContext", "get_attr", "set_attr"]
