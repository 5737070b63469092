"""The effect kinds, by name. Adding a kind: write its module (see ``docs/adding-an-effect.md``)
and list its ``KIND`` here; the order is the order the candidate search tries them in (ties:
the first wins) and the order errors list them in."""

from __future__ import annotations

from . import (
    coulomb_friction,
    cubic_stiffness,
    implicit_integrator,
    quadratic_damping,
    quadratic_stiffness,
    relative,
    sample_offset,
    sensor_bias,
    sensor_delay,
    unmodeled_mode,
)
from .base import EffectKind

#: name -> kind (a plain dict: a test may add a kind with ``monkeypatch.setitem``)
KINDS: dict[str, EffectKind] = {k.name: k for k in (
    sensor_bias.KIND,
    sensor_delay.KIND,
    sample_offset.KIND,
    unmodeled_mode.KIND,
    coulomb_friction.KIND,
    cubic_stiffness.KIND,
    quadratic_damping.KIND,
    quadratic_stiffness.KIND,
    *relative.KINDS,
    implicit_integrator.KIND,
)}


def get(name: str) -> EffectKind:
    """The kind called ``name`` (ValueError listing the kinds otherwise)."""
    try:
        return KINDS[name]
    except KeyError:
        raise ValueError(f"unknown effect kind {name!r}; choose one of "
                         f"{', '.join(KINDS)}") from None


def family(name: str) -> str:
    """"output", "structural" or "integrator" of kind ``name``."""
    return get(name).family


__all__ = ["KINDS", "family", "get"]
