"""Studies over experiments: sweeps and Monte Carlo on Dask, with results on disk as runs end."""

from flexlink.studies.spec import RunSpec, SweepSpec, load_sweep, shipped_sweeps
from flexlink.studies.sweep import SweepOutcome, run_sweep

__all__ = ["RunSpec", "SweepOutcome", "SweepSpec", "load_sweep", "run_sweep", "shipped_sweeps"]
