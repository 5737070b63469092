"""The paper's Table 1 on our truss: MAC of identified vs exact normal modes, per method.

Columns: MPC of the identified complex mode; the standard technique; symmetric CBSI; the
correction with the over-determined MPC-selected subset (the "auto" rule, cluster by
cluster); two under-determined sets with more modes than sensors (the lowest-MPC two
thirds of the modes, and all modes), solved by the paper's SQP; and the shape the
identification reports for the mode (standard, CBSI or corrected: the method per mode of
:mod:`harness.pipeline.trust`). On noisy data the MPC carries its 90 % bootstrap interval.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import identification as idn
import scenes
from harness.data.atomic import write_text
from harness.pipeline.identify import Identification, identify
from harness.pipeline.scoring import exact_modes, pair_modes
from harness.pipeline.trust import N_BOOT
from harness.simulation.mujoco_tests import simulate_experiment

#: MAC columns after the MPC; "reported" (appended: the CSV's old columns keep their order)
#: is the shape the identification reports for the mode.
COLUMNS = ("mpc", "standard", "cbsi", "overdetermined", "underdetermined", "all", "reported")


@dataclass(frozen=True)
class Table1:
    """Rows (one per paired exact mode with MPC below ``mpc_max``) and what each column was.

    ``rows[k]`` = {"mode": exact index (1-based), "freq_hz": f, "mpc": ..., "standard": MAC,
    "cbsi": MAC, "overdetermined": MAC, "underdetermined": MAC, "all": MAC, "reported": MAC,
    "method": the reported one, "mpc_ci90": [lo, hi] or None} (None where a method failed or
    left the mode unpaired, or without intervals); ``columns`` says what each set was and
    ``errors`` holds the message of any correction that failed.
    """

    scene: str
    noise: float
    rows: tuple[dict, ...]
    columns: dict[str, str]
    errors: dict[str, str]


def _mac_by_exact(shapes: np.ndarray, freqs: np.ndarray, ex) -> dict[int, float]:
    pairs = pair_modes(shapes, freqs, ex)
    m = idn.mac(ex.phi_s, shapes)
    return {e: float(m[e, k]) for e, k in pairs.items()}


def build_table1(ident: Identification, truth, scene: str, noise: float,
                 mpc_max: float = 0.99) -> Table1:
    """Table 1 from one identification: the corrections differ only in the modes coupled."""
    ex = exact_modes(truth)
    cb = ident.cbsi
    mpc_id = ident.mpc[ident.physical]
    n, l_sensors = cb.n_modes, len(ident.sensors)
    under = idn.select_modes_by_mpc(mpc_id, count=min(n, max(l_sensors + 1, (2 * n) // 3)))
    sets = {
        "overdetermined": None,  # the identification's own (auto) correction
        "underdetermined": [int(i) for i in under],
        "all": list(range(n)),
    }
    columns = {
        "overdetermined": f"auto subset {list(ident.subset)} ({len(ident.subset)} modes, "
                          f"{l_sensors} sensors)",
        "underdetermined": f"{len(under)} lowest-MPC modes, {l_sensors} sensors",
        "all": f"all {n} modes, {l_sensors} sensors",
    }
    macs: dict[str, dict[int, float]] = {
        "standard": {e: float(v) for e, v in _std_macs(ident, ex).items()},
        "cbsi": _mac_by_exact(cb.phi_y, np.sqrt(cb.omega2), ex),
    }
    errors: dict[str, str] = {}
    for key, modes in sets.items():
        try:
            cm = ident.corrected if modes is None else _correct(cb, modes, columns, key)
            if cm is None:
                raise idn.IdentificationError(ident.correction_error or "no correction")
            macs[key] = _mac_by_exact(cm.phi_y, np.sqrt(cm.omega2), ex)
        except idn.IdentificationError as exc:
            errors[key] = str(exc)
            macs[key] = {}
    trust = ident.trust
    if trust is not None:
        macs["reported"] = _mac_by_exact(
            trust.reported_shapes(ident.standard, cb, ident.corrected), np.sqrt(cb.omega2), ex)
    iv = None if trust is None else trust.intervals
    pairs = pair_modes(cb.phi_y, np.sqrt(cb.omega2), ex)
    rows = []
    for e in sorted(pairs):
        k = pairs[e]
        if mpc_id[k] >= mpc_max:
            continue
        row = {"mode": e + 1, "freq_hz": float(np.sqrt(ex.omega2[e]) / (2 * np.pi)),
               "mpc": float(mpc_id[k])}
        for key in COLUMNS[1:]:
            row[key] = macs.get(key, {}).get(e)
        row["method"] = None if trust is None else trust.methods[k]
        lo, hi = (np.nan, np.nan) if iv is None else (iv.mpc_lo[k], iv.mpc_hi[k])
        row["mpc_ci90"] = [float(lo), float(hi)] if np.isfinite([lo, hi]).all() else None
        rows.append(row)
    return Table1(scene, float(noise), tuple(rows), columns, errors)


def _correct(cb: idn.CbsiModel, modes: list[int], columns: dict[str, str], key: str):
    """The correction in the state form, or Eq. 28's where the state form has complex
    frequencies (an under-determined Vd that meets Eq. 29 only on its own block)."""
    try:
        return idn.correct(cb, modes=modes)
    except idn.IdentificationError as exc:
        if "complex eigenvalues" not in str(exc):
            raise
        columns[key] += " (Eq. 28 form: the state form gave complex frequencies)"
        return idn.correct(cb, modes=modes, form="eq28")


def _std_macs(ident: Identification, ex) -> dict[int, float]:
    cb = ident.cbsi
    pairs = pair_modes(cb.phi_y, np.sqrt(cb.omega2), ex)
    m = idn.mac(ex.phi_s, ident.standard)
    return {e: float(m[e, k]) for e, k in pairs.items()}


def table1(scene: str = "planar_truss_36dof", noise: float = 0.0, seed: int = 0,
           mpc_max: float = 0.99, n_boot: int | None = None) -> Table1:
    """Simulate the scene's pulse tests, identify from the data, and build Table 1.

    ``n_boot``: bootstrap replicates of the MPC intervals; default none on noise-free data
    (nothing to bound) and the identification's default (:data:`N_BOOT`) on noisy data.
    """
    sc = scenes.load(scene)
    exp = simulate_experiment(sc, noise=noise, seed=seed)
    if n_boot is None:
        n_boot = N_BOOT if noise > 0 else 0
    ident = identify(exp, n_boot=n_boot)
    return build_table1(ident, exp.truth, sc.name, noise, mpc_max)


def format_table1(t: Table1) -> str:
    ci = any(r.get("mpc_ci90") for r in t.rows)
    mpc_w = 23 if ci else 7
    head = (f"{'mode':>4} {'f (Hz)':>8} {'MPC' + (' [90 % CI]' if ci else ''):>{mpc_w}} "
            f"{'standard':>9} {'CBSI':>8} {'over-det':>9} {'under-det':>9} {'all':>8} "
            f"{'reported':>9} {'method':>9}")
    lines = [head, "-" * len(head)]

    def cell(v):
        return f"{v:.4f}" if v is not None else "-"

    for r in t.rows:
        mpc = f"{r['mpc']:.4f}"
        if r.get("mpc_ci90"):
            lo, hi = r["mpc_ci90"]
            mpc += f" [{lo:.4f}, {hi:.4f}]"
        lines.append(f"{r['mode']:>4} {r['freq_hz']:>8.3f} {mpc:>{mpc_w}} "
                     + " ".join(f"{cell(r.get(c)):>{w}}" for c, w in
                                zip(COLUMNS[1:], (9, 8, 9, 9, 8, 9), strict=True))
                     + f" {r.get('method') or '-':>9}")
    lines.append("")
    if ci:
        lines.append("MPC [90 % CI]: bootstrap interval of the identified mode's MPC "
                     "(docs/uncertainty.md)")
    lines.append("reported: the shape the identification reports for the mode (the method "
                 "column: standard, CBSI or corrected, chosen from the data)")
    for key, what in t.columns.items():
        lines.append(f"{key}: {what}")
    for key, msg in t.errors.items():
        lines.append(f"{key} failed: {msg}")
    return "\n".join(lines)


def write_table1(t: Table1, out: Path) -> dict[str, Path]:
    """table1.json, table1.csv and table1.md in ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    data = {"scene": t.scene, "noise": t.noise, "rows": list(t.rows), "columns": t.columns,
            "errors": t.errors}
    extra = ("method", "mpc_lo90", "mpc_hi90")  # appended: old columns keep their place
    csv_lines = [",".join(("mode", "freq_hz") + COLUMNS + extra)]
    for r in t.rows:
        ci = r.get("mpc_ci90") or (None, None)
        vals = [r.get(c) for c in ("mode", "freq_hz") + COLUMNS] + [r.get("method"), *ci]
        csv_lines.append(",".join("" if v is None else (v if isinstance(v, str) else repr(v))
                                  for v in vals))
    md = f"# Table 1 analog: {t.scene}, noise {t.noise:g}\n\n```\n{format_table1(t)}\n```\n"
    return {
        "json": write_text(out / "table1.json", json.dumps(data, indent=2) + "\n"),
        "csv": write_text(out / "table1.csv", "\n".join(csv_lines) + "\n"),
        "md": write_text(out / "table1.md", md),
    }
