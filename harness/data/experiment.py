"""An experiment: tests on one structure, as arrays (what an MCAP file v1 holds)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

OUTPUT_QUANTITIES = ("displacement", "velocity", "acceleration")
EXCITATIONS = ("pulse", "arbitrary")
#: SI units of a force input and of each output quantity (what a simulation records).
SI_INPUT_UNITS = "N"
SI_OUTPUT_UNITS = {"displacement": "m", "velocity": "m/s", "acceleration": "m/s^2"}


class ExperimentError(ValueError):
    """An experiment (or file) that breaks the format; the message says what and how to fix."""


def _frozen_array(a, shape: tuple[int, ...], label: str) -> np.ndarray:
    arr = np.array(a, dtype=float)
    if arr.shape != shape:
        raise ExperimentError(f"{label} has shape {arr.shape}, expected {shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ExperimentError(f"{label} contains NaN or inf (first at index {tuple(bad)})")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Test:
    """One test: input history u (N, m), outputs y (N, p), sample times t (N,) in seconds.

    ``input`` names the excited input, ``excitation`` is "pulse" (force pulse held one
    sample at t[0]) or "arbitrary". ``topic`` is the MCAP channel (default "/test/<k>").
    """

    __test__ = False  # not a pytest test class, whatever module imports it

    input: str
    excitation: str
    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    topic: str | None = None


@dataclass(frozen=True, eq=False)
class TruthRecord:
    """What a simulation knows (the ``modal_harness/truth`` record); only scoring reads it.

    M, D, K (n, n); B (n, m) input influence; H (p, n) output selection; ``noise`` what
    noise was added (free-form JSON object); ``effects`` list of
    {"kind", "location", "parameters"} dictionaries.
    """

    M: np.ndarray
    D: np.ndarray
    K: np.ndarray
    B: np.ndarray
    H: np.ndarray
    noise: dict = field(default_factory=dict)
    effects: tuple[dict, ...] = ()


@dataclass(frozen=True, eq=False)
class Experiment:
    """Tests on one structure with a fixed set of inputs and outputs.

    Attributes
    ----------
    dt : sampling interval, seconds.
    inputs, outputs : channel names (m and p of them).
    output_quantity : "displacement", "velocity" or "acceleration".
    collocated : {input name: output name}.
    tests : the tests; each t is uniform with step dt.
    scene, description : optional labels.
    truth : the simulation truth, or None for measured data.
    input_units, output_units : units of every column of u and of y (e.g. "N", "m/s^2"),
        or None when not known (files written before the keys existed).
    """

    dt: float
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    output_quantity: str
    collocated: dict[str, str]
    tests: tuple[Test, ...]
    scene: str | None = None
    description: str | None = None
    truth: TruthRecord | None = None
    input_units: str | None = None
    output_units: str | None = None

    def __post_init__(self) -> None:
        for label in ("input_units", "output_units"):
            value = getattr(self, label)
            if value is not None and not (isinstance(value, str) and value.strip()):
                raise ExperimentError(
                    f"{label} must be a non-empty unit name such as 'N' or 'm/s^2', or None "
                    f"when unknown; got {value!r}")
        dt = float(self.dt)
        if not (np.isfinite(dt) and dt > 0):
            raise ExperimentError(f"dt must be a positive number of seconds, got {self.dt!r}")
        object.__setattr__(self, "dt", dt)
        inputs, outputs = tuple(self.inputs), tuple(self.outputs)
        for label, names in (("inputs", inputs), ("outputs", outputs)):
            if not names or len(set(names)) != len(names) or not all(
                isinstance(x, str) and x for x in names
            ):
                raise ExperimentError(f"{label} must be distinct non-empty names, got {names}")
        object.__setattr__(self, "inputs", inputs)
        object.__setattr__(self, "outputs", outputs)
        if self.output_quantity not in OUTPUT_QUANTITIES:
            raise ExperimentError(
                f"output_quantity must be one of {OUTPUT_QUANTITIES}, got {self.output_quantity!r}"
            )
        for i, o in self.collocated.items():
            if i not in inputs or o not in outputs:
                raise ExperimentError(
                    f"collocated pair {i!r} -> {o!r} names an unknown input or output"
                )
        object.__setattr__(self, "collocated", dict(self.collocated))
        if not self.tests:
            raise ExperimentError("an experiment needs at least one test")
        tests = tuple(self._check_test(k, test) for k, test in enumerate(self.tests))
        topics = [t.topic for t in tests]
        if len(set(topics)) != len(topics):
            raise ExperimentError(f"test topics must be distinct, got {topics}")
        object.__setattr__(self, "tests", tests)

    def _check_test(self, k: int, test: Test) -> Test:
        topic = test.topic or f"/test/{k}"
        where = f"test {k} ({topic})"
        if test.input not in self.inputs:
            raise ExperimentError(f"{where}: input {test.input!r} is not one of {self.inputs}")
        if test.excitation not in EXCITATIONS:
            raise ExperimentError(
                f"{where}: excitation must be one of {EXCITATIONS}, got {test.excitation!r}"
            )
        t = np.asarray(test.t, dtype=float)
        if t.ndim != 1 or t.size < 2:
            raise ExperimentError(f"{where}: needs at least 2 samples, got t of shape {t.shape}")
        n = t.size
        t = _frozen_array(t, (n,), f"{where}: t")
        u = _frozen_array(test.u, (n, len(self.inputs)), f"{where}: u")
        y = _frozen_array(test.y, (n, len(self.outputs)), f"{where}: y")
        # uniform sampling is the premise of ERA: refuse anything else
        dev = np.abs(t - (t[0] + np.arange(n) * self.dt))
        if dev.max() > 1e-6 * self.dt:
            k_bad = int(np.argmax(dev > 1e-6 * self.dt))
            raise ExperimentError(
                f"{where}: time stamps are not uniform with dt = {self.dt} s (sample {k_bad} "
                f"at t = {t[k_bad]!r}, expected {t[0] + k_bad * self.dt!r}); resample the "
                "record or fix dt"
            )
        return Test(test.input, test.excitation, t, u, y, topic)


def unit_label(units: str | None) -> str:
    """`` [units]`` for a column header or axis label, or "" when the units are unknown."""
    return f" [{units}]" if units else ""
