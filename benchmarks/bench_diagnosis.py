"""Nonlinear simulation of the diagnosis model: the Python loop against the numba kernel.

Both in one run, BLAS pinned to one thread (threadpoolctl), on the records of issue 14:

(a) a two-test pulse record of the 4-DOF chain (``harness.simulate_experiment``, amplitudes
    1 and 3, 1 % noise) with a cubic spring at q2, its linear model fitted as ``diagnose``
    fits it;
(b) a 40,600-sample record of a one-DOF oscillator (10 Hz, 2 %) under white random force
    (first-order hold, as a measured force) with a cubic spring;
(c) an F-16-sized periodic record: 6 modes (5-33 Hz), 3 outputs, one shaker input, a
    random-phase multisine of 8192-sample periods at 400 Hz, 3 warm-up periods before the
    scored one (32,768 samples), a cubic spring (the Python loop's kind) and a relative
    cubic spring between two outputs (the kernel only).

For each: one simulation (best of repeats) and one simulation with the effect-parameter
sensitivities; the kernel's compile time is stated apart (a compile without the on-disk
cache, and the first call of the cached kernel in this process). On (a), whole fits of one
cubic candidate: the joint fit (``harness.diagnosis.fit``, linear parameters free, finite
differences) with the Python loop and with the kernel swapped in, and the held fit (linear
model fixed) with finite differences against the analytic sensitivities. On (c), the joint
fit of the cubic candidate with the kernel, capped at 10 iterations (each a finite-difference
Jacobian over 46 parameters); the Python loop's cost from its time per simulation.

Run: ``python -m benchmarks.bench_diagnosis [--quick]`` (quick: fewer repeats, the joint
fits with the Python loop capped at 40 iterations on (a), 3 on (c)).
``--truss``: the large route's steps on a clean truss record (:func:`bench_truss`).
``--diagnose [--f16 F16.mcap]``: whole ``diagnose`` runs of (a) (kernel and Python loop),
(b) as a random-force experiment (kernel; the Python loop's time estimated from its
measured cost per nonlinear simulation and the run's count) and the F-16 record.

Measured (2026-12-16, 2 shared cores at load ~13, so the ratios vary by 2x between runs):
one simulation, Python loop / kernel: (a) 0.10 s / 0.33 ms (306x), (b) 14.6 s / 49 ms (301x),
(b) with dry friction 9.9 s / 78 ms (127x), (c) 5.7 s / 79 ms (73x); with sensitivities the
kernel takes about 2x. Compile 39 s without cache, 1.5 s first call from the disk cache.
Joint cubic fit on (a): 10.7 s Python, 0.29 s kernel (193 simulations each, same k3).
Joint fit on (c), 10 iterations: 38 s kernel (379 simulations), ~36 min by the Python loop.
"""

from __future__ import annotations

import argparse
import importlib
import time
from dataclasses import replace
from unittest import mock

import numpy as np
from threadpoolctl import threadpool_limits

from harness import diagnosis as dg
from harness.diagnosis import nonlinear_kernels as nk
from harness.diagnosis import simulate as sim
from harness.diagnosis.fit import layout
from harness.diagnosis.linear import initial_model
from harness.diagnosis.records import Data, pulse_data

#: the module (``harness.diagnosis.fit`` the attribute is the function of that name)
fit_module = importlib.import_module("harness.diagnosis.fit")


def _best(fn, repeat: int) -> float:
    """Best wall time of ``repeat`` calls of ``fn`` (s)."""
    times = []
    for _ in range(max(repeat, 1)):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def python_loop(*a, **k):
    """The diagnosis model with its reference Python loop (the engine before the kernel)."""
    return sim.simulate_model(*a, engine="python", **k)


def kernel(*a, **k):
    """The diagnosis model with its recursion in the compiled kernel."""
    return sim.simulate_model(*a, engine="kernel", **k)


def _strength(mm: dg.ModalModel, u: np.ndarray, dt: float, channel: int, hold: str,
              ratio: float = 0.1, rows: tuple[int, ...] | None = None) -> float:
    """k3 whose cubic force at the RMS displacement is ``ratio`` of the lowest mode's
    linear one (a clear, stable nonlinearity)."""
    y = python_loop(mm, (), u, dt, hold=hold)
    d = y[..., channel] if rows is None else y[..., rows[0]] - y[..., rows[1]]
    return float(ratio * np.min(mm.omega2) / np.mean(d**2))


def case_a(seed: int = 1):
    """(data, linear model, cubic effect) of the chain record, as ``diagnose`` sees them;
    k3 makes the cubic force at q2's peak displacement 20 % of the lowest mode's linear one
    (unit masses; modal and physical stiffness agree in this gauge)."""
    import harness
    import scenes

    s = scenes.load("chain", n=4)
    clean = harness.simulate_experiment(s, noise=0.01, seed=seed, amplitudes=(1.0, 3.0))
    lin0 = dg.fit(pulse_data(clean), initial_model(clean, None)).model
    peak = max(float(np.max(np.abs(t.y[:, 1]))) for t in clean.tests)
    k3 = float(f"{0.2 * np.min(lin0.omega2) / peak**2:.2g}")
    exp = harness.simulate_experiment(s, noise=0.01, seed=seed, amplitudes=(1.0, 3.0),
                                      effects=[f"cubic_stiffness:q2:k3={k3!r}"])
    d = pulse_data(exp)
    lin = dg.fit(d, initial_model(exp, None))
    return d, lin.model, (dg.FittedEffect("cubic_stiffness", 1, {"k3": 0.5 * k3}),), k3


def case_b(n_samples: int = 40_600, seed: int = 0):
    rng = np.random.default_rng(seed)
    w = 2 * np.pi * 10.0
    mm = dg.ModalModel(np.array([w * w]), np.array([[2 * 0.02 * w]]), np.ones((1, 1)),
                       np.ones((1, 1)))
    dt = 0.002
    u = rng.normal(size=(1, n_samples, 1))
    k3 = _strength(mm, u, dt, 0, "foh")
    return mm, u, dt, "foh", (dg.FittedEffect("cubic_stiffness", 0, {"k3": k3}),)


def case_c(period: int = 8192, warmup: int = 3, seed: int = 0):
    rng = np.random.default_rng(seed)
    f_hz = np.array([5.2, 6.9, 8.0, 16.0, 19.2, 33.0])
    w = 2 * np.pi * f_hz
    Xi = np.diag(2 * np.array([0.01, 0.012, 0.02, 0.015, 0.02, 0.03]) * w)
    phi_y = rng.normal(size=(3, 6))
    mm = dg.ModalModel(w**2, Xi, phi_y, phi_y[:1].copy())  # input collocated with output 0
    dt = 1 / 400
    lines = np.arange(int(2 * period * dt), int(60 * period * dt))  # 2-60 Hz excited
    U = np.zeros(period // 2 + 1, complex)
    U[lines] = np.exp(2j * np.pi * rng.random(len(lines)))
    one = np.fft.irfft(U, period)
    u = np.tile(one / np.std(one), warmup + 1)[None, :, None]
    k3 = _strength(mm, u, dt, 1, "zoh")
    k3r = _strength(mm, u, dt, 1, "zoh", rows=(1, 2))
    return (mm, u, dt, "zoh", (dg.FittedEffect("cubic_stiffness", 1, {"k3": k3}),),
            (nk.RelativeEffect("relative_cubic_stiffness", 1, {"k3": k3r}, other=2),))


def compile_times() -> dict[str, float]:
    """Seconds of the first call of the cached kernel in this process (a load from the disk
    cache once it exists, else a compile that writes it), and of a compile without cache."""
    import numba

    mm, u, dt, hold, eff = case_b(64)
    t0 = time.perf_counter()
    nk.simulate_model_compiled(mm, eff, u, dt, hold=hold)
    t_first = time.perf_counter() - t0
    fresh = numba.njit(cache=False)(nk._kernel)
    t0 = time.perf_counter()
    nk._simulate(mm, eff, u, dt, "displacement", None, hold, False, fresh)
    return {"first_call_cached_s": t_first, "compile_no_cache_s": time.perf_counter() - t0}


def bench_simulation(name, mm, u, dt, hold, quantity, effects, repeat_py, repeat_k,
                     python=True) -> dict:
    def run_py():
        return python_loop(mm, effects, u, dt, quantity, hold=hold)

    def run_k():
        return nk.simulate_model_compiled(mm, effects, u, dt, quantity, hold=hold)

    out = {"case": name, "samples": u.shape[0] * u.shape[1]}
    yk = run_k()
    out["kernel_s"] = _best(run_k, repeat_k)
    out["kernel_sens_s"] = _best(lambda: nk.simulate_with_sensitivity(
        mm, effects, u, dt, quantity, hold=hold), repeat_k)
    if python:
        yp = run_py()
        out["python_s"] = _best(run_py, repeat_py)
        out["ratio"] = out["python_s"] / out["kernel_s"]
        out["max_rel_diff"] = float(np.max(np.abs(yp - yk)) / np.max(np.abs(yp)))
    return out


def _counting(fn):
    """``fn`` that counts its calls in ``wrapped.calls``."""
    def wrapped(*a, **k):
        wrapped.calls += 1
        return fn(*a, **k)

    wrapped.calls = 0
    return wrapped


def bench_fits(d, mm, effects, quick: bool) -> dict:
    """Seconds of one cubic candidate's fits on case (a), Python loop vs kernel."""
    out = {}
    for name, engine, cap in (("kernel", kernel, None),
                              ("python", python_loop, 40 if quick else None)):
        counted = _counting(engine)
        t0 = time.perf_counter()
        with mock.patch.object(fit_module, "simulate_model", counted):
            f = dg.fit(d, mm, effects, max_nfev=cap)
        out[f"joint_{name}_s"] = time.perf_counter() - t0
        out[f"joint_{name}_simulations"] = counted.calls
        out[f"joint_{name}_k3"] = f.effects[0].parameters["k3"]
    per = {k: out[f"joint_{k}_s"] / out[f"joint_{k}_simulations"] for k in ("kernel", "python")}
    out["joint_ratio_per_simulation"] = per["python"] / per["kernel"]
    # the whole Python fit, from its cost per simulation (measured above) and the
    # kernel fit's count (the same when uncapped: the two agree to rounding)
    out["joint_python_whole_fit_s"] = per["python"] * out["joint_kernel_simulations"]
    # held: the linear model fixed (as the CLI's candidate search fits), FD vs sensitivities
    for jac in ("2-point", "analytic"):
        t0 = time.perf_counter()
        e2, res = nk.fit_effects_held(d, mm, effects, jac=jac)
        out[f"held_{jac}_s"] = time.perf_counter() - t0
        out[f"held_{jac}_nfev_njev"] = (res.nfev, res.njev)
        out[f"held_{jac}_k3"] = e2[0].parameters["k3"]
    counted = _counting(python_loop)
    t0 = time.perf_counter()
    with mock.patch.object(fit_module, "simulate_model", counted):
        fh = dg.fit(d, mm, effects, linear="none")
    out["held_python_fd_s"] = time.perf_counter() - t0
    out["held_python_fd_simulations"] = counted.calls
    out["held_python_fd_k3"] = fh.effects[0].parameters["k3"]
    return out


def bench_periodic_fit(mm, u, dt, effects, period: int, python_per_simulation: float,
                       seed: int = 0, max_nfev: int | None = None) -> dict:
    """The joint fit (linear parameters free, finite differences) of a cubic candidate on
    case (c) as the diagnosis sets up a periodic record (warm-up periods, the last scored on
    the excited lines, per-group scales), with the kernel, ``max_nfev`` capped (the fit's
    default is 6 (k + 1) for k parameters); the Python loop's cost is its measured time per
    simulation times the kernel fit's count (a run would take hours)."""
    rng = np.random.default_rng(seed)
    y = nk.simulate_model_compiled(mm, effects, u, dt, "acceleration")
    y = y + 0.01 * np.std(y[:, -period:], axis=1, keepdims=True) * rng.normal(size=y.shape)
    f = np.fft.rfftfreq(period, dt)
    lines = (f >= 2.0) & (f < 60.0)
    d0 = Data(u, y, dt, "acceleration", np.ones((1, 1, y.shape[-1])),
              np.max(np.abs(u), axis=(1, 2)), {0: 0}, "zoh",
              start=u.shape[1] - period, lines=lines)
    rms = np.sqrt(np.mean(d0.y_scored**2, axis=1, keepdims=True))
    d = replace(d0, weight=1.0 / rms, noise_var=np.full(y.shape[-1], 1e-4))
    start = replace(mm, omega2=mm.omega2 * 1.005)
    guess = tuple(replace(e, parameters={"k3": 0.5 * e.parameters["k3"]}) for e in effects)
    counted = _counting(kernel)
    t0 = time.perf_counter()
    with mock.patch.object(fit_module, "simulate_model", counted):
        fit = dg.fit(d, start, guess, max_nfev=max_nfev)
    t = time.perf_counter() - t0
    k = len(layout(d, start).pack(start)) + 1
    return {"joint_kernel_s": t, "parameters": k, "max_nfev": max_nfev or 6 * (k + 1),
            "simulations": counted.calls, "per_simulation_s": t / counted.calls,
            "k3_fitted_over_true": fit.effects[0].parameters["k3"] / effects[0].parameters["k3"],
            "joint_python_estimate_s": counted.calls * python_per_simulation}


def random_record(n_samples: int = 40_600, noise: float = 0.01, seed: int = 0):
    """(b) as an experiment: the one-DOF oscillator with its cubic spring under white random
    force (first-order hold), displacement with 1 % noise, simulated by the diagnosis model."""
    from harness.data.experiment import Experiment, Test

    mm, u, dt, hold, eff = case_b(n_samples, seed)
    y = kernel(mm, eff, u, dt, hold=hold)[0]
    y = y + noise * np.std(y) * np.random.default_rng(seed + 1).normal(size=y.shape)
    t = np.arange(n_samples) * dt
    return Experiment(dt, ("f",), ("x",), "displacement", {"f": "x"},
                      (Test("f", "arbitrary", t, u[0], y),), description="bench (b)")


def time_diagnosis(exp, python_per_simulation: float | None = None, engine: str = "auto",
                   **kw) -> dict:
    """Wall time of ``diagnose(exp)``; its nonlinear simulations counted and timed. With
    ``python_per_simulation`` (s, measured on the same record) the Python loop's time is
    estimated as the run's time with each nonlinear simulation at that cost."""
    from harness.diagnosis import diagnose

    calls = {"n": 0, "s": 0.0}
    inner = sim._nonlinear_states

    def counted(*a, **k):
        t0 = time.perf_counter()
        try:
            return inner(*a[:7], engine, **k) if len(a) >= 7 else inner(*a, engine=engine, **k)
        finally:
            calls["n"] += 1
            calls["s"] += time.perf_counter() - t0

    t0, c0 = time.perf_counter(), time.process_time()
    with mock.patch.object(sim, "_nonlinear_states", counted):
        dg = diagnose(exp, **kw)
    out = {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
           "nonlinear_simulations": calls["n"],
           "nonlinear_s": calls["s"],
           "found": ";".join(f"{e.kind}@{e.location}" for e in dg.effects) or "none"}
    if python_per_simulation is not None:
        out["python_estimate_s"] = (out["wall_s"] - calls["s"]
                                    + calls["n"] * python_per_simulation)
    return out


def bench_diagnoses(quick: bool, f16_mcap: str | None) -> None:
    """Whole diagnoses with the kernel (and the Python loop on (a)), BLAS pinned."""
    import harness
    import scenes
    from harness.pipeline.markov import Periodic

    # The kernel is compiled (or loaded from numba's disk cache) before any timing, so the
    # whole-diagnosis times below hold no compile; the compile is stated apart.
    warm = compile_times()
    print(f"compile: first call {warm['first_call_cached_s']:.3g} s, without cache "
          f"{warm['compile_no_cache_s']:.3g} s (not in the times below)")
    s = scenes.load("chain", n=4)
    exp_a = harness.simulate_experiment(s, noise=0.01, seed=1, amplitudes=(1.0, 3.0),
                                        effects=["cubic_stiffness:q2:k3=6e9"])
    print("(a) chain 4-DOF, 2 pulse tests, cubic at q2:")
    _print({"engine": "kernel", **time_diagnosis(exp_a)})
    if not quick:
        _print({"engine": "python", **time_diagnosis(exp_a, engine="python")})
    exp_b = random_record()
    mmb, ub, dtb, hb, effb = case_b()
    per_b = _best(lambda: python_loop(mmb, effb, ub, dtb, hold=hb), 1)
    print(f"(b) one-DOF, 40,600 samples, random force, cubic (Python loop {per_b:.3g} s per "
          f"simulation):")
    _print({"engine": "kernel", **time_diagnosis(exp_b, per_b)})
    if f16_mcap:
        exp_c = harness.read_experiment(f16_mcap)
        per = Periodic(period=8192, discard_periods=1, band_hz=(2.0, 15.0), markov_dt=0.02)
        # the Python loop's cost per simulation on a record of the F-16's size (case c)
        mmc, uc, dtc, hc, effc, _ = case_c()
        per_c = _best(lambda: python_loop(mmc, effc, uc, dtc, hold=hc), 1)
        print(f"(c) F-16 full record, joint structural search (Python loop {per_c:.3g} s per "
              f"simulation of an F-16-sized record):")
        _print({"engine": "kernel", **time_diagnosis(exp_c, per_c, periodic=per)})


def bench_truss(noise: float = 0.01, seed: int = 100) -> None:
    """The linear fit of a clean truss record (36 modes, 18 outputs, 4 pulse tests of 4000
    samples): each step of the large route (:mod:`harness.diagnosis.large`) in CPU seconds
    and in units of :func:`benchmarks.units.unit_seconds`, against the cost of one
    finite-difference Jacobian of the time-domain fit (one linear simulation per linear
    parameter, 1350 of them: estimated from one simulation timed here; the fit before took
    several such Jacobians and did not finish in 49 min)."""
    import harness
    import scenes
    from benchmarks.units import unit_seconds
    from harness.diagnosis import diagnose, large
    from harness.diagnosis.linear import every_mode_start

    exp = harness.simulate_experiment(scenes.load("planar_truss_36dof"), noise=noise,
                                      seed=seed, amplitudes=(1.0, 3.0))
    d = pulse_data(exp)
    unit = unit_seconds()

    def cpu(fn):
        t0 = time.process_time()
        out = fn()
        return out, time.process_time() - t0

    mm0, t_start = cpu(lambda: every_mode_start(exp))
    lam0 = large.complex_modes_of(mm0)[0]
    (lam, R, _, it), t_vp = cpu(lambda: large.vp_fit(d.y, d.u, d.weight, d.dt, lam0,
                                                     max_iter=4))
    _, t_match = cpu(lambda: large.match_modes(mm0, lam, R, d.tied, large.channel_weights(d),
                                               d.y.shape[1], d.dt))
    _, t_sim = cpu(lambda: dg.evaluate(d, mm0, ()))
    n_par = layout(d, mm0).size()
    res, t_diag = cpu(lambda: diagnose(exp))
    unit2 = unit_seconds()
    u = 0.5 * (unit + unit2)
    print(f"truss, {noise:g} noise, seed {seed}: {mm0.n} modes, {n_par} linear parameters; "
          f"unit {unit:.3g} s before, {unit2:.3g} s after")
    for name, t in (("every-mode start (identify + weak modes)", t_start),
                    (f"variable projection ({it} iterations)", t_vp),
                    ("modal-domain match", t_match), ("one linear simulation", t_sim),
                    ("one finite-difference Jacobian (estimate)", n_par * t_sim),
                    (f"whole diagnose (consistent {res.consistent_with_noise}, "
                     f"{len(res.effects)} effects)", t_diag)):
        _print({"step": name, "cpu_s": t, "units": t / u})


def _print(row: dict) -> None:
    print("  " + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                           for k, v in row.items()), flush=True)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--diagnose", action="store_true",
                    help="time whole diagnoses of (a), (b) and, with --f16, the F-16")
    ap.add_argument("--f16", help="the F-16 MCAP (python -m harness.cli measured f16 --out D)")
    ap.add_argument("--truss", action="store_true",
                    help="time the linear fit of a clean 36-mode truss record, step by step")
    args = ap.parse_args(argv)
    if args.truss:
        with threadpool_limits(limits=1, user_api="blas"):
            bench_truss()
        return
    rp, rk = (1, 3) if args.quick else (2, 7)
    if not nk.numba_available():
        print("numba is not importable: nothing to compare")
        return
    if args.diagnose:
        with threadpool_limits(limits=1, user_api="blas"):
            bench_diagnoses(args.quick, args.f16)
        return
    with threadpool_limits(limits=1, user_api="blas"):
        print("compile:")
        _print(compile_times())
        print("one simulation (s):")
        d, mm, eff, k3a = case_a()
        print(f"  (a) injected k3 = {k3a:.3g} at q2; the fits start at half of it")
        _print(bench_simulation("a chain 4-DOF 2 pulses cubic", mm, d.u, d.dt, d.hold,
                                d.quantity, eff, rp + 2, rk))
        mmb, ub, dtb, hb, effb = case_b()
        _print(bench_simulation("b 1-DOF 40600 random cubic", mmb, ub, dtb, hb,
                                "displacement", effb, rp, rk))
        fric = (dg.FittedEffect("coulomb_friction", 0, {"force": 0.2 * float(np.std(ub))}),)
        _print(bench_simulation("b' same, dry friction", mmb, ub, dtb, hb, "displacement",
                                fric, rp, rk))
        mmc, uc, dtc, hc, effc, relc = case_c()
        row_c = bench_simulation("c F-16-sized 6 modes 3 out 4x8192 cubic", mmc, uc, dtc, hc,
                                 "acceleration", effc, rp, rk)
        _print(row_c)
        _print(bench_simulation("c' same, relative cubic 1-2", mmc, uc, dtc, hc,
                                "acceleration", relc, rp, rk, python=False))
        print("one cubic candidate fit on (a) (s):")
        _print(bench_fits(d, mm, eff, args.quick))
        print("one cubic candidate joint fit on (c) (s):")
        _print(bench_periodic_fit(mmc, uc, dtc, effc, 8192, row_c["python_s"],
                                  max_nfev=3 if args.quick else 10))


if __name__ == "__main__":
    main()
