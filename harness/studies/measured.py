"""Measured-data studies: the F-16 ground-vibration test and the beam accelerance FRFs.

(Just over 500 lines: the two studies share the result type, the mode table, the report
and the window study that qualifies the beam's damping; the identification itself is
:mod:`harness.pipeline.periodic`.)

Both go through the FRF route (identification.frf) and the stability rule of the one periodic
route, :mod:`harness.pipeline.periodic` (the F-16 through all of it, the beam through its
stabilization diagram with its own tolerances); nothing reads a truth, there is none. The F-16
record is imported from its CSV through :mod:`harness.data.lab_import` and the MCAP format, so
the study exercises the same path as any lab file.

* F-16 (``f16_study``): full multisine, 9 periods of 8192 samples at 400 Hz, force at the
  shaker and three accelerations (Acceleration1 at the shaker: collocated). H1 over the
  periods after the first (transient), lines 2-15 Hz, Markov parameters at 50 Hz, ERA
  stabilization, physical modes = chains stable over ``min_count`` orders with EMAC >= 0.5,
  then acceleration -> displacement shapes, CBSI (symmetric gauge at the driving point) and
  the damping correction with 3 sensors and more modes (the paper's under-determined case),
  with fallback to smaller subsets when the SQP does not converge. A split-record check
  (two disjoint halves of the periods) shows how much of the full modal damping matrix is
  data and how much is noise.
* Beam (``beam_study``): accelerance FRFs (one response, three hammer points, 0-1000 Hz at
  1 Hz). Inverse FFT at dt = 0.5 ms (P = 2000 samples = the 1 s record), ERA stabilization,
  physical modes; the damping range along each stable chain is the spread ERA gives over the
  orders. No collocated pair is documented, so no CBSI. ``window_study`` simulates a known
  lightly damped mode through the same 1 s record to show what the record length does.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import identification as idn
from harness.data.atomic import write_text
from harness.data.experiment import Experiment, ExperimentError
from harness.pipeline.markov import Periodic
from harness.pipeline.periodic import (
    PERIODIC_RULE,
    MarkovModes,
    StabilityRule,
    chain_damping_range,
    identify_periodic,
    physical_from_markov,
)
from harness.pipeline.periodic import correct_with_fallback as correct_with_fallback
from harness.pipeline.trust import N_BOOT, assess_without_driving_point, higher_orders
from identification.frf import markov_from_frf

#: Frequencies of the F-16 GVT modes in the benchmark's FRF (its README), Hz.
F16_PUBLISHED_HZ = (3.47, 3.96, 5.18, 6.59, 7.32, 9.18)
#: Peaks of the beam FRFs (its README), Hz.
BEAM_PUBLISHED_HZ = (52.0, 142.0, 279.0, 460.0, 687.0, 959.0)
#: The F-16 multisine: samples per period, periods in the file, sampling frequency (Hz).
F16_PERIOD, F16_PERIODS, F16_FS = 8192, 9, 400.0


def data_path(name: str) -> Path:
    """Where the measured data set ``name`` ships inside the package.

    Parameters
    ----------
    name : "f16" (the xz-compressed F-16 CSV) or "beam" (the folder of beam FRFs).

    Each data set's folder holds its README with the source and the licence.
    """
    from importlib.resources import files

    root = Path(str(files("harness.studies"))) / "measured_data"
    paths = {"f16": root / "f16-gvt" / "F16Data_FullMSine_Level1.csv.xz",
             "beam": root / "beam-frf"}
    if name not in paths:
        raise ValueError(f"no measured data set {name!r}: one of {sorted(paths)}")
    return paths[name]


@dataclass(frozen=True, kw_only=True)
class MeasuredResult(MarkovModes):
    """What a measured-data study found: the :class:`harness.pipeline.periodic.MarkovModes`
    fields (``markov`` in the measured quantity, acceleration per force; ``cbsi`` and
    ``corrected`` in displacement, None if not computed; ``trust`` None where no CBSI is
    possible, e.g. no driving point) and

    Attributes
    ----------
    name : "f16" or "beam".
    published_hz : reference frequencies to compare with.
    outputs, inputs : channel names.
    """

    name: str
    published_hz: tuple[float, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]

    @property
    def correction_accepted(self) -> bool:
        """Whether the corrected model passed its validity gates (the result to show)."""
        return self.corrected is not None and self.trust is not None and \
            self.trust.gate.accepted

    @property
    def frequency_hz(self) -> np.ndarray:
        return self.physical.frequency

    @property
    def damping(self) -> np.ndarray:
        return self.physical.damping

    @property
    def mpc(self) -> np.ndarray:
        return self.physical.mpc


# --------------------------------------------------------------------------- F-16


def f16_import(csv_path: str | Path, periods: int | None = None) -> Experiment:
    """The F-16 CSV as an experiment (force in N, accelerations as in the file, 400 Hz).

    ``periods`` keeps only the first so many periods of 8192 samples (an excerpt).
    """
    import dataclasses

    from harness.data.lab_import import ImportOptions, experiment_from_table, read_csv

    table = read_csv(csv_path)
    if periods is not None:
        n = int(periods) * F16_PERIOD
        table = dataclasses.replace(table, columns={k: v[:n] for k, v in table.columns.items()})
    opts = ImportOptions(
        inputs=("Force",), outputs=("Acceleration1", "Acceleration2", "Acceleration3"),
        quantity="acceleration", input_units="N", output_units="SI",
        collocated={"Force": "Acceleration1"}, fs=F16_FS, scene="f16-gvt",
        description="F-16 GVT benchmark, full multisine level 1 (Noel & Schoukens 2017); "
                    "accelerations in the file's units (not stated in the file)")
    return experiment_from_table(table, opts)


def periodic_study(
    exp: Experiment,
    *,
    period: int,
    discard_periods: int = 1,
    n_periods: int | None = None,
    first_period: int = 0,
    band_hz: tuple[float, float] | None = None,
    markov_dt: float | None = None,
    orders: Sequence[int] = PERIODIC_RULE.orders,
    min_count: int = PERIODIC_RULE.min_count,
    emac_min: float = PERIODIC_RULE.emac_min,
    name: str = "periodic",
    published_hz: tuple[float, ...] = (),
    n_boot: int = N_BOOT,
) -> MeasuredResult:
    """The periodic route (:func:`harness.pipeline.periodic.identify_periodic`) as a
    :class:`MeasuredResult` for the report: modes, CBSI, corrected normal modes and full modal
    damping of a periodic-excitation experiment.

    Parameters
    ----------
    exp : the imported experiment (arbitrary-excitation tests, at least one collocated pair).
    period, discard_periods, n_periods : the excitation's period (samples), leading periods
        dropped as transient, periods used (default all the rest).
    first_period : periods skipped before the discarded ones (for split-record checks).
    band_hz : excited band, Hz (modes outside are dropped); markov_dt : interval of the
        Markov parameters, s (default the experiment's dt).
    orders, min_count, emac_min : the stabilization diagram and the physical-mode rule
        (default :data:`harness.pipeline.periodic.PERIODIC_RULE`).
    name, published_hz : labels for the report.
    n_boot : bootstrap replicates of the 90 % intervals (0: none).
    """
    periodic = Periodic(period=period, discard_periods=discard_periods, band_hz=band_hz,
                        markov_dt=markov_dt, n_periods=n_periods)
    rule = StabilityRule(orders=tuple(orders), min_count=min_count, emac_min=emac_min)
    res = identify_periodic(exp, periodic, rule=rule, first_period=first_period, n_boot=n_boot)
    return MeasuredResult(name=name, published_hz=tuple(published_hz), inputs=exp.inputs,
                          outputs=exp.outputs, **res.markov_modes())


def f16_study(exp: Experiment, **kw) -> MeasuredResult:
    """:func:`periodic_study` with the F-16 multisine's settings: period 8192, first period
    dropped, 2-15 Hz, Markov parameters at 50 Hz (any of them can be overridden)."""
    if exp.output_quantity != "acceleration" or len(exp.tests) != 1:
        raise ExperimentError("f16_study expects the imported F-16 record: one test, "
                              "acceleration outputs")
    opts = {"period": F16_PERIOD, "discard_periods": 1, "band_hz": (2.0, 15.0),
            "markov_dt": 1 / 50, "name": "f16", "published_hz": F16_PUBLISHED_HZ, **kw}
    return periodic_study(exp, **opts)


def match_modes(f_a: np.ndarray, f_b: np.ndarray, rel_tol: float = 0.03) -> list[tuple[int, int]]:
    """Pairs (i, j) of nearest frequencies within ``rel_tol``, one to one, by distance."""
    cand = sorted((abs(a - b) / b, i, j) for i, a in enumerate(f_a) for j, b in enumerate(f_b)
                  if abs(a - b) <= rel_tol * b)
    used_a, used_b, out = set(), set(), []
    for _, i, j in cand:
        if i not in used_a and j not in used_b:
            used_a.add(i)
            used_b.add(j)
            out.append((i, j))
    return sorted(out)


# --------------------------------------------------------------------------- beam


def beam_frf(data_dir: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """The beam accelerance FRFs: lines (1001,) Hz and H (1001, 1, 3) (one response, three
    hammer points), from ``meas_point_{1,2,3}.txt`` (one Python complex literal a line)."""
    data_dir = Path(data_dir)
    cols = []
    for k in (1, 2, 3):
        path = data_dir / f"meas_point_{k}.txt"
        if not path.is_file():
            raise FileNotFoundError(f"no such file: {path}")
        try:
            vals = [complex(line) for line in path.read_text().split()]
        except ValueError as exc:
            raise ExperimentError(f"{path}: not one complex number a line ({exc})") from exc
        cols.append(np.array(vals))
    if len({c.size for c in cols}) != 1:
        raise ExperimentError(f"{data_dir}: the three FRFs have different lengths")
    H = np.stack(cols, axis=1)[:, None, :]
    return np.arange(H.shape[0], dtype=float), H


def beam_study(
    freqs_hz: np.ndarray,
    H: np.ndarray,
    *,
    n_markov: int = 1000,
    orders: Sequence[int] = tuple(range(2, 41, 2)),
    freq_tol: float = 0.002,
    damp_tol: float = 0.3,
    min_count: int = 5,
    emac_min: float = 0.5,
) -> MeasuredResult:
    """Modes of the beam from its FRFs through the inverse FFT and ERA.

    The damping of these modes (below 0.1 %) changes by tens of percent from order to order
    (a 1 s record sees only a few percent of their decay), so a pole counts as stable in
    damping within ``damp_tol`` = 30 % and in frequency within 0.2 %.
    """
    fm = markov_from_frf(freqs_hz, H)
    markov = fm.markov[:n_markov]
    rule = StabilityRule(orders=tuple(orders), min_count=min_count, emac_min=emac_min,
                         freq_tol=freq_tol, damp_tol=damp_tol)
    diagram, pm = physical_from_markov(markov, fm.dt, rule)
    r = idn.era(markov, dt=fm.dt, order=pm.order, rows=diagram.rows, cols=diagram.cols)
    trust = assess_without_driving_point(markov, r, pm.indices, "acceleration",
                                         other_orders=higher_orders(diagram, r.order))
    notes = (
        f"inverse FFT of {freqs_hz.size} lines (df {freqs_hz[1] - freqs_hz[0]:g} Hz) at dt "
        f"{fm.dt * 1e3:g} ms: P = {fm.period} samples = {fm.period * fm.dt:g} s record",
        f"ERA on the first {markov.shape[0]} samples; stabilization orders "
        f"{diagram.orders[0]}..{diagram.orders[-1]} (freq 0.2 %, damping {damp_tol:.0%}, "
        f"MAC 0.98); physical: stable over {min_count} orders, EMAC >= {emac_min}; "
        f"chosen order {pm.order}",
        "no collocated pair is documented for the beam: no CBSI / correction",
    )
    return MeasuredResult(
        name="beam", markov=markov, dt=fm.dt, period=fm.period, diagram=diagram, physical=pm,
        damping_range=chain_damping_range(diagram, pm), published_hz=BEAM_PUBLISHED_HZ,
        inputs=("hammer1", "hammer2", "hammer3"), outputs=("response",), notes=notes,
        trust=trust)


@dataclass(frozen=True)
class WindowEffect:
    """A known mode seen through a record of length ``record_s`` (see :func:`window_study`).

    Attributes
    ----------
    frequency_hz, zeta : the simulated mode.
    zeta_periodic, zeta_transient : (seeds,) ERA damping from the FRF of a steady-state
        (periodic, wrapped) and of a transient (hammer, truncated at ``record_s``) test.
    zeta_half_power : damping the half-power bandwidth of the FRF lines gives (transient).
    decay_in_record : ``exp(-zeta omega T)``, the amplitude left at the end of the record.
    noise : noise std relative to the pulse response's RMS.
    """

    frequency_hz: float
    zeta: float
    zeta_periodic: np.ndarray
    zeta_transient: np.ndarray
    zeta_half_power: float
    decay_in_record: float
    noise: float


def _half_power_zeta(f: np.ndarray, mag: np.ndarray) -> float:
    """Half-power bandwidth damping from FRF magnitudes at lines (linear interpolation)."""
    k = int(np.argmax(mag))
    half = mag[k] / np.sqrt(2)
    lo = k
    while lo > 0 and mag[lo] > half:
        lo -= 1
    hi = k
    while hi < mag.size - 1 and mag[hi] > half:
        hi += 1

    def cross(a: int, b: int) -> float:
        return f[a] + (half - mag[a]) * (f[b] - f[a]) / (mag[b] - mag[a])

    return float((cross(hi, hi - 1) - cross(lo, lo + 1)) / (2 * f[k]))


def window_study(frequency_hz: float, zeta: float, *, record_s: float = 1.0,
                 fs: float = 2000.0, noise: float = 0.0, seeds: int = 5,
                 order: int = 2) -> WindowEffect:
    """One mode of known frequency and damping identified from the FRF of a record of
    length ``record_s`` through the beam's route (inverse FFT, ERA on the first half).

    Two ways a 1 s, 1 Hz-line FRF can arise: steady-state (periodic) excitation, whose
    FRF lines are the true FRF and whose pulse response wraps around; and a hammer impact
    recorded for 1 s, whose FRF lines are the DFT of the truncated response (leakage). The
    ERA estimates are unbiased in both on exact data; what the record length costs is shown
    by the noise (the decay seen in 1 s is small) and by the half-power bandwidth of the
    lines (the lines cannot resolve a peak narrower than their spacing).
    """
    dt = 1.0 / fs
    P = int(round(record_s * fs))
    w = 2 * np.pi * frequency_hz
    lam = -zeta * w + 1j * w * np.sqrt(1 - zeta**2)
    z = np.exp(lam * dt)
    k = np.arange(P)
    # an acceleration-like pulse response: one mode, unit residue (ZOH, impulse-invariant)
    h = dt * 2 * np.real(z**k)
    h_periodic = dt * 2 * np.real(z**k / (1 - z**P))  # sum_j h[k + jP]
    f = np.fft.rfftfreq(P, dt)
    rng = np.random.default_rng(0)
    out = {}
    for label, seq in (("periodic", h_periodic), ("transient", h)):
        zs = []
        rms = np.sqrt(np.mean(seq**2))
        for _ in range(seeds):
            y = seq + noise * rms * rng.standard_normal(P)
            fm = markov_from_frf(f, np.fft.rfft(y)[:, None, None], dt=dt)
            r = idn.era(fm.markov[: P // 2], dt=dt, order=order)
            md = idn.complex_modes_discrete(r)
            j = int(np.argmin(np.abs(md.natural_frequency - w)))
            zs.append(md.damping_ratio[j])
        out[label] = np.array(zs)
    return WindowEffect(
        frequency_hz=frequency_hz, zeta=zeta, zeta_periodic=out["periodic"],
        zeta_transient=out["transient"],
        zeta_half_power=_half_power_zeta(f, np.abs(np.fft.rfft(h))),
        decay_in_record=float(np.exp(-zeta * w * record_s)), noise=noise)


def fit_residual(result: MeasuredResult) -> float:
    """RMS misfit of the ERA model at the chosen order over the Markov parameters it saw,
    relative to their RMS (a noise level for :func:`window_study`)."""
    r = idn.era(result.markov, dt=result.dt, order=result.physical.order,
                rows=result.diagram.rows, cols=result.diagram.cols)
    pred = idn.markov_parameters(r, result.markov.shape[0])
    y = result.markov[1:]
    return float(np.sqrt(np.mean((pred[1:] - y) ** 2) / np.mean(y**2)))


# --------------------------------------------------------------------------- report


def _bounds(lo: float, hi: float) -> list[float] | None:
    return [float(lo), float(hi)] if np.isfinite(lo) and np.isfinite(hi) else None


#: The pinned ``correction`` object where no correction can be attempted (no driving point).
NO_CORRECTION = {"status": "none", "reason": "no collocated input/output pair: no CBSI and no "
                 "correction", "eq22_residual": None, "eq29_residual": None,
                 "xi_min_eigenvalue": None}


def trust_payload(result: MeasuredResult) -> dict:
    """The issue-11 keys of ``results.json``: ``correction`` (the pinned gate object),
    ``xi_ci90`` (bounds of the reported Xi) and ``verdict``."""
    t = result.trust
    if t is None or result.cbsi is None:
        return {"correction": dict(NO_CORRECTION), "xi_ci90": None,
                "verdict": None if t is None else t.verdict.verdict,
                "verdict_reason": None if t is None else t.verdict.reason}
    xi, lo, hi = t.reported_xi(result.cbsi, result.corrected)
    as_list = lambda a: None if a is None else [  # noqa: E731
        [float(v) if np.isfinite(v) else None for v in row] for row in a]
    return {"correction": t.gate.to_json(), "reported_Xi": xi.tolist(),
            "xi_ci90": None if lo is None else {"lower": as_list(lo), "upper": as_list(hi)},
            "verdict": t.verdict.verdict, "verdict_reason": t.verdict.reason}


def mode_rows(result: MeasuredResult) -> list[dict]:
    """One dict per identified mode: frequency, damping (and range), MPC, EMAC, published."""
    pairs = dict(match_modes(result.frequency_hz, np.asarray(result.published_hz)))
    rows = []
    for i in range(result.frequency_hz.size):
        row = {
            "mode": i + 1,
            "frequency_hz": float(result.frequency_hz[i]),
            "damping_ratio": float(result.damping[i]),
            "damping_range": [float(v) for v in result.damping_range[i]],
            "mpc": float(result.mpc[i]),
            "emac": float(result.physical.emac[i]),
            "stable_orders": int(result.physical.count[i]),
            "published_hz": (result.published_hz[pairs[i]] if i in pairs else None),
        }
        if result.cbsi is not None:
            row["cbsi_frequency_hz"] = float(np.sqrt(result.cbsi.omega2[i]) / (2 * np.pi))
            row["cbsi_damping_ratio"] = float(result.cbsi.xi[i] / (2 * np.sqrt(
                result.cbsi.omega2[i])))
        if result.corrected is not None:
            row["corrected_frequency_hz"] = float(np.sqrt(result.corrected.omega2[i])
                                                  / (2 * np.pi))
        iv = None if result.trust is None else result.trust.intervals
        if iv is not None:
            row["frequency_hz_ci90"] = _bounds(iv.freq_hz_lo[i], iv.freq_hz_hi[i])
            row["damping_ratio_ci90"] = _bounds(iv.zeta_lo[i], iv.zeta_hi[i])
            row["mpc_ci90"] = _bounds(iv.mpc_lo[i], iv.mpc_hi[i])
        if result.trust is not None:
            row["method"] = result.trust.methods[i]
        rows.append(row)
    return rows


def write_outputs(result: MeasuredResult, out: str | Path,
                  extra: dict | None = None, f_max: float | None = None) -> dict[str, Path]:
    """Figures (stabilization, MAC, modal damping matrix), ``results.json`` and
    ``report.md`` under ``out``; returns their paths by name."""
    from harness.pipeline import figures

    out = Path(out)
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    d = result.diagram
    paths: dict[str, Path] = {}
    band = f_max or max(*(1.15 * f for f in result.published_hz),
                        float(result.frequency_hz.max()) * 1.05)
    paths["stabilization"] = figures.stabilization(
        list(d.orders), [lv.frequency for lv in d.levels], [lv.stable for lv in d.levels],
        d.singular_values, f"{result.name}: ERA stabilization diagram "
        f"(chosen order {result.physical.order})", fig_dir / "stabilization.png", f_max=band)
    labels = [f"{f:.2f}" for f in result.frequency_hz]
    if result.cbsi is not None:
        shapes_a = result.cbsi.phi_y
        shapes_b = result.corrected.phi_y if result.corrected is not None else result.cbsi.phi_y
        title = "MAC: CBSI vs corrected normal modes" if result.corrected is not None else \
            "MAC: CBSI modes"
        paths["mac"] = figures.mac_matrix(shapes_a, shapes_b, "corrected mode", "CBSI mode",
                                          f"{result.name}: {title}", fig_dir / "mac.png")
        accepted = result.correction_accepted
        xi = result.corrected.Xi if accepted else np.diag(result.cbsi.xi)
        what = "corrected" if accepted else "CBSI diagonal (the correction failed its gates)" \
            if result.corrected is not None else "CBSI diagonal"
        paths["damping"] = figures.damping_matrix(
            xi, f"{result.name}: modal damping matrix Xi, {what} (modes {', '.join(labels)} Hz)",
            fig_dir / "damping_matrix.png")
    else:
        # one response, three hammer points: compare modes by their input shapes (b rows)
        b = result.physical.modes.b.T
        paths["mac"] = figures.mac_matrix(b, b, "mode", "mode",
                                          f"{result.name}: auto-MAC of the input shapes",
                                          fig_dir / "mac.png")
        # Xi's diagonal -2 Re(lam) needs no mass normalization; its off-diagonal terms need
        # the correction, i.e. CBSI shapes (a collocated pair) and more sensors than one
        paths["damping"] = figures.damping_matrix(
            np.diag(-2 * result.physical.modes.lam.real),
            f"{result.name}: diagonal modal damping 2 zeta omega (no CBSI: off-diagonal unknown)",
            fig_dir / "damping_matrix.png")
    payload = {
        "name": result.name, "dt": result.dt, "period": result.period,
        "order": result.physical.order, "modes": mode_rows(result), "notes": list(result.notes),
        "subset": list(result.subset),
        "refused_subsets": [{"modes": list(s), "error": e} for s, e in result.attempts],
    }
    if result.corrected is not None:
        payload["Xi"] = result.corrected.Xi.tolist()
        payload["corrected_phi_y"] = result.corrected.phi_y.tolist()
    if result.cbsi is not None:
        payload["cbsi_phi_y"] = result.cbsi.phi_y.tolist()
    payload.update(trust_payload(result))
    if extra:
        payload.update(extra)
    paths["results"] = write_text(out / "results.json", json.dumps(payload, indent=1))
    paths["report"] = write_text(out / "report.md", report_text(result, extra))
    return paths


def report_text(result: MeasuredResult, extra: dict | None = None) -> str:
    """A markdown table of the modes and the notes."""
    lines = [f"# {result.name}: identified modes", ""]
    head = "| mode | f (Hz) | published (Hz) | zeta (%) | zeta range (%) | MPC | EMAC |"
    sep = "|---:|---:|---:|---:|---:|---:|---:|"
    if result.cbsi is not None:
        head += " CBSI f (Hz) | corrected f (Hz) |"
        sep += "---:|---:|"
    lines += [head, sep]
    for row in mode_rows(result):
        pub = f"{row['published_hz']:g}" if row["published_hz"] is not None else "-"
        lo, hi = row["damping_range"]
        line = (f"| {row['mode']} | {row['frequency_hz']:.3f} | {pub} | "
                f"{100 * row['damping_ratio']:.3f} | {100 * lo:.3f}-{100 * hi:.3f} | "
                f"{row['mpc']:.3f} | {row['emac']:.2f} |")
        if result.cbsi is not None:
            corr = row.get("corrected_frequency_hz")
            line += f" {row['cbsi_frequency_hz']:.3f} | {'-' if corr is None else f'{corr:.3f}'} |"
        lines.append(line)
    lines.append("")
    if result.corrected is not None:
        lines += [f"Corrected modal damping matrix Xi (rad/s), modes {list(result.subset)} "
                  "coupled:", "", "```", np.array2string(result.corrected.Xi, precision=4,
                                                        suppress_small=True), "```", ""]
    for sub, err in result.attempts:
        lines.append(f"- correction of modes {list(sub)} refused: {err}")
    lines += [f"- {n}" for n in result.notes]
    if extra:
        lines += ["", "```json", json.dumps(extra, indent=1), "```"]
    return "\n".join(lines) + "\n"
