"""The Python API: ``flexlink.run``, ``Experiment.load(...).run()`` and the RunResult."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

import flexlink
import flexlink.cli.commands
from flexlink.cli import app
from flexlink.errors import ConfigurationError, FlexlinkError
from flexlink.results.manifest import read_manifest

DURATION = 0.05


@pytest.fixture(scope="module")
def short_run() -> flexlink.RunResult:
    return flexlink.run("paper", duration=DURATION)


def test_the_one_liner_gives_the_metrics_of_the_command(
    short_run: flexlink.RunResult, tmp_path: Path
) -> None:
    result = CliRunner().invoke(app, ["run", "paper", "--duration", str(DURATION), "--json"])
    assert result.exit_code == 0, result.output
    cli = json.loads(result.stdout)
    for key in ("joint_error_max_deg", "cartesian_error_max_mm", "nis_mean", "n_samples",
                "health", "status", "Hp", "Ts_s"):  # fmt: skip
        assert short_run.metrics[key] == cli[key], key
    assert short_run.completed and short_run.health == "healthy"


def test_the_result_carries_labelled_signals_figures_and_a_summary(
    short_run: flexlink.RunResult,
) -> None:
    ds = short_run.dataset
    assert ds.sizes["time"] == round(DURATION / 1e-3)
    assert ds["q_ref"].attrs["units"] == "rad" and ds["tau"].attrs["units"] == "N m"
    assert short_run.to_xarray() is ds
    for kind in ("path", "joints", "elastic", "torques", "sensitivity", "end_effector_error"):
        figure = short_run.plot(kind)
        assert figure.axes, kind
    with pytest.raises(ConfigurationError, match="figure kind"):
        short_run.plot("spectrum")
    page = short_run._repr_html_()
    assert "healthy" in page and "paper" in page
    assert "healthy" in repr(short_run)


def test_save_writes_the_directory_of_the_command(
    short_run: flexlink.RunResult, tmp_path: Path
) -> None:
    out = short_run.save(tmp_path / "run")
    manifest = read_manifest(out)
    assert manifest["status"] == "complete" and manifest["health"] == "healthy"
    assert {"run.nc", "metrics.json", "report.html"} <= set(manifest["files"])
    assert json.loads((out / "metrics.json").read_text()) == short_run.metrics
    with pytest.raises(FlexlinkError, match="already exist"):
        short_run.save(out)
    short_run.save(out, force=True, report=False)
    assert not (out / "report.html").exists()
    page = short_run.report(tmp_path / "page.html")
    assert "plotly" in page.read_text(encoding="utf-8")


def test_experiments_load_from_names_files_and_overrides() -> None:
    exp = flexlink.Experiment.load("paper", {"plant.mass_factor": 1.1})
    assert exp.plant.mechanism.links[0].section.mass_per_length_kg_m == pytest.approx(0.3102)
    heavy = flexlink.run("paper", duration=0.01, plant__payload_kg=0.02)
    assert heavy.experiment.plant.point_masses == {"C": 0.02}
    with pytest.raises(ConfigurationError, match="unknown key"):
        flexlink.run("paper", duration=0.01, plant__mass=1.0)
