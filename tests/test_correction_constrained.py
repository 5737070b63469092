"""The constrained correction (``correct(..., mass="shrink")``, ``mass_bound``), the
first-order correction weights, the close-mode join of the auto subset (its properties:
tests/test_gates.py), and the sweep's side-by-side columns."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from systems import paper_system

import identification as idn
from harness.studies.sweep_results import (
    ALT_METRICS,
    METRICS,
    TrialResult,
    alternatives_table,
    summarize,
)
from identification.correction import first_order_weights, generalized_matrices, mass_bound
from identification.mode_selection import auto_subset


@pytest.fixture(scope="module")
def cb() -> idn.CbsiModel:
    markov = paper_system().markov(dt=0.1, n_samples=400)
    return idn.cbsi(idn.era(markov, dt=0.1, order=6), collocated={0: 1})


def _min_eig_mass(cb: idn.CbsiModel, vd: np.ndarray) -> float:
    return float(np.linalg.eigvalsh(generalized_matrices(cb.omega2, cb.xi, vd)[1])[0])


def _inflated(cb: idn.CbsiModel, factor: float) -> idn.CbsiModel:
    """The paper's CBSI model with H2 scaled: a Vd `factor` times Eq. 38's."""
    return replace(cb, h2=cb.h2 * factor)


def test_shrink_is_the_paper_solution_when_the_mass_is_positive_definite(cb):
    ref = idn.correct(cb)
    got = idn.correct(cb, mass="shrink")
    assert got.vd_scale == (1.0,)
    assert np.array_equal(got.Vd, ref.Vd) and np.array_equal(got.Xi, ref.Xi)
    assert ref.vd_scale == ()


def test_shrink_keeps_the_mass_positive_definite_where_the_paper_solution_raises(cb):
    bad = _inflated(cb, 4.0)
    with pytest.raises(idn.IdentificationError, match="generalized mass"):
        idn.correct(bad)
    vd = np.linalg.lstsq(bad.phi_y, bad.h2, rcond=None)[0]
    a = mass_bound(bad.omega2, bad.xi, vd)
    assert 0.0 < a < 1.0
    assert _min_eig_mass(bad, 0.999 * a * vd) > 0 > _min_eig_mass(bad, min(1.0, 1.01 * a) * vd)
    got = idn.correct(bad, mass="shrink")
    (scale,) = got.vd_scale
    assert scale == pytest.approx(idn.correction.MASS_MARGIN * a, rel=1e-5)
    assert np.allclose(got.Vd, scale * vd, rtol=1e-12, atol=0)
    assert got.definiteness.m_positive_definite
    half = idn.correct(bad, mass="shrink", mass_margin=0.5)
    assert half.vd_scale[0] == pytest.approx(0.5 * a, rel=1e-5)


def test_shrink_scales_each_group_on_its_own(cb):
    """Vd is block diagonal, so is the generalized mass: a group that is admissible keeps
    its least-squares Vd while another is shrunk."""
    bad = replace(cb, h2=cb.h2 * np.array([4.0, 4.0, 1.0]))
    with pytest.raises(idn.IdentificationError, match="generalized mass"):
        idn.correct(bad, modes=[[0, 1], [2]])
    got = idn.correct(bad, modes=[[0, 1], [2]], mass="shrink")
    ok = np.linalg.lstsq(bad.phi_y[:, 2:], bad.h2[:, 2:], rcond=None)[0]
    assert got.vd_scale[0] < 1.0 and got.vd_scale[1] == 1.0
    assert np.allclose(got.Vd[2:, 2:], ok, rtol=1e-12, atol=0)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 5), size=st.floats(1e-3, 10.0))
def test_mass_bound_is_the_first_loss_of_definiteness(seed, n, size):
    rng = np.random.default_rng(seed)
    omega2 = np.sort(rng.uniform(1.0, 400.0, n))
    xi = rng.uniform(0.01, 2.0, n)
    vd = size * rng.standard_normal((n, n)) / np.sqrt(omega2)[None, :]
    a = mass_bound(omega2, xi, vd)
    assert 0.0 <= a <= 1.0
    eye = np.eye(n)

    def min_eig(t):
        X = np.diag(xi)
        m_inv = eye - t * (X @ vd.T + vd @ X) + t * t * vd @ (X @ X - np.diag(omega2)) @ vd.T
        return np.linalg.eigvalsh(m_inv)[0]

    # positive definite on a grid up to the bound (the path from CBSI stays physical)
    assert all(min_eig(t) > 0 for t in np.linspace(0.0, a, 20)[:-1])
    if a < 1.0:
        assert min_eig(min(1.0, a + 2e-6)) <= 1e-9


def test_mass_options_are_checked(cb):
    with pytest.raises(idn.IdentificationError, match="mass must be"):
        idn.correct(cb, mass="clip")
    with pytest.raises(idn.IdentificationError, match="mass_margin"):
        idn.correct(cb, mass="shrink", mass_margin=0.0)


# ------------------------------------------------------------------ first-order weights

def test_first_order_weights_scale_with_the_noise_and_leave_a_square_solve_alone(cb):
    sigma = np.full((3, 1), 1e-3)
    w1 = first_order_weights(cb, sigma, 0.1)
    w2 = first_order_weights(cb, 2 * sigma, 0.1)
    assert np.all(w1.h2_var > 0) and np.all(np.isfinite(w1.h2_var))
    assert np.allclose(w2.h2_var, 4 * w1.h2_var, rtol=1e-12)
    assert np.allclose(w1.phi_y_var, w1.h2_var * np.abs(cb.lam)[None, :] ** 2, rtol=1e-12)
    # a noisier channel counts less: its variance grows by the square of its noise
    w3 = first_order_weights(cb, sigma * np.array([[1.0], [3.0], [1.0]]), 0.1)
    assert np.allclose(w3.h2_var[1], 9 * w1.h2_var[1], rtol=1e-12)
    # 3 sensors, 3 modes: the weights cannot change the exact Eq. 38 solution
    assert np.allclose(idn.correct(cb, weights=w3).Vd, idn.correct(cb).Vd, atol=1e-10)


def test_first_order_weights_refuse_bad_noise(cb):
    with pytest.raises(idn.IdentificationError, match="shape"):
        first_order_weights(cb, np.ones((2, 1)), 0.1)
    with pytest.raises(idn.IdentificationError, match="positive"):
        first_order_weights(cb, np.zeros((3, 1)), 0.1)


# ------------------------------------------------------------------ close-mode join

def test_join_close_adds_the_low_emac_partner_of_a_close_pair_only():
    """The truss at 5 % noise: the 24.26 Hz mode of the 24.26 / 24.39 Hz pair has EMAC
    0.3 and is left out of the auto subset; a low-EMAC noise pole far from the cluster
    stays out."""
    f = np.concatenate([[21.6, 24.29, 24.38, 24.69, 26.2, 40.0], np.arange(50.0, 200.0, 10.0)])
    mpc = np.concatenate([[0.997, 0.47, 0.42, 0.82, 0.998, 0.3], np.ones(15)])
    emac = np.concatenate([[0.9, 0.17, 0.61, 0.83, 0.9, 0.02], np.ones(15)])
    w, z = 2 * np.pi * f, np.full(f.size, 0.008)  # 21 modes, 18 sensors: the truss
    assert auto_subset(mpc, emac, w, z, 18) == [[2, 3]]
    assert auto_subset(mpc, emac, w, z, 18, join_close=True) == [[1, 2, 3]]


# ------------------------------------------------------------------ sweep side by side

def _trial(seed: int, **m) -> TrialResult:
    metrics = dict.fromkeys(METRICS + ALT_METRICS)
    metrics.update(m)
    return TrialResult(0.05, seed, metrics)


def test_sweep_counts_the_alternatives_against_cbsi_on_their_own_modes():
    trials = [
        _trial(0, mac_low_corrected=0.99, mac_low_cbsi=0.98, mac_low_constrained=0.95,
               mac_low_cbsi_constrained=0.90, correction_failed=0,
               correction_failed_weighted=1, correction_failed_constrained=0,
               xi_error_subset_corrected=0.02, xi_error_subset_cbsi=0.3,
               xi_error_subset_constrained=0.03, xi_error_subset_cbsi_constrained=0.34),
        _trial(1, mac_low_corrected=None, mac_low_cbsi=0.98, mac_low_weighted=0.97,
               mac_low_cbsi_weighted=0.98, correction_failed=1,
               correction_failed_weighted=0, correction_failed_constrained=0),
    ]
    (lv,) = summarize(trials, [0.05], 2)
    assert lv.wins["mac_low"] == 1 and lv.correction_failed == 1
    assert lv.alt_wins["mac_low_constrained"] == 1 and lv.alt_wins["mac_low_weighted"] == 0
    assert lv.alt_failed == {"weighted": 1, "constrained": 0, "paper": 0}
    assert lv.stats["xi_error_subset_constrained"].median == pytest.approx(0.03)
    table = "\n".join(alternatives_table((lv,)))
    assert ("| 0.05 | 0.02 (0.3) | - (-) | 0.03 (0.34) | - (-) | 1 / 0 / 1 / 0 of 2 | "
            "1 / 1 / 0 / 0 |") in table


# ------------------------------------------------------------------ the pipeline's default

@pytest.fixture(scope="module")
def three_dof_clean():
    import scenes
    from harness.studies.trials import clean_run

    return clean_run(scenes.load("spring_mass_3dof"), {})


def test_pipeline_default_is_the_paper_solution_on_exact_data(three_dof_clean):
    """Noise-free 3-DOF (the paper's well-determined case, Eq. 38): the constrained default
    and ``correction="paper"`` give the same corrected model to the last bit, exact."""
    from harness.pipeline.identify import identify

    a = identify(three_dof_clean, n_boot=0)
    b = identify(three_dof_clean, n_boot=0, correction="paper")
    assert a.subset == b.subset == (0, 1, 2)
    np.testing.assert_array_equal(a.corrected.Xi, b.corrected.Xi)
    np.testing.assert_array_equal(a.corrected.phi_y, b.corrected.phi_y)
    assert a.corrected.vd_scale == (1.0,) and a.trust.gate.accepted


def test_pipeline_default_shrinks_where_the_paper_solve_raises(three_dof_clean):
    """3-DOF at 5 % noise, seed 18 (one of the 50 trials of docs/uncertainty.md section 3):
    the paper's Vd makes the generalized mass indefinite and the correction raises; the
    default scales it to a positive definite mass, says so in the notes, and the
    intervals' replicates use the same rule (``modal_intervals(..., mass=...)``), so the
    corrected quantities have bounds. ``recorrect`` redoes either from one CBSI model."""
    from harness.pipeline.identify import identify, recorrect
    from harness.studies.trials import with_noise

    exp = with_noise(three_dof_clean, 0.05, 18)
    paper = identify(exp, n_boot=0, correction="paper")
    assert paper.corrected is None and "generalized mass" in paper.correction_error
    con = recorrect(paper, "constrained", n_boot=10)
    assert con.corrected is not None and 0.0 < con.corrected.vd_scale[0] < 1.0
    assert con.corrected.definiteness.m_positive_definite
    assert np.all(np.isfinite(con.trust.intervals.xi_lo[np.ix_(con.subset, con.subset)]))
    again = recorrect(con, "paper")
    assert again.corrected is None and again.subset == paper.subset
    default = identify(exp, n_boot=0)
    np.testing.assert_array_equal(default.corrected.Xi, con.corrected.Xi)
    assert any("mass='shrink'" in n for n in default.notes)


def test_pipeline_correction_names_are_checked(three_dof_clean):
    from harness.data.experiment import ExperimentError
    from harness.pipeline.identify import identify

    with pytest.raises(ExperimentError, match="constrained, paper"):
        identify(three_dof_clean, n_boot=0, correction="weighted")


def test_cli_run_takes_the_paper_correction(tmp_path):
    """``modal-harness run --correction paper``: the paper's solve through the CLI (noise-free
    3-DOF: the well-determined case, accepted and exact); a bad name is refused."""
    import json

    from harness.cli import main

    out = tmp_path / "r"
    assert main(["run", "spring_mass_3dof", "--correction", "paper", "--out", str(out)]) == 0
    s = json.loads((out / "scores.json").read_text())
    assert s["subset"] == [0, 1, 2] and s["correction"]["status"] == "accepted"
    assert s["xi_error"]["corrected"] < 1e-6
    with pytest.raises(SystemExit):
        main(["run", "spring_mass_3dof", "--correction", "weighted", "--out", str(out)])


def test_periodic_route_reads_the_correction_flag(cb):
    """The periodic route's fallback (all modes, then the lowest-MPC subsets) applies the
    same mass rule as the pulse route: with "paper" an indefinite mass refuses the subset
    and the next is tried, with "constrained" the same subset is kept with Vd shrunk."""
    from harness.pipeline.periodic import correct_with_fallback

    bad = _inflated(cb, 4.0)
    mpc = np.array([0.9, 0.5, 0.99])
    paper, sub_p, refused = correct_with_fallback(bad, [0, 1, 2], mpc, mass="raise")
    assert refused and refused[0][0] == (0, 1, 2) and "generalized mass" in refused[0][1]
    assert sub_p != (0, 1, 2)
    shrunk, sub_s, none = correct_with_fallback(bad, [0, 1, 2], mpc, mass="shrink")
    assert sub_s == (0, 1, 2) and none == ()
    assert shrunk.vd_scale[0] < 1.0 and shrunk.definiteness.m_positive_definite
