"""Sweep files, their expansion into runs, the run index and the summary (no Dask here)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from flexlink.errors import ConfigurationError
from flexlink.studies import load_sweep, shipped_sweeps
from flexlink.studies.aggregate import summarize, sweep_dataset
from flexlink.studies.index import read_index, scalar_metrics, write_index

SWEEP = """
base = "paper"
[sweep]
seed = 7
duration_s = 0.02
[[sweep.grid]]
key = "plant.stiffness_factor"
values = [0.95, 1.0, 1.05]
[[sweep.random]]
key = "sensors.gauge_noise_m"
distribution = "lognormal"
median = 1e-6
sigma = 0.3
samples = 2
"""


def _write(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_runs_are_the_grid_times_the_samples_with_stable_ids(tmp_path: Path) -> None:
    spec = load_sweep(_write(tmp_path, SWEEP))
    assert len(spec.runs) == 6
    assert spec.axes == ["plant.stiffness_factor", "sensors.gauge_noise_m"]
    assert [r.overrides["plant.stiffness_factor"] for r in spec.runs] == [0.95] * 2 + [1.0] * 2 + [
        1.05
    ] * 2
    noise = [r.overrides["sensors.gauge_noise_m"] for r in spec.runs]
    assert noise[:2] == noise[2:4] == noise[4:] and noise[0] != noise[1]
    again = load_sweep(_write(tmp_path, SWEEP, "copy.toml"))
    assert [r.run_id for r in again.runs] == [r.run_id for r in spec.runs]
    assert [r.overrides for r in again.runs] == [r.overrides for r in spec.runs]
    assert len({r.run_id for r in spec.runs}) == 6
    assert len({r.overrides["seed"] for r in spec.runs}) == 6  # seeds derived per run


def test_more_samples_keep_the_earlier_ones_and_a_new_seed_changes_them(tmp_path: Path) -> None:
    spec = load_sweep(_write(tmp_path, SWEEP))
    more = load_sweep(_write(tmp_path, SWEEP.replace("samples = 2", "samples = 3"), "more.toml"))
    assert {r.run_id for r in spec.runs} < {r.run_id for r in more.runs}
    other = load_sweep(_write(tmp_path, SWEEP.replace("seed = 7", "seed = 8"), "other.toml"))
    assert not {r.run_id for r in spec.runs} & {r.run_id for r in other.runs}


def test_replicates_and_an_explicit_seed_axis(tmp_path: Path) -> None:
    text = 'base = "paper"\n[sweep]\nseed = 0\nreplicates = 3\n'
    spec = load_sweep(_write(tmp_path, text))
    assert [r.replicate for r in spec.runs] == [0, 1, 2]
    assert len({r.overrides["seed"] for r in spec.runs}) == 3
    axis = '[[sweep.grid]]\nkey = "seed"\nvalues = [4, 5]\n'
    seeded = load_sweep(_write(tmp_path, text.replace("replicates = 3", "") + axis, "s.toml"))
    assert [r.overrides for r in seeded.runs] == [{"seed": 4}, {"seed": 5}]


def test_the_shipped_sweep_loads() -> None:
    assert {"robustness", "robustness-quick"} <= set(shipped_sweeps())
    spec = load_sweep("robustness-quick")
    assert len(spec.runs) == 20 and spec.duration_s == 0.3


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (("seed = 7\n", ""), "sweep.seed: missing required key"),
        (("seed = 7\n", "seed = 7\nworkers = 2\n"), "sweep.workers: unknown key"),
        (('distribution = "lognormal"', 'distribution = "cauchy"'), "sweep.random[0]: "
         "distribution must be"),
        (("samples = 2", "samples = 0"), "sweep.random[0].samples: Input should be greater"),
        (("sigma = 0.3", "sigma = -1.0"), "sweep.random[0].sigma: Input should be greater than 0"),
        (('"plant.stiffness_factor"', '"plant.stiffness"'),
         "sweep.grid[0]: plant.stiffness: unknown key"),
        (("[0.95, 1.0, 1.05]", "[0.95, -1.0]"),
         "sweep.grid[0]: plant.stiffness_factor: Input should be greater than"),
        (("[0.95, 1.0, 1.05]", "[1.0, 1.0]"), "sweep.grid[0]: values of plant.stiffness_factor "
         "must be distinct"),
        (('base = "paper"', 'base = "nope"'), "base: experiment file"),
        (("duration_s = 0.02", "duration_s = 1e-9"), "sweep.duration_s:"),
    ],
)  # fmt: skip
def test_bad_sweep_files_are_one_line_errors(tmp_path: Path, change, expected) -> None:
    path = _write(tmp_path, SWEEP.replace(*change, 1))
    with pytest.raises(ConfigurationError) as info:
        load_sweep(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(str(path)), message
    assert expected in message, message


def test_random_axes_must_share_their_samples(tmp_path: Path) -> None:
    text = SWEEP + '[[sweep.random]]\nkey = "seed"\ndistribution = "uniform"\nlow = 0\n'
    text += "high = 1\nsamples = 3\n"
    with pytest.raises(ConfigurationError, match="same samples"):
        load_sweep(_write(tmp_path, text))


def test_metrics_are_flattened_to_scalars() -> None:
    flat = scalar_metrics({"a": [1.0, None], "b": {"x": 2, "y": {"z": 3.5}}, "c": True,
                           "health": "healthy", "health_reasons": ["x"], "message": "m",
                           "d": None})  # fmt: skip
    assert flat["a_1"] == 1.0 and math.isnan(flat["a_2"])
    assert flat["b_x"] == 2.0 and flat["b_y_z"] == 3.5 and flat["c"] == 1.0
    assert math.isnan(flat["d"]) and "health" not in flat and "message" not in flat


def test_index_round_trip_is_atomic_and_summary_counts(tmp_path: Path) -> None:
    rows = [
        {"run_id": "a", "index": 0, "k": 1.0, "status": "complete", "health": "healthy", "m": 1.0},
        {"run_id": "b", "index": 1, "k": 2.0, "status": "complete", "health": "unhealthy",
         "m": 3.0},
        {"run_id": "c", "index": 2, "k": 3.0, "status": "diverged", "health": None, "m": 9.0},
        {"run_id": "d", "index": 3, "k": 4.0, "status": "failed", "health": None},
    ]  # fmt: skip
    path = write_index(rows, tmp_path / "index.parquet")
    back = read_index(path)
    assert [r["run_id"] for r in back] == ["a", "b", "c", "d"] and back[3]["m"] is None
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    summary = summarize(back, ["k"])
    assert summary["counts"]["completed"] == 2 and summary["counts"]["unhealthy"] == 1
    assert summary["counts"]["diverged"] == 1 and summary["counts"]["failed"] == 1
    assert summary["metrics"]["m"] == {"n": 2, "min": 1.0, "median": 2.0, "p95": 2.9, "max": 3.0}
    ds = sweep_dataset(back, ["k"])
    assert ds.sizes["run"] == 4 and list(ds["k"].values) == [1.0, 2.0, 3.0, 4.0]
    assert "m" in ds.data_vars and str(ds["status"].values[2]) == "diverged"


CASES = """base = "paper"
[sweep]
seed = 0
replicates = 2
[[sweep.grid]]
key = "sensors.gauge_noise_m"
values = [1e-6, 2e-6]
[[sweep.case]]
name = "nominal"
[[sweep.case]]
name = "soft-heavy"
set = { "plant.stiffness_factor" = 0.8, "plant.mass_factor" = 1.2 }
[[sweep.case]]
name = "payload"
set.plant.payload_kg = 0.05
"""


def test_cases_set_several_keys_at_once(tmp_path: Path) -> None:
    spec = load_sweep(_write(tmp_path, CASES))
    assert spec.axes == ["case", "sensors.gauge_noise_m"]
    assert len(spec.runs) == 3 * 2 * 2
    by_case = {}
    for run in spec.runs:
        by_case.setdefault(run.case, []).append(run)
    assert list(by_case) == ["nominal", "soft-heavy", "payload"]
    soft = by_case["soft-heavy"][0].overrides
    assert soft["plant.stiffness_factor"] == 0.8 and soft["plant.mass_factor"] == 1.2
    assert by_case["payload"][0].overrides["plant.payload_kg"] == 0.05  # nested tables too
    assert set(by_case["nominal"][0].overrides) == {"sensors.gauge_noise_m", "seed"}
    assert len({r.overrides["seed"] for r in spec.runs}) == len(spec.runs)
    assert len({r.run_id for r in spec.runs}) == len(spec.runs)
    assert [r.run_id for r in load_sweep(_write(tmp_path, CASES, "again.toml")).runs] == [
        r.run_id for r in spec.runs
    ]
    assert spec.runs[4].axis_value("case") == "soft-heavy"


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (('name = "payload"', 'name = "nominal"'), "case name 'nominal' is used more than once"),
        (
            ("set.plant.payload_kg", "set.sensors.gauge_noise_m"),
            "case 'payload' sets sensors.gauge_noise_m, which an axis sweeps",
        ),
        (
            ("payload_kg = 0.05", "payload_kgs = 0.05"),
            "sweep.case[2] (payload): plant.payload_kgs: unknown key",
        ),
        (
            ("payload_kg = 0.05", "payload_kg = -1.0"),
            "sweep.case[2] (payload): plant.payload_kg: Input should be greater than or equal",
        ),
        (('name = "payload"', 'name = "pay load"'), "sweep.case[2].name: String should match"),
    ],
)
def test_bad_cases_are_one_line_errors(tmp_path: Path, change, expected) -> None:
    with pytest.raises(ConfigurationError) as info:
        load_sweep(_write(tmp_path, CASES.replace(*change)))
    assert expected in str(info.value) and "\n" not in str(info.value)


def test_the_summary_of_a_sweep_of_cases_gives_each_case_its_worst_values() -> None:
    rows = [
        {"run_id": "a", "case": "nominal", "status": "complete", "health": "healthy", "e": 1.0},
        {"run_id": "b", "case": "nominal", "status": "complete", "health": "healthy", "e": 2.0},
        {"run_id": "c", "case": "soft", "status": "complete", "health": "unhealthy", "e": 5.0},
        {"run_id": "d", "case": "soft", "status": "diverged", "health": None, "e": 99.0},
    ]
    cases = summarize(rows, ["case"])["cases"]
    assert list(cases) == ["nominal", "soft"]
    assert cases["nominal"]["worst"]["e"] == 2.0 and cases["nominal"]["counts"]["healthy"] == 2
    # a diverged run stopped early: its metrics are not compared with whole runs
    assert cases["soft"]["worst"]["e"] == 5.0 and cases["soft"]["counts"]["diverged"] == 1
    assert "cases" not in summarize(rows, [])
    against = summarize(rows, ["case"])["nominal_against_worst"]
    assert against["metrics"]["e"] == {"nominal": 2.0, "worst": 5.0, "worst_case": "soft"}
    assert against["cases_with_lost_runs"] == ["soft"]
