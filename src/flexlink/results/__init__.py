"""Results: labelled time series of runs with their metadata, and their files."""

from flexlink.results.timeseries import (
    open_loop_dataset,
    read_dataset,
    write_dataset,
)

__all__ = ["open_loop_dataset", "read_dataset", "write_dataset"]
