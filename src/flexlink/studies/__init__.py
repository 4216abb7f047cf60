"""Studies over experiments: sweeps and Monte Carlo on Dask, with results on disk as runs end.

The sweep engine (:func:`run_sweep`, :class:`SweepOutcome`) needs the ``studies`` extra
(``pip install 'flexlink[studies]'``: Dask, pyarrow, Optuna); it is imported on first use, so
that reading a sweep file, ``--set`` and ``flexlink compare`` work without it.
"""

from typing import Any

from flexlink.studies.spec import RunSpec, SweepSpec, load_sweep, shipped_sweeps

__all__ = ["RunSpec", "SweepOutcome", "SweepSpec", "load_sweep", "run_sweep", "shipped_sweeps"]


def __getattr__(name: str) -> Any:
    if name in ("SweepOutcome", "run_sweep"):
        from flexlink.studies import sweep

        return getattr(sweep, name)
    raise AttributeError(f"module 'flexlink.studies' has no attribute {name!r}")
