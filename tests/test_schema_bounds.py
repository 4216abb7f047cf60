"""Values the schema accepts are values the code handles: the rest is one ``error:`` line naming
the key and its valid range, exit code 2, before anything runs."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

import flexlink.cli.commands  # noqa: F401  (registers the commands)
from flexlink.cli import app
from flexlink.errors import ConfigurationError, ParameterError
from flexlink.estimation import EstimatorSettings
from flexlink.experiments import load_experiment, shipped_experiments, with_overrides

# each crashed (OverflowError, LinAlgError) or ran a meaningless loop before it was bounded
OUT_OF_RANGE = [
    ("sensors.gauge_noise_m", "1e300", "less than or equal to 0.01"),
    ("sensors.encoder_noise_rad", "1e300", "less than or equal to 0.1"),
    ("estimator.initial_std_q_rad", "1e300", "less than or equal to 3.14"),
    ("estimator.process_std_u_m", "1e300", "less than or equal to 1"),
    ("estimator.measurement_noise_factor", "1e-300", "greater than or equal to 0.000001"),
    ("controller.terminal_factor", "1e300", "less than or equal to 1000000"),
    ("controller.input_filter_Hz", "1e-300", "greater than or equal to 0.1"),
    ("trajectory.k_jerk", "1e300", "less than or equal to 1000000000"),
    ("plant.stiffness_factor", "1e300", "less than or equal to 1000"),
    ("simulation.atol", "1e-300", "greater than or equal to 0.000000000000001"),
    ("controller.weight_q", "1e300", "less than or equal to 1000000000000"),
]


@pytest.mark.parametrize(("key", "value", "valid"), OUT_OF_RANGE)
def test_out_of_range_values_are_one_line_errors(key, value, valid) -> None:
    sets = ["--set", f"{key}={value}"]
    if key == "controller.terminal_factor":
        sets += ["--set", 'controller.terminal="output"']
    result = CliRunner().invoke(app, ["run", "paper", "--duration", "0.01", *sets])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert key in lines[0] and valid in lines[0], lines[0]


def test_a_sine_disturbance_lies_below_the_nyquist_frequency() -> None:
    paper = load_experiment("paper")
    sine = {"disturbance.kind": "sine", "disturbance.torque_Nm": [0.1, 0.1]}
    with pytest.raises(
        ConfigurationError, match=r"frequency_Hz must be below the Nyquist .* 50 Hz"
    ):
        with_overrides(paper, {**sine, "controller.Ts_s": 0.01, "disturbance.frequency_Hz": 60.0})
    with_overrides(paper, {**sine, "disturbance.frequency_Hz": 60.0})  # 500 Hz at 1 ms


def test_the_settings_objects_share_the_bounds() -> None:
    from flexlink.control import MPCSettings
    from flexlink.control.input_filter import InputFilter

    with pytest.raises(ParameterError, match=r"estimator\.initial_std_q_dot_rad_s"):
        EstimatorSettings(initial_std_q_dot_rad_s=1e300)
    with pytest.raises(ConfigurationError, match="terminal_factor must be <= 1e"):
        MPCSettings(Ts=1e-3, terminal="output", terminal_factor=1e300)
    with pytest.raises(ConfigurationError, match=r"input_filter_Hz must lie in \[0.1, 500\)"):
        InputFilter(1e-300, 2, 1e-3, 2)


@pytest.mark.parametrize("name", shipped_experiments())
def test_the_shipped_experiments_are_within_the_bounds(name) -> None:
    load_experiment(name)


def test_the_shipped_studies_are_within_the_bounds() -> None:
    from importlib import resources

    from flexlink.studies.spec import load_sweep

    folder = resources.files("flexlink.studies") / "data"
    files = [p for p in folder.iterdir() if p.name.endswith(".toml")]
    assert files
    for path in files:
        load_sweep(str(path))  # validates every run's overrides
