"""ERA speed and accuracy against python-control, and the whole identification pipeline.

The test structure: 36 modes (72 states), 18 displacement outputs, 2 force inputs, input 0
collocated with output 0, non-proportional damping (damping ratios 0.5 .. 4.2 %), modes
2 .. 60 Hz sampled at 500 Hz; exact zero-order-hold Markov parameters of a 4000-sample
record. Timed in one run, BLAS pinned to one thread (with two threads the same SVD varies
from 5 ms to 1.6 s on these machines: /work/shared/notes/engineering-facts.md, "Timing"):

(a) ``identification.era`` against ``control.eigensys_realization`` (python-control, full
    SVD of H(0)) on 150 x 150 block Hankels (2700 x 300) and 150 x 900 (2700 x 1800),
    order 72, with the Markov parameters each realization reproduces vs the exact ones;
(b) era -> cbsi -> correct on the same data.

Repeats are interleaved (idn, python-control, idn, ...) so that load from other processes
hits both alike; medians are reported. Run: ``python -m benchmarks.bench_era [--repeats N]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

import identification as idn

#: Targets from the issue: idn.era speed-up over python-control per Hankel shape.
TARGETS = {(150, 150): 10.0, (150, 900): 20.0}
#: Accuracy target on exact data: max |Y_hat - Y| / max |Y| over the record.
ACCURACY = 1e-10


@dataclass(frozen=True)
class Structure:
    """The benchmark structure and its exact data.

    Attributes
    ----------
    continuous : continuous realization (displacement outputs, force inputs).
    markov : (N, p, m) exact ZOH Markov parameters, m per N.
    dt : sampling interval, s.
    collocated : {input: output} collocated pairs.
    lam : (n_modes,) exact complex eigenvalues (upper half plane), rad/s, by |lam|.
    """

    continuous: idn.ContinuousRealization
    markov: np.ndarray
    dt: float
    collocated: dict[int, int]
    lam: np.ndarray


def build_structure(
    seed: int = 1,
    n_dof: int = 36,
    n_out: int = 18,
    n_in: int = 2,
    dt: float = 1 / 500,
    n_samples: int = 4000,
) -> Structure:
    """A random M, K, D structure with prescribed, well separated modes.

    Modes: f_i evenly spaced over 2 .. 60 Hz (jitter +-0.3 Hz, so neighbours stay > 1 Hz
    apart), mass-normalized shapes ``Phi = M^-1/2 Q`` with Q random orthogonal, so
    ``K = M^1/2 Q Om^2 Q^T M^1/2``. Modal damping ``Xi = S (0.6 I + 0.4 R) S`` with
    ``S = diag(sqrt(2 zeta_i omega_i))``, zeta_i log-uniform in 0.5 .. 5 %, and R a random
    correlation matrix: positive definite, with off-diagonal coupling (non-proportional
    damping). Forces at DOF 0 and DOF n/2 + 1; displacement sensors at every other DOF
    starting at 0 (output 0 collocated with input 0).
    """
    rng = np.random.default_rng(seed)
    masses = rng.uniform(0.5, 2.0, n_dof)
    f = np.linspace(2.0, 60.0, n_dof) + rng.uniform(-0.3, 0.3, n_dof)
    om = 2 * np.pi * f
    zeta = np.exp(rng.uniform(np.log(0.005), np.log(0.05), n_dof))
    q, _ = np.linalg.qr(rng.standard_normal((n_dof, n_dof)))
    g = rng.standard_normal((n_dof, 6))
    corr = g @ g.T
    dg = np.sqrt(np.diag(corr))
    corr = corr / np.outer(dg, dg)
    sd = np.sqrt(2 * zeta * om)
    xi = sd[:, None] * (0.6 * np.eye(n_dof) + 0.4 * corr) * sd[None, :]
    mq = np.sqrt(masses)[:, None] * q  # M^1/2 Q
    K = mq @ np.diag(om**2) @ mq.T
    D = mq @ xi @ mq.T
    K, D = 0.5 * (K + K.T), 0.5 * (D + D.T)
    B = np.zeros((n_dof, n_in))
    B[0, 0] = 1.0
    B[n_dof // 2 + 1, 1] = 1.0
    H = np.zeros((n_out, n_dof))
    H[np.arange(n_out), np.arange(0, n_dof, n_dof // n_out)] = 1.0
    minv = 1.0 / masses
    A = np.block(
        [[np.zeros((n_dof, n_dof)), np.eye(n_dof)], [-minv[:, None] * K, -minv[:, None] * D]]
    )
    Bc = np.vstack([np.zeros((n_dof, n_in)), minv[:, None] * B])
    Cc = np.hstack([H, np.zeros((n_out, n_dof))])
    cont = idn.ContinuousRealization(A, Bc, Cc, np.zeros((n_out, n_in)))
    markov = idn.markov_parameters(idn.to_discrete(cont, dt), n_samples)
    lam = np.linalg.eigvals(A)
    lam = lam[lam.imag > 0]
    return Structure(cont, markov, dt, {0: 0}, lam[np.argsort(np.abs(lam))])


def markov_error(r: idn.DiscreteRealization, markov: np.ndarray) -> float:
    """``max_k |Y_hat[k] - Y[k]| / max_k |Y[k]|`` over the whole record (dimensionless)."""
    y_hat = idn.markov_parameters(r, markov.shape[0])
    return float(np.max(np.abs(y_hat - markov)) / np.max(np.abs(markov)))


def python_control_era(markov: np.ndarray, dt: float, order: int, rows: int, cols: int):
    """``control.eigensys_realization`` on our data, as a DiscreteRealization.

    python-control wants the impulse response as (outputs, inputs, samples) with sample 0
    the direct term (``YY[:, :, k] = markov[k]``) and names the block rows ``m`` and block
    columns ``n``; its H(0) block (i, j) is ``YY[:, :, 1 + i + j]``, the same Hankel as
    ours. ``dt=True`` leaves B unscaled (a float dt would multiply B by dt for its
    unit-area impulse convention).
    """
    import control

    yy = np.ascontiguousarray(np.transpose(markov, (1, 2, 0)))
    sysd, _ = control.eigensys_realization(yy, order, m=rows, n=cols, dt=True)
    return idn.DiscreteRealization(
        A=np.asarray(sysd.A), B=np.asarray(sysd.B), C=np.asarray(sysd.C),
        D=np.asarray(sysd.D), dt=dt,
    )


def _timed(fn: Callable[[], object]) -> tuple[float, object]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


@dataclass(frozen=True)
class EraCase:
    """Timings (s: medians and minima of ``repeats``) and accuracy of one Hankel shape."""

    rows: int
    cols: int
    shape: tuple[int, int]
    svd_method: str
    t_idn: float
    t_pc: float
    t_idn_min: float
    t_pc_min: float
    err_idn: float
    err_pc: float
    target: float

    @property
    def speedup(self) -> float:
        return self.t_pc / self.t_idn


def bench_era_case(s: Structure, rows: int, cols: int, order: int, repeats: int) -> EraCase:
    """Interleaved timing of idn.era and python-control on one Hankel shape."""
    y, dt = s.markov, s.dt
    p, m = y.shape[1:]
    run_idn = lambda: idn.era(y, dt, order, rows=rows, cols=cols)  # noqa: E731
    run_pc = lambda: python_control_era(y, dt, order, rows, cols)  # noqa: E731
    run_idn()  # warm-up (imports, first BLAS/LAPACK calls)
    t_idn, t_pc = [], []
    r_idn = r_pc = None
    for _ in range(repeats):
        t, r_idn = _timed(run_idn)
        t_idn.append(t)
        t, r_pc = _timed(run_pc)
        t_pc.append(t)
    return EraCase(
        rows=rows,
        cols=cols,
        shape=(rows * p, cols * m),
        svd_method=r_idn.svd_method,
        t_idn=float(np.median(t_idn)),
        t_pc=float(np.median(t_pc)),
        t_idn_min=float(np.min(t_idn)),
        t_pc_min=float(np.min(t_pc)),
        err_idn=markov_error(r_idn, y),
        err_pc=markov_error(r_pc, y),
        target=TARGETS.get((rows, cols), float("nan")),
    )


@dataclass(frozen=True)
class PipelineCase:
    """era -> cbsi -> correct: median stage times (s) and accuracy on exact data."""

    rows: int
    cols: int
    t_era: float
    t_cbsi: float
    t_correct: float
    t_total: float
    lam_error: float
    case: str
    residual_theta_y: float
    n_modes: int


def bench_pipeline(s: Structure, rows: int, cols: int, order: int, repeats: int) -> PipelineCase:
    """The identification pipeline; ``lam_error`` = max |lam_hat - lam| / max |lam|."""
    y, dt = s.markov, s.dt
    times = []
    out = None
    for _ in range(repeats + 1):  # the first run is a warm-up
        t0 = time.perf_counter()
        r = idn.era(y, dt, order, rows=rows, cols=cols)
        t1 = time.perf_counter()
        cb = idn.cbsi(r, s.collocated)
        t2 = time.perf_counter()
        cm = idn.correct(cb)
        t3 = time.perf_counter()
        times.append((t1 - t0, t2 - t1, t3 - t2, t3 - t0))
        out = (cb, cm)
    med = np.median(np.array(times[1:]), axis=0)
    cb, cm = out
    n = min(cb.lam.size, s.lam.size)
    lam_err = (
        float(np.max(np.abs(cb.lam[:n] - s.lam[:n])) / np.max(np.abs(s.lam)))
        if cb.lam.size == s.lam.size else float("inf")
    )
    return PipelineCase(
        rows=rows, cols=cols, t_era=float(med[0]), t_cbsi=float(med[1]),
        t_correct=float(med[2]), t_total=float(med[3]), lam_error=lam_err, case=cm.case,
        residual_theta_y=cm.residual_theta_y, n_modes=int(cb.lam.size),
    )


def _blas_summary() -> str:
    libs = [f"{d.get('internal_api', '?')} {d.get('version', '')}: {d.get('num_threads')} thread(s)"
            for d in threadpool_info() if d.get("user_api") == "blas"]
    return ", ".join(libs) or "unknown BLAS"


def report(
    cases: list[EraCase], pipes: list[PipelineCase], s: Structure, blas: str, repeats: int
) -> str:
    """The printed tables."""
    import control
    import scipy

    n, p, m = s.markov.shape
    lines = [
        f"ERA benchmark: {p} outputs, {m} inputs, {s.lam.size} modes "
        f"({2 * s.lam.size} states), {n} samples, dt {s.dt:g} s",
        f"numpy {np.__version__}, scipy {scipy.__version__}, control {control.__version__}, "
        f"python {platform.python_version()}; BLAS while timing: {blas}; "
        f"load average {os.getloadavg()[0]:.2f}",
        "",
        f"{'Hankel blocks':>14} {'H(0)':>11} {'svd':>10} {'idn.era s':>10} "
        f"{'control s':>10} {'speedup':>8} {'target':>7} {'idn err':>9} {'control err':>11}"
        f"  {'min: idn s':>10} {'control s':>9} {'speedup':>7}",
    ]
    for c in cases:
        ok = "ok" if c.speedup >= c.target else "MISS"
        lines.append(
            f"{c.rows:>6} x {c.cols:<6} {c.shape[0]:>5}x{c.shape[1]:<5} {c.svd_method:>10} "
            f"{c.t_idn:>10.4f} {c.t_pc:>10.4f} {c.speedup:>7.1f}x {c.target:>5.0f}x {ok:<4}"
            f"{c.err_idn:>8.1e} {c.err_pc:>11.1e}  {c.t_idn_min:>10.4f} {c.t_pc_min:>9.4f} "
            f"{c.t_pc_min / c.t_idn_min:>6.1f}x"
        )
    lines += [
        f"(times: median of {repeats} interleaved repeats, speedup = control / idn; "
        "min: fastest repeat of each)",
        f"(err: max |Y_hat - Y| / max |Y| over all {n} samples, target {ACCURACY:.0e})",
        "",
        f"{'pipeline blocks':>15} {'era s':>8} {'cbsi s':>8} {'correct s':>9} {'total s':>8} "
        f"{'modes':>5} {'lam err':>8} {'correction':>16} {'theta_y':>8}",
    ]
    for q in pipes:
        lines.append(
            f"{q.rows:>7} x {q.cols:<5} {q.t_era:>8.4f} {q.t_cbsi:>8.4f} {q.t_correct:>9.4f} "
            f"{q.t_total:>8.4f} {q.n_modes:>5} {q.lam_error:>8.1e} {q.case:>16} "
            f"{q.residual_theta_y:>8.1e}"
        )
    lines.append("(pipeline: median stage times; lam err: max |lam_hat - lam| / max |lam| of the "
                 "complex eigenvalues; theta_y: Eq. 22 residual of the correction)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the tables. Returns 0 when every target is met.

    ``argv`` None means no options (the ``benchmarks`` runner calls ``main()``); the command
    line passes ``sys.argv[1:]``.
    """
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bench_era", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5, help="timed repeats per case (median)")
    args = ap.parse_args([] if argv is None else argv)
    s = build_structure()
    order = 2 * s.lam.size
    with threadpool_limits(limits=1):
        cases = [bench_era_case(s, r, c, order, args.repeats) for r, c in TARGETS]
        pipes = [bench_pipeline(s, r, c, order, args.repeats) for r, c in TARGETS]
        blas = _blas_summary()
    print(report(cases, pipes, s, blas, args.repeats))
    ok = all(c.speedup >= c.target and max(c.err_idn, c.err_pc) <= ACCURACY for c in cases)
    return 0 if ok else 1


if __name__ == "__main__":
    import sys

    raise SystemExit(main(sys.argv[1:]))
