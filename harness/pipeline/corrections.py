"""The damping corrections the pipeline offers (``correction=`` of ``identify``,
``identify_periodic``, ``harness.run`` and the CLI's ``--correction``), and the refinement
of the coupled modes before them (``refine=``, ``--refine``), in one place so that every
route reads the flags the same way (docs/uncertainty.md section 3)."""

from __future__ import annotations

from harness.data.experiment import ExperimentError

#: "constrained" (the default): Vd scaled toward CBSI where the generalized mass would be
#: indefinite (and, on the pulse route's auto subset, close low-EMAC modes joined to their
#: group); "paper": the paper's unweighted least squares of Eq. 22.
CORRECTIONS = ("constrained", "paper")


#: What the pipeline does to the modes of the correction's groups before CBSI (``refine=``
#: of ``identify``, ``harness.run`` and the CLI's ``--refine``): "none" (the default), ERA's
#: modes as they are; "ml", their maximum-likelihood estimates on the Markov parameters
#: (:func:`identification.modal_refinement.refine_modes`; docs/uncertainty.md, "The
#: Cramer-Rao bound of the Xi goal").
REFINEMENTS = ("none", "ml")


def check_refine(refine: str) -> None:
    """Refuse an unknown ``refine`` with the choices named."""
    if refine not in REFINEMENTS:
        raise ExperimentError(f"refine must be one of {', '.join(REFINEMENTS)}, got "
                              f"{refine!r} ('ml': maximum-likelihood estimates of the "
                              "coupled modes; 'none': ERA's, the default)")


def check_correction(correction: str) -> None:
    """Refuse an unknown ``correction`` with the choices named."""
    if correction not in CORRECTIONS:
        raise ExperimentError(f"correction must be one of {', '.join(CORRECTIONS)}, got "
                              f"{correction!r} ('paper': the paper's unweighted Eq. 22 on the "
                              "auto subset; 'constrained': the default)")


def correction_mass(correction: str) -> str:
    """The ``mass`` rule of :func:`identification.correct` for a ``correction``."""
    check_correction(correction)
    return "shrink" if correction == "constrained" else "raise"
