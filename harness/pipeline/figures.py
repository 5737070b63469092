"""The report's figures (the paper's Figs. 2-5 for our structures, a MAC matrix, the Hankel
singular values / stabilization). Matplotlib with the Agg backend: no display needed."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import identification as idn  # noqa: E402
from harness.data.atomic import atomic_path  # noqa: E402


def _save(fig, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    plt.close(fig)
    return path


def damping_matrix(xi: np.ndarray, title: str, path: Path, vmax: float | None = None) -> Path:
    """A modal damping matrix as an image (the paper's Figs. 2 and 4)."""
    fig, ax = plt.subplots(figsize=(5.2, 4.4))
    v = vmax if vmax is not None else np.abs(xi).max()
    im = ax.imshow(xi, cmap="RdBu_r", vmin=-v, vmax=v)
    ax.set_title(title)
    ax.set_xlabel("mode")
    ax.set_ylabel("mode")
    fig.colorbar(im, ax=ax, label="Xi [rad/s]")
    return _save(fig, path)


def polar_mode(psi: np.ndarray, labels: list[str], title: str, path: Path) -> Path:
    """A complex mode shape on a polar plot, magnitude vs phase (the paper's Fig. 3)."""
    z = psi / psi[np.argmax(np.abs(psi))]
    fig = plt.figure(figsize=(4.8, 4.8))
    ax = fig.add_subplot(projection="polar")
    for zi in z:
        ax.plot([0, np.angle(zi)], [0, np.abs(zi)], color="tab:blue", lw=1.2)
    ax.plot(np.angle(z), np.abs(z), "o", color="tab:blue", ms=4)
    ax.set_title(title, pad=18)
    return _save(fig, path)


def mode_shapes(exact: np.ndarray, cbsi: np.ndarray, corrected: np.ndarray | None,
                labels: list[str], title: str, path: Path, units: str | None = None) -> Path:
    """Exact, CBSI and corrected real shape of one mode at the sensors (the paper's Fig. 5).

    ``units`` (of y, e.g. "m") goes on the axis label: each shape is scaled to unit norm,
    so the plotted numbers are dimensionless ratios of the sensors' y.
    """
    def unit(v: np.ndarray, ref: np.ndarray) -> np.ndarray:
        v = v / np.linalg.norm(v)
        return v * (1.0 if v @ ref >= 0 else -1.0)

    ref = exact / np.linalg.norm(exact)
    x = np.arange(exact.size)
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    ax.plot(x, ref, "k-o", label="exact", ms=4)
    ax.plot(x, unit(cbsi, ref), "--s", color="tab:orange", label="CBSI", ms=4)
    if corrected is not None:
        ax.plot(x, unit(corrected, ref), ":^", color="tab:green", label="corrected", ms=4)
    ax.set_xticks(x, labels, rotation=70, fontsize=7)
    ax.set_ylabel("normalized shape [-]" if units is None
                  else f"normalized shape (y in {units}, unit norm) [-]")
    ax.set_xlabel("sensor")
    ax.set_title(title)
    ax.legend()
    ax.grid(alpha=0.3)
    return _save(fig, path)


def mac_matrix(a: np.ndarray, b: np.ndarray, xlabel: str, ylabel: str, title: str,
               path: Path) -> Path:
    """MAC between two sets of shapes."""
    m = idn.mac(a, b)
    fig, ax = plt.subplots(figsize=(5.2, 4.4))
    im = ax.imshow(m, cmap="viridis", vmin=0, vmax=1, origin="lower")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    fig.colorbar(im, ax=ax, label="MAC")
    return _save(fig, path)


def stabilization(orders: list[int], freqs: list[np.ndarray], stable: list[np.ndarray],
                  singular_values: np.ndarray, title: str, path: Path,
                  f_max: float | None = None) -> Path:
    """Stabilization diagram (pole frequency vs model order) over the singular values."""
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 4.2), gridspec_kw={"width_ratios": [1, 2]})
    s = singular_values / singular_values[0]
    ax0.semilogy(np.arange(1, s.size + 1), s, ".-", ms=3)
    ax0.set_xlabel("index")
    ax0.set_ylabel("Hankel singular value / first [-]")
    ax0.grid(alpha=0.3)
    for order, f, ok in zip(orders, freqs, stable, strict=True):
        ax1.plot(f[~ok], np.full((~ok).sum(), order), "x", color="0.6", ms=3)
        ax1.plot(f[ok], np.full(ok.sum(), order), "o", color="tab:red", ms=3, mfc="none")
    ax1.set_xlabel("frequency [Hz]")
    ax1.set_ylabel("model order")
    if f_max:
        ax1.set_xlim(0, f_max)
    ax1.set_title("stable (o) / new or unstable (x) poles")
    fig.suptitle(title)
    return _save(fig, path)


def curves(x: np.ndarray, ys: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
           xlabel: str, ylabel: str, title: str, path: Path, logy: bool = True) -> Path:
    """Median with a spread band per series: ys[label] = (median, low, high)."""
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for label, (med, lo, hi) in ys.items():
        ax.plot(x, med, "o-", label=label)
        ax.fill_between(x, lo, hi, alpha=0.2)
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, path)
