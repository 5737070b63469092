"""Validity gates on the correction (identification.gates) and the per-mode choices of
identification.mode_selection."""

from __future__ import annotations

import dataclasses

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from systems import paper_system

import identification as idn
from identification.gates import EQ29_TOL_UNDER, gate_correction, psd_projection
from identification.mode_selection import auto_subset, data_verdict, is_real, mode_methods


def _paper_corrected(sensors=(0, 1, 2)) -> idn.CorrectedModel:
    r = idn.era(paper_system().markov(0.1, 400), dt=0.1, order=6)
    cb = idn.cbsi(r, collocated={0: 1})
    return idn.correct(cb, sensors=list(sensors))


def test_exact_paper_correction_is_accepted_with_the_pinned_keys():
    g = gate_correction(_paper_corrected())
    assert g.status == "accepted" and g.reason == ""
    assert set(g.to_json()) == {"status", "reason", "eq22_residual", "eq29_residual",
                                "xi_min_eigenvalue"}
    assert g.eq22_residual < 1e-8 and g.eq29_residual < 1e-8 and g.xi_min_eigenvalue > 0


def test_an_indefinite_xi_is_caught():
    co = _paper_corrected()
    bad = dataclasses.replace(co, Xi=np.diag([1.0, -0.5, 2.0]))
    g = gate_correction(bad)
    assert g.status == "fallback" and "xi_psd" in g.failed_gates
    assert g.xi_min_eigenvalue == -0.5
    assert gate_correction(bad, fallback=False).status == "failed"


def test_an_under_determined_vd_off_eq29_fails():
    """The F-16 of issue 11: an under-determined Vd with Eq. 29 residual 1.65."""
    co = _paper_corrected()
    bad = dataclasses.replace(co, case="under-determined", residual_consistency=1.65)
    g = gate_correction(bad)
    assert g.status == "fallback" and g.failed_gates == ("eq29",)
    assert "1.65" in g.reason
    # a residual an over-determined least squares may keep is no excuse for it
    near = dataclasses.replace(co, case="under-determined",
                               residual_consistency=100 * EQ29_TOL_UNDER)
    assert gate_correction(near).status == "fallback"
    assert gate_correction(dataclasses.replace(near, case="over-determined")).accepted


def test_the_paper_under_determined_solution_passes_eq29():
    co = _paper_corrected(sensors=(1,))
    assert co.case == "under-determined"
    assert co.residual_consistency <= EQ29_TOL_UNDER


def test_a_large_eq22_residual_fails():
    co = dataclasses.replace(_paper_corrected(), residual_theta_y=1.0)
    assert gate_correction(co).failed_gates == ("eq22",)


def test_no_model_statuses():
    assert gate_correction(None, attempted=False).status == "none"
    g = gate_correction(None, "generalized mass not positive definite")
    assert g.status == "fallback" and "generalized mass" in g.reason
    assert g.to_json()["eq22_residual"] is None
    assert gate_correction(None, "x", fallback=False).status == "failed"


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 6))
def test_psd_projection_is_psd_and_idempotent(seed, n):
    a = np.random.default_rng(seed).standard_normal((n, n))
    p = psd_projection(a)
    assert np.linalg.eigvalsh(p)[0] >= -1e-12 * max(1.0, np.abs(p).max())
    assert np.allclose(psd_projection(p), p, atol=1e-12 * max(1.0, np.abs(p).max()))


# ------------------------------------------------------------------ mode selection

def test_paper_case_uses_the_well_determined_correction():
    """3 sensors, 3 complex modes: all three in one group (Eq. 38, exact)."""
    mpc = np.array([0.6, 0.7, 0.97])
    g = auto_subset(mpc, np.ones(3), np.array([1.4, 2.4, 4.7]), np.array([0.39, 0.23, 0.12]), 3)
    assert g == [[0, 1, 2]]


def test_a_lone_real_mode_is_never_coupled():
    """The chain of issue 11: one trusted mode, real (MPC 1.000), EMAC 0 for the others.
    With as many sensors as modes every mode is coupled jointly; with fewer sensors the
    lone trusted real mode is not coupled at all."""
    mpc = np.array([1.0, 0.999, 0.6, 0.99, 1.0, 0.98])
    emac = np.array([1.0, 0, 0, 0, 0, 0])
    w = np.arange(1.0, 7.0)
    assert auto_subset(mpc, emac, w, np.full(6, 0.02), 6) == [[0, 1, 2, 3, 4, 5]]
    assert auto_subset(mpc, emac, w, np.full(6, 0.02), 4) == []
    assert auto_subset(np.ones(6), np.ones(6), w, np.full(6, 0.02), 6) == []


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 30), sensors=st.integers(1, 20),
       join=st.booleans())
def test_auto_subset_properties(seed, n, sensors, join):
    rng = np.random.default_rng(seed)
    mpc = np.where(rng.random(n) < 0.5, 1.0, rng.uniform(0.2, 1.0, n))
    mpc_hi = np.minimum(mpc + rng.uniform(0, 0.1, n), 1.0)
    emac = rng.uniform(0, 1, n)
    w = np.sort(rng.uniform(1, 100, n))
    z = rng.uniform(0.001, 0.05, n)
    groups = auto_subset(mpc, emac, w, z, sensors, mpc_hi=mpc_hi, join_close=join)
    if join:  # joining only grows the groups of the default rule
        base = auto_subset(mpc, emac, w, z, sensors, mpc_hi=mpc_hi)
        assert len(groups) == len(base)
        assert all(set(b) <= set(g) for b, g in zip(base, groups, strict=True))
    flat = [i for g in groups for i in g]
    assert len(flat) == len(set(flat))  # disjoint
    real = is_real(mpc, mpc_hi)
    for g in groups:
        assert len(g) >= 2  # never a lone mode
        assert not np.all(real[g])  # never a group of real modes only
        if len(g) < n:  # outside the all-modes well-determined case: no real mode at all
            assert not np.any(real[g])
    if n > sensors:
        assert len(flat) <= max(2, (2 * sensors) // 3)


def test_mode_methods_follow_the_evidence():
    mpc = np.array([0.999, 0.6, 0.7, 0.5])
    hi = np.array([1.0, 0.7, 0.8, 0.6])
    assert mode_methods(mpc, (1, 2), mpc_hi=hi) == ("standard", "corrected", "corrected", "cbsi")
    assert mode_methods(mpc, (0, 1), mpc_hi=hi, accepted=False) == (
        "standard", "cbsi", "cbsi", "cbsi")
    # an MPC whose interval reaches 1 is real even when its value is below the bound
    assert mode_methods(np.array([0.98]), (0,), mpc_hi=np.array([1.0])) == ("standard",)


def test_verdicts():
    f = np.array([1.0, 2.0, 3.0])
    ok = data_verdict(f, f - 0.01, f + 0.01, np.full(3, 0.01))
    assert ok.verdict == "ok" and ok.supported == (0, 1, 2)
    wide = data_verdict(f, f - 1.5, f + 1.5, np.full(3, 0.01))
    assert wide.verdict == "too_noisy" and wide.supported == ()
    assert data_verdict(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0)).verdict == (
        "too_noisy")
    # 31 "modes" of a 3-DOF record: only the resolved ones are supported
    f31 = np.linspace(0.1, 3.0, 31)
    lo = f31 - np.where(np.arange(31) < 3, 0.01, 0.5)
    hi = f31 + np.where(np.arange(31) < 3, 0.01, 0.5)
    v = data_verdict(f31, lo, hi, np.full(31, 0.02))
    assert v.verdict == "too_noisy" and len(v.supported) <= 3


def test_noise_allowance_on_xi_definiteness():
    co = dataclasses.replace(_paper_corrected(), Xi=np.diag([1.0, -0.05, 2.0]))
    assert not gate_correction(co).accepted
    assert gate_correction(co, xi_psd_abs=0.1).accepted
    assert not gate_correction(co, xi_psd_abs=0.01).accepted


def test_an_uncertain_cbsi_shape_falls_back_to_the_standard_technique():
    from identification.mode_selection import shape_uncertainty
    phi = np.array([[1.0, 1.0], [2.0, 2.0]])
    u = shape_uncertainty(phi, phi - np.array([[0.01, 0.5]]), phi + np.array([[0.01, 0.5]]))
    assert u[0] < 0.1 < u[1]
    assert mode_methods(np.array([0.6, 0.6]), (), cbsi_shape_uncertainty=u) == (
        "cbsi", "standard")
    assert mode_methods(np.array([0.6]), (), cbsi_shape_uncertainty=np.array([np.nan])) == (
        "standard",)
