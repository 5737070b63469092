"""Markov parameters through the frequency response: periodic excitation and measured FRFs.

(Over 500 lines on purpose: the H1 estimate, the inverse FFT, the wrap-around correction and
their checks are one route whose steps share the line grid and the period; split, each part
would need the others' conventions restated.)

The route: an H1 estimate of the frequency response matrix ``H(f_l)`` at the lines
``f_l = l / (P dt)`` of a periodic excitation with period ``P`` samples, averaged over periods
(and over experiments, for several inputs), then an inverse FFT to the pulse response.

Wrap-around (time aliasing). The inverse DFT of the ``P``-point sampled frequency response of a
discrete system with Markov parameters ``h[k]`` (``h[0] = D``, ``h[k] = C A^(k-1) B``) is not
``h`` but the *periodic* pulse response

    h_P[k] = sum_{j >= 0} h[k + j P],     k = 0 .. P-1,

the response to a unit pulse repeated every period. It equals the true Markov parameters to the
extent the pulse response has decayed within one period: the error at lag ``k`` is
``h[k + P] + h[k + 2P] + ...``, about ``|z|^P`` relative for the slowest pole ``z`` (e.g. a mode of
frequency ``f`` and damping ratio ``zeta`` contributes ``exp(-2 pi zeta f T)`` with ``T = P dt``
the period length). Because every free-decay term ``C A^(k-1) B`` wraps onto itself, for
``1 <= k < P`` the wrapped sequence is *exactly* ``C A^(k-1) B_P`` with ``B_P = (I - A^P)^(-1) B``:
poles and mode shapes identified from ``h_P`` are unbiased, only the input matrix (the modal
participation and hence the scaling of the residues) and ``D`` are changed, and
:func:`correct_wraparound` undoes that exactly after ERA.

Leakage. The H1 estimate is exact only when input and output are periodic with period ``P`` in the
analysed window (steady state): drop the first periods as transient (``discard_periods``) until
the start-up response has decayed; any remaining transient or non-periodic input leaks energy into
neighbouring lines. The input's period-to-period variation is reported and warned about.

Band-limiting. Lines where the input has no power (outside a multisine's band, or where the
input spectrum matrix is singular) carry no information; they are set to zero. The pulse response
is then that of the system seen through an ideal band-pass filter over the excited lines: the
in-band modes are kept, but the sequence is no longer a finite sum of exponentials (ERA will need
extra, non-physical states for the filter's sinc-like tails, and :func:`correct_wraparound` no
longer applies). Full-band excitation (lines ``0 .. P/2`` all excited, e.g. periodic white noise)
is needed for the exact ``h_P``.

MIMO. ``H1 = Syu Suu^-1`` per line with ``Suu = sum U U^H`` and ``Syu = sum Y U^H`` over all
periods of all records. With ``m`` inputs ``Suu`` must be invertible at each line, which needs at
least ``m`` experiments with independent input spectra (e.g. a different random-phase multisine
per experiment, or one shaker at a time): the periods of one periodic record repeat the same
spectrum and count once.

References: Pintelon & Schoukens, *System Identification: A Frequency Domain Approach*, 2nd ed.,
Wiley 2012, Ch. 2-3 (periodic excitation, H1); Bendat & Piersol, *Random Data*, 4th ed., Wiley
2010, Ch. 7 (MIMO H1, multiple coherence); Juang (1994), *Applied System Identification*, §5.5
(Markov parameters from FRFs by inverse FFT).
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass

import numpy as np

from .errors import IdentificationError
from .okid import as_records
from .realization import DiscreteRealization

__all__ = [
    "FrfEstimate",
    "FrfMarkov",
    "correct_wraparound",
    "h1_estimate",
    "impulse_invariant_to_zoh",
    "markov_from_frf",
    "markov_from_periodic",
]

# Input period-to-period variation (relative) above which the excitation is taken as not
# periodic at this period: well above the noise of a measured force (F-16 GVT: 0.4 %), well
# below the O(1) of a wrong period length.
_NONPERIODIC_WARN = 0.05
# Relative tolerance for "uniform" frequency lines and for dt matching the line spacing.
_GRID_TOL = 1e-6
# Output power (relative to the output's largest line) below which coherence is undefined.
_NO_POWER = 1e-20


@dataclass(frozen=True)
class FrfEstimate:
    """H1 frequency-response estimate from periodic excitation (:func:`h1_estimate`).

    Attributes
    ----------
    freqs_hz : (L,) frequency lines ``l / (P dt)`` in Hz, ``l = 0 .. P // 2`` (cycles per sample
        when ``dt = 1``).
    frf : (L, p, m) complex H1 estimate ``Syu Suu^-1`` in output units per input unit; zero at
        lines that are not excited.
    excited : (L,) bool, lines at which ``Suu`` was invertible (all inputs excited independently).
    coherence : (L, p) multiple coherence of each output with the inputs, 1 for noise-free
        periodic data (and trivially 1 when the number of averages equals ``m``); NaN where not
        excited or where the output has no power (e.g. accelerance at 0 Hz).
    period : period ``P`` in samples.
    dt : sampling interval in seconds.
    n_averages : number of periods (all records) in the averages.
    input_nonperiodicity : largest relative difference between one period of the input and the
        record's mean period (0 for exactly periodic input; NaN when no record has two periods).
    output_nonperiodicity : the same for the output: noise or remaining transient.
    """

    freqs_hz: np.ndarray
    frf: np.ndarray
    excited: np.ndarray
    coherence: np.ndarray
    period: int
    dt: float
    n_averages: int
    input_nonperiodicity: float
    output_nonperiodicity: float


@dataclass(frozen=True)
class FrfMarkov:
    """Markov parameters from a frequency response by inverse FFT.

    Attributes
    ----------
    markov : (n_markov, p, m) periodic pulse response ``h_P[k] = sum_j h[k + j P]``, the Markov
        parameters' convention (``[0]`` direct term, ``[k] ~ C A^(k-1) B``), see module notes.
    dt : sampling interval of ``markov`` in seconds.
    period : IFFT length ``P = 1 / (df dt)`` in samples: the wrap-around period.
    freqs_hz : (P // 2 + 1,) the lines ``0 .. 1/(2 dt)`` of the IFFT.
    frf : (P // 2 + 1, p, m) the frequency response used, zero at lines without data.
    used : (P // 2 + 1,) bool, lines that carried data.
    band_limited : True if some line in ``0 .. 1/(2 dt)`` had no data (see module notes).
    estimate : the H1 estimate when built from time records, else ``None``.
    """

    markov: np.ndarray
    dt: float
    period: int
    freqs_hz: np.ndarray
    frf: np.ndarray
    used: np.ndarray
    band_limited: bool
    estimate: FrfEstimate | None = None


def _positive_int(value: object, name: str, minimum: int = 1) -> int:
    if not isinstance(value, int | np.integer) or isinstance(value, bool) or value < minimum:
        raise IdentificationError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _positive_float(value: object, name: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError) as exc:
        raise IdentificationError(f"{name} must be a positive number, got {value!r}") from exc
    if not (np.isfinite(out) and out > 0):
        raise IdentificationError(f"{name} must be a positive finite number, got {value!r}")
    return out


def _nonperiodicity(seg: np.ndarray) -> float:
    """max_j ||x_j - mean_j x_j|| / ||mean_j x_j|| over the periods of seg (n, P, channels)."""
    if seg.shape[0] < 2:
        return float("nan")
    mean = seg.mean(axis=0)
    scale = np.linalg.norm(mean)
    dev = float(np.max(np.linalg.norm((seg - mean).reshape(seg.shape[0], -1), axis=1)))
    return dev / scale if scale > 0 else (0.0 if dev == 0 else float("inf"))


def h1_estimate(
    u: object,
    y: object = None,
    period: int | None = None,
    *,
    n_periods: int | None = None,
    discard_periods: int = 0,
    dt: float = 1.0,
    excitation_tol: float = 1e-10,
) -> FrfEstimate:
    """H1 estimate ``H = Syu Suu^-1`` averaged over the periods of periodic excitation.

    Parameters
    ----------
    u, y : input (N, m) and output (N, p) records sampled at the same instants (``u[k]`` held
        over a sample, ``y[k]`` at ``t = k dt``), or several records (experiments) as lists of
        arrays or of ``(u, y)`` pairs with ``y`` omitted (``h1_estimate(records, period=P)``; see
        :func:`identification.okid.as_records`). With ``m > 1`` inputs, give at least ``m``
        records with independent excitation (module notes, MIMO).
    period : (required) period ``P`` of the excitation in samples.
    n_periods : periods to use per record after the discarded ones; default all complete periods
        (a trailing partial period is ignored).
    discard_periods : leading periods of each record dropped as start-up transient.
    dt : sampling interval in seconds (only labels the lines: ``freqs_hz = l / (P dt)``).
    excitation_tol : a line counts as excited when the smallest eigenvalue of ``Suu`` there
        exceeds ``excitation_tol`` times the largest eigenvalue of ``Suu`` over all lines, with
        every input scaled to unit total power (power ratio, so ``1e-10`` is an amplitude ratio
        of ``1e-5``). Input noise gives measured data power at every line: restrict measured
        multisine data to the excited band with ``band_hz`` of :func:`markov_from_frf` instead.

    Returns
    -------
    FrfEstimate

    Raises
    ------
    IdentificationError
        Bad shapes or values, records shorter than the requested periods, zero input, or no line
        at which all inputs are independently excited (with the MIMO fix in the message).

    Notes
    -----
    Per line ``l`` and period ``j`` of record ``r``, ``U = rfft(u_rj)``, ``Y = rfft(y_rj)``;
    ``Suu = sum U U^H``, ``Syu = sum Y U^H``, ``H1 = Syu Suu^-1`` (Bendat & Piersol 2010, §7.3).
    For noise-free steady-state periodic data ``Y = H(e^{i 2 pi l / P}) U`` exactly, so H1 is the
    exact discrete-time (ZOH) frequency response at the lines. Output noise averages out over
    periods; input noise biases H1 low (as for any H1).
    """
    records = as_records(u, y)
    if period is None:
        raise IdentificationError("period (samples per period of the excitation) is required")
    period = _positive_int(period, "period", 2)
    discard = _positive_int(discard_periods, "discard_periods", 0)
    dt = _positive_float(dt, "dt")
    if n_periods is not None:
        n_periods = _positive_int(n_periods, "n_periods")
    m, p = records[0][0].shape[1], records[0][1].shape[1]
    n_lines = period // 2 + 1

    suu = np.zeros((n_lines, m, m), dtype=complex)
    syu = np.zeros((n_lines, p, m), dtype=complex)
    syy = np.zeros((n_lines, p))
    n_avg = 0
    u_np, y_np = [], []
    for i, (ur, yr) in enumerate(records):
        complete = ur.shape[0] // period
        n = complete - discard if n_periods is None else n_periods
        if n < 1 or discard + n > complete:
            raise IdentificationError(
                f"record {i} has {ur.shape[0]} samples = {complete} complete period(s) of "
                f"{period}; discarding {discard} and using "
                f"{'all the rest' if n_periods is None else n_periods} needs "
                f"{(discard + max(n, 1)) * period} samples: check period, lower discard_periods "
                "or n_periods, or record longer"
            )
        seg_u = ur[discard * period : (discard + n) * period].reshape(n, period, m)
        seg_y = yr[discard * period : (discard + n) * period].reshape(n, period, p)
        u_np.append(_nonperiodicity(seg_u))
        y_np.append(_nonperiodicity(seg_y))
        uf = np.fft.rfft(seg_u, axis=1)  # (n, L, m)
        yf = np.fft.rfft(seg_y, axis=1)
        suu += np.einsum("jla,jlb->lab", uf, uf.conj())
        syu += np.einsum("jla,jlb->lab", yf, uf.conj())
        syy += np.sum(np.abs(yf) ** 2, axis=0)
        n_avg += n

    power = np.real(np.einsum("laa->a", suu))  # total power per input channel
    dead = np.flatnonzero(power == 0.0)
    if dead.size:
        raise IdentificationError(
            f"input channel(s) {dead.tolist()} are identically zero in the analysed periods: "
            "nothing to estimate for them; check the input channels and discard_periods"
        )
    # Excitation is judged on unit-power inputs, so that input units do not matter.
    scale = 1.0 / np.sqrt(power)
    lam = np.linalg.eigvalsh(suu * scale[None, :, None] * scale[None, None, :])  # ascending
    top = float(lam[:, -1].max())
    excited = lam[:, 0] > excitation_tol * top
    if not excited.any():
        partial = lam[:, -1] > excitation_tol * top
        if m > 1 and partial.any():
            raise IdentificationError(
                f"no frequency line has all {m} inputs independently excited (the input spectrum "
                f"matrix Suu is singular at every line, {len(records)} record(s)): MIMO H1 = Syu "
                f"Suu^-1 needs at least {m} experiments (records) with independent excitation, "
                "e.g. a different random-phase multisine per experiment or one shaker at a time; "
                "the periods of one periodic record repeat the same spectrum and count once. "
                "Pass the experiments as a list of records, or use OKID for a single record"
            )
        raise IdentificationError(
            f"no frequency line is excited above excitation_tol={excitation_tol:g}: check the "
            "input and the period"
        )

    h = np.zeros((n_lines, p, m), dtype=complex)
    s_e = suu[excited]
    # H Suu = Syu  <=>  Suu^T H^T = Syu^T, solved per line.
    h[excited] = np.linalg.solve(
        s_e.transpose(0, 2, 1), syu[excited].transpose(0, 2, 1)
    ).transpose(0, 2, 1)
    coh = np.full((n_lines, p), np.nan)
    explained = np.real(np.einsum("lab,lab->la", h[excited], syu[excited].conj()))
    # Undefined where an output has no power (e.g. accelerance at 0 Hz): 0/0 in round-off.
    alive = syy[excited] > _NO_POWER * syy.max(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        coh[excited] = np.where(alive, explained / syy[excited], np.nan)

    u_nonper = float(np.nanmax(u_np)) if not np.all(np.isnan(u_np)) else float("nan")
    y_nonper = float(np.nanmax(y_np)) if not np.all(np.isnan(y_np)) else float("nan")
    if u_nonper > _NONPERIODIC_WARN:
        warnings.warn(
            f"the input is not periodic with period {period} samples (periods differ by up to "
            f"{u_nonper:.2g} relative): the H1 estimate leaks between lines. Check the period "
            "length; for non-periodic excitation use OKID",
            stacklevel=2,
        )
    return FrfEstimate(
        freqs_hz=np.arange(n_lines) / (period * dt),
        frf=h,
        excited=excited,
        coherence=coh,
        period=period,
        dt=dt,
        n_averages=n_avg,
        input_nonperiodicity=u_nonper,
        output_nonperiodicity=y_nonper,
    )


def markov_from_frf(
    freqs_hz: object,
    H: object,
    dt: float | None = None,
    n_markov: int | None = None,
    *,
    excited: object = None,
    band_hz: tuple[float, float] | None = None,
) -> FrfMarkov:
    """Markov parameters (for ERA) from a frequency response matrix given at uniform lines.

    Parameters
    ----------
    freqs_hz : (L,) frequency lines in Hz, uniformly spaced by ``df`` and on the grid ``k df``
        (normally ``0, df, ..., f_max``; lines missing below the first are zero-filled).
    H : (L, p, m) complex frequency response (e.g. accelerance from a hammer test, output units
        per input unit). One output and one input still need shape (L, 1, 1).
    dt : sampling interval of the result in seconds. Default ``1 / (2 f_max)``: the last line is
        taken as the Nyquist frequency. A smaller ``dt`` zero-pads above ``f_max`` (band-limited,
        finer time grid); a larger one ignores lines above ``1 / (2 dt)`` (they are dropped, not
        folded). ``1 / (df dt)`` must be an integer: the IFFT length ``P``. The Markov
        parameters scale with ``dt`` (a unit pulse held over ``dt`` carries the impulse ``dt``).
    n_markov : number of Markov parameters returned, at most ``P`` (default ``P``).
    excited : optional (L,) bool mask of lines that carry data; the others are zeroed.
    band_hz : optional ``(f_lo, f_hi)``: lines outside are zeroed (e.g. the excited band).

    Returns
    -------
    FrfMarkov
        ``markov = irfft(H, P)[:n_markov]`` on the full line grid ``0 .. 1/(2 dt)``, ``dt``,
        ``period = P`` (record length ``T = P dt = 1 / df``).

    Raises
    ------
    IdentificationError
        Non-uniform or off-grid lines, shape mismatch, non-finite values, ``dt`` inconsistent
        with ``df``, ``n_markov > P``.

    Notes
    -----
    Assumptions, and what they mean:

    - The result is the pulse response of the discrete-time system at interval ``dt`` whose
      frequency response at the lines is ``H``, periodized: ``h_P[k] = sum_j h[k + j P]`` with
      ``P = 1 / (df dt)``, i.e. the record length ``T = 1 / df`` sets the wrap-around (module
      notes). A 1 Hz line spacing is a 1 s record: modes that have not decayed within 1 s wrap.
    - ``H`` on the lines ``0 .. 1/(2 dt)`` must be the whole story: lines without data are zero
      (band-limiting, module notes), so measure from 0 Hz to the Nyquist frequency wherever
      possible. Only the real part of the 0 Hz and (even ``P``) Nyquist lines enters (a real
      sequence has real spectra there).
    - For ``H`` from a DFT ratio of sampled signals (an analyser's H1, :func:`h1_estimate`) the
      result is in the ZOH Markov convention of the sampled system. For a continuous-time
      ``H_c(i 2 pi f)`` (a modal model, or a hammer test's FRF) it is, to the extent ``H_c`` is
      negligible above ``1 / (2 dt)`` (else its tails alias), the impulse-invariant sequence
      ``h[k] = dt h_c(k dt)`` for ``k >= 1``, ``h[0] = D + dt h_c(0+) / 2``: the same poles
      ``exp(lambda dt)`` and mode shapes as the ZOH sequence, but each mode's participation is
      ``lambda dt / (1 - exp(-lambda dt))`` times the ZOH one (about ``1 + lambda dt / 2``).
      :func:`impulse_invariant_to_zoh` converts a realization identified from it.
    """
    f = np.asarray(freqs_hz, dtype=float) if _is_real(freqs_hz) else None
    if f is None or f.ndim != 1 or f.size < 2 or not np.all(np.isfinite(f)):
        raise IdentificationError(
            "freqs_hz must be a 1-D array of at least two finite real frequencies in Hz"
        )
    hh = np.asarray(H)
    if hh.ndim != 3 or hh.shape[0] != f.size:
        raise IdentificationError(
            f"H has shape {hh.shape} but {f.size} frequency lines were given: expected "
            f"({f.size}, outputs, inputs); reshape a single FRF to ({f.size}, 1, 1)"
        )
    try:
        hh = hh.astype(complex)
    except (TypeError, ValueError) as exc:
        raise IdentificationError(f"H is not numeric ({exc})") from exc
    bad = ~np.isfinite(hh)
    if bad.any():
        line = int(np.argwhere(bad)[0][0])
        raise IdentificationError(
            f"H has {int(bad.sum())} non-finite values (first at line {line}, {f[line]:g} Hz): "
            "repair or mask those lines (excited=...) before the inverse FFT"
        )
    df = (f[-1] - f[0]) / (f.size - 1)
    if not df > 0 or np.max(np.abs(np.diff(f) - df)) > _GRID_TOL * df:
        raise IdentificationError(
            "freqs_hz must be increasing and uniformly spaced (the inverse FFT needs a uniform "
            f"grid); spacing varies from {np.diff(f).min():g} to {np.diff(f).max():g} Hz: "
            "resample the FRF to uniform lines"
        )
    k0f = f[0] / df
    k0 = int(round(k0f))
    if k0 < 0 or abs(k0f - k0) > _GRID_TOL * max(1.0, abs(k0f)):
        raise IdentificationError(
            f"the first line {f[0]:g} Hz is not a non-negative multiple of the spacing {df:g} Hz: "
            "the lines must lie on the grid 0, df, 2 df, ... of the inverse FFT"
        )
    k_last = k0 + f.size - 1
    if dt is None:
        dt = 1.0 / (2.0 * f[-1])
        n_fft = 2 * k_last
    else:
        dt = _positive_float(dt, "dt")
        n_fft_f = 1.0 / (df * dt)
        n_fft = int(round(n_fft_f))
        if n_fft < 2 or abs(n_fft_f - n_fft) > _GRID_TOL * n_fft_f:
            near = 1.0 / (df * max(2, n_fft))
            raise IdentificationError(
                f"dt={dt:g} s does not fit the line spacing df={df:g} Hz: the IFFT length "
                f"1/(df dt) = {n_fft_f:.6g} must be an integer >= 2 (the record length 1/df must "
                f"be a whole number of samples), e.g. dt={near:.6g} s"
            )
    n_out = n_fft // 2 + 1
    if n_markov is None:
        n_markov = n_fft
    n_markov = _positive_int(n_markov, "n_markov")
    if n_markov > n_fft:
        raise IdentificationError(
            f"n_markov={n_markov} exceeds the IFFT length {n_fft} (= 1/(df dt)): the pulse "
            "response of a sampled FRF is periodic with that period; ask for at most that many"
        )

    mask = np.ones(f.size, dtype=bool)
    if excited is not None:
        ex = np.asarray(excited)
        if ex.shape != (f.size,) or ex.dtype != bool:
            raise IdentificationError(
                f"excited must be a bool array of shape ({f.size},), got {ex.dtype} {ex.shape}"
            )
        mask &= ex
    if band_hz is not None:
        lo, hi = (float(b) for b in band_hz)
        if not lo <= hi:
            raise IdentificationError(f"band_hz must be (f_lo, f_hi) with f_lo <= f_hi: {band_hz}")
        mask &= (f >= lo) & (f <= hi)

    lines = np.arange(k0, k_last + 1)
    keep = lines < n_out
    full = np.zeros((n_out,) + hh.shape[1:], dtype=complex)
    used = np.zeros(n_out, dtype=bool)
    full[lines[keep]] = np.where(mask[keep, None, None], hh[keep], 0.0)
    used[lines[keep]] = mask[keep]
    h_p = np.fft.irfft(full, n=n_fft, axis=0)
    return FrfMarkov(
        markov=h_p[:n_markov],
        dt=float(dt),
        period=n_fft,
        freqs_hz=np.arange(n_out) * df,
        frf=full,
        used=used,
        band_limited=not bool(used.all()),
    )


def _is_real(x: object) -> bool:
    try:
        return not np.iscomplexobj(np.asarray(x)) and np.asarray(x).dtype.kind in "biuf"
    except (TypeError, ValueError):
        return False


def markov_from_periodic(
    u: object,
    y: object = None,
    period: int | None = None,
    n_markov: int | None = None,
    *,
    n_periods: int | None = None,
    discard_periods: int = 0,
    dt: float = 1.0,
    excitation_tol: float = 1e-10,
    band_hz: tuple[float, float] | None = None,
    markov_dt: float | None = None,
) -> FrfMarkov:
    """Markov parameters from periodic-excitation records: H1 over periods, then inverse FFT.

    :func:`h1_estimate` followed by :func:`markov_from_frf` on its lines ``0 .. P/2`` with the
    unexcited lines zeroed. The result is the periodic pulse response ``h_P`` (exact for
    noise-free steady-state data excited at every line, e.g. periodic white noise), equal to the
    Markov parameters ``markov[0] = D``, ``markov[k] = C A^(k-1) B`` to within the wrap-around
    ``h[k + P] + ...`` (module notes). Parameters as for :func:`h1_estimate`, plus:

    n_markov : at most the IFFT length (default: all of it, ``period`` samples at ``dt``).
    band_hz : ``(f_lo, f_hi)``, lines outside are zeroed. Needed for measured data: input noise
        gives every line some power, so lines outside a multisine's band pass the
        ``excitation_tol`` test but carry only noise (F-16 GVT: coherence 0.3 outside 2-15 Hz).
    markov_dt : sampling interval of the result, a multiple of ``dt`` dividing the period (see
        ``dt`` of :func:`markov_from_frf`): lines above ``1 / (2 markov_dt)`` are dropped, which
        for a low band (2-15 Hz sampled at 400 Hz) gives far fewer, coarser Markov parameters.
    """
    est = h1_estimate(
        u,
        y,
        period,
        n_periods=n_periods,
        discard_periods=discard_periods,
        dt=dt,
        excitation_tol=excitation_tol,
    )
    out = markov_from_frf(
        est.freqs_hz,
        est.frf,
        est.dt if markov_dt is None else markov_dt,
        n_markov,
        excited=est.excited,
        band_hz=band_hz,
    )
    return dataclasses.replace(out, estimate=est)


def correct_wraparound(r: DiscreteRealization, period: int) -> DiscreteRealization:
    """Undo the wrap-around in a realization identified from a periodic pulse response.

    ERA on ``h_P[0 .. n]`` (``n < P``, full-band FRF) returns the exact ``A`` and ``C`` but
    ``B_P = (I - A^P)^(-1) B`` and ``D_P = D + C A^(P-1) B_P`` (module notes). This returns the
    realization with ``B = (I - A^P) B_P`` and ``D = D_P - C A^(P-1) B_P``: exact for exact data.

    Parameters
    ----------
    r : realization identified from the periodic pulse response (e.g. ``FrfMarkov.markov``).
    period : the wrap-around period ``P`` in samples (``FrfMarkov.period``).

    Notes
    -----
    Not valid for band-limited pulse responses (lines zero-filled), which are not sums of
    exponentials. The factor ``(I - A^P)`` is near identity for modes that decay within a period.
    """
    period = _positive_int(period, "period", 2)
    a_p1 = np.linalg.matrix_power(r.A, period - 1)
    a_p = r.A @ a_p1
    b = r.B - a_p @ r.B
    d = r.D - r.C @ a_p1 @ r.B
    return dataclasses.replace(r, B=b, D=d)


def impulse_invariant_to_zoh(r: DiscreteRealization) -> DiscreteRealization:
    """Convert a realization of impulse-invariant Markov parameters to the ZOH convention.

    An inverse FFT of a *continuous-time* FRF gives ``h[k] = dt C_c exp(A_c k dt) B_c``
    (``k >= 1``) and ``h[0] = D + dt C_c B_c / 2`` (see :func:`markov_from_frf`), so ERA returns
    ``A = exp(A_c dt)``, ``B_ii = dt A B_c`` and ``D_ii = D + C A^-1 B_ii / 2``. The ZOH
    convention the rest of the pipeline assumes has ``B = A_c^-1 (A - I) B_c``. With
    ``A_c dt = log A`` per mode (``lambda dt = log z``):

        B = V diag((1 - 1/z) / log z) V^-1 B_ii,     D = D_ii - C A^-1 B_ii / 2.

    Parameters
    ----------
    r : realization from impulse-invariant Markov parameters (A diagonalizable, no eigenvalue
        on the closed negative real axis or at 0: no pole at the Nyquist frequency).

    Returns
    -------
    DiscreteRealization with ``B`` and ``D`` replaced (A, C and dt unchanged).
    """
    z, v = np.linalg.eig(r.A)
    if np.any(np.abs(z) == 0) or np.any((np.abs(z.imag) <= 1e-12 * np.abs(z)) & (z.real < 0)):
        raise IdentificationError(
            "A has an eigenvalue at 0 or on the negative real axis (a pole at the Nyquist "
            "frequency): its continuous-time log is undefined; identify with a finer dt"
        )
    factor = (1.0 - 1.0 / z) / np.log(z)
    b = v @ (factor[:, None] * np.linalg.solve(v, r.B))
    if np.max(np.abs(b.imag)) > 1e-8 * max(np.max(np.abs(b)), np.finfo(float).tiny):
        raise IdentificationError(
            "the conversion to ZOH gave a complex input matrix: A is defective or not real; "
            "check the realization"
        )
    d = r.D - r.C @ np.linalg.solve(r.A, r.B) / 2.0
    return dataclasses.replace(r, B=b.real, D=d)
