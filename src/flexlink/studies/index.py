"""The run index of a sweep directory: one Parquet table, one row per run, rewritten atomically.

``DIR/index.parquet`` holds, per run: ``run_id``, ``index`` (its place in the sweep),
``replicate``, one column per swept key (named by the key, e.g. ``plant.stiffness_factor``),
``seed``, ``status``, ``health``, ``attempts``, ``error``, ``worker``, ``updated_utc`` and every
scalar metric (lists and tables of metrics flattened, see :func:`scalar_metrics`).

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

__all__ = [
    "DONE_STATUSES",
    "INDEX_FILE",
    "STATUS_COLUMNS",
    "read_index",
    "scalar_metrics",
    "utc_now",
    "write_index",
]

INDEX_FILE = "index.parquet"
"""Name of the run index in a sweep directory."""

DONE_STATUSES = ("complete", "diverged")
"""Statuses of a run that has its result (a rerun skips it)."""

STATUS_COLUMNS = ("run_id", "index", "replicate", "seed", "status", "health", "attempts",
                  "error", "worker", "task_s", "updated_utc")  # fmt: skip
"""Columns of the index that are not swept keys or metrics."""

_SKIPPED = {"health", "health_reasons", "message", "status", "completed"}


def utc_now() -> str:
    """The current UTC time, ISO 8601 to the second."""
    return datetime.now(UTC).isoformat(timespec="seconds")


def scalar_metrics(metrics: Mapping[str, Any], prefix: str = "") -> dict[str, float]:
    """Every numeric metric of a run as a flat ``name -> float`` table.

    A list becomes ``name_1, name_2, …`` (crank 1, 2 …) and a table ``name_key``; ``None``
    becomes NaN. Strings and the health verdict are left out (the index has its own columns).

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
    flat: dict[str, float] = {}
    for key, value in metrics.items():
        if not prefix and key in _SKIPPED:
            continue
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(scalar_metrics(value, f"{name}_"))
        elif isinstance(value, (list, tuple)):
            if all(isinstance(v, (int, float)) or v is None for v in value):
                for i, v in enumerate(value, start=1):
                    flat[f"{name}_{i}"] = math.nan if v is None else float(v)
        elif isinstance(value, (bool, int, float)):
            flat[name] = float(value)
        elif value is None:
            flat[name] = math.nan
    return flat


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
    import pyarrow as pa

    kinds = {type(v) for v in values if v is not None}
    if kinds <= {int, float} and float in kinds:
        return pa.array([None if v is None else float(v) for v in values], type=pa.float64())
    if kinds == {int}:
        return pa.array(values, type=pa.int64())
    if kinds <= {bool}:
        return pa.array(values, type=pa.bool_())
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
