"""Scenes: structures with analytic M, D, K and MuJoCo models that carry the same physics."""

from __future__ import annotations

import inspect
import json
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
    _check_keyword_types(name, factory, kw)
    try:
        return factory(**kw)
    except TypeError as exc:
        raise ValueError(f"scene {name!r}: {exc}") from None


def _check_keyword_types(name: str, factory: Callable[..., Scene], kw: dict) -> None:
    """A keyword whose default is an int (float) must be given an int (a number): a string
    reaching the factory fails deep inside it ("'<' not supported ...")."""
    params = inspect.signature(factory).parameters
    for key, value in kw.items():
        if key not in params:
            continue  # the factory's own TypeError names it
        default = params[key].default
        if isinstance(default, bool) or default is inspect.Parameter.empty or default is None:
            continue
        if isinstance(default, int) and (isinstance(value, bool) or not isinstance(value, int)):
            raise ValueError(f"scene {name!r}: {key} must be an integer, got {value!r}")
        if isinstance(default, float) and (
                isinstance(value, bool) or not isinstance(value, (int, float))):
            raise ValueError(f"scene {name!r}: {key} must be a number, got {value!r}")


def _parse_value(text: str) -> object:
    # JSON, as harness.studies.dataset parses its specs: 3, 2.5, true, [0, 2] or text
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_spec(spec: str) -> tuple[str, dict]:
    """``"name"`` or ``"name:key=value[:key=value]"`` -> (name, keywords); values are
    parsed as JSON (3, 2.5, true, [0, 2]) or kept as text (e.g. ``"chain:n=3"``)."""
    name, *parts = spec.strip().split(":")
    kw: dict = {}
    for part in parts:
        key, sep, value = part.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"scene {spec!r}: expected name:key=value[:key=value], got {part!r}")
        kw[key.strip()] = _parse_value(value.strip())
    return name.strip(), kw


def load_spec(spec: str) -> Scene:
    """:func:`load` from a spec string such as ``"chain:n=3"`` (see :func:`parse_spec`)."""
    name, kw = parse_spec(spec)
    return load(name, **kw)


__all__ = [
    "JointLayout", "Scene", "StateSpace", "Truth", "TrussLayout", "build_mjcf", "chain",
    "compute_truth", "load", "load_spec", "markov_parameters", "model_matrices", "mpc", "names",
    "parse_spec",
    "planar_truss", "random_system", "spring_mass_3dof", "state_space", "truss_layout",
]
