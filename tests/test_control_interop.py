"""python-control interop: realizations to and from control.StateSpace, and ERA from a
StateSpace's impulse response (python-control's discrete impulse is 1/dt high)."""

from __future__ import annotations

import control
import numpy as np
import pytest
from systems import paper_system, random_system

import identification as idn

DT = 0.1


def _era(sysm, n_samples=400):
    return idn.era(sysm.markov(DT, n_samples), dt=DT, order=2 * sysm.M.shape[0])


def test_era_result_to_statespace_round_trip_is_exact():
    r = _era(paper_system())
    ss = r.to_statespace()
    assert isinstance(ss, control.StateSpace) and ss.dt == DT
    back = idn.DiscreteRealization.from_statespace(ss)
    for name in "ABCD":
        assert np.abs(getattr(back, name) - getattr(r, name)).max() < 1e-10
    assert back.dt == DT


def test_continuous_round_trip_and_same_poles_as_control():
    cont = paper_system().continuous()
    ss = cont.to_statespace()
    assert control.isctime(ss, strict=True)
    back = idn.ContinuousRealization.from_statespace(ss)
    assert np.abs(back.A - cont.A).max() < 1e-10
    assert np.allclose(np.sort_complex(ss.poles()), np.sort_complex(np.linalg.eigvals(cont.A)))


@pytest.mark.parametrize("seed, n, m", [(0, 3, 1), (4, 4, 2)])
def test_control_impulse_response_is_our_markov_over_dt(seed, n, m):
    """control.impulse_response outputs = markov / dt; markov_from_statespace undoes it."""
    sysm = random_system(seed, n, m)
    disc = idn.to_discrete(sysm.continuous(), DT)
    ss = disc.to_statespace()
    ours = idn.markov_parameters(disc, 200)
    raw = control.impulse_response(ss, T=np.arange(200) * DT, squeeze=False).outputs
    assert np.abs(raw.transpose(2, 0, 1) * DT - ours).max() < 1e-10 * np.abs(ours).max()
    assert np.abs(idn.markov_from_statespace(ss, 200) - ours).max() < 1e-10 * np.abs(ours).max()


def test_era_from_a_statespace_recovers_its_poles():
    ss = control.c2d(paper_system().continuous().to_statespace(), DT, "zoh")
    r = idn.era(idn.markov_from_statespace(ss, 400), dt=DT, order=6)
    got = np.sort_complex(np.linalg.eigvals(r.A))
    assert np.abs(got - np.sort_complex(ss.poles())).max() < 1e-8


def test_statespace_errors_name_the_fix():
    cont = paper_system().continuous().to_statespace()
    with pytest.raises(idn.IdentificationError, match="sampling interval"):
        idn.DiscreteRealization.from_statespace(cont)
    with pytest.raises(idn.IdentificationError, match="c2d"):
        idn.markov_from_statespace(cont, 10)
    with pytest.raises(idn.IdentificationError, match="control.ss"):
        idn.DiscreteRealization.from_statespace(control.tf([1], [1, 2, 1], DT))
    with pytest.raises(idn.IdentificationError, match="discrete"):
        idn.ContinuousRealization.from_statespace(_era(paper_system()).to_statespace())
