"""Tuned thresholds of the pipeline (identify, scoring), once, with their meaning.

Each value was chosen on the project's scenes; where it was measured is said beside it.
``PIPELINE`` is the default; functions that take a threshold default to it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

# identification is the lower layer: its mode-selection thresholds are the ones used
from identification.mode_selection import CLUSTER_GAP as MODE_SELECTION_CLUSTER_GAP
from identification.mode_selection import MPC_COMPLEX as MODE_SELECTION_MPC_COMPLEX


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
    mpc_complex: float = MODE_SELECTION_MPC_COMPLEX
    #: Extra states ERA is asked for beyond the suggested order (noise modes absorb noise).
    order_margin: int = 48
    #: Complex modes closer than this relative frequency gap are corrected together
    #: (identification.mode_selection.frequency_groups).
    cluster_gap: float = MODE_SELECTION_CLUSTER_GAP
    #: Consecutive stable orders of the stabilization diagram that make a pole physical
    #: (noise poles on the truss at 1 % noise chained for at most 5).
    stable_orders: int = 8
    #: Below this median signal-to-noise ratio (RMS of the realization's pulse response
    #: over the noise std the ERA residual shows, per channel) a record is refused as too
    #: noisy. Measured (3-DOF and chain, seed 0): 98-100 at 1 % noise, 5-20 at 5-20 %, 0.8
    #: at 100 %, 0.09-0.17 at 500 %, where ERA's stable "modes" (31 on the 3-DOF) are noise.
    min_snr: float = 1.0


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
