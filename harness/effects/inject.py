"""Effect specs (validation, the ``--effect`` syntax) and their injection: the MJCF edit of
the structural kinds and the logging-side transform of the output kinds. Pure text and
numpy: compiling and running the MuJoCo model is :mod:`harness.simulation.effect_injection`."""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np

from . import registry
from .base import Effect


def make_effect(kind: str, location: str | None = None, **parameters: float) -> Effect:
    """A validated :class:`Effect` (defaults filled in, unknown names refused)."""
    k = registry.get(kind)
    unknown = set(parameters) - set(k.defaults)
    if unknown:
        raise ValueError(f"effect {kind} has no parameter(s) {sorted(unknown)}; "
                         f"it takes {sorted(k.defaults)}")
    if k.needs_location and not location:
        raise ValueError(f"effect {kind} needs a location (an output or DOF name)")
    params = {}
    for name, default in k.defaults.items():
        value = parameters.get(name, default)
        if value is None:
            raise ValueError(f"effect {kind} needs parameter {name!r}")
        value = float(value)
        if not np.isfinite(value):
            raise ValueError(f"effect {kind}: {name} must be a finite number, got {value!r}")
        params[name] = value
    k.check(params)
    return Effect(kind, location or None, params)


def parse_effect(text: str) -> Effect:
    """Parse ``KIND[:LOCATION][:key=value[,key=value...]]`` (the ``--effect`` syntax)."""
    parts = [p for p in str(text).strip().split(":")]
    if not parts or not parts[0]:
        raise ValueError(f"empty effect spec {text!r}; expected KIND[:LOCATION][:key=value,...]")
    kind, location, params = parts[0], None, {}
    for part in parts[1:]:
        if "=" in part:
            for item in part.split(","):
                if not item:
                    continue
                key, sep, value = item.partition("=")
                if not sep or not key:
                    raise ValueError(f"bad parameter {item!r} in effect {text!r}; use key=value")
                try:
                    params[key.strip()] = float(value)
                except ValueError:
                    raise ValueError(f"parameter {key!r} of effect {text!r} is not a number: "
                                     f"{value!r}") from None
        elif location is None and part:
            location = part
        else:
            raise ValueError(f"effect {text!r}: unexpected field {part!r}")
    return make_effect(kind, location, **params)


def as_effects(effects: Sequence[Effect | dict | str]) -> tuple[Effect, ...]:
    """Effects from Effect objects, truth-record dicts or CLI strings."""
    out = []
    for e in effects:
        if isinstance(e, Effect):
            out.append(make_effect(e.kind, e.location, **e.parameters))
        elif isinstance(e, str):
            out.append(parse_effect(e))
        elif isinstance(e, dict):
            out.append(make_effect(e["kind"], e.get("location"), **e.get("parameters", {})))
        else:
            raise ValueError(f"not an effect: {e!r}")
    return tuple(out)


def dof_index(scene, location: str) -> int:
    """DOF index of an output name or DOF name of ``scene``."""
    if location in scene.output_names:
        return int(scene.sensors[scene.output_names.index(location)])
    if location in scene.dof_names:
        return int(scene.dof_names.index(location))
    raise ValueError(f"effect location {location!r} is neither an output "
                     f"({', '.join(scene.output_names)}) nor a DOF of scene {scene.name!r}")


def output_index(scene, location: str) -> int:
    """Output channel index of an output name (or of a sensed DOF name)."""
    if location in scene.output_names:
        return scene.output_names.index(location)
    if location in scene.dof_names:
        dof = scene.dof_names.index(location)
        if dof in scene.sensors:
            return list(scene.sensors).index(dof)
    raise ValueError(f"effect location {location!r} is not an output of scene {scene.name!r} "
                     f"({', '.join(scene.output_names)})")


def validate(scene, effects: Sequence[Effect]) -> None:
    """Refuse effects whose location does not exist in ``scene``."""
    for e in effects:
        if e.location is None:
            continue
        if registry.family(e.kind) == "structural":
            dof_index(scene, e.location)
        else:
            output_index(scene, e.location)


def is_output_side(e: Effect) -> bool:
    """The effect is applied at logging (the MuJoCo model is the plain scene's)."""
    return registry.family(e.kind) == "output"


_JOINT = re.compile(r'<joint name="[^"]*" type="slide"[^>]*?/>')


def apply_to_mjcf(xml: str, scene, effects: Sequence[Effect]) -> str:
    """MJCF with the structural effects added to the joints of their DOFs.

    The slide joints appear in DOF order in every scene's MJCF, so DOF i is the i-th
    ``<joint ... type="slide">`` element. Without structural effects ``xml`` is returned
    unchanged.
    """
    structural = [e for e in effects if registry.family(e.kind) == "structural"]
    if not structural:
        return xml
    tags = _JOINT.findall(xml)
    if len(tags) != scene.n:
        raise ValueError(f"MJCF has {len(tags)} slide joints, scene has {scene.n} DOFs")
    new = list(tags)
    for e in structural:
        i = dof_index(scene, e.location)
        new[i] = registry.get(e.kind).edit_joint(new[i], e.parameters)
    out, pos = [], 0
    for old, tag in zip(tags, new, strict=True):
        k = xml.index(old, pos)
        out.append(xml[pos:k])
        out.append(tag)
        pos = k + len(old)
    out.append(xml[pos:])
    return "".join(out)


def integrator_override(effects: Sequence[Effect]) -> tuple[str, int] | None:
    """(integrator, substeps) an integrator effect imposes, or None."""
    for e in effects:
        over = registry.get(e.kind).integrator(e.parameters)
        if over is not None:
            return over
    return None


def apply_at_logging(y: np.ndarray, u: np.ndarray, t: np.ndarray, scene,
                     effects: Sequence[Effect], dt: float) -> np.ndarray:
    """(B, N, p) clean outputs with the output-side effects applied, in spec order."""
    y = np.array(y, dtype=float)
    for e in effects:
        j = None if e.location is None else output_index(scene, e.location)
        y = registry.get(e.kind).at_logging(y, u, t, dt, j, e.parameters)
    return y


__all__ = ["apply_at_logging", "apply_to_mjcf", "as_effects", "dof_index",
           "integrator_override", "is_output_side", "make_effect", "output_index",
           "parse_effect", "validate"]
