"""identify's signal-to-noise gate reads only the samples the Hankel spans."""

import numpy as np
import pytest

from harness.pipeline.identify import DataTooNoisy, _refuse_noise_dominated
from identification.era import EraResult
from identification.realization import markov_parameters


def _realization(radius: float, rows: int, cols: int) -> EraResult:
    """One lightly damped mode (|z| 0.999) plus a weak one at ``radius``."""
    def block(r, th):
        return r * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    a = np.zeros((4, 4))
    a[:2, :2], a[2:, 2:] = block(0.999, 0.3), block(radius, 1.1)
    b = np.array([[1.0], [0.0], [1e-4], [0.0]])
    c = np.array([[1.0, 0.0, 1.0, 0.0]])
    return EraResult(A=a, B=b, C=c, D=np.zeros((1, 1)), dt=0.01, rows=rows, cols=cols)


def test_a_pole_just_outside_the_unit_circle_beyond_the_span_is_not_noise():
    """Noise-free data of the stable system; the realization differs from it only by a
    weak mode at |z| 1.003 that the 201 samples of the Hankel barely see.
    Over the span the residual is tiny; over 8000 samples that mode grows by e^24 and
    the residual is the whole response."""
    truth = _realization(0.999, 100, 100)
    markov = markov_parameters(truth, 8000)
    ident = _realization(1.003, 100, 100)
    _refuse_noise_dominated(markov, ident)  # no raise: the span fits
    with pytest.raises(DataTooNoisy):  # the whole record would read as noise
        _refuse_noise_dominated(markov, _realization(1.003, 0, 0))
