"""Figures of studies: a tuning's history, a sweep's metric against a swept key, and the
trade-off of tunings between nominal accuracy and robustness."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

from flexlink.plotting._save import save_png

__all__ = ["plot_robustness_tradeoff", "plot_sweep_metric", "plot_tuning_history"]


def plot_tuning_history(
    numbers: Sequence[int],
    values: Sequence[float | None],
    direction: str,
    objective: str,
    target: str | os.PathLike[str],
) -> Path:
    """Objective per trial (failed trials marked at the top) and the best so far, as a PNG.

    Parameters
    ----------
    numbers
        Trial numbers.
    values
        Objective values (``None`` for a failed trial).
    direction
        ``"minimize"`` or ``"maximize"``.
    objective
        The objective expression (the axis label).
    target
        The PNG file.
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 4.0), layout="constrained")
    ax = fig.add_subplot()
    ok = [(n, v) for n, v in zip(numbers, values, strict=True) if v is not None]
    failed = [n for n, v in zip(numbers, values, strict=True) if v is None]
    if ok:
        xs, ys = zip(*ok, strict=True)
        ax.plot(xs, ys, "o", color="#1565c0", label="trial")
        best, line = (math.inf if direction == "minimize" else -math.inf), []
        for y in ys:
            best = min(best, y) if direction == "minimize" else max(best, y)
            line.append(best)
        ax.step(xs, line, where="post", color="#2e7d32", label="best so far")
    if failed:
        top = max((v for _, v in ok), default=1.0)
        ax.plot(failed, [top] * len(failed), "x", color="#c62828", label="failed (diverged)")
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("trial")
    ax.set_ylabel(objective)
    ax.grid(alpha=0.3)
    if ok or failed:
        ax.legend()
    return save_png(fig, target, dpi=120)


def plot_sweep_metric(
    x: Sequence[float],
    y: Sequence[float],
    status: Sequence[str],
    xlabel: str,
    ylabel: str,
    target: str | os.PathLike[str],
    limit: float | None = None,
    log: bool = False,
) -> Path:
    """One marker per run of a sweep: a metric against a swept key, coloured by outcome.

    Runs that diverged or failed are drawn at the top (crosses); ``limit`` draws a dashed line,
    ``log`` a logarithmic metric axis. Returns the PNG written to ``target``.
    """
    from matplotlib.figure import Figure

    colours = {"complete": "#1565c0", "diverged": "#c62828", "failed": "#6a1b9a"}
    fig = Figure(figsize=(7.0, 4.0), layout="constrained")
    ax = fig.add_subplot()
    finite = [v for v, st in zip(y, status, strict=True)
              if st == "complete" and v is not None and math.isfinite(v)]  # fmt: skip
    top = max(finite, default=1.0) * (2.0 if log else 1.1)
    for outcome, colour in colours.items():
        pts = [(a, b if outcome == "complete" and b is not None and math.isfinite(b) else top)
               for a, b, s in zip(x, y, status, strict=True) if s == outcome]  # fmt: skip
        if pts:
            xs, ys = zip(*pts, strict=True)
            ax.plot(xs, ys, "o" if outcome == "complete" else "x", color=colour, label=outcome,
                    alpha=0.8)  # fmt: skip
    if limit is not None:
        ax.axhline(limit, color="#666", ls="--", lw=1, label="limit")
    if log:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    return save_png(fig, target, dpi=120)


def plot_robustness_tradeoff(
    names: Sequence[str],
    nominal: Sequence[float],
    held: Sequence[float],
    xlabel: str,
    ylabel: str,
    target: str | os.PathLike[str],
    limit: float | None = None,
    other: Sequence[float] | None = None,
    labels: tuple[str, str] = ("", ""),
) -> Path:
    """One labelled point per tuning: its nominal accuracy against how much of a set it holds.

    Parameters
    ----------
    names
        The tunings (point labels).
    nominal
        A nominal figure per tuning (x, e.g. the joint error on the nominal plant).
    held
        A robustness figure per tuning (y, e.g. the share of the set's runs within bounds, %).
    xlabel, ylabel
        Axis labels.
    target
        The PNG file.
    limit
        Draws a dashed vertical line at this nominal value (a bound), if given.
    other
        A second nominal figure per tuning (for example the joint error against the plan where
        ``nominal`` is against the crank reference), drawn as open circles joined to the first
        where the two differ.
    labels
        Legend entries of ``nominal`` and ``other`` (used with ``other``).
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 4.2), layout="constrained")
    ax = fig.add_subplot()
    ax.plot(nominal, held, "o", color="#1565c0", label=labels[0] if other is not None else None)
    if other is not None:
        ax.plot(other, held, "o", mfc="none", color="#c62828", label=labels[1])
        for x, x_other, y in zip(nominal, other, held, strict=True):
            if x_other != x:
                ax.plot([x, x_other], [y, y], color="#c62828", lw=0.6, alpha=0.6)
        ax.legend(loc="lower right", fontsize=8)
    placed: list[tuple[float, float]] = []
    span = (max(nominal) - min(nominal)) or 1.0
    for name, x, y in zip(names, nominal, held, strict=True):
        # labels of points that nearly coincide are stacked instead of overprinted
        near = sum(1 for a, b in placed if abs(a - x) < 0.15 * span and abs(b - y) < 4.0)
        placed.append((x, y))
        leader = {"arrowstyle": "-", "lw": 0.5, "color": "#888"} if near else None
        ax.annotate(name, (x, y), textcoords="offset points", xytext=(6, 4 - 13 * near),
                    arrowprops=leader, fontsize=8)  # fmt: skip
    if limit is not None:
        ax.axvline(limit, color="#666", ls="--", lw=1)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    return save_png(fig, target, dpi=120)
