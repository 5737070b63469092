"""The paper's 3-DOF example (Eqs. 34-42) through era -> cbsi -> correct, every printed digit.

Reference values are the paper's, with the signs docs/method.md restores; mode signs are free, so
each mode's column is compared after aligning its sign.
"""

from __future__ import annotations

import numpy as np
import pytest
from systems import align_signs, paper_system

import identification as idn

EQ35_OM2 = np.array([1.8980, 5.8798, 22.222])
EQ35_PHI = np.array(
    [[0.6875, 0.7261, -0.0121], [0.7226, -0.6824, 0.1104], [0.0719, -0.0847, -0.9938]]
)
EQ36_XI = np.array(
    [[0.9359, 0.8991, 0.0534], [0.8991, 1.2552, 0.0562], [0.0534, 0.0562, 1.1090]]
)
EQ37_OM2 = np.array([2.5043, 4.4578, 22.2155])
EQ37_XI = np.array([1.2281, 0.9636, 1.1083])
EQ37_PHI_Y = np.array(
    [[0.9252, 0.7416, -0.0165], [0.9025, -0.8288, 0.1109], [0.0907, -0.1071, -0.9937]]
)
EQ37_H2 = np.array(
    [[-0.1769, 0.3085, 0.0039], [0.2784, 0.2180, -0.0004], [0.0376, 0.0225, -0.0001]]
)
EQ38_VD = np.array(
    [[0.0418, 0.2907, 0.0020], [-0.2907, 0.0533, 0.0027], [-0.0027, -0.0018, 0.0000]]
)
EQ39_VD = np.array(
    [[0.0413, 0.2882, -0.0188], [-0.2878, 0.0524, -0.0199], [0.0233, 0.0123, 0.0004]]
)
EQ40_OM2 = np.array([1.8911, 5.7811, 22.6849])
EQ40_PHI_Q2 = np.array([0.7185, -0.6854, 0.1185])
EQ40_XI = np.array(
    [[0.9394, 0.8643, -0.5025], [0.8643, 1.2076, -0.4212], [-0.5025, -0.4212, 1.1530]]
)
EQ41_VD = np.array([[0.0417, 0.2904, 0.0], [-0.2904, 0.0532, 0.0], [0.0, 0.0, 0.0]])
EQ42_OM2 = np.array([1.8998, 5.8761, 22.2155])
EQ42_PHI_Q2 = np.array([0.7230, -0.6818, 0.1109])
EQ42_XI = np.array([[0.9365, 0.8978, 0.0], [0.8978, 1.2552, 0.0], [0.0, 0.0, 1.1083]])

#: Half a unit in the fourth printed decimal.
DIGITS = 0.5e-4 + 1e-12


def _signs(shapes: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Per-mode signs s making shapes * s match the reference columns."""
    s = np.sign(np.sum(shapes * reference, axis=0))
    return np.where(s == 0, 1.0, s)


def _similar(matrix: np.ndarray, s: np.ndarray) -> np.ndarray:
    """A modal matrix re-expressed after flipping mode signs s (Xi -> S Xi S, Vd -> S Vd S)."""
    return matrix * np.outer(s, s)


@pytest.fixture(scope="module")
def cb() -> idn.CbsiModel:
    sysm = paper_system()
    markov = sysm.markov(dt=0.1, n_samples=400)
    r = idn.era(markov, dt=0.1, order=6)
    return idn.cbsi(r, collocated={0: 1})


def test_eq37_cbsi_every_digit(cb):
    assert np.abs(cb.omega2 - EQ37_OM2).max() < DIGITS
    assert np.abs(cb.xi - EQ37_XI).max() < DIGITS
    s = _signs(cb.phi_y, EQ37_PHI_Y)
    assert np.abs(cb.phi_y * s - EQ37_PHI_Y).max() < DIGITS
    assert np.abs(cb.h2 * s - EQ37_H2).max() < DIGITS


def test_eq37_cbsi_itself_satisfies_consistency(cb):
    # The paper: "Using Eq. (29), we can verify that the displacement consistency criterion
    # is satisfied" by the exact Vd (Eq. 38).
    cm = idn.correct(cb)
    assert cm.residual_consistency < 1e-10
    assert cm.residual_theta_u < 1e-10


def test_eq38_eq35_eq36_all_sensors(cb):
    cm = idn.correct(cb)
    assert cm.case == "well-determined"
    s = _signs(cb.phi_y, EQ37_PHI_Y)
    assert np.abs(_similar(cm.Vd, s) - EQ38_VD).max() < DIGITS
    assert np.abs(cm.omega2[:2] - EQ35_OM2[:2]).max() < DIGITS
    assert abs(cm.omega2[2] - EQ35_OM2[2]) < 0.5e-3  # printed with three decimals
    t = _signs(cm.phi_y, EQ35_PHI)
    assert np.abs(cm.phi_y * t - EQ35_PHI).max() < DIGITS
    assert np.abs(_similar(cm.Xi, t) - EQ36_XI).max() < DIGITS


def test_eq39_eq40_q2_sensor_only(cb):
    cm = idn.correct(cb, sensors=[1])
    assert cm.case == "under-determined"
    assert cm.sqp is not None and cm.sqp.null_space_dim == 2
    s = _signs(cb.phi_y, EQ37_PHI_Y)
    assert np.abs(_similar(cm.Vd, s) - EQ39_VD).max() < DIGITS
    assert np.abs(cm.omega2 - EQ40_OM2).max() < DIGITS
    t = np.sign(cm.phi_y[1] * EQ40_PHI_Q2)
    assert np.abs(cm.phi_y[1] * t - EQ40_PHI_Q2).max() < DIGITS
    assert np.abs(_similar(cm.Xi, t) - EQ40_XI).max() < DIGITS
    # The SQP solution satisfies the consistency criterion (Eq. 29) and Theta_y (Eq. 22).
    assert cm.residual_consistency < 1e-10
    assert cm.residual_theta_y < 1e-10


def test_eq41_eq42_modes_1_2_subset(cb):
    cm = idn.correct(cb, sensors=[1], modes=[0, 1])
    s = _signs(cb.phi_y, EQ37_PHI_Y)
    # docs/method.md section 5: a faithful implementation lands within ~1e-4 of these values.
    # Measured here: Om2 and phi_y within 0.6e-4, Vd within 1e-4, Xi within 2.0e-4.
    tol = 2.5e-4
    assert np.abs(_similar(cm.Vd, s) - EQ41_VD).max() < tol
    assert np.abs(cm.omega2 - EQ42_OM2).max() < tol
    t = np.sign(cm.phi_y[1] * EQ42_PHI_Q2)
    assert np.abs(cm.phi_y[1] * t - EQ42_PHI_Q2).max() < tol
    assert np.abs(_similar(cm.Xi, t) - EQ42_XI).max() < tol
    # Mode 3 is left exactly as CBSI gives it.
    assert cm.omega2[2] == pytest.approx(cb.omega2[2], rel=1e-12)
    assert cm.Xi[2, 2] == pytest.approx(cb.xi[2], rel=1e-12)
    assert np.abs(cm.Xi[2, :2]).max() < 1e-12


def test_eq35_true_modes_are_recovered_exactly(cb):
    om2, phi, xi = paper_system().normal_modes()
    cm = idn.correct(cb)
    assert np.allclose(cm.omega2, om2, rtol=1e-9)
    assert np.allclose(align_signs(cm.phi_y, phi), phi, atol=1e-9)
    t = _signs(cm.phi_y, phi)
    assert np.allclose(_similar(cm.Xi, t), xi, atol=1e-9)


def test_input_phase_gauge_same_frequencies_b1_zero_and_refused_by_correction(cb):
    sysm = paper_system()
    r = idn.era(sysm.markov(0.1, 400), dt=0.1, order=6)
    cb2 = idn.cbsi(r, collocated={0: 1}, gauge="input-phase")
    assert np.allclose(cb2.omega2, cb.omega2) and np.allclose(cb2.xi, cb.xi)
    assert np.abs(cb2.b1).max() < 1e-12  # one input: the phase makes B1 vanish
    # mass normalization at the collocated pair: phi_u = phi_y there when B1 = 0
    assert np.allclose(cb2.phi_u[0], cb2.phi_y[1])
    with pytest.raises(idn.IdentificationError, match="symmetric CBSI gauge"):
        idn.correct(cb2)
