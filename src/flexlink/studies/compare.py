"""A sweep of cases as one column of a comparison: its nominal run and its worst over the cases.

``flexlink compare`` lays runs side by side. Given the directory of a sweep with a ``nominal``
case (the robustness set), the column shows that case's first completed run, plus rows for the
whole sweep: the runs it lost (diverged or failed) and the worst value of every metric over its
completed runs (``summary.json`` → ``nominal_against_worst``) for the performance metrics
(:data:`WORST_METRICS`), under the run metrics' names.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flexlink.atomic import check_path, is_file
from flexlink.errors import ConfigurationError
from flexlink.results.compare import WORST_PREFIX
from flexlink.studies.aggregate import NOMINAL_CASE, SUMMARY_FILE
from flexlink.studies.index import INDEX_FILE, read_index

__all__ = ["WORST_METRICS", "WORST_PREFIX", "SweepColumn", "is_sweep_dir", "sweep_column"]

WORST_METRICS = (
    "joint_error_max_deg", "joint_error_rms_deg", "joint_tracking_error_max_deg",
    "joint_tracking_error_rms_deg", "reference_offset_max_deg", "cartesian_error_max_mm",
    "cartesian_error_rms_mm", "residual_vibration_mm", "torque_max_Nm", "torque_rate_max_Nm_s",
    "torque_saturated_fraction", "nis_mean",
)  # fmt: skip
"""The metrics (and their per-joint entries) whose worst over the sweep a comparison shows:
``joint_error_*`` against the planned joint trajectory, ``joint_tracking_error_*`` against the
reference the cranks are given."""


def _count(value: Any) -> int:
    """A count read from a summary: 0 unless it is a whole, non-negative number."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return 0
    return int(value) if value == value and 0 <= value < 2**63 else 0


def _number(value: Any) -> float | None:
    """A metric value read from a summary: the number, or ``None`` when it is none."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value)


def is_sweep_dir(path: str | Path, field: str = "result directory") -> bool:
    """Whether ``path`` holds a sweep (its index and summary).

    Raises
    ------
    OutputError
        If ``path`` cannot be used (too long, or no permission to look), naming ``field``.
    """
    p = check_path(path, field)
    return is_file(p / SUMMARY_FILE, field) and is_file(p / INDEX_FILE, field)


def _index_name(flat_name: str) -> str:
    """The index column of a flattened run-metric name (``a[1]`` → ``a_1``, ``a.b`` → ``a_b``)."""
    return flat_name.replace("[", "_").replace("]", "").replace(".", "_")


@dataclass(frozen=True)
class SweepColumn:
    """A sweep of cases read once: its nominal run directory and its summary."""

    run_dir: Path
    summary: Mapping[str, Any]

    def rows(self, flat_names: list[str]) -> dict[str, Any]:
        """The sweep's rows of a comparison: ``{"runs", "runs lost", "cases with lost runs",
        WORST_PREFIX + name: worst value}`` for the performance metrics among ``flat_names``
        (the flattened run-metric names of the comparison)."""
        table = self.summary["nominal_against_worst"]
        counts = self.summary.get("counts")
        counts = counts if isinstance(counts, Mapping) else {}
        worst = table.get("metrics")
        worst = worst if isinstance(worst, Mapping) else {}
        lost = table.get("cases_with_lost_runs")
        lost = [str(c) for c in lost] if isinstance(lost, list) else []
        rows: dict[str, Any] = {
            "runs": _count(self.summary.get("n_runs")),
            "runs lost": _count(counts.get("diverged", 0)) + _count(counts.get("failed", 0)),
            "cases with lost runs": ", ".join(lost) or "none",
        }
        for name in flat_names:
            if name.split("[")[0] not in WORST_METRICS:
                continue
            entry = worst.get(_index_name(name))
            if isinstance(entry, Mapping):
                rows[WORST_PREFIX + name] = _number(entry.get("worst"))
        return rows


def sweep_column(path: str | Path) -> SweepColumn:
    """Read a sweep of cases for a comparison (its summary and index, once).

    Parameters
    ----------
    path
        A directory written by ``flexlink sweep`` over ``[[sweep.case]]`` groups with a
        ``nominal`` case.

    Returns
    -------
    SweepColumn
        With the run directory of the first completed nominal run.

    Raises
    ------
    ConfigurationError
        If the summary is no JSON object of UTF-8 text, or the sweep has no ``nominal`` case
        or no completed nominal run.
    """
    p = Path(path)
    where = str(p / SUMMARY_FILE)
    try:
        summary = json.loads((p / SUMMARY_FILE).read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise ConfigurationError(f"{where!r} is not UTF-8 text: not a sweep's summary") from None
    except RecursionError:
        raise ConfigurationError(f"{where!r} nests too deeply: not a sweep's summary") from None
    except (OSError, json.JSONDecodeError) as exc:
        text = exc.strerror if isinstance(exc, OSError) else str(exc)
        raise ConfigurationError(f"cannot read {where!r}: {text}") from None
    if not isinstance(summary, dict):
        raise ConfigurationError(
            f"{where!r} holds a JSON {type(summary).__name__}, not an object: not a sweep's "
            "summary (rerun `flexlink sweep` to rewrite it)"
        )
    if not isinstance(summary.get("nominal_against_worst"), Mapping):
        raise ConfigurationError(
            f"{str(p)!r}: the sweep has no case named {NOMINAL_CASE!r} to compare (a sweep "
            "of [[sweep.case]] groups with a nominal case, such as robustness-set)"
        )
    nominal = [r for r in read_index(p / INDEX_FILE)
               if r.get("case") == NOMINAL_CASE and r.get("status") == "complete"
               and isinstance(r.get("run_id"), str)]  # fmt: skip
    if not nominal:
        raise ConfigurationError(f"{str(p)!r}: no completed run of the nominal case")
    return SweepColumn(p / "runs" / str(nominal[0]["run_id"]), summary)
