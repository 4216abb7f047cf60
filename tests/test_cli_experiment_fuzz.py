"""Fuzz of the experiment commands: ``run``, ``paper``, ``poles``, ``robustness``, ``show``.

Each example replaces one option of a valid invocation by a value the command must refuse: bad
durations (not numbers, NaN, ≤ 0, runs of more samples than allowed), ``--set`` items that are
not ``KEY=VALUE``, name unknown keys or give invalid values, bad times and counts, and output
folders that cannot be written. The command must exit with code 2 after one ``error:`` line, with
no traceback, before any simulation, and leave no output folder behind.
"""

from __future__ import annotations

import time
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

import flexlink.cli.commands  # noqa: F401  (registers the commands)
from conftest import assert_one_line_error
from flexlink.cli import app

runner = CliRunner()

_BAD_DURATION = st.one_of(
    st.sampled_from(["abc", "", "nan", "inf", "-1", "0", "1e-9", "1e9", "1e308"]),
    st.floats(max_value=0.0, allow_nan=False, allow_infinity=False).map(repr),
    st.floats(min_value=400.0, max_value=1e12).map(repr),  # more samples than one run may have
)
_KEYS = st.sampled_from(
    [
        "plant.mass_factor",
        "controller.Hp",
        "sensors.gauge_noise_m",
        "trajectory.radius_m",
        "simulation.settle_s",
        "limits.nis_band",
    ]
)
_BAD_SET = st.one_of(
    st.text(alphabet="abcxyz._ ", min_size=0, max_size=12),  # no "=" at all
    st.builds(lambda k: f"{k}.nope=1", _KEYS),  # a key below a value
    st.builds(lambda k: f"no_such_table.{k}=1", _KEYS),
    st.sampled_from(
        [
            "plant.mass_factor=-1",
            "plant.mass_factor=nan",
            "controller.Hp=0",
            "controller.Hp=100000",
            "sensors.gauge_noise_m=-1e-6",
            "seed=-3",
            "simulation.settle_s=1e9",
            "controller.Ts_s=10.0",
            "limits.nis_band=x",
            "trajectory.path=spiral",
            "plant.elements_per_link=0",
            "=3",
            "trajectory.duration_s=0.5",
            "controller.terminal_factor=2",
        ]
    ),
)
_UNWRITABLE = st.sampled_from(["/proc/flexlink-x", "/sys/flexlink-x", "/proc/1/x/y"])


@st.composite
def _invocation(draw) -> tuple[list[str], Path | None]:
    command = draw(st.sampled_from(["run", "paper", "poles", "robustness", "show"]))
    target = ["paper"] if command != "paper" else []
    bad = draw(st.sampled_from(["duration", "set", "out", "at", "count", "factors"]))
    if command in ("poles", "robustness", "show") and bad in ("duration", "out"):
        bad = "set"
    if command in ("run", "paper", "show") and bad in ("at", "count", "factors"):
        bad = "duration" if command != "show" else "set"
    if command == "poles" and bad == "factors":
        bad = "count"
    if command == "robustness" and bad == "count":
        bad = "factors"
    args = [command, *target]
    if bad == "duration":
        args += ["--duration", draw(_BAD_DURATION)]
    elif bad == "set":
        args += ["--set", draw(_BAD_SET)]
    elif bad == "out":
        args += ["--out", draw(_UNWRITABLE), "--duration", "0.01"]
    elif bad == "at":
        args += ["--at", draw(st.sampled_from(["-1", "1e6", "nan", "x"]))]
    elif bad == "count":
        args += ["--count", draw(st.sampled_from(["0", "-5", "x"]))]
    else:
        option = draw(st.sampled_from(["--stiffness", "--mass"]))
        args += [option, draw(st.sampled_from(["", "x", "0", "-1,1", "nan", "100", "1," * 30]))]
    return args, None


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=_invocation())
def test_bad_experiment_command_options_are_one_line_errors(case) -> None:
    args, _ = case
    start = time.monotonic()
    result = runner.invoke(app, args)
    line = assert_one_line_error(result)
    assert len(line) < 400, line
    assert time.monotonic() - start < 60, args  # refused before any simulation
    assert not Path("flexlink-paper").exists()  # `paper` writes nothing when it refuses
