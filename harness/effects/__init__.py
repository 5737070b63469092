"""Undeclared effects: one module per kind, a registry, specs and their injection.

An effect is physics the linear model of a scene does not have. It is injected into the
simulated data and recorded only in the truth record (``TruthRecord.effects``), never in
the experiment record, so a diagnosis must find it from the data.

Three families (:mod:`harness.effects.registry` lists the kinds; each module says what its
kind is and does, behind :class:`harness.effects.base.EffectKind`):

* structural (in the MuJoCo model): ``coulomb_friction`` (joint ``frictionloss``, hard:
  ``solreffriction="0.001 1"``), ``cubic_stiffness`` (joint polynomial stiffness
  ``"a 0 k3"``: force = -k3 q^3 to ground), ``quadratic_damping`` (joint polynomial damping
  ``"a c2 0"``: force = -c2 v|v|);
* integrator: ``implicit_integrator`` (MuJoCo's implicit integrator at a coarse step);
* at logging (applied to the clean sensor data, before the measurement noise):
  ``sensor_bias`` (offset + drift * t on one channel), ``sensor_delay`` (one channel read
  ``seconds`` late: cubic-spline fractional delay), ``sample_offset`` (every channel read
  ``seconds`` late: the whole record shifted against its inputs), ``unmodeled_mode`` (an extra
  lightly damped mode driven by the input and seen at one channel or all).

CLI syntax (``--effect``, repeatable): ``KIND[:LOCATION][:key=value[,key=value...]]``, e.g.
``coulomb_friction:q2:force=0.05``, ``sensor_delay:q1:seconds=0.004``,
``cubic_stiffness:q3:k3=2000``, ``sensor_bias:q1:offset=0.01,drift=0.001``,
``unmodeled_mode:frequency_hz=3,damping_ratio=0.01,gain=0.05``,
``implicit_integrator:substeps=1``. LOCATION is an output name (or a DOF name).

This package imports neither MuJoCo nor :mod:`harness.simulation` (which imports it): the
compiled model with the effects is :mod:`harness.simulation.effect_injection`.
"""

from __future__ import annotations

from .base import Candidate, Effect, EffectKind, FittedEffect
from .inject import (
    apply_at_logging,
    apply_to_mjcf,
    as_effects,
    dof_index,
    integrator_override,
    is_output_side,
    make_effect,
    output_index,
    parse_effect,
    validate,
)
from .lti import delay_signal, mode_response
from .registry import KINDS

#: kinds per family, in registry order
STRUCTURAL = tuple(k for k, v in KINDS.items() if v.family == "structural")
OUTPUT_SIDE = tuple(k for k, v in KINDS.items() if v.family == "output")

__all__ = ["KINDS", "OUTPUT_SIDE", "STRUCTURAL", "Candidate", "Effect", "EffectKind",
           "FittedEffect", "apply_at_logging", "apply_to_mjcf", "as_effects", "delay_signal",
           "dof_index", "integrator_override", "is_output_side", "make_effect", "mode_response",
           "output_index", "parse_effect", "validate"]
