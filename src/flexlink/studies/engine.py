"""The study engine: Dask distributed runs experiments on workers that write their own results.

By default a :class:`distributed.LocalCluster` of worker processes (one thread each, BLAS pinned
to one thread by the nanny) is started for the call; with a scheduler address an existing
cluster is used. Every worker loads flexlink, and so compiles or loads the numba kernels, once:
:class:`WarmUp` runs a two-sample closed loop when the worker starts. A task
(:func:`execute_run`) applies its overrides to the base experiment, runs it into its own run
directory with :func:`flexlink.experiments.output.run_into` (no figures, no report) and returns
only a small dict: status, health, the scalar metrics and its own duration. The results go to
disk on the worker, never back through the scheduler, so the coordinator's and the scheduler's
memory stay bounded whatever the number of runs. A worker must see the same file system as the
coordinator (a shared ``--out``) and import the same flexlink. A worker process runs one run at
a time whatever its threads (HDF5 is not thread-safe): start workers with one thread each.
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from distributed import WorkerPlugin

from flexlink.errors import ConfigurationError, FlexlinkError, UserCodeError
from flexlink.experiments.config import ExperimentConfig
from flexlink.studies.index import FAILURE_CLASSES

__all__ = [
    "FAILURE_CLASSES",
    "SCHEDULER_SCHEMES",
    "RunTask",
    "WarmUp",
    "check_scheduler_address",
    "dask_client",
    "execute_run",
    "failure_class",
    "task_key",
    "warm_up",
]

SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss")
"""Address schemes of a Dask scheduler that workers on other machines can reach."""
CONNECT_TIMEOUT_S = 5.0
"""Seconds a first connection to a scheduler may take before it counts as unreachable."""


@dataclass(frozen=True)
class RunTask:
    """What a worker needs for one run (small, pickled to the worker)."""

    run_id: str
    base: ExperimentConfig
    overrides: dict[str, Any]
    run_dir: str
    duration_s: float | None
    source: str


def _one_line(text: str) -> str:
    return " ".join(text.split())


def failure_class(exc: BaseException) -> str:
    """The class (one of :data:`FAILURE_CLASSES`) of the exception a run failed with."""
    if isinstance(exc, UserCodeError):
        return "user_code"
    if isinstance(exc, (FlexlinkError, MemoryError)):
        return "bad_input"
    return "bug"


_ONE_RUN_PER_PROCESS = threading.Lock()
"""Held by a task while it runs: HDF5, under NetCDF, is not thread-safe (two threads writing
their ``run.nc`` at once crash the process), so a worker with several threads runs one run at a
time. Parallelism comes from worker processes (one thread each by default)."""


def execute_run(task: RunTask) -> dict[str, Any]:
    """Run one experiment into ``task.run_dir`` (on a worker) and return its small summary.

    Parameters
    ----------
    task
        The run.

    Returns
    -------
    dict
        ``run_id``, ``status`` (``complete``, ``diverged``, ``interrupted`` or ``failed``),
        ``health``, ``health_reasons`` (why it is unhealthy, ``"; "``-joined), ``error`` (why
        it is not complete, one line), ``failure`` (a failed run's class, one of
        :data:`FAILURE_CLASSES`), ``metrics`` (its scalar metrics), ``task_s`` (wall time of
        the task) and ``worker`` (host:pid).
    """
    from flexlink.experiments import with_overrides
    from flexlink.experiments.output import run_into
    from flexlink.interrupts import InterruptGuard
    from flexlink.studies.index import health_reasons, scalar_metrics

    start = time.perf_counter()
    summary: dict[str, Any] = {"run_id": task.run_id, "worker": f"{socket.gethostname()}:"
                               f"{os.getpid()}", "health": None, "health_reasons": "",
                               "failure": "", "metrics": {}}  # fmt: skip
    try:
        with _ONE_RUN_PER_PROCESS:
            config = with_overrides(task.base, task.overrides, source=task.source)
            # Not entered: a worker thread gets no signals; the coordinator stops the sweep.
            # one thread per run: the workers fill the cores (the run is the same either way)
            outcome = run_into(config, Path(task.run_dir), InterruptGuard(), task.duration_s,
                               report=False, figures=False, one_thread=True)  # fmt: skip
    except Exception as exc:  # any failure of one run is that run's result, not the sweep's
        reason = str(exc) if isinstance(exc, FlexlinkError) else f"{type(exc).__name__}: {exc}"
        summary.update(status="failed", error=_one_line(reason), failure=failure_class(exc))
    else:
        status = {"incomplete": "diverged"}.get(outcome.status, outcome.status)
        summary.update(status=status, health=outcome.metrics.get("health"),
                       health_reasons=health_reasons(outcome.metrics),
                       error=_one_line(outcome.reason) if status != "complete" else "",
                       metrics=scalar_metrics(outcome.metrics))  # fmt: skip
    summary["task_s"] = time.perf_counter() - start
    return summary


def warm_up() -> float:
    """Load flexlink and its compiled kernels in this process; return the seconds it took."""
    from flexlink.experiments import build_experiment, load_experiment

    start = time.perf_counter()
    exp = build_experiment(load_experiment("paper"))
    exp.simulate(duration_s=2 * exp.config.controller.Ts_s)
    return time.perf_counter() - start


def _quiet_closed_loop(hook: Any) -> Any:
    """``hook`` (a :data:`sys.unraisablehook`), silent for a client closed after its loop."""
    if getattr(hook, "_flexlink_quiet", False):
        return hook

    def quiet(unraisable: Any) -> None:
        exc = unraisable.exc_value
        if isinstance(exc, RuntimeError) and "IOLoop is closed" in str(exc):
            return
        hook(unraisable)

    quiet._flexlink_quiet = True  # type: ignore[attr-defined]
    return quiet


class WarmUp(WorkerPlugin):
    """Worker plugin: :func:`warm_up` once when a worker starts (before it takes tasks)."""

    name = "flexlink-warm-up"
    idempotent = True  # a second coordinator on the same cluster does not warm up again

    def setup(self, worker: Any) -> None:
        """Called by the worker when the plugin is registered or the worker starts."""
        # xarray locks NetCDF writes with a distributed semaphore on a worker; when Ctrl-C
        # closes the cluster in the middle of a write, its release fails and would log a
        # traceback, though the write itself is abandoned cleanly (atomic, redone next call)
        logging.getLogger("distributed.semaphore").setLevel(logging.CRITICAL)
        # The same lock gives the worker a client of its own; when the cluster is closed while
        # a run writes (Ctrl-C, SIGTERM), that client is collected after the worker's event
        # loop, and Python would print its failed close as an "Exception ignored" traceback.
        sys.unraisablehook = _quiet_closed_loop(sys.unraisablehook)
        warm_up()

    def teardown(self, worker: Any) -> None:
        """Nothing to release."""


def check_scheduler_address(address: str, field: str = "scheduler") -> str:
    """Check that ``address`` is a Dask scheduler's address and that something listens there.

    The form is checked first (``SCHEME://HOST:PORT``, the scheme one of
    :data:`SCHEDULER_SCHEMES`, ``tcp://`` when omitted); then the host is resolved and a TCP
    connection opened, for at most :data:`CONNECT_TIMEOUT_S` s, so that a wrong address fails
    at once instead of after the client's own timeout.

    Parameters
    ----------
    address
        The address given.
    field
        The option or argument that gave it, for the message.

    Returns
    -------
    str
        The address with its scheme.

    Raises
    ------
    ConfigurationError
        If the address is malformed, its host unknown, or nothing accepts a connection there.
    """
    valid = "give SCHEME://HOST:PORT, e.g. tcp://127.0.0.1:8786 (schemes: " \
        f"{', '.join(SCHEDULER_SCHEMES)})"  # fmt: skip
    text = address.strip() if isinstance(address, str) else ""
    scheme, sep, rest = text.partition("://")
    if not sep:
        scheme, rest = "tcp", text
    host, colon, port_text = rest.rpartition(":")
    host = host.strip("[]")
    if scheme not in SCHEDULER_SCHEMES or not colon or not host or "/" in rest:
        raise ConfigurationError(_one_line(f"{field} {address!r} is not a scheduler address; "
                                           f"{valid}"))  # fmt: skip
    if not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise ConfigurationError(_one_line(
            f"{field} {address!r}: the port must be a number from 1 to 65535; {valid}"
        ))  # fmt: skip
    port = int(port_text)
    try:
        socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except (OSError, UnicodeError) as exc:
        raise ConfigurationError(_one_line(f"{field} {address!r}: unknown host {host!r} "
                                           f"({exc})")) from None  # fmt: skip
    try:
        with socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ConfigurationError(_one_line(
            f"{field} {address!r}: no scheduler answers there ({reason}); start one with "
            "`dask scheduler`, or leave the option out for a local cluster"
        )) from None  # fmt: skip
    return f"{scheme}://{rest}"


def task_key(run_id: str, attempt: int) -> str:
    """A Dask key unique to this call, so two coordinators never share a task."""
    return f"flexlink-run-{run_id}-a{attempt}-{uuid.uuid4().hex[:8]}"


@contextmanager
def dask_client(
    workers: int | None = None, scheduler: str | None = None, processes: bool = True
) -> Iterator[Any]:
    """A :class:`distributed.Client`: to ``scheduler``, or to a new local cluster of ``workers``.

    Parameters
    ----------
    workers
        Worker processes of the local cluster (default: the machine's cores).
    scheduler
        Address of a running scheduler (``tcp://host:port``); its workers are used as they are.
    processes
        Local workers as processes (threads only for tests that share this process's kernels).

    Yields
    ------
    distributed.Client
        A client whose workers have been warmed up (with threads, BLAS is held at one thread
        for the whole block, so that concurrent runs stay deterministic).

    Raises
    ------
    ConfigurationError
        If the scheduler cannot be reached.
    """
    from distributed import Client

    if scheduler is not None:
        address = check_scheduler_address(scheduler)
        try:
            client = Client(address, timeout="20s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigurationError(
                _one_line(f"scheduler (--scheduler) {scheduler}: cannot connect ({exc})")
            ) from None
        try:
            client.register_plugin(WarmUp())
            yield client
        finally:
            client.close()
        return
    n = workers or os.cpu_count() or 1
    if not processes:
        # Worker threads share this process's BLAS: its thread count must not change under a
        # run (a run's own limit ends while another's goes on), or the results differ in the
        # last digits. Worker processes get one BLAS thread from the nanny.
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1, user_api="blas"):
            yield from _local(n, processes)
        return
    yield from _local(n, processes)


@contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored in this block (main thread only), so that processes started here
    inherit the ignored disposition (Python then installs no KeyboardInterrupt handler)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _local(n: int, processes: bool) -> Iterator[Any]:
    from distributed import Client, LocalCluster

    with _sigint_ignored():  # the workers inherit it: Ctrl-C stops the coordinator, which
        # cancels the runs and closes the cluster, instead of killing workers mid-write
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=processes,
                               dashboard_address=":0", silence_logs=logging.ERROR)  # fmt: skip
    try:
        client = Client(cluster)
        try:
            client.register_plugin(WarmUp())
            yield client
        finally:
            client.close()
    finally:
        cluster.close()
