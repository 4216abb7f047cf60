"""The run index of a sweep directory: one Parquet table, one row per run, rewritten atomically.

``DIR/index.parquet`` holds, per run: ``run_id``, ``index`` (its place in the sweep),
``replicate``, one column per swept key (named by the key, e.g. ``plant.stiffness_factor``),
``seed``, ``status``, ``health``, ``health_reasons`` (why a run is unhealthy, the reasons of its
``metrics.json`` joined by ``"; "``), ``attempts``, ``error`` (why a run is not complete),
``failure`` (a failed run's class: ``user_code``, ``bad_input`` or ``bug``), ``worker``,
``updated_utc`` and every scalar metric (lists and tables of metrics flattened, see
:func:`scalar_metrics`). A metric that is true or false (``estimator_consistent``) is a nullable
boolean column: null where a run has no verdict.

Statuses: ``pending`` (not run yet), ``running`` (claimed by the coordinator and in flight),
``complete`` (healthy or unhealthy), ``diverged`` (the run stopped early), ``failed`` (an
exception, or its worker died more often than allowed), ``interrupted`` (stopped by Ctrl-C). A row
left ``running`` by a killed coordinator is redone by the next call. The table is rewritten to a
temporary file and moved into place after every finished run, so a reader never sees a partial
index; at a thousand runs a rewrite takes milliseconds.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from flexlink.atomic import atomic_path
from flexlink.errors import ConfigurationError
from flexlink.results.folders import INDEX_FILE

__all__ = [
    "DONE_STATUSES",
    "FAILURE_CLASSES",
    "INDEX_FILE",
    "STATUS_COLUMNS",
    "health_reasons",
    "read_index",
    "scalar_metrics",
    "utc_now",
    "write_index",
]

"""Name of the run index in a sweep directory."""

DONE_STATUSES = ("complete", "diverged")
"""Statuses of a run that has its result (a rerun skips it)."""

STATUS_COLUMNS = ("run_id", "index", "replicate", "seed", "status", "health", "health_reasons",
                  "attempts", "error", "failure", "worker", "task_s", "updated_utc")  # fmt: skip
"""Columns of the index that are not swept keys or metrics."""

FAILURE_CLASSES = ("user_code", "bad_input", "bug")
"""Why a run failed, as the ``failure`` column of a sweep's index says it:

* ``user_code``: a user-supplied controller or estimator raised or returned an invalid value
  (:class:`~flexlink.errors.UserCodeError`);
* ``bad_input``: the run's settings cannot be run (any other
  :class:`~flexlink.errors.FlexlinkError`, or not enough memory);
* ``bug``: anything else, a bug in flexlink (or a worker that died under the run)."""


_SKIPPED = {"health", "health_reasons", "message", "status", "completed"}


def utc_now() -> str:
    """The current UTC time, ISO 8601 to the second."""
    return datetime.now(UTC).isoformat(timespec="seconds")


def health_reasons(metrics: Mapping[str, Any]) -> str:
    """The reasons of a run's health verdict (``health_reasons`` of its metrics), ``"; "``-joined.

    Parameters
    ----------
    metrics
        The content of a run's ``metrics.json``.

    Returns
    -------
    str
        The reasons in one line; ``""`` when there are none (or they are not text).
    """
    reasons = metrics.get("health_reasons") if isinstance(metrics, Mapping) else None
    if isinstance(reasons, str):
        reasons = [reasons]
    if not isinstance(reasons, (list, tuple)):
        return ""
    return "; ".join(" ".join(str(r).split()) for r in reasons if str(r).strip())


def scalar_metrics(metrics: Mapping[str, Any], prefix: str = "") -> dict[str, float | bool | None]:
    """Every numeric metric of a run as a flat ``name -> value`` table.

    A list becomes ``name_1, name_2, …`` (crank 1, 2 …) and a table ``name_key``; ``None``
    becomes NaN, except in a list or table of true/false values. A true/false metric
    (``estimator_consistent``) stays a bool, and its ``None`` (no verdict) stays ``None``, so the
    index has a nullable boolean column. Strings and the health verdict are left out (the index
    has its own columns).

    Parameters
    ----------
    metrics
        The content of a run's ``metrics.json``.
    prefix
        Prepended to every name (used for nested tables).

    Returns
    -------
    dict
        Flat metric names and values.
    """
    flat: dict[str, float | bool | None] = {}
    for key, value in metrics.items():
        if not prefix and key in _SKIPPED:
            continue
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(scalar_metrics(value, f"{name}_"))
        elif isinstance(value, (list, tuple)):
            if all(isinstance(v, (int, float)) or v is None for v in value):
                flags = any(isinstance(v, bool) for v in value)
                for i, v in enumerate(value, start=1):
                    flat[f"{name}_{i}"] = _scalar(v, flags)
        elif isinstance(value, bool) or (value is None and _is_flag(key)):
            flat[name] = value
        elif isinstance(value, (int, float)):
            flat[name] = _scalar(value, False)
        elif value is None:
            flat[name] = math.nan
    return flat


_FLAGS = ("estimator_consistent",)
"""Metrics that are true, false or null (no verdict)."""


def _is_flag(key: str) -> bool:
    return key in _FLAGS or key.endswith("_consistent")


def _scalar(value: Any, flags: bool) -> float | bool | None:
    if isinstance(value, bool):
        return value
    if value is None:
        return None if flags else math.nan
    try:
        return float(value)
    except OverflowError:  # an integer beyond float range
        return math.inf if value > 0 else -math.inf


def write_index(rows: Iterable[Mapping[str, Any]], path: Path) -> Path:
    """Write the index atomically (a temporary Parquet file, then ``os.replace``).

    Columns are the union of the rows' keys, in first-seen order; a missing value is null.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = list(rows)
    columns: dict[str, None] = {}
    for row in rows:
        columns.update(dict.fromkeys(row))
    data = {c: [row.get(c) for row in rows] for c in columns}
    table = pa.table({c: _column(v) for c, v in data.items()}) if rows else pa.table({})
    with atomic_path(path, suffix=".parquet") as tmp:
        pq.write_table(table, tmp)
    return path


def _column(values: list[Any]) -> Any:
    """One typed, nullable column: bool, int64, float64 (bools as 0 / 1 among numbers) or text."""
    import pyarrow as pa

    kinds = {type(v) for v in values if v is not None}
    if kinds <= {bool}:
        return pa.array(values, type=pa.bool_())
    if kinds == {int} and all(-(2**63) <= v < 2**63 for v in values if v is not None):
        return pa.array(values, type=pa.int64())
    if kinds <= {int, float, bool}:
        return pa.array([None if v is None else _scalar(v, False) for v in values],
                        type=pa.float64())  # fmt: skip
    if kinds <= {str}:
        return pa.array(values, type=pa.string())
    return pa.array([None if v is None else str(v) for v in values], type=pa.string())


def read_index(path: Path) -> list[dict[str, Any]]:
    """The rows of an index file (an empty list when there is none).

    Raises
    ------
    ConfigurationError
        If the file exists but is not a readable Parquet table.
    """
    if not path.is_file():
        return []
    import pyarrow.parquet as pq

    try:
        return pq.read_table(path).to_pylist()
    except (OSError, ValueError) as exc:
        raise ConfigurationError(f"{path}: not a readable run index ({exc})") from None
