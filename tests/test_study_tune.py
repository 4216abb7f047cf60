"""Tuning with Optuna on the sweep engine: resume from SQLite, the best experiment file, the
history plot, a diverged trial counted as failed, objective expressions and one-line errors.

Trials run 20 ms scenarios on a local cluster of threads in this process.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from flexlink.errors import ConfigurationError
from flexlink.experiments import load_experiment
from flexlink.interrupts import InterruptGuard
from flexlink.studies.engine import dask_client
from flexlink.studies.objective import Objective
from flexlink.studies.tune import load_tuning, run_tuning

TUNE = """
base = "paper"
[tune]
seed = 1
trials = {trials}
duration_s = 0.02
objective = "max(cartesian_error_max_mm) + 0 * p95(joint_error_max_deg_1)"
[[tune.param]]
key = "controller.weight_elastic"
low = 1e2
high = 1e4
log = true
[[tune.grid]]
key = "plant.stiffness_factor"
values = [0.97, 1.03]
"""


@pytest.fixture(scope="module")
def client():
    with dask_client(2, processes=False) as c:
        yield c


def _file(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "tune.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_tuning_resumes_and_writes_a_runnable_best_experiment(tmp_path: Path, client) -> None:
    out = tmp_path / "out"
    with InterruptGuard() as guard:
        first = run_tuning(load_tuning(_file(tmp_path, TUNE.format(trials=1))), out, guard,
                           client=client)  # fmt: skip
        assert (first["n_trials"], first["n_complete"]) == (1, 1)
        again = run_tuning(load_tuning(_file(tmp_path, TUNE.format(trials=1))), out, guard,
                           client=client)  # fmt: skip
        assert again["n_trials"] == 1  # resumed from study.db: nothing more to do
        more = run_tuning(load_tuning(_file(tmp_path, TUNE.format(trials=2))), out, guard,
                          client=client)  # fmt: skip
    assert more["n_trials"] == 2 and more["n_complete"] == 2
    history = json.loads((out / "history.json").read_text())
    assert [h["number"] for h in history] == [0, 1]
    values = [h["value"] for h in history]
    assert more["best_value"] == min(values)
    best = load_experiment(more["best_file"])
    weight = more["best_params"]["controller.weight_elastic"]
    assert best.controller.weight_elastic == pytest.approx(weight)
    assert best.name == "paper-tuned" and best.plant.stiffness_factor == 1.0
    assert (out / "history.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(list((out / "trials").iterdir())) == 2  # one sweep directory per trial


def test_a_diverging_trial_is_a_failed_trial(tmp_path: Path, client) -> None:
    text = TUNE.format(trials=1).replace(
        '"controller.weight_elastic"', '"simulation.max_elastic_m"'
    )
    text = text.replace("low = 1e2\nhigh = 1e4", "low = 1e-9\nhigh = 2e-9")
    with InterruptGuard() as guard:
        outcome = run_tuning(load_tuning(_file(tmp_path, text)), tmp_path / "out", guard,
                             client=client)  # fmt: skip
    assert (outcome["n_failed"], outcome["n_complete"], outcome["best_file"]) == (1, 0, None)
    (trial,) = json.loads((tmp_path / "out" / "history.json").read_text())
    assert trial["state"] == "FAIL" and "diverged" in trial["reason"]


def test_objective_expressions() -> None:
    runs = [{"a": 1.0, "b": 2.0}, {"a": 3.0, "b": 4.0}]
    assert Objective("max(a) + 2 * min(b)").evaluate(runs) == 7.0
    assert Objective("mean(a * b)").evaluate(runs) == 7.0
    assert Objective("a").evaluate(runs[:1]) == 1.0
    with pytest.raises(ValueError, match="must aggregate"):
        Objective("a").evaluate(runs)
    with pytest.raises(ValueError, match="no metric 'c'"):
        Objective("max(c)").evaluate(runs)
    for bad in ("__import__('os')", "a.b", "sum(a)", "max(a, b)", "a if b else a"):
        with pytest.raises(ValueError):
            Objective(bad)


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (("objective = ", "objective = 'sum(a)' #"), "tune.objective: unknown function sum()"),
        (("low = 1e2", "low = 1e5"), "tune.param[0]: low (100000.0) must be < high"),
        (("low = 1e2", "low = -1.0"), "tune.param[0]: a log scale needs low > 0"),
        (("trials = 2", "trials = 0"), "tune.trials: Input should be greater than or equal"),
        (('"controller.weight_elastic"', '"controller.nope"'),
         "tune.param[0]: controller.nope: unknown key"),
    ],
)  # fmt: skip
def test_bad_tuning_files_are_one_line_errors(tmp_path: Path, change, expected) -> None:
    path = _file(tmp_path, TUNE.format(trials=2).replace(*change, 1))
    with pytest.raises(ConfigurationError) as info:
        load_tuning(path)
    message = str(info.value)
    assert "\n" not in message and message.startswith(str(path))
    assert expected in message, message
