"""The vectorized over-determined symmetric gauge reaches MINPACK's minimizer.

Reference: the per-mode Levenberg-Marquardt with a finite-difference Jacobian that
``identification.cbsi`` used before (same residuals, scale and start).
"""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import least_squares

import identification as idn
from identification.cbsi import _mode_shapes, _symmetric_gauge_closed_form
from tests.systems import random_system


def _reference_gauge(lam, b, c, pairs):
    v0 = _symmetric_gauge_closed_form(lam, b[pairs[0][0]], c[pairs[0][1]])
    scale = max(abs(np.sqrt(abs(lam)) * b[j]) + abs(c[k]) / np.sqrt(abs(lam)) for j, k in pairs)

    def fun(x):
        v = np.exp(x[0] + 1j * x[1])
        b1, phi_u, phi_y, h2 = _mode_shapes(lam, b, c, v)
        xi = -2 * lam.real
        return np.array([r for j, k in pairs
                         for r in (b1[j] - h2[k], xi * b1[j] + phi_u[j] - phi_y[k])]) / scale

    sol = least_squares(fun, [np.log(abs(v0)), np.angle(v0)], method="lm", xtol=1e-15,
                        ftol=1e-15, gtol=1e-15)
    return complex(np.exp(sol.x[0] + 1j * sol.x[1])), 2 * sol.cost


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(3, 7), scatter=st.floats(0.0, 0.05))
def test_gauge_equals_minpack(seed, n, scatter):
    sysm = random_system(seed, n, m=2)
    modes = idn.complex_modes_discrete(idn.to_discrete(sysm.continuous(), 0.05))
    rng = np.random.default_rng(seed)
    # scatter the shapes as noise does, so the two pairs disagree (over-determined)
    c = modes.c * (1 + scatter * rng.standard_normal(modes.c.shape))
    b = modes.b * (1 + scatter * rng.standard_normal(modes.b.shape))
    modes = idn.ComplexModes(lam=modes.lam, b=b, c=c, d=modes.d)
    col = {j: int(np.flatnonzero(sysm.B[:, j])[0]) for j in range(2)}
    try:
        cb = idn.cbsi(modes, collocated=col)
    except idn.IdentificationError:
        return  # a pair inconsistent for the closed form: refused before and after alike
    pairs = sorted(col.items())
    for i in range(modes.n_modes):
        lam = complex(cb.lam[i])
        k = int(np.argmin(np.abs(modes.lam - lam)))
        v_ref, _ = _reference_gauge(lam, b[k], c[:, k], pairs)
        # same v up to the sign convention; MINPACK stops on the cost's relative change,
        # which resolves v to about 1e-8
        assert min(abs(cb.v[i] - v_ref), abs(cb.v[i] + v_ref)) <= 1e-6 * abs(v_ref)
