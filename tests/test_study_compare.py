"""``flexlink compare`` with sweep directories: a sweep of cases stands for its nominal run, with
its lost runs and the worst value of each metric over its cases (checked against its index)."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

import flexlink.cli.commands  # noqa: F401  (registers the commands)
from conftest import assert_one_line_error
from flexlink.cli import app
from flexlink.interrupts import InterruptGuard
from flexlink.studies import load_sweep, run_sweep
from flexlink.studies.compare import WORST_PREFIX
from flexlink.studies.engine import dask_client

CASES = """
base = "{base}"
[sweep]
seed = 3
duration_s = 0.03
[[sweep.case]]
name = "{first}"
[[sweep.case]]
name = "softer"
set = {{ "plant.stiffness_factor" = 0.9 }}
[[sweep.case]]
name = "heavier"
set = {{ "plant.mass_factor" = 1.2 }}
"""


def _sweep(folder: Path, base: str, first: str = "nominal") -> Path:
    path = folder / f"{base}-{first}.toml"
    path.write_text(CASES.format(base=base, first=first), encoding="utf-8")
    with dask_client(2, processes=False) as client, InterruptGuard() as guard:
        outcome = run_sweep(load_sweep(path), folder / f"out-{base}-{first}", guard, client=client)
    assert outcome.n_done == 3
    return folder / f"out-{base}-{first}"


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("compare-sweeps")
    return _sweep(folder, "robust"), _sweep(folder, "pd-feedforward")


def test_a_sweep_column_is_its_nominal_run_and_its_worst_over_the_cases(sweeps, tmp_path) -> None:
    robust, pd_ff = sweeps
    figure = tmp_path / "cmp.png"
    result = CliRunner().invoke(
        app, ["compare", str(robust), str(pd_ff), "--json", "--out", str(figure)]
    )
    assert result.exit_code == 0, result.output
    table = json.loads(result.stdout)
    assert [r["label"] for r in table["runs"]] == [robust.name, pd_ff.name]
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    metrics = table["metrics"]
    for column, sweep in enumerate((robust, pd_ff)):
        index = pd.read_parquet(sweep / "index.parquet")
        nominal = index[index.case == "nominal"].iloc[0]
        own = json.loads((sweep / "runs" / nominal.run_id / "metrics.json").read_text())
        assert metrics["cartesian_error_max_mm"][column] == own["cartesian_error_max_mm"]
        assert metrics["runs lost"][column] == int((index.status != "complete").sum())
        for name, col in (("cartesian_error_max_mm", "cartesian_error_max_mm"),
                          ("joint_error_max_deg[2]", "joint_error_max_deg_2")):  # fmt: skip
            worst = metrics[WORST_PREFIX + name][column]
            assert worst == pytest.approx(index[index.status == "complete"][col].max())
            assert worst >= metrics[name][column]
    assert WORST_PREFIX + "Ts_s" not in metrics  # settings are no metric of the sweep


def test_a_sweep_without_a_nominal_case_is_a_one_line_error(sweeps, tmp_path) -> None:
    other = _sweep(tmp_path, "robust", first="drawing")
    result = CliRunner().invoke(app, ["compare", str(other), str(sweeps[0])])
    message = assert_one_line_error(result)
    assert "no case named 'nominal'" in message
