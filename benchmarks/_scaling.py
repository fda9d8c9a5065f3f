"""Scaling curves shared by the benchmark modules: the fitted exponent and the log-log figure."""

from __future__ import annotations

from pathlib import Path

import numpy as np

FIGURES = Path(__file__).resolve().parents[1] / "docs" / "img" / "benchmarks"


def fitted_exponent(size: np.ndarray, seconds: np.ndarray) -> float:
    """Slope of log(seconds) against log(size), least squares.

    Parameters
    ----------
    size, seconds : array_like
        Work size and time of each point (at least two, all positive).

    Returns
    -------
    float
        The exponent ``k`` of ``seconds ~ size**k``.
    """
    x, y = np.asarray(size, dtype=float), np.asarray(seconds, dtype=float)
    if x.size < 2 or x.shape != y.shape or (x <= 0).any() or (y <= 0).any():
        raise ValueError("need at least two points with positive sizes and times")
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def loglog_figure(path: Path, series: dict[str, tuple[list[float], list[float]]], *, xlabel: str,
                  title: str, ylabel: str = "seconds") -> dict[str, float]:
    """Draw every series on one log-log axes, its fitted exponent in the legend; print and return them.

    Parameters
    ----------
    path : Path
        PNG to write (its folder is created).
    series : dict
        Label -> (sizes, seconds); a series with fewer than two points is drawn but not fitted.
    xlabel, title, ylabel : str
        Axis labels and the figure title.

    Returns
    -------
    dict
        Label -> fitted exponent.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    exponents: dict[str, float] = {}
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    for label, (size, sec) in series.items():
        name = label
        if len(size) >= 2:
            exponents[label] = fitted_exponent(np.array(size), np.array(sec))
            name = f"{label} (n^{exponents[label]:.2f})"
            print(f"exponent {label}: {exponents[label]:.3f} over {len(size)} points", flush=True)
        ax.loglog(size, sec, marker="o", label=name)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    print(f"wrote {path}", flush=True)
    return exponents
