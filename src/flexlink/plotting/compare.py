"""Overlay figure of several closed-loop runs (``flexlink compare``).

Three stacked panels against time, one colour per run:

* the joint errors against the plan (``joint_error`` of ``run.nc``: planned minus true crank
  angle, deg), one line style per joint;
* the norm of the end-effector error (planned ERLS end-effector minus the true one, mm);
* the penalised elastic displacements on the true plant (mm), one line style per output.

Given the worst values over sweeps (:meth:`flexlink.studies.compare.SweepColumn.rows`), a row of
bars below compares each run's nominal joint error against the plan, joint tracking error
against the crank reference, end-effector error and residual vibration with the worst over its
sweep (log scale).

The PNG is written atomically (temporary file in the same directory, then :func:`os.replace`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from flexlink.plotting._save import save_png
from flexlink.results.compare import (
    WORST_PREFIX,
    ResultRun,
    flatten_metrics,
    plant_model,
    reference_end_effector,
    run_labels,
)

__all__ = ["plot_comparison", "save_comparison"]

_STYLES = ("-", "--", ":", "-.")


_BARS = (
    ("joint error max vs plan [deg]", ("joint_error_max_deg[1]", "joint_error_max_deg[2]")),
    (
        "joint tracking error max vs crank reference [deg]",
        ("joint_tracking_error_max_deg[1]", "joint_tracking_error_max_deg[2]"),
    ),
    ("end-effector error max vs plan [mm]", ("cartesian_error_max_mm",)),
    ("residual vibration [mm]", ("residual_vibration_mm",)),
)
"""The bar panels (title, metrics: the largest is drawn) of nominal against worst over a sweep."""


def _largest(values: Sequence[Any]) -> float:
    """The largest finite number among ``values`` (NaN when none is; text and flags are none)."""
    numbers = [float(v) for v in values
               if isinstance(v, (int, float)) and not isinstance(v, bool)]  # fmt: skip
    finite = [v for v in numbers if np.isfinite(v)]
    return max(finite, default=np.nan)


def plot_comparison(
    runs: Sequence[ResultRun],
    labels: Sequence[str] | None = None,
    worst: Sequence[Mapping[str, Any]] | None = None,
) -> Figure:
    """Overlay the joint errors, end-effector errors and elastic displacements of ``runs``.

    Parameters
    ----------
    runs
        The loaded runs (:func:`flexlink.results.compare.load_runs`).
    labels
        Legend label per run (default: :func:`flexlink.results.compare.run_labels`).
    worst
        Per run, the rows its sweep adds to a comparison (empty for a run without one); with
        any, the bars of nominal against worst are drawn below.

    Returns
    -------
    matplotlib.figure.Figure
        The figure (close it with :func:`matplotlib.pyplot.close` when done).
    """
    labels = list(labels) if labels is not None else run_labels(runs)
    bars = worst is not None and any(worst)
    fig = plt.figure(figsize=(8.0, 11.0 if bars else 8.0), layout="constrained")
    n_bars = len(_BARS)
    bar_row = [f"b{i}" for i in range(n_bars)]
    rows = [["q"] * n_bars, ["c"] * n_bars, ["u"] * n_bars] + ([bar_row] if bars else [])
    axes = fig.subplot_mosaic(rows, height_ratios=[1, 1, 1, 1.1][: len(rows)])
    ax_q, ax_c, ax_u = axes["q"], axes["c"], axes["u"]
    ax_c.sharex(ax_q)
    ax_u.sharex(ax_q)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (run, label) in enumerate(zip(runs, labels, strict=True)):
        ds = run.dataset
        color = colors[i % len(colors)]
        t = np.asarray(ds["time"].values, dtype=float)
        err = np.degrees(np.asarray(ds["joint_error"].values, dtype=float))
        for j, joint in enumerate(ds["joint"].values):
            ax_q.plot(t, err[:, j], color=color, linestyle=_STYLES[j % len(_STYLES)],
                      label=f"{label}: {joint}")  # fmt: skip
        model = plant_model(run)
        planned = reference_end_effector(model, ds)
        true = np.asarray(ds["end_effector_true"].values, dtype=float)
        ax_c.plot(t, 1e3 * np.linalg.norm(planned - true, axis=1), color=color, label=label)
        z = np.asarray(ds["z_elastic_true"].values, dtype=float)
        for j, name in enumerate(ds["penalised"].values):
            ax_u.plot(t, 1e3 * z[:, j], color=color, linestyle=_STYLES[j % len(_STYLES)],
                      label=f"{label}: {name}")  # fmt: skip
    ax_q.set_ylabel("joint error vs plan [deg]")
    ax_c.set_ylabel("end-effector error ‖e_C‖ [mm]")
    ax_u.set_ylabel("elastic displacement [mm]")
    ax_u.set_xlabel("time [s]")
    ax_q.set_title("planned minus true crank angle, on the true plant")
    for ax in (ax_q, ax_c, ax_u):
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize="small")
    if bars:
        _draw_bars([axes[f"b{i}"] for i in range(n_bars)], runs, labels, worst, colors)
    return fig


def _draw_bars(axes, runs, labels, worst, colors) -> None:
    """Nominal (solid) against worst over the sweep (hatched) per run, one panel per metric."""
    x = np.arange(len(runs))
    for ax, (title, names) in zip(axes, _BARS, strict=True):
        for i, (run, extra) in enumerate(zip(runs, worst, strict=True)):
            flat = flatten_metrics(run.metrics)
            nominal = _largest([flat.get(n) for n in names])
            bad = _largest([extra.get(WORST_PREFIX + n) for n in names])
            color = colors[i % len(colors)]
            ax.bar(x[i] - 0.2, nominal, 0.4, color=color)
            ax.bar(x[i] + 0.2, bad, 0.4, color=color, alpha=0.45, hatch="//")
        ax.set_yscale("log")
        ax.set_title(title, fontsize="small")
        ax.set_xticks(x, labels, rotation=60, ha="right", fontsize="x-small")
        ax.grid(True, axis="y", alpha=0.3)
    axes[0].set_ylabel("nominal (solid) | worst over the sweep (hatched)", fontsize="x-small")


def save_comparison(
    runs: Sequence[ResultRun],
    out: str | os.PathLike[str],
    labels: Sequence[str] | None = None,
    dpi: int = 120,
    worst: Sequence[Mapping[str, Any]] | None = None,
) -> Path:
    """Write :func:`plot_comparison` of ``runs`` as a PNG to ``out``, atomically.

    Parameters
    ----------
    runs
        The loaded runs.
    out
        Target PNG file (its directory is created if missing).
    labels
        Legend label per run.
    dpi
        Resolution.
    worst
        Per run, the rows its sweep adds (see :func:`plot_comparison`).

    Returns
    -------
    pathlib.Path
        The file written.
    """
    target = Path(out)
    fig = plot_comparison(runs, labels, worst)
    return save_png(fig, target, dpi=dpi, close=True)
