"""Scenes: structures with analytic M, D, K and MuJoCo models that carry the same physics."""

from __future__ import annotations

from collections.abc import Callable

from .chain import chain
from .mjcf import build_mjcf, model_matrices
from .random_system import random_system
from .scene import JointLayout, Scene, TrussLayout
from .spring_mass import spring_mass_3dof
from .truss import planar_truss, truss_layout
from .truth import StateSpace, Truth, compute_truth, markov_parameters, mpc, state_space

_FACTORIES: dict[str, Callable[..., Scene]] = {
    "spring_mass_3dof": spring_mass_3dof,
    "chain": chain,
    "planar_truss_36dof": planar_truss,
    "random": random_system,
}


def names() -> tuple[str, ...]:
    """Names :func:`load` accepts."""
    return tuple(_FACTORIES)


def load(name: str, **kw) -> Scene:
    """Build a scene by name; keywords go to its factory (e.g. ``n=``, ``seed=``, ``n_bays=``).

    Raises
    ------
    ValueError
        For an unknown name or keyword, naming the valid ones.
    """
    try:
        factory = _FACTORIES[name]
    except KeyError:
        raise ValueError(f"unknown scene {name!r}; choose one of {', '.join(names())}") from None
    try:
        return factory(**kw)
    except TypeError as exc:
        raise ValueError(f"scene {name!r}: {exc}") from None


__all__ = [
    "JointLayout", "Scene", "StateSpace", "Truth", "TrussLayout", "build_mjcf", "chain",
    "compute_truth", "load", "markov_parameters", "model_matrices", "mpc", "names",
    "planar_truss", "random_system", "spring_mass_3dof", "state_space", "truss_layout",
]
