"""Several result directories side by side: loading, checking, and their metrics in one table.

A *result directory* is what ``flexlink run`` / ``flexlink paper`` write with ``--out``: at least
``run.nc`` (the time series, :mod:`flexlink.results.closed_loop_io`) and ``metrics.json``. This
module loads such directories (:func:`load_run`), rebuilds the plant model a run was simulated
with from the settings stored in the file (:func:`plant_model`), and lays the metrics of several
runs out side by side (:func:`compare_metrics`): nested metrics are flattened to dotted names
(``controller_step_ms.median``) and per-joint lists to indexed ones (``joint_error_max_deg[1]``,
1-based like the joint names ``q1, q2``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from flexlink.atomic import check_path, exists, is_directory
from flexlink.dynamics import ERLSModel
from flexlink.dynamics.factory import model_from_settings
from flexlink.errors import ConfigurationError
from flexlink.results.closed_loop_io import (
    METRICS_FILE,
    RUN_FILE,
    planned_crank_angles,
    read_closed_loop,
    read_metrics,
)
from flexlink.results.manifest import check_finished
from flexlink.results.timeseries import erls_end_effector

__all__ = [
    "WORST_PREFIX",
    "ResultRun",
    "add_rows",
    "compare_metrics",
    "flatten_metrics",
    "format_value",
    "load_run",
    "load_runs",
    "plant_model",
    "reference_end_effector",
    "run_labels",
]

WORST_PREFIX = "worst over the sweep: "
"""Prefix of the rows a sweep adds to a comparison (the worst value of a metric over it)."""


@dataclass(frozen=True)
class ResultRun:
    """One loaded result directory.

    Attributes
    ----------
    path
        The directory.
    dataset
        The time series (``run.nc``), loaded into memory.
    metrics
        The metrics (``metrics.json``).
    settings
        The experiment settings stored in the dataset (empty when absent).
    """

    path: Path
    dataset: xr.Dataset
    metrics: dict[str, Any]
    settings: dict[str, Any]

    @property
    def name(self) -> str:
        """The experiment's name from its settings (``""`` when absent)."""
        return str(self.settings.get("name", ""))


def format_value(value: Any, digits: int = 4) -> str:
    """A metric value as text: ``digits`` significant digits, ``yes``/``no``, ``—`` if absent."""
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return f"{value:.{digits}g}" if np.isfinite(value) else str(value)
    return str(value)


def check_result_dir(path: str | os.PathLike[str]) -> Path:
    """Return ``path`` as a :class:`~pathlib.Path` if it is a result directory.

    Raises
    ------
    ConfigurationError
        If it does not exist, is not a directory, or lacks ``run.nc`` or ``metrics.json``.
    """
    p = check_path(path, "result directory")
    if not exists(p, "result directory"):
        raise ConfigurationError(f"result directory {str(p)!r} does not exist")
    if not is_directory(p, "result directory"):
        raise ConfigurationError(f"{str(p)!r} is not a directory")
    check_finished(p)
    missing = [name for name in (RUN_FILE, METRICS_FILE) if not (p / name).is_file()]
    if missing:
        raise ConfigurationError(
            f"{str(p)!r} is not a result directory: no {' or '.join(missing)} "
            "(write one with `flexlink run FILE --out DIR`)"
        )
    return p


def load_run(path: str | os.PathLike[str]) -> ResultRun:
    """Load one result directory (time series, metrics and settings).

    Parameters
    ----------
    path
        A directory written by ``flexlink run`` or ``flexlink paper``.

    Returns
    -------
    ResultRun
        The loaded run.

    Raises
    ------
    ConfigurationError
        If ``path`` is not a result directory or its files cannot be read.
    """
    p = check_result_dir(path)
    try:
        ds = read_closed_loop(p)
        metrics = read_metrics(p)
    except RecursionError:
        raise ConfigurationError(f"{str(p / METRICS_FILE)!r} nests too deeply") from None
    except UnicodeDecodeError:
        raise ConfigurationError(f"{str(p / METRICS_FILE)!r} is not UTF-8 text") from None
    except (OSError, ValueError, RuntimeError) as exc:  # RuntimeError: the NetCDF library's
        text = " ".join(str(exc).split())
        raise ConfigurationError(f"cannot read the results in {str(p)!r}: {text}") from None
    if not isinstance(metrics, dict):
        raise ConfigurationError(f"{str(p / METRICS_FILE)!r} does not hold a JSON object")
    if _depth(metrics) > MAX_METRICS_DEPTH:
        raise ConfigurationError(
            f"{str(p / METRICS_FILE)!r} nests lists or tables more than {MAX_METRICS_DEPTH} "
            "levels deep: not a run's metrics"
        )
    if "x_true" not in ds or "q_ref" not in ds:
        raise ConfigurationError(f"{str(p / RUN_FILE)!r} is not a closed-loop run (no x_true)")
    try:
        settings = json.loads(ds.attrs.get("settings", "{}"))
    except json.JSONDecodeError:
        settings = {}
    return ResultRun(p, ds, metrics, settings if isinstance(settings, dict) else {})


MAX_METRICS_DEPTH = 16
"""Deepest nesting of lists and tables a run's ``metrics.json`` may have."""


def _depth(value: Any) -> int:
    """How deeply lists and tables nest in ``value`` (0 for a scalar), without recursion."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        item, depth = stack.pop()
        children = (item.values() if isinstance(item, Mapping)
                    else item if isinstance(item, (list, tuple)) else None)  # fmt: skip
        if children is None:
            continue
        deepest = max(deepest, depth + 1)
        if deepest > MAX_METRICS_DEPTH:
            break
        stack.extend((child, depth + 1) for child in children)
    return deepest


def _completed(dataset: xr.Dataset) -> bool:
    """The ``completed`` attribute of a run's dataset (1 when absent or unreadable)."""
    value = dataset.attrs.get("completed", 1)
    try:
        return bool(int(value))
    except (TypeError, ValueError, OverflowError):
        return str(value).strip().lower() in ("true", "yes")


def load_runs(paths: Sequence[str | os.PathLike[str]]) -> list[ResultRun]:
    """Load several result directories (see :func:`load_run`), in the order given."""
    return [load_run(p) for p in paths]


def plant_model(run: ResultRun) -> ERLSModel:
    """Rebuild the plant model a run was simulated with from its stored settings.

    Uses the settings' ``plant`` table with every model key (mesh, parameter changes, payload),
    through the package's one model factory (:func:`flexlink.dynamics.factory.model_from_settings`),
    and checks that the rebuilt model has the
    recorded state names.

    Raises
    ------
    ConfigurationError
        If the settings lack a plant description or it does not match the recorded states.
    """
    model = model_from_settings(run.settings, "plant")
    recorded = [str(s) for s in run.dataset["state"].values]
    if recorded != list(model.state_names):
        raise ConfigurationError(
            f"{str(run.path)!r}: the plant rebuilt from the stored settings has "
            f"{model.n_x} states, the file records {len(recorded)} with other names"
        )
    return model


def reference_end_effector(model: ERLSModel, dataset: xr.Dataset) -> np.ndarray:
    """Planned end-effector positions (m), ``(N, 2)``: the ERLS at the planned crank angles."""
    q = planned_crank_angles(dataset).reshape(-1, model.n_q)
    return np.array([erls_end_effector(model, qk) for qk in q], dtype=float).reshape(-1, 2)


def flatten_metrics(metrics: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten nested metrics: dicts to ``a.b``, lists to ``a[1]``, ``a[2]`` (1-based).

    Parameters
    ----------
    metrics
        A metrics dict as written to ``metrics.json``.
    prefix
        Prepended to every name (used for the recursion).

    Returns
    -------
    dict
        Scalar values (numbers, strings, booleans or ``None``) by flat name, in the input order.
    """
    flat: dict[str, Any] = {}
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten_metrics(value, f"{name}."))
        elif isinstance(value, (list, tuple)):
            for i, item in enumerate(value):
                if isinstance(item, Mapping):
                    flat.update(flatten_metrics(item, f"{name}[{i + 1}]."))
                else:
                    flat[f"{name}[{i + 1}]"] = item
        else:
            flat[name] = value
    return flat


def run_labels(runs: Sequence[ResultRun]) -> list[str]:
    """Short unique column labels: the directory names, or their full paths where those clash."""
    names = [r.path.name or str(r.path) for r in runs]
    if len(set(names)) == len(names):
        return names
    return [str(r.path) for r in runs]


def compare_metrics(
    runs: Sequence[ResultRun], labels: Sequence[str] | None = None
) -> dict[str, Any]:
    """The metrics of several runs side by side.

    Parameters
    ----------
    runs
        The loaded runs (:func:`load_runs`).
    labels
        A column label per run (default: :func:`run_labels`).

    Returns
    -------
    dict
        ``{"runs": [{"label", "path", "name", "completed", "health"}, ...], "metrics":
        {flat_name: [value per run, ...]}}``; a metric a run does not have is ``None`` in its
        column. Metric names keep the order in which they first appear. ``health`` is the run's
        verdict (``healthy``, ``unhealthy``, or ``None``: not assessed).
    """
    flats = [flatten_metrics(r.metrics) for r in runs]
    names: list[str] = []
    for flat in flats:
        names.extend(n for n in flat if n not in names)
    labels = list(labels) if labels is not None else run_labels(runs)
    if len(set(labels)) != len(labels):
        labels = run_labels(runs)
    return {
        "runs": [
            {
                "label": label,
                "path": str(r.path),
                "name": r.name,
                "completed": _completed(r.dataset),
                "health": _health(r.metrics.get("health")),
            }
            for label, r in zip(labels, runs, strict=True)
        ],
        "metrics": {n: [flat.get(n) for flat in flats] for n in names},
    }


def _health(value: Any) -> str | None:
    """A run's verdict as text (``None``: not assessed, or not a verdict)."""
    return value if isinstance(value, str) and value else None


def add_rows(table: dict[str, Any], rows: Sequence[Mapping[str, Any]]) -> None:
    """Add rows to a :func:`compare_metrics` table: one mapping of name → value per run
    (``None`` in the columns of runs without a name), after the metrics."""
    names: list[str] = []
    for extra in rows:
        names.extend(n for n in extra if n not in names)
    for name in names:
        table["metrics"][name] = [extra.get(name) for extra in rows]
