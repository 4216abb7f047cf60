"""What a result directory holds: a run, a sweep or a tuning, told by the files that mark it.

Each command writes into a directory of its own kind (or a new one) and refuses the marker
files of the other kinds, ``force`` or not: a sweep's index and report are never replaced by a
run's files, nor a run's by a sweep's.
"""

from __future__ import annotations

from flexlink.results.closed_loop_io import METRICS_FILE, RUN_FILE
from flexlink.results.manifest import MANIFEST_FILE

__all__ = ["INDEX_FILE", "STUDY_FILE", "markers_of_other_kinds"]

INDEX_FILE = "index.parquet"
"""The run index of a sweep (one Parquet table)."""
STUDY_FILE = "study.db"
"""The Optuna study of a tuning (SQLite)."""

_KIND = {MANIFEST_FILE: "run", RUN_FILE: "run", METRICS_FILE: "run", INDEX_FILE: "sweep",
         STUDY_FILE: "tuning"}  # fmt: skip
_WHAT = {"run": "a run of `flexlink run`", "sweep": "a sweep of `flexlink sweep`",
         "tuning": "a tuning of `flexlink tune`"}  # fmt: skip


def markers_of_other_kinds(kind: str) -> dict[str, str]:
    """The files that mark a directory as another kind than ``kind``, and what each marks.

    Parameters
    ----------
    kind
        ``"run"``, ``"sweep"`` or ``"tuning"``: the directory the caller writes.

    Returns
    -------
    dict
        ``{file name: "a sweep of `flexlink sweep`", ...}``, in a fixed order.
    """
    return {name: _WHAT[k] for name, k in _KIND.items() if k != kind}
