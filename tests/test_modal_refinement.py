"""Maximum-likelihood refinement of chosen modes (identification.modal_refinement).

Properties: on exact data the refinement recovers the exact modes from a perturbed start and
leaves an exact start where it is; on noisy data it estimates the close pair's damping
better than ERA (its purpose: ERA's scatter is about 3x the Cramer-Rao bound on the truss);
bad input is refused by name; the pipeline's ``refine="ml"`` brings the truss's coupled-block
Xi error at 5 % noise, seed 0, from ERA's 0.061 to 0.014 (the medians over 49 trials: 0.035
and 0.0138; docs/uncertainty.md, "The Cramer-Rao bound of the Xi goal").
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import harness
import identification as idn
from harness.data.experiment import ExperimentError
from identification.modal import ComplexModes
from identification.modal_refinement import refine_modes
from identification.uncertainty import modal_intervals, noise_level, refined_group_modes

DT, N = 0.04, 600


def close_pair(seed: int, p: int = 6) -> ComplexModes:
    """Two modes 3 % apart (2.00, 2.06 Hz) and one apart (3.5 Hz), complex shapes."""
    rng = np.random.default_rng(seed)
    w = 2 * np.pi * np.array([2.0, 2.06, 3.5])
    z = np.array([0.02, 0.015, 0.02])
    lam = -z * w + 1j * w * np.sqrt(1 - z**2)
    c = rng.standard_normal((p, 3)) + 0.3j * rng.standard_normal((p, 3))
    b = rng.standard_normal((3, 2)) + 0.3j * rng.standard_normal((3, 2))
    return ComplexModes(lam=lam, b=b, c=c, d=np.zeros((p, 2)))


def markov_of(modes: ComplexModes, n: int = N) -> np.ndarray:
    return idn.markov_parameters(idn.to_discrete(modes.realization(), DT), n)


def residues(modes: ComplexModes) -> np.ndarray:
    """(n, p, m) discrete-time residues c g^T, gauge-free."""
    z = np.exp(modes.lam * DT)
    g = modes.b * ((z - 1) / modes.lam)[:, None]
    return np.einsum("pn,nm->npm", modes.c, g)


def perturbed(modes: ComplexModes, which: list[int], size: float, seed: int) -> ComplexModes:
    rng = np.random.default_rng(seed)
    lam, b = modes.lam.copy(), modes.b.copy()
    lam[which] *= 1 + size * rng.standard_normal(len(which))
    b[which] *= 1 + size * rng.standard_normal((len(which), b.shape[1]))
    return ComplexModes(lam=lam, b=b, c=modes.c, d=modes.d)


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 10_000), size=st.sampled_from([1e-4, 1e-3, 3e-3]))
def test_exact_data_give_back_the_exact_modes_from_a_perturbed_start(seed, size):
    exact = close_pair(seed)
    mk = markov_of(exact)
    start = perturbed(exact, [0, 1], size, seed + 1)
    # the held third mode is exact; the start's own response is the "fit" it came from
    res = refine_modes(mk, DT, start, [0, 1], markov_of(start), np.ones((6, 2)))
    assert res.converged, res.reason
    np.testing.assert_allclose(res.modes.lam[:2], exact.lam[:2], rtol=1e-8)
    r_ex, r_ml = residues(exact)[:2], residues(res.modes)[:2]
    assert np.max(np.abs(r_ml - r_ex)) < 1e-6 * np.max(np.abs(r_ex))
    assert res.cost < 1e-12 * max(res.cost_start, 1e-300) or res.cost < 1e-20


def test_an_exact_start_is_a_fixed_point():
    exact = close_pair(3)
    mk = markov_of(exact)
    res = refine_modes(mk, DT, exact, [0, 1], mk, np.ones((6, 2)))
    assert res.converged
    np.testing.assert_allclose(res.modes.lam, exact.lam, rtol=1e-10)
    np.testing.assert_allclose(residues(res.modes), residues(exact), atol=1e-9)
    # the model it reports is the data's
    np.testing.assert_allclose(res.fit, mk, atol=1e-9 * np.max(np.abs(mk)))


def test_noisy_data_the_close_pair_damping_is_better_than_eras():
    exact = close_pair(0)
    mk = markov_of(exact)
    rms = np.sqrt(np.mean(mk[1:] ** 2, axis=0))
    e_era, e_ml = [], []
    for seed in range(30):
        rng = np.random.default_rng(seed)
        noisy = mk + 0.05 * rms * rng.standard_normal(mk.shape)
        noisy[0] = 0.0
        r = idn.era(noisy, dt=DT, order=6, rows=40, cols=40)
        cm = idn.complex_modes_discrete(r)
        assert cm.n_modes == 3
        ref = refined_group_modes(noisy, r, cm, [0, 1])
        assert ref.converged, ref.reason
        e_era.append(cm.damping_ratio[:2] / exact.damping_ratio[:2] - 1)
        e_ml.append(ref.modes.damping_ratio[:2] / exact.damping_ratio[:2] - 1)
    rms_era = np.sqrt(np.mean(np.square(e_era)))
    rms_ml = np.sqrt(np.mean(np.square(e_ml)))
    assert rms_ml < 0.85 * rms_era, (rms_ml, rms_era)


@pytest.mark.parametrize("kw, words", [
    ({"fit": np.zeros((N - 1, 6, 2))}, "fit must have"),
    ({"noise_std": np.zeros((6, 2))}, "noise_std must be"),
    ({"noise_std": np.ones((2, 6))}, "noise_std must be"),
    ({"noise_std": -np.ones((6, 2))}, r"noise_std must be positive, got -1 at \(output, input\)"),
    ({"refine": [0, 5]}, r"refine \[5\] out of range: there are 3 modes"),
    ({"refine": [1, 1]}, "refine has repeated indices"),
    ({"refine": []}, "refine is empty"),
    ({"refine": [0.5]}, "refine must hold integers"),
    ({"refine": None}, "refine must hold integers"),
    ({"dt": 0.0}, "dt"),
    ({"markov": np.full((N, 6, 2), np.nan)}, "markov holds .* NaN"),
    ({"modes": "not modes"}, "modes must be ComplexModes, got str"),
    ({"modes": "unexcited"}, "no finite, nonzero input row"),
])
def test_bad_input_is_refused_by_name(kw, words):
    exact = close_pair(1)
    mk = markov_of(exact)
    args = {"markov": mk, "dt": DT, "modes": exact, "refine": [0, 1], "fit": mk,
            "noise_std": np.ones((6, 2))}
    if kw.get("modes") == "unexcited":
        b = exact.b.copy()
        b[0] = 0.0
        kw["modes"] = ComplexModes(lam=exact.lam, b=b, c=exact.c, d=exact.d)
    args.update(kw)
    with pytest.raises(idn.IdentificationError, match=words):
        refine_modes(**args)


def test_refined_intervals_are_the_refined_estimators():
    """The replicates refine too: the close pair's damping intervals shrink with the
    refined estimator's scatter and still hold the exact value."""
    exact = close_pair(0)
    mk = markov_of(exact)
    rms = np.sqrt(np.mean(mk[1:] ** 2, axis=0))
    rng = np.random.default_rng(7)
    noisy = mk + 0.05 * rms * rng.standard_normal(mk.shape)
    noisy[0] = 0.0
    # no driving point (the random shapes are not a physical collocated pair): frequency,
    # damping and MPC intervals, the group's modes refined all the same
    kw = dict(collocated={}, rows=40, cols=40, groups=[[0, 1]], n_boot=20, seed=1,
              workers=1)
    width = {}
    for refine in (False, True):
        iv = modal_intervals(noisy, DT, 6, refine=refine, **kw)
        width[refine] = iv.zeta_hi[:2] - iv.zeta_lo[:2]
        assert np.all((iv.zeta_lo[:2] <= exact.damping_ratio[:2])
                      & (exact.damping_ratio[:2] <= iv.zeta_hi[:2]))
    assert np.all(width[True] < width[False]), width


def test_refined_intervals_compare_alternatives_refined_too():
    """ERA at other orders is an alternative estimate; with the refinement its group modes
    are refined before the comparison, so ERA's own scatter does not stretch the refined
    interval (measured: 2.3x wider for the 2.00 Hz mode when the alternatives stayed ERA's)."""
    exact = close_pair(0)
    mk = markov_of(exact)
    rms = np.sqrt(np.mean(mk[1:] ** 2, axis=0))
    noisy = mk + 0.05 * rms * np.random.default_rng(7).standard_normal(mk.shape)
    noisy[0] = 0.0
    others = tuple(idn.era(noisy, dt=DT, order=o, rows=40, cols=40) for o in (8, 10))
    kw = dict(collocated={}, rows=40, cols=40, groups=[[0, 1]], n_boot=20, seed=1,
              workers=1, refine=True)
    alone = modal_intervals(noisy, DT, 6, **kw)
    both = modal_intervals(noisy, DT, 6, other_orders=others, **kw)
    np.testing.assert_allclose(both.zeta_hi[:2] - both.zeta_lo[:2],
                               alone.zeta_hi[:2] - alone.zeta_lo[:2], rtol=0.2)


@pytest.fixture(scope="module")
def truss_5pct():
    return {r: harness.run("planar_truss_36dof", noise=0.05, seed=0, n_boot=0,
                           figures=False, refine=r) for r in ("none", "ml")}


def test_truss_5pct_refinement_brings_the_coupled_xi_near_its_bound(truss_5pct):
    xi = {r: res.scores["xi_error_subset"]["corrected"] for r, res in truss_5pct.items()}
    # ERA 0.0605, refined 0.0138 (the bound's median over noise draws: 0.0128)
    assert xi["none"] > 0.05 and xi["ml"] < 0.02, xi
    notes = truss_5pct["ml"].identification.notes
    assert any("refine='ml': modes [8, 9, 10] refined" in n for n in notes), notes
    assert not any("refine" in n for n in truss_5pct["none"].identification.notes)
    # what refine did is in scores.json too, not only on the console
    assert truss_5pct["ml"].scores["refine"]["method"] == "ml"
    assert truss_5pct["ml"].scores["refine"]["notes"] == [
        n for n in notes if n.startswith("refine=")]
    assert truss_5pct["none"].scores["refine"] == {"method": "none", "notes": []}


def test_reported_mpc_is_the_refined_shapes(truss_5pct):
    """identify's MPC of the physical modes (what `identify` prints and the trust rules
    read) is that of the modes it reports, the refined ones under refine='ml'."""
    for res in truss_5pct.values():
        ident = res.identification
        np.testing.assert_allclose(ident.mpc[ident.physical], idn.mpc(ident.modes.c),
                                   rtol=1e-12)
    a, b = (truss_5pct[r].identification for r in ("none", "ml"))
    assert not np.allclose(a.mpc[a.physical][8:11], b.mpc[b.physical][8:11])


def test_a_replicate_the_refinement_refuses_keeps_eras_modes():
    """The estimate keeps ERA's modes where its refinement refuses, so a replicate does
    too: leaving such replicates out dropped every mode's draw (the 3-DOF at 5 %, seed 2:
    11 of 30, no mode resolved, verdict "too noisy"; with refine='none' the run is ok)."""
    res = harness.run("spring_mass_3dof", noise=0.05, seed=2, refine="ml", figures=False)
    assert res.scores["verdict"] == "ok"
    assert res.identification.trust.intervals.n_valid.tolist() == [30, 30, 30]


def test_refine_choices_are_checked_before_any_work():
    with pytest.raises(ExperimentError, match="refine must be one of none, ml"):
        harness.run("spring_mass_3dof", refine="mle", figures=False, n_boot=0)


def test_noise_free_3dof_is_unchanged_by_refinement():
    """On exact data ERA's modes are the maximum-likelihood ones already (the paper's
    3-DOF system, well-determined case)."""
    runs = {r: harness.run("spring_mass_3dof", n_boot=0, figures=False, refine=r)
            for r in ("none", "ml")}
    xi = {r: res.scores["xi_error"]["corrected"] for r, res in runs.items()}
    assert xi["ml"] == pytest.approx(xi["none"], abs=1e-6)


def test_the_noise_level_weights_only_by_their_ratios():
    exact = close_pair(2)
    mk = markov_of(exact)
    rms = np.sqrt(np.mean(mk[1:] ** 2, axis=0))
    noisy = mk + 0.02 * rms * np.random.default_rng(0).standard_normal(mk.shape)
    noisy[0] = 0.0
    r = idn.era(noisy, dt=DT, order=6, rows=40, cols=40)
    cm = idn.complex_modes_discrete(r)
    fit = idn.markov_parameters(r, N)
    s = noise_level(noisy, r, fit)
    a = refine_modes(noisy, DT, cm, [0, 1], fit, s)
    b = refine_modes(noisy, DT, cm, [0, 1], fit, 7.0 * s)
    assert a.converged and b.converged
    assert not np.allclose(a.modes.lam, cm.lam, rtol=1e-9, atol=0)  # it moved
    np.testing.assert_allclose(a.modes.lam, b.modes.lam, rtol=1e-9)
