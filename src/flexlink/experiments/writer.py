"""The one writer of a run directory, which never claims more than the directory holds.

Order of work of :class:`RunWriter` (both ``flexlink run --out`` through
:func:`flexlink.experiments.output.run_into` and :meth:`RunResult.save
<flexlink.experiments.result.RunResult.save>` go through it):

1. :meth:`~RunWriter.start`: ``manifest.json`` is written with status ``running``;
2. :meth:`~RunWriter.clear`: the outputs of an earlier run are removed (``force`` replaces them);
3. :meth:`~RunWriter.write_files`: ``run.nc`` (with the robustness summary the report shows,
   when given), the figures and ``report.html`` are written, each atomically, then
   ``metrics.json``: so a ``metrics.json`` saying ``completed: true`` exists only beside every
   other file;
4. :meth:`~RunWriter.finish`: the manifest is replaced with the final status, the health verdict
   and the files written; :meth:`~RunWriter.fail` instead, best effort, when the run or the
   writing ended without its results.

A SIGKILL leaves the manifest at ``running``, which every reader takes as a partial directory.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from contextlib import suppress
from pathlib import Path
from typing import Any

from flexlink.atomic import check_writable_directory
from flexlink.errors import (
    EXIT_DIVERGED,
    EXIT_UNHEALTHY,
    ConfigurationError,
    FlexlinkError,
    OutputError,
)
from flexlink.experiments.protocol import BuiltExperiment
from flexlink.results.closed_loop_io import (
    METRICS_FILE,
    RUN_FILE,
    closed_loop_dataset,
    write_metrics,
)
from flexlink.results.folders import markers_of_other_kinds
from flexlink.results.manifest import MANIFEST_FILE, read_manifest, write_manifest
from flexlink.results.report import REPORT_FILE, ROBUSTNESS_ATTR
from flexlink.simulation.closed_loop import ClosedLoopResult

__all__ = [
    "REPORT_FILE",
    "RunWriter",
    "check_output_dir",
    "exit_code",
    "run_outputs",
    "save_record",
]


def run_outputs() -> tuple[str, ...]:
    """Every file a run writes into its directory, the manifest last."""
    from flexlink.plotting.paper_figures import FIGURE_FILES

    return (RUN_FILE, *FIGURE_FILES.values(), REPORT_FILE, METRICS_FILE, MANIFEST_FILE)


def check_output_dir(
    out: Path, force: bool, option: str = "--out", force_name: str = "--force"
) -> None:
    """Fail unless ``out`` can receive a run: writable, and no earlier run unless ``force``.

    ``option`` and ``force_name`` are what the errors call the directory and the overwrite
    switch: the command line's flags, or a Python function's arguments.

    Raises
    ------
    OutputError
        If the directory cannot be written there.
    ConfigurationError
        If it holds an earlier run's files and ``force`` is false.
    """
    check_writable_directory(out, option)
    for name, what in markers_of_other_kinds("run").items():
        if (out / name).exists():  # its report.html is the study's: never replaced by a run's
            raise ConfigurationError(
                f"{option} {str(out)!r} holds {what} ({name}); write the run to another directory"
            )
    existing = [str(out / name) for name in run_outputs() if (out / name).exists()]
    if existing and not force:
        raise ConfigurationError(
            f"{', '.join(existing)} already exist(s); pass {force_name} to overwrite"
        )


def exit_code(status: str, health: str | None) -> int:
    """The exit code of a run that ended with ``status`` and the verdict ``health``."""
    if status == "incomplete":
        return EXIT_DIVERGED
    return EXIT_UNHEALTHY if health == "unhealthy" else 0


class RunWriter:
    """Writes one run's directory ``out`` in the order of the module's docstring.

    Parameters
    ----------
    out
        The directory (checked beforehand with :func:`check_output_dir`).
    experiment
        The experiment's name, recorded in the manifest.
    """

    def __init__(self, out: Path, experiment: str) -> None:
        self.out = out
        self.common = {"experiment": experiment}

    def present(self) -> list[str]:
        """The run's files that exist in the directory (the manifest aside)."""
        return [name for name in run_outputs()[:-1] if (self.out / name).is_file()]

    def start(self) -> None:
        """Create the directory and write the manifest with status ``running``."""
        self.out.mkdir(parents=True, exist_ok=True)
        write_manifest(self.out, "running", **self.common)

    def clear(self) -> None:
        """Remove the outputs of an earlier run (its manifest's files and the known names).

        Raises
        ------
        OutputError
            If one cannot be removed.
        """
        try:
            old = read_manifest(self.out) or {}
        except ConfigurationError:
            old = {}
        listed = [n for n in old.get("files", []) if isinstance(n, str) and "/" not in n]
        for name in {*listed, *run_outputs()[:-1]}:
            try:
                (self.out / name).unlink(missing_ok=True)
            except OSError as exc:
                raise OutputError(
                    f"cannot remove {str(self.out / name)!r}: {exc.strerror}"
                ) from None

    def write_files(
        self,
        record: ClosedLoopResult,
        experiment: BuiltExperiment,
        metrics: dict[str, Any],
        report: bool = True,
        figures: bool = True,
        robustness: Mapping[str, Any] | None = None,
    ) -> None:
        """``run.nc``, the figures, the report, and ``metrics.json`` last, each atomically.

        Parameters
        ----------
        record
            The recorded run.
        experiment
            The experiment that ran (its settings, models and trajectory).
        metrics
            Its metrics and health verdict.
        report
            Write ``report.html`` too.
        figures
            Write the paper's figures too.
        robustness
            The robustness summary the report shows, stored in ``run.nc``
            (:data:`~flexlink.results.report.ROBUSTNESS_ATTR`); ``None``: not stored.
        """
        from flexlink.plotting.paper_figures import paper_figures
        from flexlink.results.report import build_report
        from flexlink.results.timeseries import write_dataset

        exp = experiment
        settings = exp.config.model_dump(mode="json")
        ds = closed_loop_dataset(record, exp.plant, exp.prediction, settings, metrics)
        if robustness is not None:
            ds.attrs[ROBUSTNESS_ATTR] = json.dumps(robustness)
        write_dataset(ds, self.out / RUN_FILE)
        if figures:
            paper_figures(record, exp.plant, exp.trajectory, self.out)
        if report:
            build_report(self.out)
        write_metrics(metrics, self.out)

    def finish(self, status: str, reason: str, code: int, **fields: Any) -> list[str]:
        """Replace the manifest with the final ``status``, ``reason``, exit ``code``, further
        ``fields`` (the health verdict) and the files present; returns those files."""
        files = self.present()
        write_manifest(self.out, status, reason, files, **fields, exit_code=code, **self.common)
        return files

    def fail(self, status: str, reason: str, code: int = 2) -> None:
        """Best effort: the manifest of a run that ends without its results (else: "running")."""
        with suppress(FlexlinkError):
            write_manifest(self.out, status, reason, self.present(), exit_code=code,
                           **self.common)  # fmt: skip


def save_record(
    out: Path,
    record: ClosedLoopResult,
    experiment: BuiltExperiment,
    metrics: dict[str, Any],
    force: bool = False,
    report: bool = True,
    robustness: Mapping[str, Any] | None = None,
) -> Path:
    """Write the directory of a finished run (arguments as :meth:`RunWriter.write_files`);
    returns ``out``.

    Raises
    ------
    OutputError, ConfigurationError
        If the directory cannot be written, or holds an earlier run and ``force`` is false.
    """
    check_output_dir(out, force, "directory", "force=True")
    writer = RunWriter(out, experiment.config.name)
    writer.start()
    try:
        writer.clear()
        writer.write_files(record, experiment, metrics, report, True, robustness)
    except Exception as exc:
        reason = str(exc) if isinstance(exc, FlexlinkError) else f"{type(exc).__name__}: {exc}"
        writer.fail("failed", reason)
        raise
    status = metrics.get("status", "complete")
    health = metrics.get("health")
    reason = (
        record.message if status != "complete" else "; ".join(metrics.get("health_reasons", []))
    )
    writer.finish(status, reason, exit_code(status, health), health=health)
    return out
