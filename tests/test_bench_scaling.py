"""The scaling benchmark's fits (issue 12): exponents are fitted within one SVD method and
Hankel layout, never across the regimes where the cost law changes."""

from __future__ import annotations

import json

import numpy as np

from benchmarks.bench_scaling import Case, fit_lines, fit_regime, main, regime


def _case(n: int, hankel: tuple[int, int], svd: str, seconds: float, sensors: int = 0,
          samples: int = 8192, error: str = "") -> Case:
    return Case(n, sensors or n, samples, seconds, 10.0 * n, 100.0, n, 2 * n, hankel, svd,
                error, n, n, "accepted", "0/0/0", 0.1, unit_s=0.5, load1=1.0)


def _dof_sweep() -> list[Case]:
    """The DOF sweep's layouts: a Hankel sized from the order below 64 sensors, a
    whole-record 3p x 8188 one at 100-300 DOF, capped columns at 500 and 1000; time
    ~ DOF^2.2 in the whole-record regime only, a failure at 400."""
    law = {n: 0.5 * 1e-3 * n ** 2.2 for n in (100, 150, 200, 300)}
    return [_case(25, (2825, 2828), "randomized", 7.0),
            _case(50, (2800, 2828), "randomized", 17.0),
            *[_case(n, (3 * n, 8188), "thin", t) for n, t in law.items()],
            _case(400, (0, 0), "", 1.0, error="DataTooNoisy: ..."),
            _case(500, (1500, 5333), "thin", 70.0),
            _case(1000, (3000, 2666), "thin", 45.0)]


def test_regimes_follow_the_svd_method_and_hankel_layout():
    cases = _dof_sweep()
    keys = [regime(c) for c in cases]
    assert keys[0] == keys[1] == ("r", "sized from the order")
    assert len({keys[k] for k in range(2, 6)}) == 1
    assert keys[2] == ("t", "wide", 3, "whole record")
    assert keys[6] == ()  # failed
    assert keys[7] == ("t", "wide", 3, 5333) != keys[8]


def test_randomized_passes_before_a_thin_svd_are_another_regime():
    """The states' doubling may run randomized SVDs before the thin one: not the cost law
    of a thin SVD alone, so not fitted with it."""
    from dataclasses import replace

    cases = _dof_sweep()
    thin, doubled = cases[2], replace(cases[5], svd_passes="r200+t")
    assert regime(replace(thin, svd_passes="t")) == regime(thin)
    assert regime(doubled) == ("r+t", "wide", 3, "whole record")
    fit = fit_regime([*cases[:5], doubled, *cases[6:]], "DOF", unit=0.5)
    assert (fit.lo, fit.hi) == (100, 200)


def test_the_fit_is_over_one_regime_and_says_which():
    cases = _dof_sweep()
    fit = fit_regime(cases, "DOF", unit=0.5)
    assert (fit.lo, fit.hi, len(fit.cases)) == (100, 300, 4)
    assert np.isclose(fit.time, 2.2, atol=1e-9)  # fitted over every case: far from 2.2
    assert np.isclose(fit.memory, 1.0, atol=1e-9)
    lines = fit_lines(cases, "DOF", unit=0.5)
    assert lines[0].startswith("fitted exponents over 100-300 DOF (thin SVD of a 3p x 8188 "
                               "Hankel, whole record; 4 cases): time ~ DOF^2.20")
    assert any("failed: 400 DOF" in ln for ln in lines)
    assert any("500 DOF (thin SVD of a 3p x 5333 Hankel, columns capped)" in ln
               for ln in lines)


def test_an_earlier_json_replots(tmp_path, capsys):
    """A JSON written before the per-case unit (no unit_s, load1) re-prints and re-plots."""
    cases = [{k: v for k, v in c.__dict__.items() if k not in ("unit_s", "load1")}
             for c in _dof_sweep()]
    path = tmp_path / "old.json"
    path.write_text(json.dumps({"unit_s": 0.5, "sweeps": {"DOF (all sensors)": cases}}))
    assert main(["--from-json", str(path), "--plot", str(tmp_path / "s.png")]) == 0
    out = capsys.readouterr().out
    assert "time ~ DOF^2.20" in out
    assert (tmp_path / "s.png").stat().st_size > 10_000
