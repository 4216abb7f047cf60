"""``flexlink list``, ``flexlink show``, ``--set`` overrides and ``python -m flexlink``."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

from typer.testing import CliRunner

import flexlink.cli.commands  # noqa: F401
from conftest import assert_one_line_error
from flexlink import __version__
from flexlink.cli import app
from flexlink.experiments import load_experiment, shipped_experiments

runner = CliRunner()


def test_list_names_every_shipped_experiment_mechanism_and_parameter_set() -> None:
    result = runner.invoke(app, ["list", "--json"])
    assert result.exit_code == 0, result.output
    listing = json.loads(result.stdout)
    assert sorted(listing["experiments"]) == shipped_experiments()
    assert "five-bar" in listing["mechanisms"] and "paper-5r" in listing["parameter_sets"]
    assert listing["experiments"]["paper"] == load_experiment("paper").description


def test_show_prints_a_complete_file_that_loads_back_to_the_same_experiment(
    tmp_path: Path,
) -> None:
    for name in shipped_experiments():
        result = runner.invoke(app, ["show", name])
        assert result.exit_code == 0, result.output
        assert "base" not in tomllib.loads(result.stdout)  # merged: stands on its own
        file = tmp_path / f"{name}.toml"
        file.write_text(result.stdout, encoding="utf-8")
        assert load_experiment(file) == load_experiment(name), name


def test_set_overrides_are_validated_like_the_file(tmp_path: Path) -> None:
    sets = ["seed=3", "plant.mass_factor=1.1", 'trajectory.path="line"',
            "trajectory.points_m=[[0.1, 0.5], [0.2, 0.5]]"]  # fmt: skip
    result = runner.invoke(app, ["show", "paper", "--json", *(f"--set={s}" for s in sets)])
    assert result.exit_code == 0, result.output
    shown = json.loads(result.stdout)
    assert shown["seed"] == 3 and shown["plant"]["mass_factor"] == 1.1
    assert shown["trajectory"]["path"] == "line" and "radius_m" not in shown["trajectory"]
    for bad, words in (("plant.massfactor=2", "plant.massfactor: unknown key"),
                       ("seed", "expected KEY=VALUE"),
                       ("controller.Hp=0", "controller.Hp")):  # fmt: skip
        line = assert_one_line_error(runner.invoke(app, ["run", "paper", "--set", bad]))
        assert "--set" in line and words in line, line


def test_python_dash_m_runs_the_command_line() -> None:
    done = subprocess.run([sys.executable, "-m", "flexlink", "--version"], capture_output=True,
                          text=True, timeout=120)  # fmt: skip
    assert done.returncode == 0 and done.stdout.strip() == f"flexlink {__version__}"
