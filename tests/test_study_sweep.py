"""The sweep engine on Dask: determinism, resume, retries, a killed worker, a SIGKILL of the whole
command, an existing scheduler, and the command line.

Most tests share one local cluster of threads in this process (its kernels are compiled already);
the tests of killed processes and of a scheduler address start real worker processes (20–40 s
each on two shared cores): they are marked ``slow`` and run with ``pytest -m slow``. Every run
simulates 20–50 ms of the paper experiment.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

import flexlink.cli.commands  # noqa: F401  (registers the commands)
import flexlink.studies.sweep as sweep_module
from conftest import assert_one_line_error
from flexlink.cli import app
from flexlink.interrupts import InterruptGuard
from flexlink.studies import load_sweep, run_sweep
from flexlink.studies.engine import dask_client, execute_run
from flexlink.studies.index import INDEX_FILE, read_index
from flexlink.studies.sweep import RUNS_DIR

runner = CliRunner()

SWEEP = """
base = "paper"
[sweep]
seed = 3
duration_s = {duration}
[[sweep.grid]]
key = "plant.stiffness_factor"
values = [0.97, 1.03]
[[sweep.random]]
key = "sensors.gauge_noise_m"
distribution = "uniform"
low = 5e-7
high = 1.5e-6
samples = {samples}
"""

VOLATILE = {"wall_time_s", "task_s", "worker", "updated_utc", "attempts"}
"""Columns that measure the machine, not the simulation."""


def _sweep_file(tmp_path: Path, samples: int = 2, duration: float = 0.02) -> Path:
    path = tmp_path / "sweep.toml"
    path.write_text(SWEEP.format(samples=samples, duration=duration), encoding="utf-8")
    return path


def _results(out: Path) -> dict[str, dict]:
    """Every run's index row without the machine-dependent columns (NaN as None)."""
    rows = read_index(out / INDEX_FILE)
    return {
        r["run_id"]: {
            k: None if isinstance(v, float) and math.isnan(v) else v
            for k, v in r.items()
            if k not in VOLATILE and not k.startswith("controller_step_ms")
        }
        for r in rows
    }


def _env() -> dict[str, str]:
    src = str(Path(sweep_module.__file__).resolve().parents[2])
    return {**os.environ, "PYTHONPATH": src, "MPLBACKEND": "Agg"}


@pytest.fixture(scope="module")
def client():
    """A local cluster of two worker threads in this process."""
    with dask_client(2, processes=False) as c:
        yield c


def test_same_file_and_seed_give_identical_metrics(tmp_path: Path, client) -> None:
    spec = load_sweep(_sweep_file(tmp_path))
    with InterruptGuard() as guard:
        first = run_sweep(spec, tmp_path / "a", guard, client=client, report=False)
        second = run_sweep(load_sweep(_sweep_file(tmp_path)), tmp_path / "b", guard,
                           client=client, report=False)  # fmt: skip
    assert first.n_done == second.n_done == 4 and first.n_failed == 0
    a, b = _results(tmp_path / "a"), _results(tmp_path / "b")
    assert a == b
    assert all(r["status"] == "complete" for r in a.values())
    assert all(r["cartesian_error_max_mm"] > 0 for r in a.values())
    for name in ("sweep.nc", "summary.json"):
        assert (tmp_path / "a" / name).is_file()
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["counts"]["completed"] == 4
    assert set(summary["metrics"]["cartesian_error_max_mm"]) == {"n", "min", "median", "p95",
                                                                  "max"}  # fmt: skip
    import xarray as xr

    with xr.open_dataset(tmp_path / "a" / "sweep.nc") as ds:
        assert ds.sizes["run"] == 4
        assert "plant.stiffness_factor" in ds.coords and "cartesian_error_max_mm" in ds


def test_rerun_skips_done_runs_and_redoes_one_left_in_flight(tmp_path: Path, client) -> None:
    spec = load_sweep(_sweep_file(tmp_path))
    out = tmp_path / "out"
    with InterruptGuard() as guard:
        run_sweep(spec, out, guard, client=client, report=False)
        # What a SIGKILL of the coordinator leaves: one run claimed and half written.
        lost = spec.runs[1].run_id
        (out / RUNS_DIR / lost / "metrics.json").unlink()
        manifest = out / RUNS_DIR / lost / "manifest.json"
        manifest.write_text(json.dumps({"status": "running"}))
        stamps = {r.run_id: (out / RUNS_DIR / r.run_id / "metrics.json").stat().st_mtime_ns
                  for r in spec.runs if r.run_id != lost}  # fmt: skip
        again = run_sweep(spec, out, guard, client=client, report=False)
    assert (again.n_skipped, again.n_done, again.n_redone) == (3, 1, 1)
    for rid, stamp in stamps.items():
        assert (out / RUNS_DIR / rid / "metrics.json").stat().st_mtime_ns == stamp
    rows = read_index(out / INDEX_FILE)
    assert len(rows) == 4 and all(r["status"] == "complete" for r in rows)
    assert {r["run_id"]: r["attempts"] for r in rows}[lost] == 2


_CALLS: dict[str, int] = {}
_CALLS_LOCK = threading.Lock()


def _flaky(task):
    """Fails the first attempt of every run, then runs it (module level: Dask pickles it)."""
    with _CALLS_LOCK:
        _CALLS[task.run_id] = _CALLS.get(task.run_id, 0) + 1
        first = _CALLS[task.run_id] == 1
    if first:
        return {"run_id": task.run_id, "status": "failed", "error": "flaky", "metrics": {}}
    return execute_run(task)


def test_failed_runs_are_retried_up_to_retries(tmp_path: Path, client, monkeypatch) -> None:
    calls = _CALLS
    calls.clear()
    monkeypatch.setattr(sweep_module, "execute_run", _flaky)
    spec = load_sweep(_sweep_file(tmp_path, samples=1))
    with InterruptGuard() as guard:
        none = run_sweep(spec, tmp_path / "none", guard, client=client, retries=0, report=False)
        assert none.n_failed == 2
        rows = read_index(tmp_path / "none" / INDEX_FILE)
        assert {r["status"] for r in rows} == {"failed"} and rows[0]["error"] == "flaky"
        calls.clear()
        one = run_sweep(spec, tmp_path / "one", guard, client=client, retries=1, report=False)
    assert one.n_failed == 0 and one.n_done == 2
    assert set(calls.values()) == {2}
    assert {r["attempts"] for r in read_index(tmp_path / "one" / INDEX_FILE)} == {2}


def test_sweep_command_json_and_one_line_errors(tmp_path: Path, client) -> None:
    path = _sweep_file(tmp_path, samples=1)
    out = tmp_path / "out"
    with InterruptGuard() as guard:
        run_sweep(load_sweep(path), out, guard, client=client, report=False)
    result = runner.invoke(app, ["sweep", str(path), "--out", str(out), "--json", "--no-report"])
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    assert {"n_runs", "n_done", "n_skipped", "n_failed", "wall_time_s"} <= set(payload)
    assert (payload["n_runs"], payload["n_done"], payload["n_skipped"]) == (2, 0, 2)
    bad = tmp_path / "bad.toml"
    bad.write_text(SWEEP.format(samples=0, duration=0.02))
    assert str(bad) in assert_one_line_error(runner.invoke(app, ["sweep", str(bad), "--out",
                                                                 str(out)]))  # fmt: skip
    both = runner.invoke(app, ["sweep", str(path), "--out", str(out), "--workers", "1",
                               "--scheduler", "tcp://127.0.0.1:1"])  # fmt: skip
    assert "not both" in assert_one_line_error(both)


def _wait_for(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def _complete(out: Path) -> list[str]:
    try:
        rows = read_index(out / INDEX_FILE)
    except Exception:  # being replaced
        return []
    return [r["run_id"] for r in rows if r["status"] == "complete"]


@pytest.mark.slow
def test_sigkill_of_the_whole_sweep_then_rerun_runs_each_once(tmp_path: Path) -> None:
    path = _sweep_file(tmp_path, samples=3, duration=0.05)
    out = tmp_path / "out"
    cmd = [sys.executable, "-c", "from flexlink.cli import main; main()", "sweep", str(path),
           "--out", str(out), "--workers", "1", "--json", "--no-report"]  # fmt: skip
    proc = subprocess.Popen(cmd, env=_env(), start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
    try:
        _wait_for(lambda: len(_complete(out)) >= 2 or proc.poll() is not None, 240, "2 runs")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the coordinator, the nanny and the worker
        proc.communicate()
    done = _complete(out)
    assert 2 <= len(done) < 6, "the sweep finished before the kill; make the runs longer"
    stamps = {rid: (out / RUNS_DIR / rid / "metrics.json").stat().st_mtime_ns for rid in done}
    rerun = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    payload = json.loads(rerun.stdout)
    assert payload["n_skipped"] == len(done) and payload["n_done"] == 6 - len(done)
    rows = read_index(out / INDEX_FILE)
    assert len(rows) == 6 and all(r["status"] == "complete" for r in rows)
    for rid, stamp in stamps.items():  # done once: not run again
        assert (out / RUNS_DIR / rid / "metrics.json").stat().st_mtime_ns == stamp
    assert not list(out.rglob(".*.tmp")) and not list(out.glob(".*.parquet"))


@pytest.mark.slow
def test_a_killed_worker_is_retried(tmp_path: Path) -> None:
    spec = load_sweep(_sweep_file(tmp_path, samples=2, duration=0.05))
    out = tmp_path / "out"
    killed: list[int] = []
    with dask_client(1) as client:
        (pid,) = client.run(os.getpid).values()

        def kill_when_running() -> None:
            def running() -> bool:
                for manifest in out.glob(f"{RUNS_DIR}/*/manifest.json"):
                    try:
                        if json.loads(manifest.read_text())["status"] == "running":
                            return True
                    except (OSError, ValueError, KeyError):
                        pass
                return False

            _wait_for(running, 120, "a run in flight")
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

        thread = threading.Thread(target=kill_when_running, daemon=True)
        thread.start()
        with InterruptGuard() as guard:
            outcome = run_sweep(spec, out, guard, client=client, report=False)
        thread.join(5)
    assert killed == [pid]
    assert outcome.n_failed == 0 and outcome.n_done == 4
    rows = read_index(out / INDEX_FILE)
    assert all(r["status"] == "complete" for r in rows)
    assert all(not r["worker"].endswith(f":{pid}") for r in rows[1:])  # a new worker did them


@pytest.mark.slow
def test_an_existing_scheduler_gives_the_same_results(tmp_path: Path, client) -> None:
    path = _sweep_file(tmp_path, samples=1)
    with InterruptGuard() as guard:
        run_sweep(load_sweep(path), tmp_path / "local", guard, client=client, report=False)
    scheduler_file = tmp_path / "scheduler.json"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    scheduler = subprocess.Popen([*dask, "--scheduler-file", str(scheduler_file), "--port", "0",
                                  "--no-dashboard"], env=_env(), stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)  # fmt: skip
    worker = None
    try:
        _wait_for(scheduler_file.is_file, 60, "the scheduler")
        address = json.loads(scheduler_file.read_text())["address"]
        worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address,
                                   "--nthreads", "1", "--no-dashboard"], env=_env(),
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
        result = runner.invoke(app, ["sweep", str(path), "--out", str(tmp_path / "remote"),
                                     "--scheduler", address, "--json", "--no-report"])  # fmt: skip
    finally:
        for proc in (worker, scheduler):
            if proc is not None:
                proc.terminate()
                try:
                    proc.wait(30)
                except subprocess.TimeoutExpired:
                    proc.kill()
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["n_done"] == 2
    assert _results(tmp_path / "remote") == _results(tmp_path / "local")


@pytest.mark.slow
def test_ctrl_c_stops_cleanly_and_a_rerun_finishes(tmp_path: Path) -> None:
    path = _sweep_file(tmp_path, samples=3, duration=0.05)
    out = tmp_path / "out"
    cmd = [sys.executable, "-c", "from flexlink.cli import main; main()", "sweep", str(path),
           "--out", str(out), "--workers", "1", "--json", "--no-report"]  # fmt: skip
    proc = subprocess.Popen(cmd, env=_env(), start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        _wait_for(lambda: len(_complete(out)) >= 1 or proc.poll() is not None, 240, "1 run")
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does: the whole group
        _, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert proc.returncode == 130, stderr
    assert "rerun to resume" in stderr and "Traceback" not in stderr
    rows = read_index(out / INDEX_FILE)
    assert not [r for r in rows if r["status"] == "running"]
    assert not list(out.rglob(".*.tmp")) and not list(out.glob(".*.parquet"))
    done = _complete(out)
    rerun = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    payload = json.loads(rerun.stdout)
    assert payload["n_skipped"] == len(done) and payload["n_done"] == 6 - len(done)
