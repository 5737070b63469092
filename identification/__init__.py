"""Identification: ERA -> continuous-time complex modes -> CBSI -> damping correction.

Alvin, Peterson & Park, "Extraction of Normal Modes and Full Modal Damping from Complex
Modal Parameters", AIAA J. 35(7), 1997. numpy and scipy only; nothing here knows of
MuJoCo or files.
"""

from .cbsi import CbsiModel, cbsi
from .correction import (
    CorrectedModel,
    CorrectionWeights,
    consistency_residual,
    correct,
    generalized_matrices,
)
from .era import EraResult, block_hankel, era, leading_svd, suggest_order
from .errors import IdentificationError
from .frf import markov_from_frf, markov_from_periodic
from .indicators import emac, mac, mpc, select_modes_by_mpc, standard_real_mode
from .inverse import PhysicalModel, physical_from_complex_modes, physical_from_normal_modes
from .modal import (
    ComplexModes,
    complex_modes_continuous,
    complex_modes_discrete,
    to_continuous,
    to_discrete,
)
from .okid import OkidResult, okid
from .output_quantity import to_displacement
from .realization import (
    ContinuousRealization,
    DiscreteRealization,
    markov_from_statespace,
    markov_parameters,
)
from .stabilization import StabilizationDiagram, physical_modes, stabilization

__all__ = [
    "OkidResult",
    "PhysicalModel",
    "StabilizationDiagram",
    "markov_from_frf",
    "markov_from_periodic",
    "okid",
    "physical_from_complex_modes",
    "physical_from_normal_modes",
    "physical_modes",
    "stabilization",
    "CbsiModel",
    "ComplexModes",
    "ContinuousRealization",
    "CorrectedModel",
    "CorrectionWeights",
    "DiscreteRealization",
    "EraResult",
    "IdentificationError",
    "block_hankel",
    "cbsi",
    "complex_modes_continuous",
    "complex_modes_discrete",
    "consistency_residual",
    "correct",
    "emac",
    "era",
    "generalized_matrices",
    "leading_svd",
    "mac",
    "markov_from_statespace",
    "markov_parameters",
    "mpc",
    "select_modes_by_mpc",
    "standard_real_mode",
    "suggest_order",
    "to_continuous",
    "to_discrete",
    "to_displacement",
]
