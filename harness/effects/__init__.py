"""Undeclared effects: specs, parsing, and their injection into a simulation.

An effect is physics the linear model of a scene does not have. It is injected into the
simulated data and recorded only in the truth record (``TruthRecord.effects``), never in
the experiment record, so a diagnosis must find it from the data.

Two families:

* structural (in the MuJoCo model): ``coulomb_friction`` (joint ``frictionloss``, hard:
  ``solreffriction="0.001 1"``), ``cubic_stiffness`` (joint polynomial stiffness
  ``"a 0 k3"``: force = -k3 q^3 to ground), ``quadratic_damping`` (joint polynomial damping
  ``"a c2 0"``: force = -c2 v|v|), ``implicit_integrator`` (MuJoCo's implicit integrator at
  a coarse step);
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
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

#: kind -> (parameter names with defaults, whether a location is required, family)
KINDS: dict[str, tuple[dict[str, float | None], bool, str]] = {
    "sensor_bias": ({"offset": 0.0, "drift": 0.0}, True, "output"),
    "sensor_delay": ({"seconds": None}, True, "output"),
    "sample_offset": ({"seconds": None}, False, "output"),
    "unmodeled_mode": ({"frequency_hz": None, "damping_ratio": 0.01, "gain": 0.05}, False,
                       "output"),
    "coulomb_friction": ({"force": None}, True, "structural"),
    "cubic_stiffness": ({"k3": None}, True, "structural"),
    "quadratic_damping": ({"c2": None}, True, "structural"),
    "implicit_integrator": ({"substeps": 1.0}, False, "integrator"),
}
STRUCTURAL = tuple(k for k, v in KINDS.items() if v[2] == "structural")
OUTPUT_SIDE = tuple(k for k, v in KINDS.items() if v[2] == "output")


@dataclass(frozen=True)
class Effect:
    """One undeclared effect: kind, location (output/DOF name or None), parameters."""

    kind: str
    location: str | None = None
    parameters: dict[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict:
        """The truth-record form ``{"kind", "location", "parameters"}``."""
        return {"kind": self.kind, "location": self.location,
                "parameters": {k: float(v) for k, v in self.parameters.items()}}


def make_effect(kind: str, location: str | None = None, **parameters: float) -> Effect:
    """A validated :class:`Effect` (defaults filled in, unknown names refused)."""
    if kind not in KINDS:
        raise ValueError(f"unknown effect kind {kind!r}; choose one of {', '.join(KINDS)}")
    defaults, needs_location, _ = KINDS[kind]
    unknown = set(parameters) - set(defaults)
    if unknown:
        raise ValueError(f"effect {kind} has no parameter(s) {sorted(unknown)}; "
                         f"it takes {sorted(defaults)}")
    if needs_location and not location:
        raise ValueError(f"effect {kind} needs a location (an output or DOF name)")
    params = {}
    for name, default in defaults.items():
        value = parameters.get(name, default)
        if value is None:
            raise ValueError(f"effect {kind} needs parameter {name!r}")
        value = float(value)
        if not np.isfinite(value):
            raise ValueError(f"effect {kind}: {name} must be a finite number, got {value!r}")
        params[name] = value
    for name in ("seconds", "force", "k3", "c2", "frequency_hz", "damping_ratio"):
        if name in params and params[name] < 0:
            raise ValueError(f"effect {kind}: {name} must be >= 0, got {params[name]}")
    if kind == "implicit_integrator" and (params["substeps"] < 1
                                          or params["substeps"] != int(params["substeps"])):
        raise ValueError("effect implicit_integrator: substeps must be a positive integer")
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
        if KINDS[e.kind][2] == "structural":
            dof_index(scene, e.location)
        else:
            output_index(scene, e.location)


# ---------------------------------------------------------------------------- structural


_JOINT = re.compile(r'<joint name="[^"]*" type="slide"[^>]*?/>')


def _set_attr(tag: str, attr: str, value: str) -> str:
    pat = re.compile(rf'\s{attr}="([^"]*)"')
    if pat.search(tag):
        return pat.sub(f' {attr}="{value}"', tag, count=1)
    return tag.replace("/>", f' {attr}="{value}"/>', 1)


def _get_attr(tag: str, attr: str) -> float:
    m = re.search(rf'\s{attr}="([^"]*)"', tag)
    return float(m.group(1).split()[0]) if m else 0.0


def apply_to_mjcf(xml: str, scene, effects: Sequence[Effect]) -> str:
    """MJCF with the structural effects added to the joints of their DOFs.

    The slide joints appear in DOF order in every scene's MJCF, so DOF i is the i-th
    ``<joint ... type="slide">`` element. Without structural effects ``xml`` is returned
    unchanged.
    """
    structural = [e for e in effects if e.kind in STRUCTURAL]
    if not structural:
        return xml
    tags = _JOINT.findall(xml)
    if len(tags) != scene.n:
        raise ValueError(f"MJCF has {len(tags)} slide joints, scene has {scene.n} DOFs")
    new = list(tags)
    for e in structural:
        i = dof_index(scene, e.location)
        tag = new[i]
        if e.kind == "coulomb_friction":
            # a hard friction: MuJoCo's default solref makes frictionloss a soft constraint
            tag = _set_attr(tag, "frictionloss", repr(e.parameters["force"]))
            tag = _set_attr(tag, "solreffriction", "0.001 1")
        elif e.kind == "cubic_stiffness":
            a = _get_attr(tag, "stiffness")
            tag = _set_attr(tag, "stiffness", f"{a!r} 0 {e.parameters['k3']!r}")
        elif e.kind == "quadratic_damping":
            a = _get_attr(tag, "damping")
            tag = _set_attr(tag, "damping", f"{a!r} {e.parameters['c2']!r} 0")
        new[i] = tag
    out, pos = [], 0
    for old, tag in zip(tags, new, strict=True):
        k = xml.index(old, pos)
        out.append(xml[pos:k])
        out.append(tag)
        pos = k + len(old)
    out.append(xml[pos:])
    return "".join(out)


def integrator_override(effects: Sequence[Effect]) -> tuple[str, int] | None:
    """(integrator, substeps) of an ``implicit_integrator`` effect, or None."""
    for e in effects:
        if e.kind == "implicit_integrator":
            return "implicit", int(e.parameters["substeps"])
    return None


def mujoco_response(scene, u: np.ndarray, effects: Sequence[Effect], *, dt: float,
                    substeps: int, integrator: str = "RK4",
                    process_force: np.ndarray | None = None,
                    output_quantity: str = "displacement") -> np.ndarray:
    """(B, N, p) MuJoCo response of ``scene`` with its structural/integrator effects."""
    import mujoco

    from harness.simulation import mujoco_tests as simulate

    over = integrator_override(effects)
    if over is not None:
        integrator, substeps = over
    xml = scene.mjcf(timestep=dt / substeps, integrator=integrator,
                     output_quantity=output_quantity)
    model = mujoco.MjModel.from_xml_string(apply_to_mjcf(xml, scene, effects))
    u = np.asarray(u, float)
    pf = None if process_force is None else np.asarray(process_force, float).reshape(
        u.shape[0], u.shape[1], scene.n)
    return simulate._rollout([model] * u.shape[0], u, substeps, pf)


# ---------------------------------------------------------------------------- at logging


def delay_signal(y: np.ndarray, dt: float, seconds: float) -> np.ndarray:
    """y read ``seconds`` late: y(t - seconds) along axis -2 (rest before the record).

    Whole samples shift exactly; the fraction is a cubic-spline interpolation with the
    system at rest (y = 0) before t = 0, as for a test started from rest.
    """
    from scipy.interpolate import CubicSpline

    y = np.asarray(y, float)
    if seconds == 0:
        return y.copy()
    n = y.shape[-2]
    pad = 4
    yy = np.concatenate([np.zeros(y.shape[:-2] + (pad, y.shape[-1])), y], axis=-2)
    t = (np.arange(n + pad) - pad) * dt
    spline = CubicSpline(t, yy, axis=-2)
    tq = np.arange(n) * dt - seconds
    out = spline(np.maximum(tq, t[0]))
    out[..., tq < t[0], :] = 0.0
    return out


def mode_response(u: np.ndarray, b: np.ndarray, dt: float, frequency_hz: float,
                  damping_ratio: float) -> np.ndarray:
    """(B, N) exact ZOH response of x'' + 2 z w x' + w^2 x = u @ b (unit modal mass)."""
    import scipy.linalg

    w = 2 * np.pi * frequency_hz
    A = np.array([[0.0, 1.0], [-w * w, -2 * damping_ratio * w]])
    E = scipy.linalg.expm(np.block([[A, np.array([[0.0], [1.0]])], [np.zeros((1, 3))]]) * dt)
    Ad, bd = E[:2, :2], E[:2, 2]
    f = np.asarray(u, float) @ np.asarray(b, float)
    x = np.zeros((f.shape[0], 2))
    out = np.empty(f.shape)
    for k in range(f.shape[1]):
        out[:, k] = x[:, 0]
        x = x @ Ad.T + f[:, k, None] * bd
    return out


def apply_at_logging(y: np.ndarray, u: np.ndarray, t: np.ndarray, scene,
                     effects: Sequence[Effect], dt: float) -> np.ndarray:
    """(B, N, p) clean outputs with the output-side effects applied, in spec order."""
    y = np.array(y, dtype=float)
    for e in effects:
        prm = e.parameters
        j = None if e.location is None else output_index(scene, e.location)
        if e.kind == "sensor_bias":
            y[..., j] += prm["offset"] + prm["drift"] * t
        elif e.kind == "sensor_delay":
            y[..., j : j + 1] = delay_signal(y[..., j : j + 1], dt, prm["seconds"])
        elif e.kind == "sample_offset":
            y = delay_signal(y, dt, prm["seconds"])
        elif e.kind == "unmodeled_mode":
            # the mode is driven by every input alike; its modal response is scaled so its
            # peak is ``gain`` times the peak of the clean outputs it is added to
            x = mode_response(u, np.ones(u.shape[-1]), dt, prm["frequency_hz"],
                              prm["damping_ratio"])
            cols = slice(None) if j is None else slice(j, j + 1)
            scale = prm["gain"] * np.max(np.abs(y[..., cols])) / max(np.max(np.abs(x)), 1e-300)
            y[..., cols] += scale * x[..., None]
    return y


__all__ = ["Effect", "KINDS", "OUTPUT_SIDE", "STRUCTURAL", "apply_at_logging", "apply_to_mjcf",
           "as_effects", "delay_signal", "dof_index", "integrator_override", "make_effect",
           "mode_response", "mujoco_response", "output_index", "parse_effect", "validate"]
