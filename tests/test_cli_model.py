"""Smoke tests of the model commands of the CLI: ``modes``, ``simulate`` and ``bench model``."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import xarray as xr
from typer.testing import CliRunner

import flexlink.cli.commands  # noqa: F401  (registers the commands)
from conftest import assert_one_line_error
from flexlink.cli import app

runner = CliRunner()


def invoke(*args: str):
    """Run the CLI in-process with ``args``."""
    return runner.invoke(app, list(args))


def test_modes_five_bar_json_has_24_elastic_coordinates_and_plausible_first_mode() -> None:
    result = invoke("modes", "five-bar", "--json")
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    assert {"mechanism", "q_deg", "condition", "n_elastic", "frequencies_hz"} <= set(payload)
    assert payload["mechanism"] == "five-bar"
    assert payload["condition"] == "locked"
    assert payload["n_elastic"] == 24
    assert len(payload["frequencies_hz"]) == 24
    assert 5.0 < payload["frequencies_hz"][0] < 50.0
    assert payload["frequencies_hz"] == sorted(payload["frequencies_hz"])
    # default configuration: end-effector at the circle centre, elbows out
    assert payload["q_deg"] == pytest.approx([161.35, 18.65], abs=0.01)
    assert payload["end_effector_m"] == pytest.approx([0.15, 0.51], abs=1e-9)


def test_modes_at_free_count_and_table() -> None:
    free = json.loads(invoke("modes", "five-bar", "--at", "0.15,0.5", "--free", "--json").stdout)
    assert free["condition"] == "free"
    assert len(free["frequencies_hz"]) == 24
    few = json.loads(invoke("modes", "four-bar", "--q", "60", "--count", "3", "--json").stdout)
    assert few["n_elastic"] == 18 and len(few["frequencies_hz"]) == 3
    table = invoke("modes", "single-link", "--elements", "3")
    assert table.exit_code == 0, table.output
    assert "frequency [Hz]" in table.stdout


def test_simulate_writes_netcdf_and_png_and_refuses_to_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "run"
    args = ["simulate", "five-bar", "--q", "161.35,18.65", "--torque", "0.05,-0.05"]
    args += ["--duration", "0.02", "--out", str(out)]
    result = invoke(*args, "--json")
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    for key in ("t_end", "q_deg", "end_effector_m", "elastic_max_m", "energy_drift"):
        assert key in payload
    assert payload["t_end"] == pytest.approx(0.02)
    assert len(payload["q_deg"]) == 2 and len(payload["end_effector_m"]) == 2
    assert payload["elastic_max_m"] > 0.0
    with xr.open_dataset(out / "simulation.nc") as ds:
        assert ds.sizes["time"] == 21
        assert ds["q1"].attrs["units"] == "rad"
        assert ds["time"].attrs["units"] == "s"
        assert ds["L2_mid_transverse"].attrs["units"] == "m"
        assert ds.attrs["status"] == "complete"
        assert ds.attrs["mechanism"] == "five-bar"
    assert (out / "simulation.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in out.iterdir()) == ["simulation.nc", "simulation.png"]
    message = assert_one_line_error(invoke(*args, "--json"))
    assert "--force" in message
    assert invoke(*args, "--force", "--json").exit_code == 0


def test_simulate_divergence_is_reported_and_recorded(tmp_path: Path) -> None:
    # large torques drive the 5-R into a singular configuration within 0.35 s
    result = invoke(
        "simulate", "five-bar", "--torque", "1,1", "--duration", "0.5", "--out", str(tmp_path),
        "--json",
    )  # fmt: skip
    assert_one_line_error(result, code=4)  # diverged
    payload = json.loads(result.stdout)
    assert payload["completed"] is False
    with xr.open_dataset(tmp_path / "simulation.nc") as ds:
        assert ds.attrs["status"] == "incomplete" and ds.attrs["completed"] == 0
        assert float(ds["time"][-1]) < 0.5


@pytest.mark.parametrize(
    "args",
    [
        ["modes", "five-bar", "--q", "1,2,3"],
        ["modes", "five-bar", "--q", "a,b"],
        ["modes", "five-bar", "--q", "60,120"],  # elbows coincide: the loop is singular
        ["modes", "five-bar", "--at", "1,1"],
        ["modes", "four-bar", "--at", "0.1,0.1"],
        ["modes", "five-bar", "--elements", "0"],
        ["modes", "nine-bar"],
        ["simulate", "five-bar", "--torque", "0,0", "--duration", "-1"],
        ["simulate", "five-bar", "--torque", "0", "--duration", "0.1"],
    ],
)
def test_bad_input_gives_one_line_and_exit_2(args: list[str]) -> None:
    assert_one_line_error(invoke(*args))


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["modes", "five-bar", "--elements", "10000"], "an integer from 1 to 64, got 10000"),
        (["linearize", "five-bar", "--elements", "10000", "--out", "m.npz"], "--elements"),
        (["modes", "five-bar", "--q", "1e308,1e308"], "between -360 and 360 deg"),
        (["simulate", "five-bar", "--torque", "0,0", "--duration", "1", "--sample", "1e-9"],
         "give --duration <= 0.0197 s, a longer --sample"),
        (["simulate", "five-bar", "--torque", "0,0", "--duration", "1", "--elements", "64"],
         "1540 states"),
        (["simulate", "five-bar", "--torque", "0,0", "--duration", "100", "--sample", "1e-4",
          "--step", "1e-4"], "25,000,000 values"),
        (["simulate", "five-bar", "--torque", "1e4,0", "--duration", "0.1"], "1000 N m"),
    ],
)  # fmt: skip
def test_what_would_exhaust_memory_or_time_is_refused_at_once(
    args: list[str], fragment: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    assert fragment in assert_one_line_error(invoke(*args))
    assert list(tmp_path.iterdir()) == []


def _flexlink_script() -> list[str]:
    found = shutil.which("flexlink") or str(Path(sys.executable).with_name("flexlink"))
    if not os.access(found, os.X_OK):
        pytest.skip("the flexlink script is not installed")
    return [found]


@pytest.mark.parametrize(
    "args", [["modes", "five-bar", "--at", "1,1"], ["simulate", "single-link", "--torque", "0"]]
)
def test_installed_script_reports_bad_input_in_one_line(args: list[str]) -> None:
    if "simulate" in args:
        args = [*args, "--duration", "0"]
    proc = subprocess.run(
        [*_flexlink_script(), *args], capture_output=True, text=True, timeout=300, check=False
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    assert proc.stdout == ""


def test_help_states_units() -> None:
    text = invoke("simulate", "--help").stdout
    for unit in ("degrees", "N m", "seconds"):
        assert unit in text
    assert "metres" in invoke("modes", "--help").stdout


def test_bench_model_runs() -> None:
    result = invoke("bench", "model", "--repeat", "1", "--duration", "0.01", "--json")
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    for key in (
        "f_median_us_python_call",
        "f_median_us_in_compiled_loop",
        "linearization_median_us_python_call",
        "simulation_sim_s_per_wall_s",
    ):
        assert payload[key] > 0.0


def test_bench_control_splits_the_sample_and_gives_the_real_time_ratio() -> None:
    result = invoke("bench", "control", "--repeat", "1", "--duration", "0.02", "--json")
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    parts = payload["sample_mean_us"]
    assert set(parts) == {"sensors", "controller", "plant", "prediction", "rest"}
    assert all(v > 0.0 for v in parts.values())
    assert payload["simulated_s"] == pytest.approx(0.02)
    wall_per_sample = payload["run_wall_time_s"] / 20 * 1e6
    assert sum(parts.values()) <= wall_per_sample  # the parts of a sample lie within the run
    assert payload["run_sim_s_per_wall_s"] == pytest.approx(0.02 / payload["run_wall_time_s"])
    assert payload["target_run_sim_s_per_wall_s"] == 5.0


def test_failed_write_leaves_nothing_behind(tmp_path: Path) -> None:
    from flexlink.results import write_dataset

    target = tmp_path / "run.nc"
    target.write_bytes(b"previous")
    bad = xr.Dataset({"a": ("time", [1.0, 2.0])}, attrs={"unstorable": object()})
    with pytest.raises((TypeError, ValueError)):
        write_dataset(bad, target)
    assert target.read_bytes() == b"previous"
    assert [p.name for p in tmp_path.iterdir()] == ["run.nc"]
