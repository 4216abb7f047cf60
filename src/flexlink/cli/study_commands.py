"""Commands on studies: ``sweep``, ``tune`` and ``bench sweep``."""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from flexlink.cli import app, bench_app, emit, fail, require_extra
from flexlink.cli.completion import complete_sweep
from flexlink.errors import EXIT_OK, FlexlinkError
from flexlink.interrupts import Interrupted, InterruptGuard
from flexlink.progress import ProgressBar

__all__ = ["bench_sweep", "sweep", "tune"]


_Json = Annotated[bool, typer.Option("--json", help="Print the outcome as one JSON object.")]
_Workers = Annotated[
    int | None,
    typer.Option("--workers", help="Worker processes of the local cluster (default: cores)."),
]
_Scheduler = Annotated[
    str | None,
    typer.Option("--scheduler", help="Address of a running Dask scheduler, tcp://HOST:PORT."),
]
_Quiet = Annotated[bool, typer.Option("--quiet", help="No progress bar.")]


def _check_engine(workers: int | None, scheduler: str | None) -> None:
    if workers is not None and scheduler is not None:
        fail("give --workers or --scheduler, not both (a scheduler brings its own workers)")
    if workers is not None and workers < 1:
        fail(f"--workers must be >= 1, got {workers}")
    if scheduler is not None:
        from flexlink.studies.engine import check_scheduler_address

        try:
            check_scheduler_address(scheduler, "--scheduler")
        except FlexlinkError as exc:
            fail(str(exc))


@app.command()
def sweep(
    file: Annotated[
        Path,
        typer.Argument(
            help="Sweep TOML file, or a shipped sweep's name.", autocompletion=complete_sweep
        ),
    ],
    out: Annotated[Path, typer.Option("--out", help="Sweep directory (resumed if it exists).")],
    workers: _Workers = None,
    scheduler: _Scheduler = None,
    retries: Annotated[
        int, typer.Option("--retries", help="Times a failed run is retried in this call.")
    ] = 2,
    as_json: _Json = False,
    no_report: Annotated[bool, typer.Option("--no-report", help="Skip report.html.")] = False,
    quiet: _Quiet = False,
    force: Annotated[
        bool,
        typer.Option(
            "--force",
            help="Redefine the sweep in --out when its file changed: the index, summary and "
            "report then list this sweep's runs only (runs already done stay in runs/).",
        ),
    ] = False,
) -> None:
    """Run a sweep or Monte Carlo of an experiment on Dask; rerun the same command to resume.

    Exit codes: 0 a run completed and none failed (diverged and unhealthy runs are results);
    with failed runs the code of their class: 1 a bug in flexlink, 5 a user-supplied
    controller or estimator failed, 2 bad input; 4 no run completed (every run diverged);
    2 bad input of the command; 130 / 143 interrupted (rerun to resume).
    """
    require_extra("studies", "flexlink sweep")
    from flexlink.studies import load_sweep, run_sweep
    from flexlink.studies.sweep import check_sweep_out

    _check_engine(workers, scheduler)
    if retries < 0:
        fail(f"--retries must be >= 0, got {retries}")
    with InterruptGuard() as guard:
        try:
            spec = load_sweep(file)
            check_sweep_out(spec, out, force, cli=True)
            with ProgressBar(quiet or as_json, "runs") as bar:
                outcome = run_sweep(spec, out, guard, workers, scheduler, retries,
                                    progress=bar, report=not no_report,
                                    force=force)  # fmt: skip
        except FlexlinkError as exc:
            fail(str(exc))
        except Interrupted as exc:
            typer.echo(f"error: interrupted by {exc.signal_name}; rerun to resume", err=True)
            raise typer.Exit(code=exc.exit_code) from None

    def human(p: dict[str, Any]) -> None:
        by_class = p["n_failed_by_class"]
        typer.echo(f"{p['n_runs']} runs ({p['n_done']} done now, {p['n_skipped']} found done): "
                   f"{p['n_healthy']} healthy, {p['n_unhealthy']} unhealthy, "
                   f"{p['n_diverged']} diverged, {p['n_failed']} failed "
                   f"({by_class['user_code']} user code, {by_class['bad_input']} bad input, "
                   f"{by_class['bug']} bug), {p['n_interrupted']} interrupted "
                   f"in {p['wall_time_s']:.1f} s")  # fmt: skip
        report = "" if no_report else " and report.html"
        typer.echo(f"index.parquet, sweep.nc, summary.json{report} in {p['out']}")

    emit(outcome.payload(), as_json, human)
    if outcome.interrupted is not None:
        name, stopped = outcome.interrupted.signal_name, outcome.n_interrupted
        typer.echo(f"error: interrupted by {name}; {stopped} run(s) stopped, rerun to resume",
                   err=True)  # fmt: skip
        raise typer.Exit(code=outcome.interrupted.exit_code)
    if outcome.exit_code != EXIT_OK:
        typer.echo(f"error: {outcome.verdict()}; see {out}/summary.json (reasons)", err=True)
        raise typer.Exit(code=outcome.exit_code)


@app.command()
def tune(
    file: Annotated[Path, typer.Argument(help="Tuning TOML file.")],
    out: Annotated[Path, typer.Option("--out", help="Tuning directory (resumed if it exists).")],
    workers: _Workers = None,
    scheduler: _Scheduler = None,
    as_json: _Json = False,
    quiet: _Quiet = False,
    force: Annotated[
        bool,
        typer.Option(
            "--force",
            help="Start a new study in --out when its tuning file changed (the old study is "
            "kept in study.db, never mixed with the new one).",
        ),
    ] = False,
) -> None:
    """Tune experiment keys with Optuna (TPE) on the Dask engine; rerun to resume.

    Writes DIR/study.db (the Optuna study), DIR/trials/<n>/ (each trial's runs), DIR/best.toml
    (an experiment file for ``flexlink run``) and DIR/history.png.

    Exit codes: 0 a trial completed; 1 a trial met a bug in flexlink; 5 a user-supplied
    controller or estimator failed; when no trial completed, 2 (bad input, or no objective
    value) or 4 (every trial diverged); 2 bad input of the command; 130 / 143 interrupted
    (rerun to resume).
    """
    require_extra("studies", "flexlink tune")
    from flexlink.studies.tune import check_tune_out, load_tuning, run_tuning

    _check_engine(workers, scheduler)
    with InterruptGuard() as guard:
        try:
            spec = load_tuning(file)
            check_tune_out(out, cli=True)
            with ProgressBar(quiet or as_json, "trials") as bar:
                outcome = run_tuning(spec, out, guard, workers, scheduler, progress=bar,
                                     force=force, cli=True)  # fmt: skip
        except FlexlinkError as exc:
            fail(str(exc))
        except Interrupted as exc:
            typer.echo(f"error: interrupted by {exc.signal_name}; rerun to resume", err=True)
            raise typer.Exit(code=exc.exit_code) from None

    def human(p: dict[str, Any]) -> None:
        by_class = ", ".join(f"{n} {c.replace('_', ' ')}"
                             for c, n in p["n_failed_by_class"].items() if n)  # fmt: skip
        typer.echo(f"{p['n_trials']} trials: {p['n_complete']} complete, {p['n_failed']} failed"
                   + (f" ({by_class})" if by_class else ""))  # fmt: skip
        if p["best_value"] is not None:
            typer.echo(f"best objective {p['best_value']:.6g} at {p['best_params']}")
            typer.echo(f"best experiment: {p['best_file']}  (flexlink run {p['best_file']})")

    emit(outcome, as_json, human)
    if outcome.get("interrupted"):
        typer.echo(f"error: interrupted by {outcome['interrupted_by']}; rerun to resume",
                   err=True)  # fmt: skip
        raise typer.Exit(code=outcome["interrupted_exit_code"])
    if outcome["exit_code"] != EXIT_OK:
        typer.echo(f"error: {outcome['verdict']}; see {out}/history.json", err=True)
        raise typer.Exit(code=outcome["exit_code"])


@bench_app.command("sweep")
def bench_sweep(
    runs: Annotated[int, typer.Option("--runs", help="Runs of the Monte Carlo.")] = 64,
    workers: Annotated[int, typer.Option("--workers", help="Worker processes.")] = 2,
    duration: Annotated[
        float | None, typer.Option("--duration", help="Simulated time per run, s (default all).")
    ] = None,
    serial_runs: Annotated[
        int, typer.Option("--serial-runs", help="Runs timed serially in this process.")
    ] = 4,
    as_json: _Json = False,
) -> None:
    """Parallel efficiency of a Monte Carlo of ``paper`` (seeds only) against serial runs.

    The serial per-run time is the median of --serial-runs runs of the same task in this process
    (after warm-up); the sweep runs on a local cluster of --workers processes (warmed up before
    timing) and its wall time includes the index and aggregate writes. Efficiency =
    runs × serial per-run time / (workers × sweep wall time); overhead per run =
    workers × wall / runs − serial per-run time. On a machine shared with other work both
    depend on the load; the engine's own overhead is also given as the worker time spent
    outside tasks per run (workers × wall − Σ task times) / runs.
    """
    require_extra("studies", "flexlink bench sweep")
    from flexlink.experiments import load_experiment
    from flexlink.studies.engine import RunTask, dask_client, execute_run, warm_up
    from flexlink.studies.spec import SweepSettings, SweepSpec, expand_runs
    from flexlink.studies.sweep import run_sweep

    if runs < 1 or workers < 1 or serial_runs < 1:
        fail("--runs, --workers and --serial-runs must be >= 1")
    if duration is not None and not duration > 0:
        fail(f"--duration must be > 0 s, got {duration}")
    base = load_experiment("paper")
    settings = SweepSettings(seed=0, duration_s=duration, replicates=runs)
    spec = SweepSpec(Path("bench"), settings, base, "paper", expand_runs(settings, base))
    with tempfile.TemporaryDirectory(prefix="flexlink-bench-sweep-") as tmp, \
            InterruptGuard() as guard:  # fmt: skip
        warm_up()
        serial = []
        for run in spec.runs[:serial_runs]:
            task = RunTask(run.run_id, base, run.overrides, f"{tmp}/serial/{run.run_id}",
                           duration, "bench")  # fmt: skip
            start = time.perf_counter()
            summary = execute_run(task)
            serial.append(time.perf_counter() - start)
            if summary["status"] not in ("complete", "diverged"):
                fail(f"serial run failed: {summary['error']}")
        per_run = statistics.median(serial)
        with dask_client(workers) as client:
            start = time.perf_counter()
            outcome = run_sweep(spec, Path(tmp) / "sweep", guard, client=client, report=False)
            wall = time.perf_counter() - start
        from flexlink.studies.index import INDEX_FILE, read_index

        task_s = [r["task_s"] for r in read_index(Path(tmp) / "sweep" / INDEX_FILE)
                  if r.get("task_s") is not None]  # fmt: skip
    payload = {
        "runs": runs,
        "workers": workers,
        "duration_s": duration,
        "serial_per_run_s": per_run,
        "serial_total_s": per_run * runs,
        "sweep_wall_s": wall,
        "parallel_per_run_s": wall / runs,
        "efficiency": per_run * runs / (workers * wall),
        "overhead_per_run_ms": 1e3 * (workers * wall / runs - per_run),
        "task_median_s": statistics.median(task_s) if task_s else None,
        "worker_busy_fraction": sum(task_s) / (workers * wall),
        "engine_overhead_per_run_ms": 1e3 * (workers * wall - sum(task_s)) / runs,
        "n_failed": outcome.n_failed,
    }

    def human(p: dict[str, Any]) -> None:
        typer.echo(f"serial per run      {p['serial_per_run_s']:.3f} s (median of {serial_runs})")
        typer.echo(f"sweep of {runs} runs  {p['sweep_wall_s']:.1f} s on {workers} workers "
                   f"({p['parallel_per_run_s']:.3f} s per run)")  # fmt: skip
        typer.echo(f"task on a worker    {p['task_median_s']:.3f} s (median)")
        typer.echo(f"efficiency          {100 * p['efficiency']:.1f} %")
        typer.echo(
            f"overhead per run    {p['overhead_per_run_ms']:.1f} ms against the serial "
            f"time; {p['engine_overhead_per_run_ms']:.1f} ms of worker time outside tasks "
            f"(workers busy {100 * p['worker_busy_fraction']:.1f} %)"
        )

    emit(payload, as_json, human)
