"""The damping corrections the pipeline offers (``correction=`` of ``identify``,
``identify_periodic``, ``harness.run`` and the CLI's ``--correction``), in one place so that
every route reads the flag the same way (docs/uncertainty.md section 3)."""

from __future__ import annotations

from harness.data.experiment import ExperimentError

#: "constrained" (the default): Vd scaled toward CBSI where the generalized mass would be
#: indefinite (and, on the pulse route's auto subset, close low-EMAC modes joined to their
#: group); "paper": the paper's unweighted least squares of Eq. 22.
CORRECTIONS = ("constrained", "paper")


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
