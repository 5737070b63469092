"""Bootstrap intervals (identification.uncertainty) and inverse-variance weighting of the
correction (identification.correction.weighted_vd)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from systems import paper_system

import identification as idn
from identification.era import factorize
from identification.uncertainty import (
    ORDER_SHIFT_SD,
    modal_intervals,
    noise_level,
    nominal_identification,
    replicate_interval,
)

DT = 0.1
N_MARKOV = 200
KW = dict(rows=40, cols=120)


def _exact():
    return paper_system().markov(DT, N_MARKOV)


def _noisy(mk: np.ndarray, frac: float, seed: int) -> np.ndarray:
    # the harness's measurement noise: a fraction of each channel's RMS
    rms = np.sqrt(np.mean(mk[1:] ** 2, axis=0, keepdims=True))
    out = mk + frac * rms * np.random.default_rng(seed).standard_normal(mk.shape)
    out[0] = mk[0]
    return out


def test_noise_level_recovers_the_added_noise():
    mk = _exact()
    rms = np.sqrt(np.mean(mk[1:] ** 2, axis=0))
    noisy = _noisy(mk, 0.01, 3)
    r = idn.era(noisy, dt=DT, order=6, **KW)
    ratio = noise_level(noisy, r) / (0.01 * rms)
    assert np.all(np.abs(ratio - 1.0) < 0.1)


def test_coverage_on_the_paper_system_at_one_percent():
    """90 % intervals contain the exact frequency, damping ratio and CBSI Xi in 75-99 % of
    trials (12 trials x 3 modes x 3 quantities, a 200-sample record; the full study,
    docs/studies/interval_coverage.py on the harness's 512 samples, gives 0.86-0.91 with 40)."""
    sysm = paper_system()
    mk = _exact()
    lam = np.linalg.eigvals(sysm.continuous().A)
    lam = np.sort_complex(lam[lam.imag > 0])
    lam = lam[np.argsort(np.abs(lam))]
    hits = []
    for t in range(12):
        iv = modal_intervals(_noisy(mk, 0.01, t), DT, 6, {0: 1}, n_boot=30, seed=100 + t, **KW)
        for lo, hi, x in ((iv.freq_hz_lo, iv.freq_hz_hi, np.abs(lam) / 2 / np.pi),
                          (iv.zeta_lo, iv.zeta_hi, -lam.real / np.abs(lam)),
                          (iv.xi_cbsi_lo, iv.xi_cbsi_hi, -2 * lam.real)):
            hits += ((lo <= x) & (x <= hi)).tolist()
    assert len(hits) == 108
    assert 0.75 <= np.mean(hits) <= 0.99


def test_intervals_scale_with_the_noise_and_contain_the_nominal():
    mk = _exact()
    widths = []
    for frac in (0.005, 0.02):
        noisy = _noisy(mk, frac, 1)
        iv = modal_intervals(noisy, DT, 6, {0: 1}, groups=[[0, 1, 2]], n_boot=30, seed=0, **KW)
        nom = nominal_identification(noisy, DT, 6, {0: 1}, groups=[[0, 1, 2]], **KW)
        f0 = np.abs(nom.modes.lam) / 2 / np.pi
        assert np.all((iv.freq_hz_lo < f0) & (f0 < iv.freq_hz_hi))
        assert np.all(iv.xi_lo <= iv.xi_hi)
        assert iv.xi_lo.shape == (3, 3) and iv.phi_y_lo.shape == (3, 3)
        widths.append(np.median(iv.freq_hz_hi - iv.freq_hz_lo))
    assert 2.0 < widths[1] / widths[0] < 8.0  # 4x the noise


def test_other_orders_widen_every_interval_and_modes_equal_realizations():
    """Realizations at higher orders (or their complex modes, as the harness passes a
    stabilization diagram's levels) only widen the intervals, by the same amount; the
    corrected Xi's bounds keep containing the nominal correction's Xi."""
    noisy = _noisy(_exact(), 0.02, 1)
    kw = dict(groups=[[0, 1, 2]], n_boot=12, seed=3, **KW)
    fac = factorize(noisy, DT, rows=40, cols=120, states=12)
    reals = tuple(fac.realization(k) for k in (8, 10, 12))
    base = modal_intervals(noisy, DT, 6, {0: 1}, **kw)
    wide = modal_intervals(noisy, DT, 6, {0: 1}, other_orders=reals, **kw)
    same = modal_intervals(noisy, DT, 6, {0: 1}, other_orders=tuple(
        idn.complex_modes_discrete(r) for r in reals), **kw)
    nom = nominal_identification(noisy, DT, 6, {0: 1}, groups=[[0, 1, 2]], **KW)
    widened = 0
    for key in ("freq_hz", "zeta", "mpc", "phi_y", "xi_cbsi", "xi", "phi_c"):
        lo0, hi0 = getattr(base, key + "_lo"), getattr(base, key + "_hi")
        lo, hi = getattr(wide, key + "_lo"), getattr(wide, key + "_hi")
        assert np.all(np.isfinite(lo)) and np.all(np.isfinite(lo0)), key
        assert np.all(lo <= lo0 + 1e-15) and np.all(hi >= hi0 - 1e-15), key
        assert np.allclose(lo, getattr(same, key + "_lo")), key
        widened += int(np.sum(lo < lo0 - 1e-15) + np.sum(hi > hi0 + 1e-15))
    assert widened > 0
    assert np.all((wide.xi_lo <= nom.corrected.Xi) & (nom.corrected.Xi <= wide.xi_hi))


@pytest.mark.parametrize("how, era_calls", [("era", 6), ("warm", 0)])
def test_replicate_svd_chooses_eras_own_or_the_warm_start(monkeypatch, how, era_calls):
    """On a Hankel too large for a thin SVD (here: the limit patched below the paper
    system's 120 x 120) ``replicate_svd="era"`` identifies every replicate by ERA itself, as
    the nominal is; ``"warm"`` (the default) takes one subspace iteration from the nominal's
    subspace and calls no ERA (docs/uncertainty.md, the truss at 5 %: which to use)."""
    import identification.uncertainty as unc

    monkeypatch.setattr(unc, "_THIN_SVD_MAX_SIDE", 50)
    calls = []

    def counted(*args, **kwargs):
        calls.append(1)
        return idn.era(*args, **kwargs)

    monkeypatch.setattr(unc, "era", counted)
    noisy = _noisy(_exact(), 0.01, 4)
    r = idn.era(noisy, dt=DT, order=6, **KW)
    iv = modal_intervals(noisy, DT, 6, {0: 1}, n_boot=6, seed=0, realization=r,
                         replicate_svd=how, **KW)
    assert len(calls) == era_calls
    assert np.all(np.isfinite(iv.freq_hz_lo)) and np.all(iv.freq_hz_lo < iv.freq_hz_hi)


def test_intervals_are_reproducible_for_a_seed():
    noisy = _noisy(_exact(), 0.01, 2)
    a = modal_intervals(noisy, DT, 6, {0: 1}, n_boot=10, seed=5, **KW)
    b = modal_intervals(noisy, DT, 6, {0: 1}, n_boot=10, seed=5, **KW)
    assert np.array_equal(a.zeta_lo, b.zeta_lo, equal_nan=True)


def _fields(iv) -> dict:
    from dataclasses import asdict

    return asdict(iv)


def _assert_bit_identical(a, b) -> None:
    fa, fb = _fields(a), _fields(b)
    for k, x in fa.items():
        y = fb[k]
        if isinstance(x, np.ndarray):
            assert x.shape == y.shape and x.tobytes() == y.tobytes(), k
        else:
            assert x == y, k


@pytest.mark.parametrize("large", [False, True])
def test_intervals_do_not_depend_on_the_worker_count(monkeypatch, large):
    """The replicates run on a thread pool; every field of the intervals is the same bit
    for bit with 1, 2 and 3 workers (7 replicates: more than the 2 x workers in flight,
    not a multiple of them), with the correction and the model-order term. ``large``: the
    Hankel-size limit patched below the paper system's, so the replicates take the truss's
    path (FFT products, subspace iteration from the nominal's subspace)."""
    import identification.uncertainty as unc

    if large:
        monkeypatch.setattr(unc, "_THIN_SVD_MAX_SIDE", 50)
    noisy = _noisy(_exact(), 0.02, 6)
    r = idn.era(noisy, dt=DT, order=6, **KW)
    higher = [idn.era(noisy, dt=DT, order=8, **KW)]
    kw = dict(groups=[[0, 1, 2]], n_boot=7, seed=3, realization=r, other_orders=higher,
              mass="shrink", **KW)
    one = modal_intervals(noisy, DT, 6, {0: 1}, workers=1, **kw)
    assert one.n_corrected > 0 and np.all(np.isfinite(one.xi_lo))
    for w in (2, 3):
        _assert_bit_identical(one, modal_intervals(noisy, DT, 6, {0: 1}, workers=w, **kw))


def test_replicates_run_concurrently_and_one_worker_runs_them_in_the_caller(monkeypatch):
    """With 2 workers two replicates are in flight at once (a barrier the first two must
    pass together, else it times out); with one worker every replicate runs in the calling
    thread, and the intervals are the same."""
    import threading

    import identification.uncertainty as unc

    barrier = threading.Barrier(2, timeout=20)
    threads: list[int] = []
    real = unc._replicate_era

    def watched(*args, **kwargs):
        threads.append(threading.get_ident())
        if len(threads) <= 2:
            barrier.wait()
        return real(*args, **kwargs)

    monkeypatch.setattr(unc, "_replicate_era", watched)
    noisy = _noisy(_exact(), 0.01, 2)
    two = modal_intervals(noisy, DT, 6, {0: 1}, n_boot=6, seed=1, workers=2, **KW)
    assert len(threads) == 6 and threading.get_ident() not in threads
    threads.clear()
    barrier = threading.Barrier(1)
    one = modal_intervals(noisy, DT, 6, {0: 1}, n_boot=6, seed=1, workers=1, **KW)
    assert set(threads) == {threading.get_ident()}
    _assert_bit_identical(one, two)
    assert unc.default_workers() >= 1


@pytest.mark.parametrize("workers", [1, 2])
def test_an_error_in_a_replicate_is_raised_whatever_the_worker_count(monkeypatch, workers):
    """A replicate that fails with anything but an IdentificationError (which drops the
    replicate) ends the bootstrap with that error, on the pool as in the serial loop."""
    import identification.uncertainty as unc

    real = unc._replicate_era
    calls = []

    def failing(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("replicate 3 failed")
        return real(*args, **kwargs)

    monkeypatch.setattr(unc, "_replicate_era", failing)
    with pytest.raises(RuntimeError, match="replicate 3 failed"):
        modal_intervals(_noisy(_exact(), 0.01, 2), DT, 6, {0: 1}, n_boot=8, seed=1,
                        workers=workers, **KW)


@settings(max_examples=60, deadline=None)
@given(b=st.integers(5, 80), shift=st.floats(-50.0, 50.0), scale=st.floats(1e-9, 1e3),
       lost=st.floats(0.0, 0.5), seed=st.integers(0, 10_000))
def test_normal_interval_contains_its_estimate_and_needs_resolved_modes(b, shift, scale, lost,
                                                                        seed):
    """Whatever the replicates' bias (``shift`` sd, e.g. the F-16's mode 4 at 7 sd), the
    interval contains the point estimate; a quantity lost in more than the tail mass
    (1 - level) of the replicates has no bounds."""
    rng = np.random.default_rng(seed)
    q0 = rng.standard_normal(4)
    samples = q0 + scale * (shift + rng.standard_normal((b, 4)))
    samples[rng.random((b, 4)) < lost] = np.nan
    need = int(np.ceil(0.9 * b - 1e-9))
    lo, hi = replicate_interval(samples, q0, 0.9, "normal", need)
    have = np.sum(np.isfinite(samples), axis=0) >= need
    assert np.array_equal(np.isfinite(lo), have) and np.array_equal(np.isfinite(hi), have)
    assert np.all((lo[have] <= q0[have]) & (q0[have] <= hi[have]))


def test_small_bias_is_corrected_and_large_bias_widens():
    """Bias below one sd: the interval is centred on q0 - bias; above: it spans both q0 and
    q0 - bias (the hull), never excluding the estimate."""
    z = np.random.default_rng(0).standard_normal(200)
    z = (z - z.mean()) / z.std(ddof=1)  # replicates with mean exactly 0 and sd exactly 1
    for bias in (0.5, 3.0):
        lo, hi = replicate_interval((bias + z)[:, None], np.zeros(1), 0.9, "normal", 1)
        half = 1.6525 * np.sqrt(1 + 1 / 200)  # t(0.95, 199) sd sqrt(1 + 1/B)
        if bias < 1:
            assert np.allclose([lo[0], hi[0]], [-bias - half, -bias + half], atol=1e-3)
        else:
            assert np.allclose([lo[0], hi[0]], [-bias - half, half], atol=1e-3)


def test_an_estimate_that_moves_with_the_order_widens_only_beyond_half_an_sd():
    """Other orders' estimates within ORDER_SHIFT_SD sd of q0 leave the interval as it is;
    one beyond it is contained with the half-width on its side; a missing one (NaN)
    changes nothing."""
    z = np.random.default_rng(1).standard_normal(200)
    z = (z - z.mean()) / z.std(ddof=1)
    base = replicate_interval(z[:, None], np.zeros(1), 0.9, "normal", 1)
    half = base[1][0]
    near = np.array([[0.4], [-0.45], [np.nan]])
    assert np.allclose(replicate_interval(z[:, None], np.zeros(1), 0.9, "normal", 1, near),
                       base)
    far = np.array([[0.4], [-3.0], [np.nan]])
    lo, hi = replicate_interval(z[:, None], np.zeros(1), 0.9, "normal", 1, far)
    assert np.isclose(lo[0], -3.0 - half) and np.isclose(hi[0], half)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), k=st.integers(1, 6), spread=st.floats(0.0, 20.0))
def test_other_orders_only_widen_and_are_contained(seed, k, spread):
    """The model-order term never narrows an interval, and every other order's estimate
    beyond ORDER_SHIFT_SD sd lies inside it."""
    rng = np.random.default_rng(seed)
    q0 = rng.standard_normal(3)
    samples = q0 + rng.standard_normal((30, 3))
    others = q0 + spread * rng.standard_normal((k, 3))
    lo0, hi0 = replicate_interval(samples, q0, 0.9, "normal", 27)
    lo, hi = replicate_interval(samples, q0, 0.9, "normal", 27, others)
    assert np.all(lo <= lo0) and np.all(hi >= hi0)
    sd = np.std(samples, axis=0, ddof=1)
    far = np.abs(others - q0) > ORDER_SHIFT_SD * sd
    assert np.all(~far | ((lo <= others) & (others <= hi)))


@pytest.mark.parametrize("kw, word", [({"kind": "bayes"}, "kind"), ({"level": 1.5}, "level"),
                                      ({"n_boot": 1}, "n_boot"),
                                      ({"replicate_svd": "cold"}, "replicate_svd"),
                                      ({"workers": 0}, "workers"),
                                      ({"workers": 1.5}, "workers")])
def test_bad_settings_are_named(kw, word):
    with pytest.raises(idn.IdentificationError, match=word):
        modal_intervals(_exact(), DT, 6, {0: 1}, **KW, **kw)


@settings(max_examples=25, deadline=None)
@given(var=st.floats(1e-8, 1e3), pvar=st.floats(0.0, 1e3), seed=st.integers(0, 1000))
def test_equal_variances_give_the_unweighted_vd(var, pvar, seed):
    rng = np.random.default_rng(seed)
    py = rng.standard_normal((7, 4))
    h2 = rng.standard_normal((7, 4))
    ref = np.linalg.lstsq(py, h2, rcond=None)[0]
    got = idn.correction.weighted_vd(py, h2, np.full((7, 4), var), np.full((7, 4), pvar))
    assert np.max(np.abs(got - ref)) <= 1e-12 * max(1.0, np.max(np.abs(ref)))


def test_weights_favour_the_confident_sensor():
    """One sensor's H2 is corrupted; a large variance on it removes its influence."""
    rng = np.random.default_rng(0)
    py = rng.standard_normal((6, 2))
    vd = rng.standard_normal((2, 2))
    h2 = py @ vd
    h2[0] += 5.0
    var = np.ones((6, 2))
    var[0] = 1e6
    got = idn.correction.weighted_vd(py, h2, var)
    plain = np.linalg.lstsq(py, h2, rcond=None)[0]
    assert np.max(np.abs(got - vd)) < 1e-2 < np.max(np.abs(plain - vd))


def test_correct_with_equal_weights_matches_unweighted():
    cb = idn.cbsi(idn.era(_noisy(_exact(), 0.01, 4), dt=DT, order=6, **KW), collocated={0: 1})
    w = idn.CorrectionWeights(h2_var=np.full((3, 3), 2.0), phi_y_var=np.full((3, 3), 0.5))
    a = idn.correct(cb)
    b = idn.correct(cb, weights=w)
    assert np.max(np.abs(a.Xi - b.Xi)) <= 1e-12 * np.max(np.abs(a.Xi))


def test_correct_rejects_weights_of_the_wrong_shape():
    cb = idn.cbsi(idn.era(_exact(), dt=DT, order=6, **KW), collocated={0: 1})
    with pytest.raises(idn.IdentificationError, match="h2_var"):
        idn.correct(cb, weights=idn.CorrectionWeights(h2_var=np.ones((2, 3))))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 1000))
def test_shrink_vd_keeps_confident_entries_and_zeroes_uncertain_ones(seed):
    rng = np.random.default_rng(seed)
    vd = rng.standard_normal((3, 3))
    assert np.allclose(idn.correction.shrink_vd(vd, np.zeros((3, 3))), vd, rtol=1e-14, atol=0)
    out = idn.correction.shrink_vd(vd, np.full((3, 3), 1e12))
    assert np.max(np.abs(out)) < 1e-9 * max(1.0, np.max(np.abs(vd)))
    mid = idn.correction.shrink_vd(vd, np.ones((3, 3)))
    assert np.all(np.abs(mid) <= np.abs(vd)) and np.all(mid * vd >= 0)


def test_an_uncoupled_corrected_mode_off_its_partner_keeps_the_coupled_block():
    """An uncoupled corrected mode is its CBSI mode in both models, so a replicate's or
    another order's is paired to the nominal's by its CBSI owner, not by frequency and
    shape: one that has moved off its partner (here 1.5x its frequency) still leaves the
    coupled block's Xi, shapes and frequencies, which the pairing by frequency and shape
    over every corrected mode threw away (the truss's alternatives at 5 % noise)."""
    from dataclasses import replace

    from identification.uncertainty import (
        _corrected_at_nominal,
        corrected_owner,
        pair_to_nominal,
    )

    cb = idn.cbsi(idn.complex_modes_discrete(idn.era(_exact(), DT, 6, **KW)),
                  collocated={0: 1})
    co0 = idn.correct(cb, modes=[[0, 1]])
    owner0 = corrected_owner(co0)
    far = int(np.flatnonzero(owner0 == 2)[0])
    omega2 = co0.omega2.copy()
    omega2[far] *= 2.25
    co = replace(co0, omega2=omega2)
    assert np.any(pair_to_nominal(np.sqrt(co.omega2).astype(complex), co.phi_y,
                                  np.sqrt(co0.omega2).astype(complex), co0.phi_y) < 0)
    phi, freq, xi = _corrected_at_nominal(co, co0, owner0, [0, 1], np.ones(3, bool))
    block = [int(np.flatnonzero(owner0 == i)[0]) for i in (0, 1)]
    assert np.array_equal(xi, co0.Xi)
    assert np.array_equal(phi, co0.phi_y)
    assert np.allclose(freq[block] * 2 * np.pi, np.sqrt(co0.omega2[block]), rtol=1e-14)
    assert freq[far] * 2 * np.pi == pytest.approx(1.5 * np.sqrt(co0.omega2[far]))
    # a corrected mode whose CBSI mode did not pair is the nominal's copy: NaN, not data
    _, freq_u, xi_u = _corrected_at_nominal(co, co0, owner0, [0, 1],
                                            np.array([True, True, False]))
    assert np.isnan(freq_u[far]) and np.all(np.isnan(xi_u[far])) and np.all(
        np.isfinite(xi_u[np.ix_(block, block)]))
