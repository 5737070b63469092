"""An extra mode is one physical mode of the second-order model (issue 14 item 4): found
at the frequency of the mode the model lacks, with its shape at the outputs, located at the
output where it is strongest, the residual at the noise floor; none on a clean record."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

import harness
import scenes
from harness.diagnosis import FittedEffect, ModalModel, diagnose, simulate_model


@pytest.fixture(scope="module")
def chain_record():
    """The 4-DOF chain (local dashpots: non-proportional damping, complex residues), two
    pulse tests of 1 and 3, 1 % noise."""
    return harness.simulate_experiment(scenes.load("chain", n=4), noise=0.01, seed=1,
                                       amplitudes=(1.0, 3.0))


def _truth_modes(exp):
    tr = exp.truth
    w2, phi = scipy.linalg.eigh(tr.K, tr.M)
    return np.sqrt(w2) / (2 * np.pi), tr.H @ phi, (tr.B.T @ phi)[0]


def test_a_mode_the_model_lacks_is_added_as_one_physical_mode(chain_record, monkeypatch):
    """The diagnosis starts from three of the chain's four modes (the highest hidden). It
    adds one mode within 1 % of the hidden one's frequency, whose shape at the outputs is
    the truth's (MAC > 0.99), located at the output where the truth's mode is strongest
    relative to the channel's RMS; the residual drops to the noise floor. Measured: 29.887
    Hz for 29.911; NRMSE 0.0272 -> 0.0100 at a floor of 0.0095. Without the mode's damping
    coupling (its residues real, the output-side oscillator of before) NRMSE stayed 0.0136."""
    import harness.diagnosis.search as search

    real = search.initial_starts

    def lacking_the_highest(exp, order, **kw):
        mm, starts = real(exp, order, **kw)
        keep = np.sort(np.argsort(mm.omega2)[:-1])
        return ModalModel(mm.omega2[keep], mm.Xi[np.ix_(keep, keep)], mm.phi_y[:, keep],
                          mm.phi_u[:, keep]), starts

    monkeypatch.setattr(search, "initial_starts", lacking_the_highest)
    dg = diagnose(chain_record)
    f_true, shapes, drive = _truth_modes(chain_record)
    assert [e.kind for e in dg.effects] == ["unmodeled_mode"], dg.trials
    mode = dg.effects[0]
    assert mode.parameters["frequency_hz"] == pytest.approx(f_true[-1], rel=0.01)
    # the structural modes stay where they are: model plus extra mode is the structure
    f_model = np.sort(np.sqrt(dg.model_after.omega2) / (2 * np.pi))
    np.testing.assert_allclose(f_model, f_true[:-1], rtol=0.01)
    gains = np.array([mode.parameters[f"gain_{o}"] for o in chain_record.outputs])
    mac = (gains @ shapes[:, -1]) ** 2 / ((gains @ gains) * (shapes[:, -1] @ shapes[:, -1]))
    assert mac > 0.99, (gains, shapes[:, -1])
    rms = np.sqrt(np.mean(np.concatenate([t.y for t in chain_record.tests]) ** 2, axis=0))
    strongest = chain_record.outputs[int(np.argmax(np.abs(shapes[:, -1] * drive[-1]) / rms))]
    assert mode.location == strongest
    assert dg.consistent_with_noise
    assert dg.nrmse_after <= 1.25 * dg.noise_floor
    assert dg.nrmse_after < 0.5 * dg.nrmse_before


def test_a_clean_record_gets_no_extra_mode(chain_record):
    dg = diagnose(chain_record)
    assert dg.effects == (), dg.trials
    assert dg.consistent_with_noise


def test_an_extra_mode_is_a_mode_of_the_model():
    """Simulated with an extra mode, the model is the one with that mode appended: shape
    entries at the outputs, participation at the collocated input its shape entry there,
    damping coupling in Xi (exact to rounding); its state does not enter the returned
    states, and a structural force at an output drives it through its shape there."""
    rng = np.random.default_rng(2)
    w = 2 * np.pi * np.array([1.0, 2.5])
    mm = ModalModel(w**2, np.array([[0.2, 0.05], [0.05, 0.4]]), rng.normal(size=(3, 2)),
                    np.zeros((1, 2)))
    mm = ModalModel(mm.omega2, mm.Xi, mm.phi_y, mm.phi_y[1:2].copy())  # input at output 1
    prm = {"frequency_hz": 1.8, "damping_ratio": 0.02, "gain_0": 0.3, "gain_1": -0.5,
           "gain_2": 0.7, "tie_0": 1.0, "xi_0": 0.03, "xi_1": -0.02}
    extra = FittedEffect("unmodeled_mode", None, prm)
    we = 2 * np.pi * 1.8
    Xi = np.zeros((3, 3))
    Xi[:2, :2] = mm.Xi
    Xi[2, 2] = 2 * 0.02 * we
    Xi[2, :2] = Xi[:2, 2] = [0.03, -0.02]
    shape = np.array([0.3, -0.5, 0.7])
    full = ModalModel(np.append(mm.omega2, we**2), Xi, np.column_stack([mm.phi_y, shape]),
                      np.column_stack([mm.phi_u, [shape[1]]]))
    u = rng.normal(size=(2, 300, 1))
    dt = 0.02
    for quantity in ("displacement", "acceleration"):
        y, st = simulate_model(mm, (extra,), u, dt, quantity, return_state=True)
        y_full, st_full = simulate_model(full, (), u, dt, quantity, return_state=True)
        np.testing.assert_allclose(y, y_full, atol=1e-12 * np.abs(y_full).max())
        np.testing.assert_allclose(st, st_full[..., [0, 1, 3, 4]], atol=1e-12)
        cubic = FittedEffect("cubic_stiffness", 2, {"k3": 50.0})
        np.testing.assert_allclose(simulate_model(mm, (extra, cubic), u, dt, quantity),
                                   simulate_model(full, (cubic,), u, dt, quantity),
                                   atol=1e-10 * np.abs(y_full).max())
