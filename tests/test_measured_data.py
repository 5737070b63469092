"""Measured data (issue 6, items 4-5): the F-16 GVT excerpt and the beam FRFs, end to end
through ``modal-harness measured``; the full F-16 record is a slow study."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from harness.cli import main
from harness.studies import measured as ms

# the copies shipped with the package: present on every clone, so nothing here skips
F16 = ms.data_path("f16")
BEAM = ms.data_path("beam")


def _check_f16(out: Path) -> dict:
    res = json.loads((out / "results.json").read_text())
    freqs = np.array([m["frequency_hz"] for m in res["modes"]])
    # five of the six published modes (6.59 Hz has no consistent pole at this level)
    for f_pub in (3.47, 3.96, 5.18, 7.32, 9.18):
        assert np.min(np.abs(freqs - f_pub)) < 0.01 * f_pub
    for m in res["modes"]:
        assert 0.002 < m["damping_ratio"] < 0.03
        assert m["mpc"] > 0.99  # nearly real modes at this excitation level
    assert res["subset"] or res["refused_subsets"]  # corrected, or each refusal reported
    if res["subset"]:
        xi = np.array(res["Xi"])
        assert xi.shape == (len(res["subset"]),) * 2 or xi.shape[0] == len(res["modes"])
        np.testing.assert_allclose(xi, xi.T, atol=1e-8)
    for name in ("stabilization", "mac", "damping_matrix"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 1000
    assert (out / "f16.mcap").is_file() and (out / "report.md").is_file()
    return res


def test_f16_excerpt_end_to_end(tmp_path):
    out = tmp_path / "f16"
    # no --data: the default is the copy shipped in the package (a fresh clone has it)
    assert main(["measured", "f16", "--excerpt", "--out", str(out)]) == 0
    _check_f16(out)


@pytest.mark.slow
def test_f16_full_record_and_split_check(tmp_path):
    out = tmp_path / "f16"
    assert main(["measured", "f16", "--data", str(F16), "--out", str(out)]) == 0
    res = _check_f16(out)
    a, b = (np.array(v) for v in res["split_record"]["frequency_hz"])
    np.testing.assert_allclose(a, b, rtol=1e-3)  # the two halves agree on the frequencies


def test_beam_six_modes(tmp_path):
    out = tmp_path / "beam"
    assert main(["measured", "beam", "--excerpt", "--out", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())
    freqs = np.array([m["frequency_hz"] for m in res["modes"]])
    for f_pub in ms.BEAM_PUBLISHED_HZ:  # the README's peaks are read off 1 Hz lines
        assert np.min(np.abs(freqs - f_pub)) < 0.015 * f_pub
    for m in res["modes"]:
        assert 0 < m["damping_ratio"] < 0.002  # lightly damped: below 0.2 %
    for name in ("stabilization", "mac", "damping_matrix"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 1000


def test_shipped_data_sets_are_complete_and_carry_their_source():
    from harness.data.lab_import import read_csv

    table = read_csv(F16)  # xz-compressed: decompressed as it is read
    assert table.names[:6] == ("Force", "Voltage", "Acceleration1", "Acceleration2",
                               "Acceleration3", "Fs")
    assert table.columns["Force"].size == ms.F16_PERIODS * ms.F16_PERIOD
    assert table.columns["Fs"][0] == ms.F16_FS
    assert np.isfinite(table.columns["Acceleration3"]).all()
    f, H = ms.beam_frf(BEAM)
    assert H.shape == (1001, 1, 3) and f[-1] == 1000.0
    for folder, words in ((F16.parent, ("Noël", "licence")), (BEAM, ("pyuff", "LGPL"))):
        text = (folder / "README.md").read_text(encoding="utf-8")
        assert all(w in text for w in words)


def test_unknown_data_set_is_named():
    with pytest.raises(ValueError, match="one of"):
        ms.data_path("f15")


def test_window_study_era_is_unbiased_half_power_is_not():
    # a 52 Hz mode at 0.03 %: 90 % of its amplitude is left at the end of the 1 s record
    w = ms.window_study(52.0, 3e-4, seeds=1)
    assert w.decay_in_record > 0.85
    assert w.zeta_periodic[0] == pytest.approx(3e-4, rel=1e-6)
    assert w.zeta_transient[0] == pytest.approx(3e-4, rel=1e-6)
    assert w.zeta_half_power > 10 * 3e-4  # the 1 Hz lines cannot resolve a 0.03 Hz peak


def test_correct_with_fallback_reports_refusals():
    import identification as idn
    import scenes

    s = scenes.load("spring_mass_3dof")
    r = idn.era(scenes.markov_parameters(s, dt=0.1, n=200), dt=0.1, order=6)
    cb = idn.cbsi(r, collocated={0: 1})
    cm, sub, failed = ms.correct_with_fallback(cb, [1], np.array([0.9, 0.5, 0.99]))
    assert cm is not None and sub == (0, 1, 2) and failed == ()


def test_f16_through_the_import_cli_and_periodic_study(tmp_path):
    mcap = tmp_path / "f16.mcap"
    assert main(["import", "csv", str(F16), "--inputs", "Force", "--outputs",
                 "Acceleration1,Acceleration2,Acceleration3", "--quantity", "acceleration",
                 "--collocated", "Force=Acceleration1", "--fs", "400", "--units", "N,SI",
                 "--rows", f":{3 * 8192}", "--out", str(mcap)]) == 0
    out = tmp_path / "per"
    assert main(["measured", "periodic", "--data", str(mcap), "--period", "8192", "--band",
                 "2,15", "--markov-dt", "0.02", "--out", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())
    freqs = np.array([m["frequency_hz"] for m in res["modes"]])
    for f_pub in (3.47, 3.96, 5.18, 7.32, 9.18):
        assert np.min(np.abs(freqs - f_pub)) < 0.01 * f_pub


def test_f16_excerpt_diagnosis_finds_the_linear_model_short_of_the_noise(tmp_path):
    """The closed loop on the measured record (3-period excerpt: 1 dropped, 2 averaged):
    the five-mode linear model with out-of-band residual terms misfits the averaged period
    far above the noise of the average (full record, measured: NRMSE 0.134 against 0.0011),
    so the record is not consistent with a linear model plus noise."""
    import harness

    mcap = tmp_path / "f16.mcap"
    harness.write_experiment(mcap, ms.f16_import(F16, periods=3))
    out, png = tmp_path / "diag.json", tmp_path / "diag.png"
    assert main(["diagnose", str(mcap), "--period", "8192", "--band", "2,15",
                 "--markov-dt", "0.02", "--max-effects", "0", "--json", str(out),
                 "--plot", str(png)]) == 0
    doc = json.loads(out.read_text())
    assert doc["noise_test"].startswith("F") and doc["ljung_box_p"] is None
    assert not doc["consistent_with_noise"]
    assert doc["nrmse_before"] > 10 * doc["noise_floor"]
    freqs = np.array(doc["model_after"]["frequency_hz"])
    for f_pub in (3.47, 3.96, 5.18, 7.32, 9.18):
        assert np.min(np.abs(freqs - f_pub)) < 0.02 * f_pub
    assert any("input hold between samples: foh" in n for n in doc["notes"])
    assert png.stat().st_size > 1000


@pytest.mark.slow
def test_f16_full_record_diagnosis_finds_the_mode_the_stabilization_dropped():
    """The whole record (8 averaged periods; ~15 min): the first effect is a missing mode
    at the published 6.59 Hz, which the stabilization rule did not keep (measured: 6.613 Hz,
    zeta 0.66 %, NRMSE 0.134 -> 0.099); the residual stays ~100x the noise of the average."""
    from harness.diagnosis import diagnose
    from harness.pipeline.markov import Periodic

    dg = diagnose(ms.f16_import(F16), periodic=Periodic(period=8192, discard_periods=1,
                                                        band_hz=(2.0, 15.0), markov_dt=0.02))
    first = dg.effects[0]
    assert first.kind == "unmodeled_mode"
    assert first.parameters["frequency_hz"] == pytest.approx(6.59, rel=0.01)
    assert first.nrmse_after < 0.8 * first.nrmse_before
    assert not dg.consistent_with_noise and dg.nrmse_after > 10 * dg.noise_floor


def test_one_periodic_route_for_identify_measured_and_diagnosis():
    """identify(exp, periodic=...) without an order, measured's periodic_study and the
    diagnosis' route are one function: the same modes, CBSI and corrected Xi on the F-16
    excerpt (3 periods: 1 dropped, 2 averaged)."""
    from harness.pipeline.identify import identify
    from harness.pipeline.markov import Periodic
    from harness.pipeline.periodic import identify_periodic

    exp = ms.f16_import(F16, periods=3)
    per = Periodic(period=ms.F16_PERIOD, discard_periods=1, band_hz=(2.0, 15.0),
                   markov_dt=0.02)
    route = identify_periodic(exp, per)
    study = ms.f16_study(exp)
    idf = identify(exp, periodic=per)
    assert route.physical.frequency.size >= 5
    for other in (study, idf):
        np.testing.assert_array_equal(other.cbsi.omega2, route.cbsi.omega2)
        np.testing.assert_array_equal(other.cbsi.xi, route.cbsi.xi)
        assert other.subset == route.subset
        if route.corrected is None:
            assert other.corrected is None
        else:
            np.testing.assert_array_equal(other.corrected.Xi, route.corrected.Xi)
    np.testing.assert_array_equal(idf.frequencies_hz,
                                  route.modes.natural_frequency / (2 * np.pi))
    # the stages identify reports are the route's: physical indices into the chosen order
    np.testing.assert_array_equal(idf.all_modes.lam[idf.physical], route.physical.modes.lam)
    # an explicit subset is corrected as given, not by the fallback; a refusal is reported
    pair = identify(exp, periodic=per, subset=[0, 2])
    assert pair.subset == (0, 2) and pair.corrected is not None
    off = pair.corrected.Xi - np.diag(np.diag(pair.corrected.Xi))
    assert np.flatnonzero(off).tolist() == [2, 10]  # only Xi[0, 2] and Xi[2, 0] coupled
    # Mh indefinite on this excerpt: the paper's solve refuses it, the default shrinks Vd
    refused = identify(exp, periodic=per, subset=[0, 1], correction="paper")
    assert refused.corrected is None and "Eq. 28" in refused.correction_error
    shrunk = identify(exp, periodic=per, subset=[0, 1])
    assert shrunk.subset == (0, 1) and shrunk.corrected is not None
    assert shrunk.corrected.vd_scale[0] < 1.0
    assert shrunk.corrected.definiteness.m_positive_definite


@pytest.mark.parametrize("rule", ["all", 2])
def test_periodic_identify_with_a_subset_rule_runs_the_route_once(monkeypatch, rule):
    """identify(exp, periodic=..., subset="all" or a count) picks the subset among the
    route's own physical modes, with no probe run of the route: one FRF estimate and one
    ERA at the chosen order (the one reported), the subset the rule's on those modes."""
    import harness.pipeline.periodic as periodic_module
    import identification as idn
    from harness.pipeline.identify import identify, subset_modes
    from harness.pipeline.markov import Periodic

    calls = {"frf": 0, "era": 0}
    real_frf, real_era = periodic_module.markov_from_periodic, idn.era

    def counted_frf(*args, **kw):
        calls["frf"] += 1
        return real_frf(*args, **kw)

    def counted_era(*args, **kw):
        calls["era"] += 1
        return real_era(*args, **kw)

    monkeypatch.setattr(periodic_module, "markov_from_periodic", counted_frf)
    monkeypatch.setattr(idn, "era", counted_era)
    exp = ms.f16_import(F16, periods=3)
    per = Periodic(period=ms.F16_PERIOD, discard_periods=1, band_hz=(2.0, 15.0),
                   markov_dt=0.02)
    ident = identify(exp, periodic=per, subset=rule, n_boot=0)
    assert calls == {"frf": 1, "era": 1}
    want = subset_modes(ident.mpc[ident.physical], ident.emac[ident.physical],
                        len(ident.sensors), rule).tolist()
    if ident.corrected is not None:
        assert list(ident.subset) == want
    else:
        assert f"modes {want}" in ident.correction_error


def test_periodic_route_refuses_pulse_tests_and_missing_collocation():
    import dataclasses

    from harness.data.experiment import ExperimentError
    from harness.pipeline.markov import Periodic
    from harness.pipeline.periodic import identify_periodic

    exp = ms.f16_import(F16, periods=2)
    per = Periodic(period=ms.F16_PERIOD)
    with pytest.raises(ExperimentError, match="collocated"):
        identify_periodic(dataclasses.replace(exp, collocated={}), per)
    pulse = dataclasses.replace(exp, tests=(dataclasses.replace(exp.tests[0],
                                                                excitation="pulse"),))
    with pytest.raises(ExperimentError, match="pulse"):
        identify_periodic(pulse, per)
