"""A run directory never claims more than it holds: signals, kills, write failures, health.

The interruption tests run the installed command in a subprocess and send it real signals.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from typer.testing import CliRunner

import flexlink.cli.commands  # noqa: F401
from conftest import assert_one_line_error
from flexlink.cli import app
from flexlink.errors import ConfigurationError
from flexlink.experiments import load_experiment
from flexlink.results.health import assess_health
from flexlink.results.manifest import read_manifest

runner = CliRunner()
FLEXLINK = [sys.executable, "-c", "from flexlink.cli import main; main()"]


def _hidden(folder: Path) -> list[str]:
    """Temporary files left in ``folder`` (atomic writes use hidden names)."""
    return [p.name for p in folder.iterdir() if p.name.startswith(".")]


def _wait_for(predicate, timeout_s: float = 120.0) -> None:
    end = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > end:
            raise AssertionError("timed out waiting for the subprocess")
        time.sleep(0.05)


def _status(folder: Path) -> str | None:
    try:
        manifest = read_manifest(folder)
    except ConfigurationError:  # being replaced right now
        return None
    return None if manifest is None else manifest["status"]


def _handles_sigterm(pid: int) -> bool:
    """Whether process ``pid`` has a handler for SIGTERM (Linux: the SigCgt mask)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) >> (signal.SIGTERM - 1) & 1)
    return False


def _experiment(tmp_path: Path, name: str, tables: str) -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(f'base = "paper"\nname = "{name}"\n{tables}\n', encoding="utf-8")
    return path


# ---------------------------------------------------------------------------------- signals
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_the_simulation_ends_the_run_and_writes_what_it_recorded(
    tmp_path: Path, sig: signal.Signals
) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [*FLEXLINK, "run", "paper", "--out", str(out), "--no-report", "--duration", "60"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    _wait_for(lambda: _status(out) == "running")
    time.sleep(4.0)  # into the loop of a 60 s run, past loading the compiled kernels
    sent = time.monotonic()
    proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 128 + sig
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: interrupted by "), stderr
    assert signal.Signals(sig).name in lines[0] and "Traceback" not in stderr
    manifest = read_manifest(out)
    assert manifest["status"] == "interrupted" and manifest["exit_code"] == 128 + sig
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["completed"] is False and metrics["status"] == "interrupted"
    assert 0 < metrics["n_samples"] < 60_000
    assert sorted(manifest["files"]) == sorted(p.name for p in out.iterdir()
                                               if p.name != "manifest.json")  # fmt: skip
    assert _hidden(out) == []
    assert time.monotonic() - sent < 60  # the loop stopped; writing took the rest


_SLOW_WRITE = """
import sys, time
import flexlink.results.timeseries as ts
from flexlink.atomic import atomic_path

def slow_write(dataset, path):
    with atomic_path(path) as tmp:
        tmp.write_bytes(b"partial")
        print("WRITING", flush=True)
        time.sleep(60)

ts.write_dataset = slow_write
from flexlink.cli import main
sys.argv = ["flexlink", "run", "paper", "--duration", "0.02", "--out", sys.argv[1]]
main()
"""


def test_a_signal_while_writing_leaves_no_temporary_file_and_no_false_success(
    tmp_path: Path,
) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-c", _SLOW_WRITE, str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "WRITING"
    assert _hidden(out)  # the temporary file of run.nc is there while it is written
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143, stderr
    assert stderr.strip().splitlines() == [
        "error: interrupted by SIGTERM while writing the results"
    ]
    assert _hidden(out) == []
    assert not (out / "metrics.json").exists() and not (out / "run.nc").exists()
    manifest = read_manifest(out)
    assert manifest["status"] == "interrupted" and manifest["files"] == []


def test_a_killed_run_reads_as_partial(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [*FLEXLINK, "run", "paper", "--out", str(out), "--no-report", "--duration", "20"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    _wait_for(lambda: _status(out) == "running")
    time.sleep(0.5)
    proc.kill()
    proc.wait(timeout=30)
    assert _status(out) == "running"
    assert not (out / "metrics.json").exists()
    for command in (["report", str(out)], ["compare", str(out), str(out)],
                    ["animate", str(out)]):  # fmt: skip
        assert "partial run" in assert_one_line_error(runner.invoke(app, command))
    # and a new run replaces it only with --force
    again = runner.invoke(app, ["run", "paper", "--out", str(out), "--duration", "0.01"])
    assert "already exist" in assert_one_line_error(again)


def test_a_write_failure_marks_the_directory_failed_and_says_why(tmp_path: Path) -> None:
    out = tmp_path / "run"
    script = """
import errno, sys
import matplotlib.figure
def full(*args, **kwargs):
    raise OSError(errno.ENOSPC, "No space left on device")
matplotlib.figure.Figure.savefig = full
from flexlink.cli import main
sys.argv = ["flexlink", "run", "paper", "--duration", "0.02", "--out", sys.argv[1]]
main()
"""
    done = subprocess.run([sys.executable, "-c", script, str(out)], capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "No space left on device" in lines[0], done.stderr
    assert lines[0].startswith("error: cannot write ") and ".png" in lines[0]
    manifest = read_manifest(out)
    assert manifest["status"] == "failed" and "No space left" in manifest["reason"]
    assert manifest["files"] == ["run.nc"]  # what was written before the failure
    assert not (out / "metrics.json").exists()
    assert _hidden(out) == []


# ---------------------------------------------------------------------------------- health
def test_a_run_that_completes_without_doing_its_job_is_unhealthy(tmp_path: Path) -> None:
    weak = _experiment(tmp_path, "weak", "[controller]\ntorque_min_Nm = -1e-4\n"
                                         "torque_max_Nm = 1e-4")  # fmt: skip
    out = tmp_path / "weak-run"
    result = runner.invoke(app, ["run", str(weak), "--out", str(out), "--duration", "0.4",
                                 "--json", "--no-report"])  # fmt: skip
    assert result.exit_code == 3, result.output
    metrics = json.loads(result.stdout)
    assert metrics["completed"] is True and metrics["health"] == "unhealthy"
    reasons = " | ".join(metrics["health_reasons"])
    assert "limits.joint_error_max_deg" in reasons and "limits.saturated_fraction_max" in reasons
    assert metrics["torque_saturated_fraction"] > 0.9
    assert read_manifest(out)["health"] == "unhealthy"
    assert "unhealthy" in result.stderr
    report = runner.invoke(app, ["report", str(out)])
    assert report.exit_code == 0, report.output
    page = (out / "report.html").read_text(encoding="utf-8")
    assert 'class="badge bad">unhealthy' in page and "limits.joint_error_max_deg" in page
    shown = runner.invoke(app, ["compare", str(out), str(out), "--json"])
    assert [r["health"] for r in json.loads(shown.stdout)["runs"]] == ["unhealthy"] * 2


def _fake_run(nis: np.ndarray, tau: np.ndarray, m: int = 4) -> SimpleNamespace:
    return SimpleNamespace(nis=nis, tau=tau, t=1e-3 * np.arange(nis.size),
                           y_names=tuple(f"y{i}" for i in range(m)),
                           completed=True)  # fmt: skip


def test_estimator_consistency_is_a_warning_unless_a_limit_requires_it() -> None:
    rng = np.random.default_rng(0)
    tau = np.zeros((2000, 2))
    good = {"joint_error_max_deg": [0.01, 0.01], "cartesian_error_max_mm": 0.1, "qp_failures": 0}
    limits = load_experiment("paper").limits.model_dump()
    consistent = rng.chisquare(4, size=2000)
    verdict = assess_health(_fake_run(consistent, tau), good, limits, (-5.0, 5.0))
    assert verdict["health"] == "healthy" and verdict["estimator_consistent"] is True, verdict
    assert verdict["estimator_warning"] is None
    for factor, which in ((1e-2, "under-confident"), (100.0, "over-confident")):
        verdict = assess_health(_fake_run(factor * consistent, tau), good, limits, (-5.0, 5.0))
        assert verdict["health"] == "healthy" and verdict["estimator_consistent"] is False
        assert which in verdict["estimator_warning"]
        # the figure quoted is the metric of that name
        assert f"nis_test_mean {verdict['nis_test_mean']:.4g}" in verdict["estimator_warning"]
    strict = {**limits, "require_consistent_estimator": True}
    verdict = assess_health(_fake_run(100 * consistent, tau), good, strict, (-5, 5))
    assert verdict["health"] == "unhealthy"
    assert "limits.require_consistent_estimator" in verdict["health_reasons"][0]
    short = assess_health(_fake_run(100 * consistent[:80], tau[:80]), good, strict, (-5, 5))
    assert short["health"] == "healthy" and short["estimator_consistent"] is None  # 30 samples
    assert [line.split(":")[0] for line in short["limits_not_tested"]] == [
        "limits.require_consistent_estimator"
    ]


def test_each_limit_bounds_the_metric_of_its_name_and_quotes_it() -> None:
    tau = np.zeros((100, 2))
    measured = {"joint_error_max_deg": [0.01, 0.2], "joint_tracking_error_max_deg": [0.3, 0.02],
                "cartesian_error_max_mm": 0.1, "residual_vibration_mm": None,
                "qp_failures": 2}  # fmt: skip
    limits = {**load_experiment("paper").limits.model_dump(), "qp_failures_max": 1,
              "joint_tracking_error_max_deg": 0.25, "residual_vibration_max_mm": 0.1}  # fmt: skip
    verdict = assess_health(_fake_run(np.ones(100), tau), measured, limits, (-5.0, 5.0))
    reasons = verdict["health_reasons"]
    assert verdict["health"] == "unhealthy" and len(reasons) == 3, reasons
    assert "joint_error_max_deg[2] 0.2° > 0.12°" in reasons[0]
    assert "joint_tracking_error_max_deg[1] 0.3° > 0.25°" in reasons[1]
    assert "qp_failures 2 > 1" in reasons[2]
    # the run ended before the motion did: its residual vibration cannot be tested
    assert verdict["limits_not_tested"] == [
        "limits.residual_vibration_max_mm: the run ended before the motion did"
    ]


def test_health_counts_saturated_samples() -> None:
    tau = np.zeros((100, 2))
    tau[:10, 1] = 5.0
    good = {"joint_error_max_deg": [0.01, 0.01], "cartesian_error_max_mm": 0.1}
    limits = load_experiment("paper").limits.model_dump()
    verdict = assess_health(_fake_run(np.ones(100), tau), good, limits, (-5.0, 5.0))
    assert verdict["torque_saturated_fraction"] == pytest.approx(0.1)
    assert verdict["health"] == "unhealthy"
    loose = {**limits, "saturated_fraction_max": 0.2}
    assert assess_health(_fake_run(np.ones(100), tau), good, loose, (-5, 5))["health"] == "healthy"


# ---------------------------------------------------------------------------------- divergence
@pytest.mark.parametrize(
    ("key", "value", "kind", "unit"),
    [("max_elastic_m", "1e-4", "translation", " m "), ("max_elastic_rad", "1e-4", "rotation",
                                                        " rad ")],
)  # fmt: skip
def test_divergence_names_the_kind_that_tripped_in_its_own_unit(
    tmp_path: Path, key: str, value: str, kind: str, unit: str
) -> None:
    file = _experiment(tmp_path, key, f"[simulation]\n{key} = {value}")
    out = tmp_path / "out"
    result = runner.invoke(app, ["run", str(file), "--out", str(out), "--no-report"])
    assert result.exit_code == 4, result.output  # diverged
    line = result.stderr.strip().splitlines()[-1]
    assert f"elastic {kind}" in line and unit in line and f"simulation.{key}" in line, line
    assert read_manifest(out)["status"] == "incomplete"
    assert json.loads((out / "metrics.json").read_text())["health"] is None


# ---------------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    ("tables", "names"),
    [
        ("[simulation]\nsettle_s = 1e9", "settle_s"),
        ("[simulation]\nintegrator_step_s = 1e-12", "integrator_step_s"),
        ("[controller]\nTs_s = 10.0", "controller.Ts_s"),
        ("[controller]\nHp = 100000", "controller.Hp"),
        ("[controller]\nweight_elastic = inf", "controller.weight_elastic"),
        ("[trajectory]\nduration_s = 0.6", "duration_s"),
        ("[controller]\nterminal_factor = 2.0", "terminal_factor"),
        ('[trajectory]\npath = "line"\npoints_m = [[0.1, 0.5], [0.2, 0.5]]\nradius_m = 0.1',
         "radius_m"),
    ],
)  # fmt: skip
def test_bad_experiment_values_fail_fast_naming_file_and_key(
    tmp_path: Path, tables: str, names: str
) -> None:
    file = _experiment(tmp_path, "bad", tables)
    out = tmp_path / "out"
    start = time.monotonic()
    line = assert_one_line_error(runner.invoke(app, ["run", str(file), "--out", str(out)]))
    assert time.monotonic() - start < 30
    assert str(file) in line and names in line, line
    assert not out.exists()


def test_run_length_is_checked_before_anything_is_written(tmp_path: Path) -> None:
    out = tmp_path / "out"
    for duration, words in (("1e9", "more than"), ("1e-9", "shorter than one")):
        result = runner.invoke(app, ["run", "paper", "--out", str(out), "--duration", duration])
        assert words in assert_one_line_error(result)
        assert not out.exists()


def test_unwritable_output_is_refused_before_the_run() -> None:
    for target in ("/proc/flexlink-run", "/sys/flexlink-run"):
        start = time.monotonic()
        line = assert_one_line_error(runner.invoke(app, ["run", "paper", "--out", target]))
        assert "--out" in line and target in line
        assert time.monotonic() - start < 30  # refused before the simulation


def test_deeply_nested_toml_is_a_one_line_error(tmp_path: Path) -> None:
    file = tmp_path / "deep.toml"
    file.write_text("name = 'x'\nseed = " + "[" * 100_000 + "]" * 100_000 + "\n")
    assert "nested too deeply" in assert_one_line_error(runner.invoke(app, ["run", str(file)]))


def test_inherited_keys_that_no_longer_apply_are_dropped(tmp_path: Path) -> None:
    line = _experiment(tmp_path, "line", '[trajectory]\npath = "line"\n'
                                         "points_m = [[0.1, 0.5], [0.2, 0.5]]")  # fmt: skip
    config = load_experiment(line)
    assert config.trajectory.path == "line"
    assert "radius_m" not in config.trajectory.model_fields_set  # the circle's, from paper


def test_a_relative_parameter_set_resolves_against_its_experiment_file(tmp_path: Path) -> None:
    from importlib import resources

    folder = tmp_path / "study"
    folder.mkdir()
    text = (resources.files("flexlink.params") / "data" / "paper-5r.toml").read_text()
    (folder / "steel.toml").write_text(text.replace("200e9", "180e9", 1))
    file = _experiment(folder, "soft", '[plant]\nparameter_set = "steel.toml"')
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    cwd = Path.cwd()
    os.chdir(elsewhere)
    try:
        config = load_experiment(file)
    finally:
        os.chdir(cwd)
    assert Path(config.plant.parameter_set) == folder / "steel.toml"


def test_any_command_interrupted_ends_in_one_line(tmp_path: Path) -> None:
    """An open-loop simulation ends at the next output sample, writes what it recorded."""
    out = tmp_path / "sim"
    proc = subprocess.Popen(
        [*FLEXLINK, "simulate", "five-bar", "--torque", "0,0", "--duration", "200",
         "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    _wait_for(lambda: _handles_sigterm(proc.pid))  # the command's signal handlers are in place
    time.sleep(4.0)  # into a run of minutes, past loading the compiled kernels
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert stderr.strip().splitlines() == ["error: interrupted by SIGINT"]
    import xarray as xr

    if out.exists():  # the simulation had started: what it recorded is written, marked so
        with xr.open_dataset(out / "simulation.nc") as ds:
            assert ds.attrs["status"] == "incomplete" and "interrupted" in ds.attrs["message"]
        assert _hidden(out) == []


def test_a_run_is_never_saved_into_a_sweeps_directory(tmp_path: Path) -> None:
    """With force=True too: the sweep's report.html is the sweep's, not a run's to replace."""
    from flexlink import run as run_experiment

    sweep_dir = tmp_path / "sweep"
    sweep_dir.mkdir()
    (sweep_dir / "index.parquet").write_bytes(b"PAR1")
    (sweep_dir / "report.html").write_text("the sweep's report")
    result = run_experiment("paper", duration=0.01)
    with pytest.raises(ConfigurationError, match="holds a sweep"):
        result.save(sweep_dir, force=True)
    assert (sweep_dir / "report.html").read_text() == "the sweep's report"
    assert sorted(p.name for p in sweep_dir.iterdir()) == ["index.parquet", "report.html"]
