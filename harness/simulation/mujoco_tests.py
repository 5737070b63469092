"""Impulse tests of a scene: MuJoCo (rollout, RK4 sub-steps) or the exact ZOH recursion.

Conventions: the force input is held constant over each sample (ZOH); a pulse test has
u[0] = amplitude at its input and zero elsewhere; y[k] is the response at t = k*dt
(MuJoCo's sensordata after a step belongs to the state before it, see ``_rollout``).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

import scenes
from harness import effects as _effects
from harness.data.experiment import (
    SI_INPUT_UNITS,
    SI_OUTPUT_UNITS,
    Experiment,
    Test,
    TruthRecord,
)
from harness.simulation.effect_injection import effect_model
from scenes import Scene

_INTEGRATORS = {"RK4": "mjINT_RK4", "Euler": "mjINT_EULER", "implicit": "mjINT_IMPLICIT",
                "implicitfast": "mjINT_IMPLICITFAST"}
# bytes of per-sub-step buffers (controls, sensordata) one rollout segment may allocate
_ROLLOUT_BYTES = 64 * 2**20


@dataclass(frozen=True)
class Setup:
    """Sampling of a test: dt (s), n_samples, substeps (integrator steps per sample)."""

    dt: float
    n_samples: int
    substeps: int


def setup(scene: Scene, dt: float | None = None, n_samples: int | None = None,
          substeps: int | None = None) -> Setup:
    """The scene's default sampling with any of the three overridden (validated)."""
    s = Setup(scene.dt if dt is None else float(dt),
              scene.n_samples if n_samples is None else int(n_samples),
              scene.substeps if substeps is None else int(substeps))
    if not (np.isfinite(s.dt) and s.dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    if s.n_samples < 2 or s.substeps < 1:
        raise ValueError(f"need n_samples >= 2 and substeps >= 1, got {s.n_samples}, {s.substeps}")
    return s


def pulse(n_inputs: int, input_index: int, n_samples: int, amplitude: float = 1.0) -> np.ndarray:
    """(N, m) input history of a force pulse of ``amplitude`` held over sample 0."""
    u = np.zeros((n_samples, n_inputs))
    u[0, input_index] = amplitude
    return u


def _batch(u: np.ndarray) -> np.ndarray:
    u = np.asarray(u, dtype=float)
    return u[None] if u.ndim == 2 else u


def exact_response(scene: Scene, u: np.ndarray, *, dt: float | None = None,
                   process_force: np.ndarray | None = None,
                   output_quantity: str = "displacement") -> np.ndarray:
    """Exact ZOH-discrete response (matrix exponential), zero initial state.

    Parameters
    ----------
    u : (N, m) or (B, N, m) input force histories, held over each sample.
    process_force : optional (B, N, n) generalized force on every DOF (same ZOH).

    Returns
    -------
    (N, p) or (B, N, p) outputs, y[k] at t = k*dt.
    """
    single = np.ndim(u) == 2
    u = _batch(u)
    ss = scenes.state_space(scene, dt, output_quantity)
    f = np.einsum("ij,bkj->bki", scene.B, u)
    if process_force is not None:
        f = f + np.asarray(process_force, dtype=float).reshape(f.shape)
    # x[k+1] = Ad x[k] + Bf_d f[k]; the recursion is sequential, batched over B
    drive = f @ ss.Bf_d.T
    x = np.zeros((u.shape[0], ss.Ad.shape[0]))
    y = np.empty((u.shape[0], u.shape[1], ss.C.shape[0]))
    AdT, CT, DfT = ss.Ad.T, ss.C.T, ss.Df.T
    for k in range(u.shape[1]):
        y[:, k] = x @ CT + f[:, k] @ DfT
        x = x @ AdT + drive[:, k]
    return y[0] if single else y


def compile_model(scene: Scene, *, substeps: int, dt: float, integrator: str = "RK4",
                  output_quantity: str = "displacement", D: np.ndarray | None = None):
    """Compiled MuJoCo model of ``scene`` (optionally with another damping matrix D)."""
    import mujoco

    if integrator not in _INTEGRATORS:
        raise ValueError(f"integrator must be one of {tuple(_INTEGRATORS)}, got {integrator!r}")
    sc = scene if D is None else _with_damping(scene, D)
    return mujoco.MjModel.from_xml_string(
        sc.mjcf(timestep=dt / substeps, integrator=integrator, output_quantity=output_quantity)
    )


def _with_damping(scene: Scene, D: np.ndarray) -> Scene:
    import dataclasses

    if isinstance(scene.layout, scenes.TrussLayout):
        raise ValueError("damping variants of a truss: build the scene with other dashpots")
    return dataclasses.replace(scene, D=np.asarray(D, dtype=float))


def _rollout(models: list, u: np.ndarray, substeps: int, process_force: np.ndarray | None,
             nthread: int | None = None) -> np.ndarray:
    """Run len(models) open-loop simulations; returns sensordata at each sample (B, N, p).

    One ``mujoco.batch.Batch`` steps all runs on ``nthread`` threads (default: one per core,
    at most one per run) and records only ``sensordata``, in segments of samples whose
    per-sub-step buffers stay under ``_ROLLOUT_BYTES``: peak memory is the (B, N, p) result
    plus a bounded buffer, whatever the sub-step count or the number of DOF (the former
    ``rollout.rollout`` call stored the full state at every sub-step, 1.3 GB per test at
    200 DOF). The numbers are bit-identical to that call and to a Python ``mj_step`` loop.
    """
    import mujoco
    from mujoco.batch import Batch

    m0 = models[0]
    n_b, n, m_in = u.shape
    spec = mujoco.mjtState.mjSTATE_CTRL
    n_ctrl = m_in
    if process_force is not None:
        # qfrc_applied in the control vector costs ~30 % of throughput: only when needed
        spec |= mujoco.mjtState.mjSTATE_QFRC_APPLIED
        n_ctrl += m0.nv
    nthread = min(nthread or os.cpu_count() or 1, n_b)
    sim = Batch(m0, n_b, nthread=nthread)
    if any(model is not m0 for model in models):
        sim.set_models(models)
    # bytes per recorded sample of the whole batch: sensordata and control of every sub-step
    per_sample = n_b * substeps * (m0.nsensordata + n_ctrl) * 8
    seg = max(1, min(n, _ROLLOUT_BYTES // per_sample))
    out = np.empty((n_b, n, m0.nsensordata))
    for k0 in range(0, n, seg):
        k1 = min(n, k0 + seg)
        ctrl = np.empty((n_b, (k1 - k0) * substeps, n_ctrl))
        # ZOH: the sample's force is held over all its sub-steps
        ctrl[:, :, :m_in] = np.repeat(u[:, k0:k1], substeps, axis=1)
        if process_force is not None:
            ctrl[:, :, m_in:] = np.repeat(process_force[:, k0:k1], substeps, axis=1)
        rec = sim.rollout((k1 - k0) * substeps, ctrl, control_spec=int(spec),
                          record=("sensordata",))["sensordata"]
        # rec[:, j] is evaluated before sub-step j (at its start): sample k is sub-step k*substeps
        out[:, k0:k1] = rec[:, ::substeps]
        del ctrl, rec
    return out


def mujoco_response(scene: Scene, u: np.ndarray, *, dt: float | None = None,
                    substeps: int | None = None, integrator: str = "RK4",
                    process_force: np.ndarray | None = None,
                    output_quantity: str = "displacement",
                    damping: Sequence[np.ndarray] | None = None) -> np.ndarray:
    """Response simulated by MuJoCo through ``mujoco.rollout`` (one batch, threads).

    Parameters
    ----------
    u : (N, m) or (B, N, m) force histories, held over each sample (ZOH).
    substeps : integrator steps per sample (h = dt / substeps).
    integrator : "RK4" (default: matches the exact response to 1e-6), "Euler",
        "implicit", "implicitfast" (the implicit ones miss cross-body tendon damping).
    process_force : optional (B, N, n) generalized force on every DOF.
    damping : optional B damping matrices, one model per batch entry.

    Returns
    -------
    (N, p) or (B, N, p) sensor outputs, y[k] at t = k*dt.
    """
    single = np.ndim(u) == 2
    u = _batch(u)
    s = setup(scene, dt, u.shape[1], substeps)
    if damping is None:
        base = compile_model(scene, substeps=s.substeps, dt=s.dt, integrator=integrator,
                             output_quantity=output_quantity)
        models = [base] * u.shape[0]
    else:
        if len(damping) != u.shape[0]:
            raise ValueError(f"need one damping matrix per run ({u.shape[0]}), got {len(damping)}")
        models = [compile_model(scene, substeps=s.substeps, dt=s.dt, integrator=integrator,
                                output_quantity=output_quantity, D=D) for D in damping]
    pf = None if process_force is None else np.asarray(process_force, float).reshape(
        u.shape[0], u.shape[1], scene.n)
    y = _rollout(models, u, s.substeps, pf)
    return y[0] if single else y


def truth_record(scene: Scene, noise: dict, effects: Sequence[dict] = ()) -> TruthRecord:
    """The ``modal_harness/truth`` record of a simulation of ``scene``."""
    return TruthRecord(M=np.array(scene.M), D=np.array(scene.D), K=np.array(scene.K),
                       B=scene.B, H=scene.H, noise=dict(noise), effects=tuple(effects))


def _plan(scene: Scene, inputs: Sequence[int] | None, amplitudes: Sequence[float]):
    which = range(len(scene.inputs)) if inputs is None else list(inputs)
    plan = []
    for j in which:
        if not 0 <= j < len(scene.inputs):
            raise ValueError(f"input {j} is not one of the scene's {len(scene.inputs)} inputs")
        for a in amplitudes:
            if not np.isfinite(a) or a == 0:
                raise ValueError(f"pulse amplitude must be a non-zero number, got {a!r}")
            plan.append((j, float(a)))
    return plan


def add_measurement_noise(y: np.ndarray, fraction: float, rng: np.random.Generator) -> np.ndarray:
    """y + white Gaussian noise with std = fraction * RMS of each channel (over the record)."""
    if fraction < 0 or not np.isfinite(fraction):
        raise ValueError(f"noise must be a non-negative fraction of the RMS, got {fraction!r}")
    if fraction == 0:
        return y
    rms = np.sqrt(np.mean(y**2, axis=-2, keepdims=True))
    return y + fraction * rms * rng.standard_normal(y.shape)


#: Largest h |lambda| (step times the fastest eigenvalue's modulus) an explicit integrator
#: is given: RK4's stability region reaches 2.83 on the imaginary axis, MuJoCo's
#: semi-implicit Euler 2 for an undamped oscillator; a margin keeps the responses accurate
#: enough to be worth identifying. The implicit integrators are unconditionally stable.
_STABLE_STEP = {"RK4": 2.5, "Euler": 1.8}


def check_stable_step(scene: Scene, s: Setup, integrator: str) -> None:
    """Refuse a sampling whose integrator step cannot be stable for the scene's fastest mode
    (MuJoCo would warn, reset the state and return zeros)."""
    bound = _STABLE_STEP.get(integrator)
    if bound is None:
        return
    lam = np.abs(scene.truth().eigenvalues)
    h = s.dt / s.substeps
    if lam.size and h * lam.max() > bound:
        h_max = bound / lam.max()
        raise ValueError(
            f"the {integrator} step dt/substeps = {h:.4g} s is unstable for the fastest mode "
            f"({lam.max() / (2 * np.pi):.4g} Hz, needs a step below {h_max:.3g} s): use a "
            f"smaller dt, more substeps (at least {int(np.ceil(h / h_max))} at this dt) or "
            "an implicit integrator"
        )


def check_response(y: np.ndarray, u: np.ndarray) -> None:
    """A simulation that went non-finite, or answered a non-zero input with zeros (MuJoCo
    resets an unstable simulation), is an error: nothing is written from it."""
    if not np.all(np.isfinite(y)):
        raise ValueError("the simulation diverged (NaN or inf outputs): use a smaller dt, "
                         "more substeps or an implicit integrator")
    for i in range(y.shape[0]):
        if np.any(u[i]) and not np.any(y[i]):
            raise ValueError(f"run {i} answered a non-zero input with all-zero outputs (an "
                             "unstable step makes MuJoCo reset the state): use a smaller dt, "
                             "more substeps or an implicit integrator")


def simulate_batch(scene: Scene, seeds: Sequence[int | None], *, noise: float = 0.0,
                   process_noise: float = 0.0, dt: float | None = None,
                   n_samples: int | None = None, substeps: int | None = None,
                   integrator: str = "RK4", amplitudes: Sequence[float] = (1.0,),
                   inputs: Sequence[int] | None = None, method: str = "mujoco",
                   output_quantity: str = "displacement",
                   damping: Sequence[np.ndarray] | None = None,
                   progress: bool = False, effects: Sequence = ()) -> list[Experiment]:
    """Many experiments (seeds x damping variants) in one ``mujoco.rollout`` batch.

    Parameters
    ----------
    seeds : one experiment per seed and variant, each with its own
        ``numpy.random.default_rng(seed)``: the process noise is drawn first (all tests,
        shape (tests, N, n)), then the measurement noise (tests, N, p).
    noise : measurement noise std as a fraction of each channel's RMS.
    process_noise : std of a random generalized force on every DOF, in force units
        (N for SI scenes), white and held over each sample.
    amplitudes : pulse amplitudes; one test per (input, amplitude).
    inputs : positions in ``scene.inputs`` to excite (default all).
    method : "mujoco" (rollout) or "exact" (scipy ZOH recursion).
    damping : optional damping matrices; the result has len(damping) * len(seeds)
        experiments (variant-major) and each truth record holds its D.
    effects : undeclared effects (:mod:`harness.effects`: Effect objects, dicts or
        ``KIND[:LOCATION][:key=value,...]`` strings), injected into the simulation and
        listed only in the truth record.

    Returns
    -------
    list of :class:`Experiment`, ordered (variant, seed).
    """
    if method not in ("mujoco", "exact"):
        raise ValueError(f"method must be 'mujoco' or 'exact', got {method!r}")
    if noise < 0 or not np.isfinite(noise):
        raise ValueError(f"noise must be a non-negative fraction of the RMS, got {noise!r}")
    if not len(seeds):
        raise ValueError("seeds must list at least one seed (None for an unseeded run)")
    if process_noise < 0 or not np.isfinite(process_noise):
        raise ValueError(f"process_noise must be a non-negative force std, got {process_noise!r}")
    s = setup(scene, dt, n_samples, substeps)
    if method == "mujoco":
        check_stable_step(scene, s, integrator)
    plan = _plan(scene, inputs, amplitudes)
    effects = _effects.as_effects(effects)
    _effects.validate(scene, effects)
    model_effects = any(not _effects.is_output_side(e) for e in effects)
    if damping is not None and model_effects:
        raise ValueError("structural effects and damping variants cannot be combined")
    if method == "exact" and model_effects:
        raise ValueError("structural and integrator effects need method='mujoco', not 'exact'")
    m = len(scene.inputs)
    u_tests = np.stack([pulse(m, j, s.n_samples, a) for j, a in plan])
    variants = [None] if damping is None else [np.asarray(D, float) for D in damping]
    # a fresh Generator per (variant, seed): each experiment equals simulate_experiment
    # with that seed, and variants share their random forces (common random numbers)
    rngs = [[np.random.default_rng(seed) for seed in seeds] for _ in variants]
    # without process noise the seeds only differ in measurement noise: simulate once
    runs_per_variant = len(seeds) if process_noise > 0 else 1
    u_all, pf_all, d_all = [], [], []
    for v, D in enumerate(variants):
        for r in range(runs_per_variant):
            u_all.append(u_tests)
            d_all += [D] * len(plan)
            if process_noise > 0:
                pf_all.append(process_noise * rngs[v][r].standard_normal(
                    (len(plan), s.n_samples, scene.n)))
    u_b = np.concatenate(u_all)
    pf = np.concatenate(pf_all) if pf_all else None
    if progress:
        print(f"simulating {u_b.shape[0]} run(s) of {s.n_samples} samples x {s.substeps} "
              f"sub-steps ({method})...", file=sys.stderr, flush=True)
    if method == "exact":
        ys = []
        for i, D in enumerate(d_all):
            sc = scene if D is None else _with_damping(scene, D)
            ys.append(exact_response(sc, u_b[i], dt=s.dt, output_quantity=output_quantity,
                                     process_force=None if pf is None else pf[i][None]))
        y_b = np.stack(ys)
    elif model_effects:
        model, sub = effect_model(scene, effects, dt=s.dt, substeps=s.substeps,
                                  integrator=integrator, output_quantity=output_quantity)
        pf_b = None if pf is None else pf.reshape(u_b.shape[0], u_b.shape[1], scene.n)
        y_b = _rollout([model] * u_b.shape[0], u_b, sub, pf_b)
    else:
        y_b = mujoco_response(scene, u_b, dt=s.dt, substeps=s.substeps, integrator=integrator,
                              process_force=pf, output_quantity=output_quantity,
                              damping=None if damping is None else d_all)
    check_response(y_b, u_b)
    t = np.arange(s.n_samples) * s.dt
    if effects:
        y_b = _effects.apply_at_logging(y_b, u_b, t, scene, effects, s.dt)
    y_b = y_b.reshape(len(variants), runs_per_variant, len(plan), s.n_samples, -1)
    out = []
    for v, D in enumerate(variants):
        sc = scene if D is None else _with_damping(scene, D)
        for r, seed in enumerate(seeds):
            y = y_b[v, r if process_noise > 0 else 0]
            y = add_measurement_noise(y, noise, rngs[v][r])
            tests = tuple(
                Test(input=scene.input_names[j], excitation="pulse", t=t, u=u_tests[i], y=y[i],
                     topic=f"/test/{i}")
                for i, (j, _) in enumerate(plan)
            )
            noise_info = {"measurement_rms_fraction": float(noise),
                          "process_force_std": float(process_noise),
                          "seed": seed, "method": method, "integrator": integrator,
                          "substeps": s.substeps}
            out.append(Experiment(
                dt=s.dt, inputs=scene.input_names, outputs=scene.output_names,
                output_quantity=output_quantity, collocated=scene.collocated_names,
                tests=tests, scene=scene.name, description=scene.description,
                truth=truth_record(sc, noise_info, [e.as_dict() for e in effects]),
                input_units=SI_INPUT_UNITS, output_units=SI_OUTPUT_UNITS[output_quantity]))
    return out


def simulate_experiment(scene: Scene, *, noise: float = 0.0, seed: int | None = None,
                        **kw) -> Experiment:
    """One experiment: a pulse test per input (and amplitude), see :func:`simulate_batch`.

    With no arguments it uses the scene's default sampling, RK4 in MuJoCo, unit pulses
    and no noise.
    """
    return simulate_batch(scene, [seed], noise=noise, **kw)[0]


def relative_error(y: np.ndarray, y_ref: np.ndarray) -> float:
    """max |y - y_ref| / max |y_ref| (the measure the 1e-6 accuracy claims use)."""
    return float(np.max(np.abs(y - y_ref)) / np.max(np.abs(y_ref)))


__all__ = ["Setup", "add_measurement_noise", "compile_model", "exact_response",
           "mujoco_response", "pulse", "relative_error", "setup", "simulate_batch",
           "simulate_experiment", "truth_record"]
