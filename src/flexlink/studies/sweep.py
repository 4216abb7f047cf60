"""Run a sweep into a directory: skip what is done, claim what runs, record each run as it ends.

Layout of ``DIR``::

    runs/<run id>/   manifest.json, run.nc, metrics.json of each run (written on its worker)
    index.parquet    one row per run: parameters, status, every scalar metric (see ``index``)
    sweep.nc         the index as xarray: a ``run`` dimension, the axes as coordinates
    summary.json     counts and min / median / p95 / max per metric
    report.html      the sweep report (histograms, metric against parameter, worst runs)

One coordinator process owns ``DIR`` during a call. Order of work (:func:`run_sweep`):

1. every run's directory is read: one whose manifest says ``complete`` or ``incomplete``
   (diverged) beside its ``metrics.json`` is done and skipped, with its metrics taken from there;
   every other run (never started, failed, interrupted, or left ``running`` by a killed call) is
   to do;
2. the index is written with the runs to do as ``pending``; a run is marked ``running`` (claimed)
   when it is submitted, at most a few per worker at a time;
3. each finished run's row is written to the index at once (atomically); a failed run (an
   exception, or a worker that died under it more often than Dask allows) is submitted again up
   to ``retries`` times in this call;
4. the aggregates are written from the index.

Before any of it, ``DIR`` is checked (:func:`check_sweep_out`): a folder that holds a single run
(``flexlink run``) or a tuning is refused, and so is a sweep whose runs are not this sweep's (its
file changed) unless ``force``: the index, summary and report then list this sweep's runs only
(the run directories already done stay in ``runs/``, and are reused when a run is the same).
A sweep's outputs are never mixed with another's, and nothing the sweep did not write is removed.

A run is therefore never run twice once done; a SIGKILL loses at most the runs in flight, which
the next call redoes. Ctrl-C (SIGINT) or SIGTERM stops the submission, cancels the runs in flight
(their rows say ``interrupted``), writes the aggregates of what is done and returns.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from flexlink.atomic import check_writable_directory, exists, is_directory
from flexlink.errors import (
    EXIT_BAD_INPUT,
    EXIT_BUG,
    EXIT_DIVERGED,
    EXIT_OK,
    EXIT_USER_CODE,
    ConfigurationError,
    OutputError,
)
from flexlink.interrupts import Interrupted, InterruptGuard
from flexlink.results.closed_loop_io import METRICS_FILE, read_metrics
from flexlink.results.folders import markers_of_other_kinds
from flexlink.results.manifest import read_manifest
from flexlink.studies.engine import (
    FAILURE_CLASSES,
    RunTask,
    check_scheduler_address,
    dask_client,
    execute_run,
    task_key,
)
from flexlink.studies.index import (
    INDEX_FILE,
    health_reasons,
    read_index,
    scalar_metrics,
    utc_now,
    write_index,
)
from flexlink.studies.spec import RunSpec, SweepSpec

__all__ = [
    "FAILURE_EXIT_CODES",
    "RUNS_DIR",
    "SweepOutcome",
    "check_sweep_out",
    "run_sweep",
    "study_exit_code",
    "sweep_rows",
]

RUNS_DIR = "runs"
"""Folder of the run directories in a sweep directory."""

FAILURE_EXIT_CODES = {"bug": EXIT_BUG, "user_code": EXIT_USER_CODE, "bad_input": EXIT_BAD_INPUT}
"""Exit code of a study with failed runs, by the runs' failure class, in order of precedence."""


def study_exit_code(failed: dict[str, int], n_complete: int, n_diverged: int) -> int:
    """The exit code of a study from its runs' outcomes (:mod:`flexlink.errors`).

    Parameters
    ----------
    failed
        Failed runs by class (:data:`~flexlink.studies.index.FAILURE_CLASSES`).
    n_complete
        Runs that completed (healthy or unhealthy).
    n_diverged
        Runs that stopped early.

    Returns
    -------
    int
        :data:`~flexlink.errors.EXIT_OK` when a run completed and none failed; with failed runs
        the code of their class (a bug first, then a user's controller or estimator, then bad
        input); with no failed and no completed run, :data:`~flexlink.errors.EXIT_DIVERGED`.
    """
    for name, code in FAILURE_EXIT_CODES.items():
        if failed.get(name):
            return code
    if n_complete == 0 and (n_diverged or sum(failed.values()) == 0):
        return EXIT_DIVERGED
    return EXIT_OK


@dataclass
class SweepOutcome:
    """What a call of :func:`run_sweep` did.

    ``n_failed_by_class`` counts the failed runs per class (``user_code``, ``bad_input``,
    ``bug``); ``n_healthy + n_unhealthy`` runs completed.
    """

    n_runs: int
    n_done: int
    n_skipped: int
    n_failed: int
    n_diverged: int
    n_unhealthy: int
    n_interrupted: int
    n_redone: int
    wall_time_s: float
    out: str
    interrupted: Interrupted | None = None
    n_healthy: int = 0
    n_failed_by_class: dict[str, int] | None = None
    n_pending: int = 0

    @property
    def n_complete(self) -> int:
        """Runs of the sweep that completed (healthy or unhealthy)."""
        return self.n_runs - self.n_failed - self.n_diverged - self.n_interrupted - self.n_pending

    @property
    def exit_code(self) -> int:
        """The exit code of the sweep (:func:`study_exit_code`; not for an interrupted call)."""
        return study_exit_code(self.n_failed_by_class or {}, self.n_complete, self.n_diverged)

    def verdict(self) -> str:
        """Why the sweep is no success, in one line (``""`` when its exit code is 0)."""
        code = self.exit_code
        if code == EXIT_OK:
            return ""
        by_class = self.n_failed_by_class or {}
        if self.n_failed:
            parts = [f"{n} {name.replace('_', ' ')}" for name, n in by_class.items() if n]
            return f"{self.n_failed} of {self.n_runs} run(s) failed ({', '.join(parts)})"
        return f"no run completed: {self.n_diverged} of {self.n_runs} run(s) diverged"

    def payload(self) -> dict[str, Any]:
        """The JSON summary printed by ``flexlink sweep --json``."""
        data = asdict(self)
        data.pop("interrupted")
        data["interrupted"] = self.interrupted is not None
        data["n_failed_by_class"] = {c: (self.n_failed_by_class or {}).get(c, 0)
                                     for c in FAILURE_CLASSES}  # fmt: skip
        data["exit_code"] = self.exit_code
        return data


def _listing(out: Path, option: str = "out") -> list[str]:
    try:
        return sorted(p.name for p in out.iterdir())
    except OSError as exc:
        raise OutputError(f"{option} {str(out)!r}: cannot be read ({exc.strerror})") from None


def check_sweep_out(spec: SweepSpec, out: Path, force: bool = False, cli: bool = False) -> None:
    """Fail unless ``out`` is new, empty, or this very sweep's directory (``force``: any sweep's).

    Parameters
    ----------
    spec
        The sweep to run there.
    out
        The sweep directory.
    force
        Accept a sweep directory of another definition (the sweep is redefined: its index,
        summary and report list this sweep's runs only; nothing is removed).
    cli
        Name the command's options (``--out``, ``--force``) in the messages instead of the
        Python arguments (``out``, ``force=True``).

    Raises
    ------
    OutputError
        If ``out`` holds a single run or a tuning (never written into, ``force`` or not).
    ConfigurationError
        If ``out`` holds a sweep whose runs differ from ``spec``'s and ``force`` is false, or the
        outputs of a sweep without its index.
    """
    option, flag = ("--out", "--force") if cli else ("out", "force=True")
    check_writable_directory(out, option)
    if not is_directory(out, option):
        return
    names = _listing(out, option)
    for name, what in markers_of_other_kinds("sweep").items():
        if name in names:
            raise OutputError(
                f"{option} {str(out)!r} holds {what} ({name}); a sweep is written into a folder of "
                f"its own: give another {option}"
            )
    index = out / INDEX_FILE
    if not exists(index, option):
        mine = [n for n in ("sweep.nc", "summary.json", "report.html") if n in names]
        if mine and not force:
            raise ConfigurationError(
                f"{option} {str(out)!r} holds {', '.join(mine)} but no {INDEX_FILE}: not a sweep "
                f"this command can resume; give another {option}, or pass {flag} to overwrite"
            )
        return
    old = {str(r.get("run_id")) for r in read_index(index)}
    new = {r.run_id for r in spec.runs}
    if old == new or force:
        return
    gone, added = len(old - new), len(new - old)
    raise ConfigurationError(
        f"{option} {str(out)!r} holds another sweep ({len(old)} runs, {gone} not in this one; "
        f"this one has {len(new)}, {added} new): its file changed. Give another {option}, or "
        f"pass {flag} to redefine the sweep there (its index, summary and report then list this "
        f"sweep's runs only; the runs already done stay in {RUNS_DIR}/)"
    )


def _done_row(run_dir: Path) -> dict[str, Any] | None:
    """The status, health and metrics of a finished run directory, or ``None`` if not done."""
    try:
        manifest = read_manifest(run_dir)
    except ConfigurationError:
        return None
    if manifest is None or manifest["status"] not in ("complete", "incomplete"):
        return None
    if not (run_dir / METRICS_FILE).is_file():
        return None
    try:
        metrics = read_metrics(run_dir)
    except (ConfigurationError, OSError, ValueError):
        return None
    if not isinstance(metrics, dict):
        return None
    status = "complete" if manifest["status"] == "complete" else "diverged"
    error = "" if status == "complete" else str(manifest.get("reason", ""))
    return {"status": status, "health": metrics.get("health"),
            "health_reasons": health_reasons(metrics), "error": error, "failure": "",
            **scalar_metrics(metrics)}  # fmt: skip


def _base_row(run: RunSpec, axes: list[str]) -> dict[str, Any]:
    row: dict[str, Any] = {"run_id": run.run_id, "index": run.index, "replicate": run.replicate}
    row.update({key: run.axis_value(key) for key in axes})
    row["seed"] = run.overrides.get("seed")
    return row


def sweep_rows(spec: SweepSpec, out: Path) -> tuple[list[dict[str, Any]], list[int]]:
    """The index rows of every run of ``spec`` in ``out`` as found on disk, and those to do.

    Returns
    -------
    rows, todo
        One row per run, in sweep order; the positions of the runs that are not done.
    """
    previous = {row["run_id"]: row for row in read_index(out / INDEX_FILE)}
    rows, todo = [], []
    for run in spec.runs:
        row = _base_row(run, spec.axes)
        old = previous.get(run.run_id, {})
        row["attempts"] = int(old.get("attempts") or 0)
        row["worker"], row["task_s"] = old.get("worker"), old.get("task_s")
        done = _done_row(out / RUNS_DIR / run.run_id)
        if done is not None:
            row.update(done)
            row["updated_utc"] = old.get("updated_utc")
        else:
            row.update(status="pending", health=None, health_reasons="",
                       error=old.get("error") or "", failure=old.get("failure") or "",
                       updated_utc=old.get("updated_utc"))  # fmt: skip
            todo.append(run.index)
        rows.append(row)
    return rows, todo


def run_sweep(
    spec: SweepSpec,
    out: Path,
    guard: InterruptGuard,
    workers: int | None = None,
    scheduler: str | None = None,
    retries: int = 2,
    client: Any = None,
    progress: Callable[[int, int], None] | None = None,
    report: bool = True,
    force: bool = False,
) -> SweepOutcome:
    """Run every run of ``spec`` that is not done into ``out`` (order of work in the module doc).

    Parameters
    ----------
    spec
        The validated sweep.
    out
        The sweep directory (created if missing).
    guard
        The active signal guard of the command.
    workers
        Worker processes of the local cluster (default: the machine's cores).
    scheduler
        Address of an existing Dask scheduler instead of a local cluster.
    retries
        Times a failed run is submitted again in this call.
    client
        An existing :class:`distributed.Client` to use (tests, tuning); overrides the two above.
    progress
        ``progress(n_finished, n_runs)``, called as runs finish.
    report
        Write ``report.html`` with the other aggregates.
    force
        Redefine a sweep of ``out`` whose runs are not these (see :func:`check_sweep_out`).

    Returns
    -------
    SweepOutcome
        Counts of this call and of the whole sweep.
    """
    from flexlink.studies.aggregate import write_aggregates
    from flexlink.studies.report import write_sweep_report

    start = time.perf_counter()
    if retries < 0:
        raise ConfigurationError(f"retries must be >= 0, got {retries}")
    check_sweep_out(spec, out, force)
    if client is None and scheduler is not None:
        check_scheduler_address(scheduler)  # before anything is written
    rows, todo = sweep_rows(spec, out)
    n_redone = sum(1 for i in todo if rows[i]["attempts"])
    index_path = out / INDEX_FILE
    write_index(rows, index_path)
    n_skipped = len(rows) - len(todo)
    if progress is not None:
        progress(n_skipped, len(rows))
    stopped: Interrupted | None = None
    if todo:
        context = nullcontext(client) if client is not None else dask_client(workers, scheduler)
        with context as active:
            stopped = _run_todo(spec, out, guard, active, rows, todo, retries, progress, n_skipped)
    with guard.deferred():
        summary = write_aggregates(out, rows, spec.axes)
        if report:
            write_sweep_report(out, rows, spec.axes, summary)
    counts = {s: sum(1 for r in rows if r["status"] == s) for s in
              ("complete", "diverged", "failed", "interrupted")}  # fmt: skip
    by_class = {c: sum(1 for r in rows if r["status"] == "failed" and _class(r) == c)
                for c in FAILURE_CLASSES}  # fmt: skip
    return SweepOutcome(
        n_runs=len(rows),
        n_done=counts["complete"] + counts["diverged"] - n_skipped,
        n_skipped=n_skipped,
        n_failed=counts["failed"],
        n_diverged=counts["diverged"],
        n_unhealthy=sum(
            1 for r in rows if r["status"] == "complete" and r.get("health") == "unhealthy"
        ),
        n_interrupted=counts["interrupted"],
        n_redone=n_redone,
        wall_time_s=time.perf_counter() - start,
        out=str(out),
        interrupted=stopped,
        n_healthy=sum(
            1 for r in rows if r["status"] == "complete" and r.get("health") == "healthy"
        ),
        n_failed_by_class=by_class,
        n_pending=sum(1 for r in rows if r["status"] in ("pending", "running")),
    )


def _class(row: dict[str, Any]) -> str:
    """A failed row's class (``bug`` when it says none: a worker died, or an older index)."""
    value = row.get("failure")
    return value if value in FAILURE_CLASSES else "bug"


def _run_todo(
    spec: SweepSpec,
    out: Path,
    guard: InterruptGuard,
    client: Any,
    rows: list[dict[str, Any]],
    todo: list[int],
    retries: int,
    progress: Callable[[int, int], None] | None,
    n_finished: int,
) -> Interrupted | None:
    """Submit the runs to do, a few per worker at a time, and record each as it finishes."""
    from distributed import wait

    index_path = out / INDEX_FILE
    queue = deque((i, 0) for i in todo)
    in_flight: dict[Any, tuple[int, int]] = {}
    threads = sum(client.nthreads().values()) or 1
    window = max(2, 2 * threads)
    source = str(spec.path)

    def submit() -> None:
        changed = False
        while queue and len(in_flight) < window:
            i, tries = queue.popleft()
            run = spec.runs[i]
            rows[i].update(status="running", attempts=rows[i]["attempts"] + 1,
                           updated_utc=utc_now())  # fmt: skip
            task = RunTask(run.run_id, spec.base, run.overrides,
                           str(out / RUNS_DIR / run.run_id), spec.duration_s, source)  # fmt: skip
            future = client.submit(execute_run, task, key=task_key(run.run_id, tries), pure=False)
            in_flight[future] = (i, tries)
            changed = True
        if changed:
            write_index(rows, index_path)

    with guard.deferred():
        submit()
        while in_flight and not guard.requested:
            try:
                done, _ = wait(list(in_flight), timeout=0.5, return_when="FIRST_COMPLETED")
            except TimeoutError:  # nothing finished: poll the stop request
                done = set()
            for future in done:
                i, tries = in_flight.pop(future)
                summary = _summary(future)
                if summary["status"] == "failed" and tries < retries:
                    queue.append((i, tries + 1))
                    rows[i].update(status="pending", error=summary["error"])
                else:
                    _record(rows[i], summary)
                    n_finished += 1
                future.release()
            if done:
                write_index(rows, index_path)
                if progress is not None:
                    progress(n_finished, len(rows))
            if not guard.requested:
                submit()
    if not guard.requested:
        return None
    client.cancel(list(in_flight))
    for i, _ in in_flight.values():
        rows[i].update(status="interrupted", error="stopped by the coordinator",
                       updated_utc=utc_now())  # fmt: skip
    for i, _ in queue:
        rows[i]["status"] = "pending"
    with guard.deferred():
        write_index(rows, index_path)
    return guard.interrupted()


def _summary(future: Any) -> dict[str, Any]:
    """The task's summary, or a failed one when the task raised or its workers died."""
    if future.status == "finished":
        return future.result()
    try:
        exc = future.exception(timeout=5)
    except Exception as err:  # cancelled or lost
        exc = err
    text = " ".join(f"{type(exc).__name__}: {exc}".split())
    return {"status": "failed", "error": f"its worker failed: {text}", "failure": "bug",
            "health": None, "metrics": {}, "worker": None, "task_s": None}  # fmt: skip


def _record(row: dict[str, Any], summary: dict[str, Any]) -> None:
    failed = summary["status"] == "failed"
    failure = summary.get("failure") if summary.get("failure") in FAILURE_CLASSES else "bug"
    row.update(status=summary["status"], health=summary.get("health"),
               health_reasons=summary.get("health_reasons") or "",
               error=summary.get("error") or "", failure=failure if failed else "",
               worker=summary.get("worker"), task_s=summary.get("task_s"),
               updated_utc=utc_now())  # fmt: skip
    row.update(summary.get("metrics") or {})
