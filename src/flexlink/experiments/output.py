"""Run an experiment into a result directory that never claims more than it holds.

Order of work (:func:`run_into`):

1. the experiment file is validated and the output directory probed before anything runs;
2. ``manifest.json`` is written with status ``running`` (and the outputs of an earlier run are
   removed when ``--force`` replaces them);
3. the closed loop runs; a SIGINT or SIGTERM ends it at the next sample, marked interrupted;
4. ``run.nc``, the figures and ``report.html`` are written, each atomically, then
   ``metrics.json``: so a ``metrics.json`` saying ``completed: true`` exists only beside every
   other file;
5. the manifest is replaced with the final status, the health verdict and the files written.

A signal or a write failure during step 4 stops the writing; the manifest then says
``interrupted`` or ``failed`` and lists the files that exist. A SIGKILL leaves the manifest at
``running``, which every reader takes as a partial directory.

Exit codes of :class:`RunOutcome` (:mod:`flexlink.errors`): 0 complete and healthy; 3 complete
but unhealthy (a ``[limits]`` check failed); 4 the run stopped early (diverged); 128 + signal
number (130 SIGINT, 143 SIGTERM) interrupted. Bad input and unwritable outputs raise the
project's errors (exit 2); a failing user-supplied controller or estimator raises
:class:`~flexlink.errors.UserCodeError` (exit 5).
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import suppress
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flexlink.atomic import check_writable_directory
from flexlink.errors import (
    EXIT_BAD_INPUT,
    EXIT_BUG,
    EXIT_DIVERGED,
    EXIT_UNHEALTHY,
    EXIT_USER_CODE,
    ConfigurationError,
    FlexlinkError,
    OutputError,
    UserCodeError,
)
from flexlink.experiments.config import ExperimentConfig
from flexlink.experiments.metrics import run_metrics
from flexlink.experiments.runner import build_experiment
from flexlink.interrupts import Interrupted, InterruptGuard
from flexlink.results.closed_loop_io import (
    METRICS_FILE,
    RUN_FILE,
    closed_loop_dataset,
    write_metrics,
)
from flexlink.results.manifest import MANIFEST_FILE, read_manifest, write_manifest

if TYPE_CHECKING:
    from flexlink.experiments.result import RunResult

__all__ = [
    "RunOutcome",
    "check_output_dir",
    "run_into",
    "save_run",
]

REPORT_FILE = "report.html"
_STUDY_OUTPUTS = {"index.parquet": "a sweep", "study.db": "a tuning"}
"""Files that mark a study's directory, which a run never writes into, even with ``force``."""


def _figure_files() -> tuple[str, ...]:
    from flexlink.plotting.paper_figures import FIGURE_FILES

    return tuple(FIGURE_FILES.values())


def _outputs() -> tuple[str, ...]:
    """Every file a run writes into its directory, the manifest last."""
    return (RUN_FILE, *_figure_files(), REPORT_FILE, METRICS_FILE, MANIFEST_FILE)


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
    for name, what in _STUDY_OUTPUTS.items():
        if (out / name).exists():  # its report.html is the study's: never replaced by a run's
            raise ConfigurationError(
                f"{option} {str(out)!r} holds {what} ({name}); write the run to another directory"
            )
    existing = [str(out / name) for name in _outputs() if (out / name).exists()]
    if existing and not force:
        raise ConfigurationError(
            f"{', '.join(existing)} already exist(s); pass {force_name} to overwrite"
        )


@dataclass
class RunOutcome:
    """What :func:`run_into` did: metrics, the directory's final status, exit code, files."""

    metrics: dict[str, Any]
    status: str
    reason: str
    exit_code: int
    files: list[str] = field(default_factory=list)
    interrupted: Interrupted | None = None


def _present(out: Path) -> list[str]:
    return [name for name in _outputs()[:-1] if (out / name).is_file()]


def _clear(out: Path) -> None:
    """Remove the outputs of an earlier run (its manifest's files and the known names)."""
    try:
        old = read_manifest(out) or {}
    except ConfigurationError:
        old = {}
    listed = [n for n in old.get("files", []) if isinstance(n, str) and "/" not in n]
    for name in {*listed, *_outputs()[:-1]}:
        try:
            (out / name).unlink(missing_ok=True)
        except OSError as exc:
            raise OutputError(f"cannot remove {str(out / name)!r}: {exc.strerror}") from None


def run_into(
    config: ExperimentConfig,
    out: Path | None,
    guard: InterruptGuard,
    duration_s: float | None = None,
    report: bool = True,
    progress: Callable[[float, float], None] | None = None,
    figures: bool = True,
    one_thread: bool = False,
) -> RunOutcome:
    """Run ``config`` and, with ``out``, write its result directory (order in the module doc).

    Parameters
    ----------
    config
        The validated experiment.
    out
        The result directory (checked beforehand with :func:`check_output_dir`), or ``None``.
    guard
        The active signal guard of the command.
    duration_s
        Simulated time (default: the trajectory plus the settling time).
    report
        Write ``report.html`` too.
    progress
        ``progress(t, t_end)``, called during the run.
    figures
        Write the paper's figures too (sweeps skip them: they cost more than a short run).
    one_thread
        Relinearise on the loop's own thread instead of a worker thread (sweeps, whose workers
        fill the cores already). The run is the same; the recorded controller step times then
        include the relinearisations.

    Returns
    -------
    RunOutcome
        The metrics (with the health verdict), status, exit code and files written.
    """
    common = {"experiment": config.name}
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_manifest(out, "running", **common)
    try:
        return _run_and_write(config, out, guard, duration_s, report, progress, common, figures,
                              one_thread)  # fmt: skip
    except Interrupted as exc:  # before the loop: planning, compiling, clearing
        _mark(out, "interrupted", f"interrupted by {exc.signal_name}", common, exc.exit_code)
        raise
    except Exception as exc:
        reason = str(exc) if isinstance(exc, FlexlinkError) else f"{type(exc).__name__}: {exc}"
        _mark(out, "failed", reason, common, _failure_code(exc))
        raise


def _failure_code(exc: BaseException) -> int:
    """The exit code of a run that failed with ``exc``."""
    if isinstance(exc, UserCodeError):
        return EXIT_USER_CODE
    return EXIT_BAD_INPUT if isinstance(exc, FlexlinkError) else EXIT_BUG


def _mark(out: Path | None, status: str, reason: str, common: dict, code: int = 2) -> None:
    """Best effort: the manifest of a run that ends without its results (else: "running")."""
    if out is not None:
        with suppress(FlexlinkError):
            write_manifest(out, status, reason, _present(out), exit_code=code, **common)


def _run_and_write(
    config: ExperimentConfig,
    out: Path | None,
    guard: InterruptGuard,
    duration_s: float | None,
    report: bool,
    progress: Callable[[float, float], None] | None,
    common: dict[str, Any],
    figures: bool = True,
    one_thread: bool = False,
) -> RunOutcome:
    if out is not None:
        _clear(out)
    exp = build_experiment(config)  # planning: a signal raises at once
    if one_thread:
        exp.loop = replace(exp.loop, background=False)
    with guard.deferred():  # the loop: a signal ends it at the next sample
        result = exp.simulate(
            duration_s=duration_s, progress=progress, stop=lambda: guard.requested
        )
    if guard.requested and len(result.t) == 0:
        exc = guard.interrupted()
        reason = f"interrupted by {exc.signal_name} before the first sample"
        if out is not None:
            write_manifest(out, "interrupted", reason, [], exit_code=exc.exit_code, **common)
        return RunOutcome({}, "interrupted", reason, exc.exit_code, interrupted=exc)
    metrics = run_metrics(exp, result)
    if guard.requested:
        status, code = "interrupted", guard.interrupted().exit_code
        result.message = result.message.replace(
            "interrupted", f"interrupted by {guard.interrupted().signal_name}", 1
        )
        metrics["message"] = result.message
    else:
        status = metrics["status"]
        code = _exit_code(status, metrics["health"])
    reason = result.message if status != "complete" else "; ".join(metrics["health_reasons"])
    metrics["status"] = status
    outcome = RunOutcome(metrics, status, reason, code,
                         interrupted=guard.interrupted() if guard.requested else None)  # fmt: skip
    if out is None:
        return outcome
    try:
        _write_files(result, exp, out, metrics, report, figures)
    except Interrupted as exc:
        outcome.status, outcome.exit_code, outcome.interrupted = "interrupted", exc.exit_code, exc
        outcome.reason = f"interrupted by {exc.signal_name} while writing the results"
    outcome.files = _present(out)
    with guard.deferred():  # a second signal must not leave the manifest at "running"
        write_manifest(out, outcome.status, outcome.reason, outcome.files,
                       health=metrics["health"], exit_code=outcome.exit_code, **common)  # fmt: skip
    return outcome


def save_run(run: RunResult, out: Path, force: bool = False, report: bool = True) -> Path:
    """Write the directory of a finished run (order as :func:`run_into`); returns ``out``."""
    check_output_dir(out, force, "directory", "force=True")
    common = {"experiment": run.experiment.config.name}
    out.mkdir(parents=True, exist_ok=True)
    write_manifest(out, "running", **common)
    try:
        _clear(out)
        _write_files(run.record, run.experiment, out, run.metrics, report)
    except Exception as exc:
        reason = str(exc) if isinstance(exc, FlexlinkError) else f"{type(exc).__name__}: {exc}"
        _mark(out, "failed", reason, common)
        raise
    status = run.metrics.get("status", "complete")
    code = _exit_code(status, run.metrics.get("health"))
    reason = (
        run.record.message
        if status != "complete"
        else "; ".join(run.metrics.get("health_reasons", []))
    )
    write_manifest(out, status, reason, _present(out), health=run.metrics.get("health"),
                   exit_code=code, **common)  # fmt: skip
    return out


def _exit_code(status: str, health: str | None) -> int:
    if status == "incomplete":
        return EXIT_DIVERGED
    return EXIT_UNHEALTHY if health == "unhealthy" else 0


def _write_files(
    result, exp, out: Path, metrics: dict[str, Any], report: bool, figures: bool = True
) -> None:
    """``run.nc``, the figures, the report, and ``metrics.json`` last, each atomically."""
    from flexlink.plotting.paper_figures import paper_figures
    from flexlink.results.report import build_report
    from flexlink.results.timeseries import write_dataset

    settings = exp.config.model_dump(mode="json")
    write_dataset(closed_loop_dataset(result, exp.plant, exp.prediction, settings, metrics),
                  out / RUN_FILE)  # fmt: skip
    if figures:
        paper_figures(result, exp.plant, exp.trajectory, out)
    if report:
        build_report(out)
    write_metrics(metrics, out)
