"""Run an experiment into a result directory that never claims more than it holds.

Order of work (:func:`run_into`; the directory is written by the one
:class:`~flexlink.experiments.writer.RunWriter`):

1. the experiment file is validated and the output directory probed before anything runs;
2. ``manifest.json`` is written with status ``running`` (and the outputs of an earlier run are
   removed when ``--force`` replaces them);
3. the closed loop runs; a SIGINT or SIGTERM ends it at the next sample, marked interrupted;
4. with the report, the robustness summary it shows is computed
   (:func:`flexlink.experiments.robustness.robustness_summary`) and stored in ``run.nc``;
   ``run.nc``, the figures and ``report.html`` are written, each atomically, then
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

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flexlink.errors import (
    EXIT_BAD_INPUT,
    EXIT_BUG,
    EXIT_USER_CODE,
    FlexlinkError,
    UserCodeError,
)
from flexlink.experiments.config import (
    ExperimentConfig,
    experiment_keys_in_effect,
    parse_experiment,
)
from flexlink.experiments.metrics import run_metrics
from flexlink.experiments.robustness import robustness_or_reason
from flexlink.experiments.runner import build_experiment
from flexlink.experiments.writer import RunWriter, check_output_dir, exit_code, save_record
from flexlink.interrupts import Interrupted, InterruptGuard

if TYPE_CHECKING:
    from flexlink.experiments.result import RunResult

__all__ = [
    "RunOutcome",
    "check_output_dir",
    "robustness_of_settings",
    "run_into",
    "save_run",
]


@dataclass
class RunOutcome:
    """What :func:`run_into` did: metrics, the directory's final status, exit code, files."""

    metrics: dict[str, Any]
    status: str
    reason: str
    exit_code: int
    files: list[str] = field(default_factory=list)
    interrupted: Interrupted | None = None


def robustness_of_settings(settings: Mapping[str, Any]) -> dict[str, Any]:
    """The robustness summary a report shows of the experiment of a run's stored settings
    (plain JSON data; :func:`~flexlink.experiments.robustness.robustness_or_reason`)."""
    try:
        document = experiment_keys_in_effect(dict(settings))
        experiment = build_experiment(parse_experiment(document, "the run's settings"))
    except (FlexlinkError, KeyError, TypeError, ValueError, OSError) as exc:
        return {"unavailable": str(exc)}
    return robustness_or_reason(experiment)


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
        Write ``report.html`` too (and store the robustness summary it shows).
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
    writer = RunWriter(out, config.name) if out is not None else None
    if writer is not None:
        writer.start()
    try:
        return _run_and_write(config, writer, guard, duration_s, report, progress, figures,
                              one_thread)  # fmt: skip
    except Interrupted as exc:  # before the loop: planning, compiling, clearing
        if writer is not None:
            writer.fail("interrupted", f"interrupted by {exc.signal_name}", exc.exit_code)
        raise
    except Exception as exc:
        if writer is not None:
            writer.fail("failed", _reason(exc), _failure_code(exc))
        raise


def _reason(exc: BaseException) -> str:
    return str(exc) if isinstance(exc, FlexlinkError) else f"{type(exc).__name__}: {exc}"


def _failure_code(exc: BaseException) -> int:
    """The exit code of a run that failed with ``exc``."""
    if isinstance(exc, UserCodeError):
        return EXIT_USER_CODE
    return EXIT_BAD_INPUT if isinstance(exc, FlexlinkError) else EXIT_BUG


def _run_and_write(
    config: ExperimentConfig,
    writer: RunWriter | None,
    guard: InterruptGuard,
    duration_s: float | None,
    report: bool,
    progress: Callable[[float, float], None] | None,
    figures: bool = True,
    one_thread: bool = False,
) -> RunOutcome:
    if writer is not None:
        writer.clear()
    exp = build_experiment(config)  # planning: a signal raises at once
    if one_thread:
        exp.loop = exp.loop.model_copy(update={"background": False})
    with guard.deferred():  # the loop: a signal ends it at the next sample
        result = exp.simulate(
            duration_s=duration_s, progress=progress, stop=lambda: guard.requested
        )
    if guard.requested and len(result.t) == 0:
        exc = guard.interrupted()
        reason = f"interrupted by {exc.signal_name} before the first sample"
        if writer is not None:
            writer.finish("interrupted", reason, exc.exit_code)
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
        code = exit_code(status, metrics["health"])
    reason = result.message if status != "complete" else "; ".join(metrics["health_reasons"])
    metrics["status"] = status
    outcome = RunOutcome(metrics, status, reason, code,
                         interrupted=guard.interrupted() if guard.requested else None)  # fmt: skip
    if writer is None:
        return outcome
    try:
        robustness = robustness_or_reason(exp) if report else None
        writer.write_files(result, exp, metrics, report, figures, robustness)
    except Interrupted as exc:
        outcome.status, outcome.exit_code, outcome.interrupted = "interrupted", exc.exit_code, exc
        outcome.reason = f"interrupted by {exc.signal_name} while writing the results"
    with guard.deferred():  # a second signal must not leave the manifest at "running"
        outcome.files = writer.finish(outcome.status, outcome.reason, outcome.exit_code,
                                      health=metrics["health"])  # fmt: skip
    return outcome


def save_run(run: RunResult, out: Path, force: bool = False, report: bool = True) -> Path:
    """Write the directory of a finished run as :meth:`RunResult.save
    <flexlink.experiments.result.RunResult.save>` does, its report with the robustness summary
    (computed here); returns ``out``."""
    robustness = robustness_or_reason(run.experiment) if report else None
    return save_record(out, run.record, run.experiment, run.metrics, force, report, robustness)
