"""``modal-harness measured f16|beam|periodic``: the measured-data studies of issue 6.

``f16``: import the F-16 GVT CSV (CSV route -> MCAP v1 -> read back), identify 2-15 Hz through
the FRF route, ERA stabilization, MPC, CBSI, corrected normal modes (3 sensors) and the full
modal damping matrix, with a split-record check. ``beam``: the beam accelerance FRFs through
the inverse FFT and ERA, and what the 1 s record does to the damping (simulated). Both write
``report.md``, ``results.json`` and ``figures/*.png`` under ``--out``. ``periodic``: the
F-16 analysis on any imported MCAP file with periodic excitation (``--data FILE.mcap
--period N``); MCAP format v1 has no period field, so it is given here.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

HELP = "measured-data studies: the F-16 GVT (FRF route, CBSI, correction) or the beam FRFs"

def add_arguments(parser: argparse.ArgumentParser) -> None:
    from .periodic_args import add_periodic_arguments

    parser.add_argument("study", choices=("f16", "beam", "periodic"),
                        help="which data set; periodic: an imported MCAP file (--data)")
    parser.add_argument("--data", default=None,
                        help="the data file or folder (default the copies shipped in "
                             "harness/studies/measured_data/: f16-gvt/"
                             "F16Data_FullMSine_Level1.csv.xz, beam-frf/; "
                             "periodic: the .mcap file, required)")
    add_periodic_arguments(parser, "periodic: ")
    parser.add_argument("--out", default=None, help="output folder (default runs/<study>)")
    parser.add_argument("--excerpt", action="store_true",
                        help="f16: the first 3 periods only (1 transient + 2 averaged), no "
                             "split-record check; beam: no window simulation (CI)")


def _stage(k: int, n: int, msg: str) -> None:
    """A progress line on stderr, flushed: seen at once when the output is piped (the
    library functions print nothing; the stages of the beam take tens of seconds)."""
    print(f"[{k}/{n}] {msg}", file=sys.stderr, flush=True)


def _print_table(result, file=None) -> None:
    from harness.studies.measured import mode_rows

    file = sys.stdout if file is None else file  # looked up at call time (pytest swaps it)
    def half(ci, scale=1.0):
        return "-" if not ci else f"+-{scale * (ci[1] - ci[0]) / 2:.2g}"

    print(f"{'mode':>4} {'f Hz':>9} {'90%':>8} {'publ.':>6} {'zeta %':>7} {'90%':>8} "
          f"{'MPC':>6} {'EMAC':>5}"
          + ("  CBSI f  corr. f  method" if result.cbsi is not None else ""), file=file)
    for row in mode_rows(result):
        pub = "-" if row["published_hz"] is None else f"{row['published_hz']:g}"
        line = (f"{row['mode']:>4} {row['frequency_hz']:9.3f} "
                f"{half(row.get('frequency_hz_ci90')):>8} {pub:>6} "
                f"{100 * row['damping_ratio']:7.3f} {half(row.get('damping_ratio_ci90'), 100):>8} "
                f"{row['mpc']:6.3f} {row['emac']:5.2f}")
        if result.cbsi is not None:
            # a corrected frequency is shown only where the correction passed its gates
            corr = row.get("corrected_frequency_hz") if result.correction_accepted else None
            line += (f" {row['cbsi_frequency_hz']:7.3f} " + ("      -" if corr is None else
                     f"{corr:7.3f}") + f"  {row.get('method', '-')}")
        print(line, file=file)


def _describe(cm) -> dict:
    """The correction's case, Eq. 29 residual and definiteness, as JSON values."""
    import numpy as np

    d = cm.definiteness
    return {"case": str(cm.case),
            "residual_consistency": float(np.max(np.abs(cm.residual_consistency))),
            "min_eig_Kh": float(d.min_eig_k), "min_eig_Mh": float(d.min_eig_m),
            "min_eig_Dh": float(d.min_eig_d),
            "Xi_eigenvalues": np.linalg.eigvalsh(cm.Xi).tolist()}


def _f16(args: argparse.Namespace, out: Path) -> dict:
    import numpy as np

    import harness
    import identification as idn
    from harness.studies import measured as ms

    csv = Path(args.data) if args.data else ms.data_path("f16")
    periods = 3 if args.excerpt else None
    n = 4 if args.excerpt else 5
    _stage(1, n, f"importing {csv.name}" + (" (first 3 periods)" if args.excerpt else ""))
    exp = ms.f16_import(csv, periods=periods)
    _stage(2, n, f"writing and reading back {out / 'f16.mcap'}")
    mcap = harness.write_experiment(out / "f16.mcap", exp)
    exp = harness.read_experiment(mcap)
    _stage(3, n, "identifying: FRF route, ERA stabilization, CBSI, correction, "
                 "90 % intervals")
    result = ms.f16_study(exp)
    extra: dict = {"mcap": str(mcap)}
    if result.corrected is not None:
        cm = result.corrected
        # the pinned gate object (status, reason, residuals) with the old description keys
        extra["correction"] = {**ms.trust_payload(result)["correction"], **_describe(cm)}
        # the closest, most complex pair alone (well-determined with 3 sensors)
        pair = tuple(int(i) for i in np.sort(np.argsort(result.mpc, kind="stable")[:2]))
        try:
            cp = idn.correct(result.cbsi, sensors=list(range(len(exp.outputs))),
                             modes=list(pair))
            extra["pair_correction"] = {"modes": list(pair), "Xi": cp.Xi.tolist(),
                                        **_describe(cp)}
        except idn.IdentificationError as exc:
            extra["pair_correction"] = {"modes": list(pair), "error": str(exc)}
    if not args.excerpt:
        # split record: periods 2-5 and 6-9 (each after its own transient period) identified
        # separately; the spread of Xi says what of it is data rather than noise
        # (point estimates: the intervals of the whole record are the reported ones)
        _stage(4, n, "split-record check: periods 2-5, 6-9 and the 2.5-14 Hz band "
                     "identified separately")
        halves = [ms.f16_study(exp, n_periods=4, n_boot=0),
                  ms.f16_study(exp, first_period=4, n_periods=4, n_boot=0)]
        variants = halves + [ms.f16_study(exp, band_hz=(2.5, 14.0), n_boot=0)]
        xis = [v.corrected.Xi for v in variants if v.corrected is not None
               and v.corrected.Xi.shape == (result.corrected.Xi.shape if result.corrected
                                            is not None else None)]
        extra["split_record"] = {
            "frequency_hz": [v.frequency_hz.tolist() for v in halves],
            "damping_ratio": [v.damping.tolist() for v in halves],
            "Xi": [v.corrected.Xi.tolist() if v.corrected is not None else None
                   for v in halves],
        }
        extra["band_2.5_14_Xi"] = (variants[2].corrected.Xi.tolist()
                                   if variants[2].corrected is not None else None)
        if xis and result.corrected is not None:
            stack = np.array(xis + [result.corrected.Xi])
            extra["Xi_spread_over_variants"] = (stack.max(axis=0) - stack.min(axis=0)).tolist()
    _stage(n, n, f"writing report, results and figures to {out}")
    paths = ms.write_outputs(result, out, extra, f_max=15.0)
    _print_table(result)
    _print_gate(result)
    for sub, err in result.attempts:
        print(f"correction of modes {list(sub)} refused: {err}")
    return paths


def _print_gate(result) -> None:
    """What the correction's gates decided, and the modal damping matrix that is the
    result: the corrected one only when it passed them."""
    import numpy as np

    t = result.trust
    if t is None or result.corrected is None:
        return
    gate = t.gate
    if gate.accepted:
        print("correction gates (Eqs. 22, 29, Mh > 0, Xi >= 0): accepted")
        print("corrected modal damping matrix Xi (rad/s):")
        print(np.array2string(result.corrected.Xi, precision=3, suppress_small=True))
        return
    print(f"correction gates (Eqs. 22, 29, Mh > 0, Xi >= 0): {gate.status}: {gate.reason}")
    print("the corrected Xi is not a result; reported instead: the CBSI diagonal "
          "2 zeta omega (rad/s):")
    print(np.array2string(result.cbsi.xi, precision=3, suppress_small=True))


def _beam(args: argparse.Namespace, out: Path) -> dict:
    import numpy as np

    from harness.studies import measured as ms

    folder = Path(args.data) if args.data else ms.data_path("beam")
    n = 3 if args.excerpt else 5
    _stage(1, n, f"reading the beam FRFs from {folder}")
    f, H = ms.beam_frf(folder)
    _stage(2, n, "identifying: inverse FFT, ERA, 90 % intervals")
    result = ms.beam_study(f, H)
    noise = ms.fit_residual(result)
    extra: dict = {"era_fit_residual": noise}
    if not args.excerpt:
        # the same data at higher orders: how far the damping moves with the model order
        _stage(3, n, "the same data at ERA orders 2-80")
        high = ms.beam_study(f, H, orders=tuple(range(2, 81, 2)))
        pairs = ms.match_modes(result.frequency_hz, high.frequency_hz, rel_tol=0.002)
        extra["orders_2_80"] = {"order": high.physical.order,
                                "pairs": [[int(i), float(high.frequency_hz[j]),
                                           float(high.damping[j])] for i, j in pairs]}
        rows = []
        _stage(4, n, f"window study: {len(result.frequency_hz)} mode(s) simulated in a 1 s "
                     "record, 5 seeds each")
        for k, (fr, z) in enumerate(zip(result.frequency_hz, result.damping, strict=True)):
            print(f"  mode {k + 1}/{len(result.frequency_hz)}: {float(fr):.2f} Hz",
                  file=sys.stderr, flush=True)
            w = ms.window_study(float(fr), float(z), noise=noise, seeds=5)
            rows.append({"frequency_hz": float(fr), "zeta": float(z),
                         "zeta_periodic_mean": float(w.zeta_periodic.mean()),
                         "zeta_periodic_std": float(w.zeta_periodic.std()),
                         "zeta_transient_mean": float(w.zeta_transient.mean()),
                         "zeta_transient_std": float(w.zeta_transient.std()),
                         "zeta_half_power_1hz_lines": w.zeta_half_power,
                         "amplitude_left_at_1s": w.decay_in_record})
        extra["window_study"] = rows
        sigma = result.damping * 2 * np.pi * result.frequency_hz
        extra["decay_rate_per_s"] = sigma.tolist()
    _stage(n, n, f"writing report, results and figures to {out}")
    paths = ms.write_outputs(result, out, extra, f_max=1000.0)
    _print_table(result)
    for row in extra.get("window_study", []):
        print(f"1 s record, simulated {row['frequency_hz']:7.2f} Hz zeta "
              f"{100 * row['zeta']:.4f} %: ERA periodic {100 * row['zeta_periodic_mean']:.4f}"
              f" +- {100 * row['zeta_periodic_std']:.4f} %, transient "
              f"{100 * row['zeta_transient_mean']:.4f} +- {100 * row['zeta_transient_std']:.4f}"
              f" %, half-power on 1 Hz lines {100 * row['zeta_half_power_1hz_lines']:.3f} %")
    return paths


def _periodic(args: argparse.Namespace, out: Path) -> dict:
    import harness
    from harness.errors import UserError
    from harness.studies import measured as ms

    from .periodic_args import periodic_from_args

    if not args.data or args.period is None:
        raise UserError("measured periodic needs --data FILE.mcap and --period SAMPLES")
    periodic = periodic_from_args(args)
    band = periodic.band_hz
    _stage(1, 3, f"reading {args.data}")
    exp = harness.read_experiment(args.data)
    _stage(2, 3, f"identifying: period {periodic.period} samples, FRF route, ERA, CBSI, "
                 "correction, 90 % intervals")
    result = ms.periodic_study(exp, period=periodic.period,
                               discard_periods=periodic.discard_periods, band_hz=band,
                               markov_dt=periodic.markov_dt, name=Path(args.data).stem)
    _stage(3, 3, f"writing report, results and figures to {out}")
    paths = ms.write_outputs(result, out, f_max=None if band is None else band[1])
    _print_table(result)
    return paths


def run(args: argparse.Namespace) -> int:
    from harness.errors import UserError

    out = Path(args.out or f"runs/{args.study}")
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    paths = {"f16": _f16, "beam": _beam, "periodic": _periodic}[args.study](args, out)
    print(f"wrote {', '.join(str(p) for p in paths.values())} "
          f"({time.perf_counter() - start:.1f} s)")
    return 0
