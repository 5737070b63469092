"""Trust on noisy and measured data (issue 11): the six cases of the issue, end to end.

Each case is what a user ran; the property is what the issue asks the product to do there.
"""

from __future__ import annotations

import numpy as np
import pytest

import harness
from harness.cli import main
from harness.pipeline.identify import DataTooNoisy


def _mean_mac(scores: dict, key: str) -> float:
    return float(np.mean([m["mac"][key] for m in scores["modes"]]))


def test_paper_case_uses_the_well_determined_correction_and_is_exact():
    """3 sensors, 3 modes: the auto subset couples all modes (Eq. 38), exact on exact data
    (it was capped at 2/3 of the sensors: Xi error 0.048)."""
    s = harness.run("spring_mass_3dof").scores
    assert s["subset"] == [0, 1, 2]
    assert s["correction"]["status"] == "accepted"
    assert s["xi_error"]["corrected"] < 1e-6
    assert s["verdict"] == "ok"


def test_chain_never_couples_a_lone_real_mode_and_gates_the_result():
    """chain at 1 %: the old auto subset coupled one real mode (residuals 1.0 and 2.0)
    and printed it as a normal correction; now every mode has a sensor, all are coupled,
    and the gates decide whether the result is shown."""
    s = harness.run("chain", noise=0.01, seed=0).scores
    assert len(s["subset"]) != 1
    gate = s["correction"]
    if gate["status"] == "accepted":
        assert gate["eq22_residual"] <= 0.5 and gate["eq29_residual"] <= 1.5
        assert s["xi_error"]["corrected"] < s["xi_error"]["cbsi"]
    else:
        assert gate["reason"]
        assert all(m["method"] != "corrected" for m in s["modes"])


@pytest.fixture(scope="module")
def truss_1pct():
    return harness.run("planar_truss_36dof", noise=0.01, seed=0).scores


def test_truss_reported_shapes_at_least_as_good_as_the_standard_technique(truss_1pct):
    """Truss at 1 %: over all modes the standard technique (0.9962) beat CBSI (0.9892) and
    the corrected modes; the shapes reported per mode must not be worse than it."""
    s = truss_1pct
    assert _mean_mac(s, "reported") >= _mean_mac(s, "standard") - 1e-4
    assert {m["method"] for m in s["modes"]} >= {"standard"}


def test_truss_close_group_reports_its_corrected_shapes(truss_1pct):
    """Truss at 1 %, seed 0: the 24.27/24.39/24.71 Hz group's corrected shapes have
    intervals (every replicate's correction pairs: a far uncoupled mode that misses its
    partner no longer discards it) and are reported (MAC 0.9999, 0.9994, 0.9999; the
    standard technique's 0.971, 0.951, 0.993). Before the mend 10 of 30 replicates were
    discarded and the 24.27 Hz mode was reported with its standard shape."""
    group = [m for m in truss_1pct["modes"] if 24.0 < m["freq_hz"]["exact"] < 25.0]
    assert len(group) == 3
    assert [m["method"] for m in group] == ["corrected"] * 3
    assert min(m["mac"]["reported"] for m in group) > 0.999


def test_truss_intervals_contain_most_exact_damping_ratios(truss_1pct):
    """90 % intervals: on one record most exact complex-mode damping ratios lie inside
    (coverage over Monte Carlo trials is docs/uncertainty.md's table; here a loose
    single-record check). The frequency interval of a CBSI or standard mode is about its
    complex-mode frequency |lambda|, not the undamped normal-mode frequency the scores
    list as exact, so it is not checked against that."""
    inside = [m["zeta"]["ci90"][0] <= m["zeta"]["exact"] <= m["zeta"]["ci90"][1]
              for m in truss_1pct["modes"] if m["zeta"]["ci90"]]
    assert len(inside) >= 30 and np.mean(inside) >= 0.6


def test_truss_frequency_intervals_bound_the_quantity_they_name(truss_1pct):
    """A frequency interval bounds what the mode reports: a corrected mode's undamped
    sqrt(Om2) ("normal_mode", against ``exact``) or a CBSI / standard mode's complex-pole
    |lambda| ("pole", against ``exact_pole``; on the 3-DOF the two differ by 15 %)."""
    inside = []
    for m in truss_1pct["modes"]:
        f = m["freq_hz"]
        assert f["ci90_of"] in ("normal_mode", "pole")
        if f["ci90"]:
            x = f["exact"] if f["ci90_of"] == "normal_mode" else f["exact_pole"]
            inside.append(f["ci90"][0] <= x <= f["ci90"][1])
    assert len(inside) >= 30 and np.mean(inside) >= 0.6


def test_a_failing_gate_falls_back_and_says_which_gate():
    """An indefinite corrected Xi is not presented as the result: status fallback, the
    gate named, no mode reported as corrected."""
    s = harness.run("chain", noise=0.01, seed=0, subset=[0, 1]).scores
    gate = s["correction"]
    assert gate["status"] in ("accepted", "fallback")
    if gate["status"] == "fallback":
        assert any(word in gate["reason"] for word in ("Eq. 22", "Eq. 29", "mass", "Xi"))
        assert all(m["method"] != "corrected" for m in s["modes"])


def test_too_noisy_data_get_a_verdict_and_a_nonzero_exit(tmp_path, capsys):
    """3-DOF at noise 5 (500 % of the RMS): 31 'modes' and an internal error about order
    388 before; now a verdict, one line, exit 3, and the output folder untouched."""
    with pytest.raises(DataTooNoisy):
        harness.run("spring_mass_3dof", noise=5.0)
    out = tmp_path / "r"
    assert main(["run", "spring_mass_3dof", "--noise", "5", "--out", str(out)]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert "too noisy" in err[-1]
    assert not out.exists()


def test_truss_at_5_percent_falls_back_when_the_correction_raises():
    """Truss at 5 %, seed 4, the paper's solve (``correction="paper"``): the generalized
    mass is not positive definite, so there is no corrected model; the result falls back
    (CBSI / standard per mode) instead of having none, and says why. (The default, the
    constrained correction, scales that Vd to a positive definite mass; its Eq. 29
    residual then fails the gate, docs/uncertainty.md section 3: a fallback too.)"""
    s = harness.run("planar_truss_36dof", noise=0.05, seed=4, correction="paper").scores
    gate = s["correction"]
    assert gate["status"] == "fallback" and "generalized mass" in gate["reason"]
    assert all(m["method"] in ("standard", "cbsi") for m in s["modes"])
    assert _mean_mac(s, "reported") >= _mean_mac(s, "standard") - 1e-3
