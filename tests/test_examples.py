"""Every script in ``examples/`` runs to completion (in a fresh working directory)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SCRIPTS = sorted(EXAMPLES.glob("*.py"))


def run_script(script: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    """Run ``script`` with this interpreter in ``cwd``; on failure, fail with its stderr."""
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run(
        [sys.executable, str(script), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert proc.returncode == 0, f"{script.name} exited {proc.returncode}:\n{proc.stderr}"
    assert proc.stdout.strip(), f"{script.name} printed nothing"
    return proc


def test_the_documented_examples_exist() -> None:
    names = [p.name for p in SCRIPTS]
    for expected in (
        "01_model_and_modes.py",
        "02_planning.py",
        "03_paper_experiment.py",
        "04_custom_experiment.py",
        "05_custom_controller.py",
    ):
        assert expected in names


@pytest.mark.parametrize("script", SCRIPTS, ids=[p.stem for p in SCRIPTS])
def test_example_runs(script: Path, tmp_path: Path) -> None:
    run_script(script, tmp_path)
    # examples write nothing into the working directory unless asked to
    assert list(tmp_path.iterdir()) == []


def test_paper_example_writes_into_the_given_directory(tmp_path: Path) -> None:
    out = tmp_path / "paper"
    proc = run_script(EXAMPLES / "03_paper_experiment.py", tmp_path, str(out))
    assert (out / "run.nc").is_file() and (out / "metrics.json").is_file()
    assert "joint errors max" in proc.stdout
