"""The aggregate outputs of a sweep directory: ``sweep.nc`` and ``summary.json``, from the index.

``sweep.nc`` holds every run of the sweep along one ``run`` dimension: ``run_id``, the swept keys
(named as in the sweep file, e.g. ``plant.stiffness_factor``), ``seed``, ``replicate``,
``status`` and ``health`` are coordinates, every scalar metric is a variable (NaN where a run has
no value). ``summary.json`` counts the runs per outcome (``completed``, ``healthy``,
``unhealthy``, ``diverged``, ``failed`` and, per class, ``failed_user_code``, ``failed_bad_input``,
``failed_bug``, then ``interrupted``, ``pending``), says why each run that is not healthy is
not (``reasons``: its run id, outcome and the reasons of its verdict or its error, for the first
:data:`MAX_REASONS` of them) and gives min, median, p95 and max per metric over the completed
runs (diverged runs stop early; their metrics would mix horizons). A
sweep with ``[[sweep.case]]`` groups also gets, per case, its outcome counts and the worst value
of every metric over its completed runs (``cases``); with a case named ``nominal``, per metric
the nominal value against the worst over all cases, and the cases that lost a run
(``nominal_against_worst``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flexlink.atomic import write_text_atomic
from flexlink.studies.index import FAILURE_CLASSES, STATUS_COLUMNS
from flexlink.studies.spec import CASE_AXIS

__all__ = [
    "MAX_REASONS",
    "NOMINAL_CASE",
    "SUMMARY_FILE",
    "SWEEP_FILE",
    "metric_columns",
    "outcome",
    "summarize",
    "sweep_dataset",
    "why",
    "write_aggregates",
]

SWEEP_FILE = "sweep.nc"
"""Name of the sweep's dataset in its directory."""
SUMMARY_FILE = "summary.json"
"""Name of the sweep's summary in its directory."""

_IGNORED = {"task_s"}
MAX_REASONS = 200
"""Runs whose reasons ``summary.json`` lists (the index has every run's)."""
NOMINAL_CASE = "nominal"
"""The case a sweep of cases compares every other case with."""


def metric_columns(rows: Sequence[Mapping[str, Any]], axes: Sequence[str]) -> list[str]:
    """The scalar metric columns of the index rows, in first-seen order."""
    skip = {*STATUS_COLUMNS, *axes}
    names: dict[str, None] = {}
    for row in rows:
        names.update((k, None) for k in row if k not in skip)
    return list(names)


def _floats(rows: Sequence[Mapping[str, Any]], name: str) -> np.ndarray:
    values = []
    for row in rows:
        v = row.get(name)
        values.append(float(v) if isinstance(v, (int, float)) and v is not None else math.nan)
    return np.array(values, dtype=float)


def summarize(rows: Sequence[Mapping[str, Any]], axes: Sequence[str]) -> dict[str, Any]:
    """The counts per outcome and min / median / p95 / max per metric over completed runs.

    Parameters
    ----------
    rows
        The index rows.
    axes
        The swept keys.

    Returns
    -------
    dict
        ``n_runs``, ``counts``, ``reasons`` and ``metrics``
        (``name -> {n, min, median, p95, max}``).
    """
    summary = {"n_runs": len(rows), "axes": list(axes), "counts": _counts(rows),
               "reasons": _reasons(rows), "metrics": _statistics(rows, axes)}  # fmt: skip
    if CASE_AXIS in axes:
        summary["cases"] = _per_case(rows, axes)
        if NOMINAL_CASE in summary["cases"]:
            summary["nominal_against_worst"] = _nominal_against_worst(summary["cases"])
    return summary


def outcome(row: Mapping[str, Any]) -> str:
    """A row's outcome: ``healthy``, ``unhealthy``, ``diverged``, ``failed``, ``interrupted``
    or ``pending``."""
    status = str(row.get("status"))
    if status == "complete":
        return "unhealthy" if row.get("health") == "unhealthy" else "healthy"
    return "pending" if status == "running" else status


def why(row: Mapping[str, Any]) -> str:
    """Why a run is not healthy, in one line: its health reasons, or its error (``""``)."""
    if outcome(row) == "unhealthy":
        return str(row.get("health_reasons") or "") or "unhealthy (no reason recorded)"
    return str(row.get("error") or "")


def _reasons(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    chosen = [r for r in rows if outcome(r) in ("unhealthy", "diverged", "failed")]
    return [{"run_id": r.get("run_id"), "outcome": outcome(r), "why": why(r),
             **({"failure": r.get("failure")} if outcome(r) == "failed" else {})}
            for r in chosen[:MAX_REASONS]]  # fmt: skip


def _counts(rows: Sequence[Mapping[str, Any]]) -> dict[str, int]:
    status = [r.get("status") for r in rows]
    failed = [r for r in rows if r.get("status") == "failed"]
    by_class = {f"failed_{c}": sum(1 for r in failed if (r.get("failure") or "bug") == c)
                for c in FAILURE_CLASSES}  # fmt: skip
    return {
        "completed": status.count("complete"),
        "healthy": sum(
            1 for r in rows if r.get("status") == "complete" and r.get("health") == "healthy"
        ),
        "unhealthy": sum(
            1 for r in rows if r.get("status") == "complete" and r.get("health") == "unhealthy"
        ),
        "diverged": status.count("diverged"),
        "failed": status.count("failed"),
        **by_class,
        "interrupted": status.count("interrupted"),
        "pending": status.count("pending") + status.count("running"),
    }


def _statistics(rows: Sequence[Mapping[str, Any]], axes: Sequence[str]) -> dict[str, Any]:
    completed = [r for r in rows if r.get("status") == "complete"]
    metrics: dict[str, Any] = {}
    for name in metric_columns(rows, axes):
        values = _floats(completed, name)
        values = values[np.isfinite(values)]
        if values.size == 0:
            metrics[name] = {"n": 0, "min": None, "median": None, "p95": None, "max": None}
            continue
        metrics[name] = {
            "n": int(values.size),
            "min": float(values.min()),
            "median": float(np.median(values)),
            "p95": float(np.percentile(values, 95)),
            "max": float(values.max()),
        }
    return metrics


def _nominal_against_worst(cases: Mapping[str, Any]) -> dict[str, Any]:
    """Per metric: the nominal case's worst value, the worst over every case, and that case."""
    table = {}
    for metric, nominal in cases[NOMINAL_CASE]["worst"].items():
        worst, where = nominal, NOMINAL_CASE
        for name, case in cases.items():
            value = case["worst"].get(metric)
            if value is not None and (worst is None or value > worst):
                worst, where = value, name
        table[metric] = {"nominal": nominal, "worst": worst, "worst_case": where}
    lost = [name for name, case in cases.items()
            if case["counts"]["diverged"] + case["counts"]["failed"] > 0]  # fmt: skip
    return {"metrics": table, "cases_with_lost_runs": lost}


def _per_case(rows: Sequence[Mapping[str, Any]], axes: Sequence[str]) -> dict[str, Any]:
    """Per case, in sweep order: outcome counts and each metric's worst (largest) value."""
    names = list(dict.fromkeys(str(r.get(CASE_AXIS)) for r in rows))
    cases = {}
    for name in names:
        chosen = [r for r in rows if str(r.get(CASE_AXIS)) == name]
        worst = {m: s["max"] for m, s in _statistics(chosen, axes).items()}
        cases[name] = {"counts": _counts(chosen), "worst": worst}
    return cases


def _coordinate(values: list[Any]) -> np.ndarray:
    if all(isinstance(v, bool) for v in values if v is not None):
        return np.array(["" if v is None else str(v) for v in values], dtype=object)
    if all(isinstance(v, (int, float)) for v in values if v is not None):
        return np.array([math.nan if v is None else float(v) for v in values])
    return np.array(["" if v is None else str(v) for v in values], dtype=object)


def sweep_dataset(rows: Sequence[Mapping[str, Any]], axes: Sequence[str]) -> Any:
    """The index as an :class:`xarray.Dataset` over ``run`` (layout in the module doc)."""
    import xarray as xr

    coords: dict[str, Any] = {
        "run_id": ("run", np.array([r["run_id"] for r in rows], dtype=object))
    }
    for key in (*axes, "seed", "replicate"):
        if key not in coords:
            coords[key] = ("run", _coordinate([r.get(key) for r in rows]))
    for key in ("status", "health", "health_reasons", "error", "failure"):
        coords[key] = ("run", np.array([str(r.get(key) or "") for r in rows], dtype=object))
    data = {name: ("run", _floats(rows, name)) for name in metric_columns(rows, axes)
            if name not in _IGNORED}  # fmt: skip
    ds = xr.Dataset(data, coords=coords)
    ds.attrs["axes"] = json.dumps(list(axes))
    ds.attrs["description"] = "flexlink sweep: one entry per run; metrics NaN where a run has none"
    return ds


def write_aggregates(
    out: Path, rows: Sequence[Mapping[str, Any]], axes: Sequence[str]
) -> dict[str, Any]:
    """Write ``sweep.nc`` and ``summary.json`` into ``out`` (the HTML sweep report of
    :func:`flexlink.studies.report.write_sweep_report` reads the summary returned).

    Returns
    -------
    dict
        The summary.
    """
    from flexlink.results.timeseries import write_dataset

    summary = summarize(rows, axes)
    write_dataset(sweep_dataset(rows, axes), out / SWEEP_FILE)
    write_text_atomic(json.dumps(summary, indent=2) + "\n", out / SUMMARY_FILE)
    return summary
