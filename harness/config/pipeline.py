"""Tuned thresholds of the pipeline (identify, scoring), once, with their meaning.

Each value was chosen on the project's scenes; where it was measured is said beside it.
``PIPELINE`` is the default; functions that take a threshold default to it.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class IdentifyThresholds:
    """What :func:`harness.pipeline.identify.identify` keeps and couples."""

    #: Modes below this EMAC are treated as noise (Pappa et al. 1993 use 0.5 .. 0.8).
    emac_min: float = 0.5
    #: Modes more damped than this are not structural (the paper's 3-DOF example: 0.39).
    zeta_max: float = 0.6
    #: Modes below this MPC are "complex" (low-MPC): the "auto" correction subset couples
    #: them, the regression's low-MPC metrics average over the exact ones, a dataset's
    #: truth summary counts them. The one definition of "low-MPC".
    mpc_complex: float = 0.85
    #: Extra states ERA is asked for beyond the suggested order (noise modes absorb noise).
    order_margin: int = 48
    #: Complex modes closer than this relative frequency gap are corrected together.
    cluster_gap: float = 0.1
    #: Consecutive stable orders of the stabilization diagram that make a pole physical
    #: (noise poles on the truss at 1 % noise chained for at most 5).
    stable_orders: int = 8


@dataclass(frozen=True)
class ScoringThresholds:
    """When :func:`harness.pipeline.scoring.pair_modes` pairs an identified and an exact
    mode (Hungarian assignment on 1 - MAC + relative frequency distance)."""

    #: A pair needs at least this MAC at the sensors ...
    pair_mac_min: float = 0.5
    #: ... and natural frequencies within this relative distance.
    pair_freq_tol: float = 0.3


@dataclass(frozen=True)
class PipelineConfig:
    """Every tuned threshold of :mod:`harness.pipeline`."""

    identify: IdentifyThresholds = field(default_factory=IdentifyThresholds)
    scoring: ScoringThresholds = field(default_factory=ScoringThresholds)


#: The defaults.
PIPELINE = PipelineConfig()
#: The one low-MPC threshold (see :attr:`IdentifyThresholds.mpc_complex`).
MPC_COMPLEX = PIPELINE.identify.mpc_complex

__all__ = ["IdentifyThresholds", "MPC_COMPLEX", "PIPELINE", "PipelineConfig",
           "ScoringThresholds"]
