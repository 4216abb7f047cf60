"""A run and everything it carries: the experiment, the recorded signals, metrics and health.

``flexlink.run("paper", duration=0.2)`` or ``Experiment.load("paper").run()`` returns a
:class:`RunResult`: ``.metrics`` (with the health verdict), ``.dataset`` (labelled signals with
units, CF conventions), ``.plot(kind)``, ``.report(path)``, ``.save(directory)`` and an HTML
summary for notebooks.
"""

from __future__ import annotations

import html
import json
import os
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flexlink.errors import ConfigurationError, OutputError
from flexlink.experiments.metrics import run_metrics
from flexlink.experiments.protocol import BuiltExperiment
from flexlink.simulation.closed_loop import ClosedLoopResult

if TYPE_CHECKING:
    import xarray as xr
    from matplotlib.figure import Figure

__all__ = ["RunResult"]


def _path_argument(value: object, argument: str) -> Path:
    """``value`` as a path, or an error naming the Python ``argument``."""
    if not isinstance(value, (str, os.PathLike)) or not str(value):
        raise ConfigurationError(
            f"{argument} must be a file system path (a str or os.PathLike), got {value!r}"
        )
    return Path(value)


@dataclass
class RunResult:
    """One closed-loop run of an experiment.

    Attributes
    ----------
    experiment : Experiment
        The built experiment that ran (settings, models, trajectory):
        a :class:`flexlink.experiments.runner.Experiment`.
    record : ClosedLoopResult
        Every recorded signal, one row per sample.
    metrics : dict
        The performance figures on the true plant and the health verdict (JSON-ready).
    """

    experiment: BuiltExperiment
    record: ClosedLoopResult
    metrics: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_record(cls, experiment: BuiltExperiment, record: ClosedLoopResult) -> RunResult:
        """The result of ``record``, its metrics computed."""
        return cls(experiment, record, run_metrics(experiment, record))

    @property
    def completed(self) -> bool:
        """Whether the run reached its end (it did not diverge or stop early)."""
        return bool(self.record.completed)

    @property
    def health(self) -> str | None:
        """``"healthy"``, ``"unhealthy"`` (see :attr:`metrics` ``health_reasons``) or ``None``."""
        return self.metrics.get("health")

    @cached_property
    def dataset(self) -> xr.Dataset:
        """The recorded signals as a labelled xarray dataset (the content of ``run.nc``)."""
        from flexlink.results.closed_loop_io import closed_loop_dataset

        exp = self.experiment
        settings = exp.config.model_dump(mode="json")
        return closed_loop_dataset(self.record, exp.plant, exp.prediction, settings, self.metrics)

    def to_xarray(self) -> xr.Dataset:
        """The same as :attr:`dataset`."""
        return self.dataset

    def plot(self, kind: str = "joints") -> Figure:
        """One figure of the run: ``path``, ``joints``, ``elastic``, ``torques``,
        ``sensitivity`` or ``end_effector_error`` (the paper's Figs. 3a–5b)."""
        from flexlink.plotting.paper_figures import paper_figure

        exp = self.experiment
        return paper_figure(kind, self.record, exp.plant, exp.trajectory)

    def report(self, path: str | os.PathLike[str], force: bool = False) -> Path:
        """Write the self-contained HTML report of the run to ``path`` (atomically).

        Raises
        ------
        ConfigurationError
            If ``path`` is no path, or names an existing file and ``force`` is false.
        OutputError
            If it cannot be written.
        """
        from flexlink.atomic import write_text_atomic
        from flexlink.experiments.robustness import robustness_or_reason
        from flexlink.results.report import ROBUSTNESS_ATTR, report_html

        target = _path_argument(path, "path")
        try:
            exists = target.exists()
        except OSError as exc:  # a name too long
            raise OutputError(f"path {str(target)[:80]!r}: {exc.strerror}") from None
        if exists and not force:
            raise ConfigurationError(f"{target} already exists; pass force=True to overwrite it")
        dataset = self.dataset.copy()  # the summary is stored with the report's data, as a run's
        dataset.attrs[ROBUSTNESS_ATTR] = json.dumps(robustness_or_reason(self.experiment))
        page = report_html(dataset, self.metrics, source=self.experiment.config.name)
        return write_text_atomic(page, target)

    def save(
        self, directory: str | os.PathLike[str], force: bool = False, report: bool = True
    ) -> Path:
        """Write the run's directory as ``flexlink run --out`` does (manifest, files, metrics).

        With ``report``, the robustness summary it shows is computed and stored in ``run.nc``, as
        ``flexlink run --out`` does.

        Raises
        ------
        OutputError, ConfigurationError
            If the directory cannot be written, or holds an earlier run and ``force`` is false.
        """
        from flexlink.experiments.robustness import robustness_or_reason
        from flexlink.experiments.writer import save_record

        target = _path_argument(directory, "directory")
        robustness = robustness_or_reason(self.experiment) if report else None
        return save_record(target, self.record, self.experiment, self.metrics, force, report,
                           robustness)  # fmt: skip

    def summary(self) -> str:
        """The run's figures as a readable table, with units and targets (as ``flexlink run``)."""
        from flexlink.results.summary import summary_table

        return summary_table(self.metrics, self.experiment.config.limits.model_dump())

    def _repr_html_(self) -> str:
        from flexlink.results.summary import summary_rows

        rows = summary_rows(self.metrics, self.experiment.config.limits.model_dump())
        body = "".join(
            f"<tr><th style='text-align:left'>{html.escape(figure)}</th>"
            f"<td>{html.escape(value)}</td><td>{html.escape(target)}</td></tr>"
            for figure, value, target in rows
        )
        name = html.escape(self.experiment.config.name)
        return f"<table><caption>flexlink run of {name}</caption>{body}</table>"

    def __repr__(self) -> str:
        m = self.metrics
        return (
            f"RunResult({self.experiment.config.name!r}, status={m.get('status')!r}, "
            f"health={m.get('health')!r}, joint_error_max_deg={m.get('joint_error_max_deg')}, "
            f"joint_tracking_error_max_deg={m.get('joint_tracking_error_max_deg')})"
        )
