"""Fuzz of the model, planning and result commands: every bad option value is one error line.

Each hypothesis example takes a valid, cheap invocation of one command and replaces the value of
one option (or the positional argument) by a value drawn from what that option must refuse: text
that is not a number, NaN and infinities, numbers outside the documented bounds of
:mod:`flexlink.cli.limits`, wrong counts, unknown names, and output locations that cannot be
written (``/proc`` and ``/sys`` refuse new files even to root). The command must exit with code 2
after printing exactly one ``error:`` line, with no traceback, and write nothing. Because the
bounds are checked before any work, every example returns in milliseconds.

A second fuzz draws cheap invocations whose values all lie within the bounds: each must either
work (exit 0, one JSON object) or be refused in one line (a loop that cannot close, a point
outside the workspace, a plan that cannot meet its bounds), never end in a traceback.

Two subprocess calls of the installed ``flexlink`` script check the same on a real stderr.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

import flexlink.cli.commands  # noqa: F401  (registers the commands)
from conftest import assert_one_line_error
from flexlink.cli import app
from flexlink.cli.limits import (
    MAX_ABS_ANGLE_DEG,
    MAX_ABS_POSITION_M,
    MAX_ABS_TORQUE_N_M,
    MAX_BENCH_DURATION_S,
    MAX_BENCH_REPEATS,
    MAX_ELEMENTS_PER_LINK,
    MAX_FPS,
    MAX_PLAN_DURATION_S,
    MAX_PLAN_SWEEP_DEG,
    MAX_SCALE,
    MAX_TS_S,
    MAX_VIA_POINTS,
    MIN_TS_S,
)
from flexlink.errors import EXIT_BAD_INPUT, EXIT_DIVERGED
from flexlink.simulation import warm_up

runner = CliRunner()

UNWRITABLE_DIRS = ("/proc", "/sys")
"""Locations where no file can be created, whoever runs the tests (root included)."""

# ------------------------------------------------------------------------------ bad values
_NOT_A_NUMBER = st.sampled_from(["", "abc", "1,,x", "0x", "--", "1e", "½", "1;2", "None"])
_NON_FINITE = st.sampled_from(["nan", "inf", "-inf", "NaN", "1e309", "-1e400"])


def _fmt(value: float) -> str:
    return repr(float(value))


def _outside(low: float, high: float) -> st.SearchStrategy[str]:
    """Finite numbers below ``low`` or above ``high``, as text."""
    below = st.floats(max_value=low, exclude_max=True, allow_nan=False, allow_infinity=False)
    above = st.floats(min_value=high, exclude_min=True, allow_nan=False, allow_infinity=False)
    return st.one_of(below, above).map(_fmt)


def _bad_number(low: float, high: float) -> st.SearchStrategy[str]:
    """Anything a number option bounded to ``[low, high]`` must refuse."""
    return st.one_of(_NOT_A_NUMBER, _NON_FINITE, _outside(low, high))


def _bad_positive(high: float | None = None) -> st.SearchStrategy[str]:
    """Anything an option that must be ``> 0`` (and ``<= high``) must refuse."""
    non_positive = st.floats(max_value=0.0, allow_nan=False, allow_infinity=False).map(_fmt)
    strategies = [_NOT_A_NUMBER, _NON_FINITE, non_positive]
    if high is not None:
        strategies.append(
            st.floats(min_value=high, exclude_min=True, allow_infinity=False).map(_fmt)
        )
    return st.one_of(*strategies)


def _bad_integer(low: int, high: int) -> st.SearchStrategy[str]:
    """Anything an integer option bounded to ``[low, high]`` must refuse."""
    outside = st.one_of(st.integers(max_value=low - 1), st.integers(min_value=high + 1))
    return st.one_of(_NOT_A_NUMBER, st.sampled_from(["1.5", "nan", "2e3"]), outside.map(str))


def _bad_list(count: int, bound: float) -> st.SearchStrategy[str]:
    """Comma-separated lists with the wrong count, a non-number, or a value beyond ``bound``."""
    finite = st.floats(-bound, bound, allow_nan=False)
    wrong_count = (
        st.integers(0, 5)
        .filter(lambda n: n != count)
        .flatmap(lambda n: st.lists(finite, min_size=n, max_size=n))
    )
    too_big = st.lists(finite, min_size=count, max_size=count).flatmap(
        lambda values: st.tuples(
            st.just(values),
            st.integers(0, count - 1),
            _outside(-bound, bound),
        )
    )

    def with_big(arg: tuple[list[float], int, str]) -> str:
        values, index, big = arg
        text = [_fmt(v) for v in values]
        text[index] = big
        return ",".join(text)

    return st.one_of(
        wrong_count.map(lambda values: ",".join(_fmt(v) for v in values)),
        too_big.map(with_big),
        _NOT_A_NUMBER,
        _NON_FINITE.map(lambda v: ",".join([v] * count)),
    )


def _unwritable(name: str) -> st.SearchStrategy[str]:
    return st.sampled_from(UNWRITABLE_DIRS).map(lambda d: f"{d}/{name}")


_BAD_NAME = st.text("abcdefghijklmnopqrstuvwxyz-_.", min_size=1, max_size=12).map(
    lambda s: f"zz{s}"
)

# --------------------------------------------------------------------------- the commands
# (valid base arguments, option or None for the positional argument, values it must refuse)
_SIM = ["simulate", "five-bar", "--torque", "0.01,-0.01", "--duration", "0.01"]
_PLAN = ["plan", "circle"]
CASES: list[tuple[list[str], str | None, st.SearchStrategy[str]]] = [
    (["modes"], None, _BAD_NAME),
    (["modes", "five-bar"], "--q", _bad_list(2, MAX_ABS_ANGLE_DEG)),
    (["modes", "four-bar"], "--q", _bad_list(1, MAX_ABS_ANGLE_DEG)),
    (["modes", "five-bar"], "--at", _bad_list(2, MAX_ABS_POSITION_M)),
    (["modes", "five-bar"], "--elements", _bad_integer(1, MAX_ELEMENTS_PER_LINK)),
    (["modes", "single-link"], "--count", _bad_integer(1, 12)),  # 12 elastic coordinates
    (["simulate"], None, _BAD_NAME),
    (_SIM, "--torque", _bad_list(2, MAX_ABS_TORQUE_N_M)),
    (_SIM, "--duration", st.one_of(_bad_positive(), st.floats(1e4, 1e300).map(_fmt))),
    (_SIM, "--sample", st.one_of(_bad_positive(), st.floats(1e-300, 1e-10).map(_fmt))),
    (_SIM, "--step", st.one_of(_bad_positive(), st.floats(1e-300, 1e-12).map(_fmt))),
    (_SIM, "--q", _bad_list(2, MAX_ABS_ANGLE_DEG)),
    (_SIM, "--elements", _bad_integer(1, MAX_ELEMENTS_PER_LINK)),
    (_SIM, "--out", _unwritable("flexlink-sim")),
    (_SIM, "--method", _BAD_NAME),
    (
        _SIM,
        "--rtol",
        st.one_of(_NOT_A_NUMBER, _NON_FINITE, _outside(0.0, 1.0), st.sampled_from(["0", "1"])),
    ),
    (_SIM, "--atol", _bad_positive()),
    (["linearize", "five-bar", "--out", "OUT/m.npz"], "--ts", _bad_number(MIN_TS_S, MAX_TS_S)),
    (["linearize", "five-bar", "--out", "OUT/m.npz"], "--outputs", _BAD_NAME),
    (["linearize", "five-bar", "--out", "OUT/m.npz"], "--q", _bad_list(2, MAX_ABS_ANGLE_DEG)),
    (["linearize", "five-bar", "--out", "OUT/m.npz"], "--at", _bad_list(2, MAX_ABS_POSITION_M)),
    (
        ["linearize", "five-bar", "--out", "OUT/m.npz"],
        "--elements",
        _bad_integer(1, MAX_ELEMENTS_PER_LINK),
    ),
    (
        ["linearize", "five-bar"],
        "--out",
        st.one_of(_unwritable("m.npz"), st.sampled_from(["OUT/m.txt", "OUT/m", "OUT"])),
    ),
    (_PLAN, "--via", _bad_integer(2, MAX_VIA_POINTS)),
    (_PLAN, "--radius", _bad_positive(MAX_ABS_POSITION_M)),
    (_PLAN, "--center", _bad_list(2, MAX_ABS_POSITION_M)),
    (_PLAN, "--start-angle", _bad_number(-MAX_ABS_ANGLE_DEG, MAX_ABS_ANGLE_DEG)),
    (_PLAN, "--sweep", _bad_positive(MAX_PLAN_SWEEP_DEG)),
    (_PLAN, "--kt", _bad_number(1e-15, 1e15)),
    (_PLAN, "--kj", _bad_number(1e-15, 1e15)),
    (_PLAN, "--vmax", st.one_of(_bad_positive(), st.just("1,2,3"))),
    (_PLAN, "--amax", st.one_of(_bad_positive(), st.just("1,2,3"))),
    (_PLAN, "--jmax", st.one_of(_bad_positive(), st.just("1,2,3"))),
    ([*_PLAN, "--primitive", "polynomial"], "--duration", _bad_positive(MAX_PLAN_DURATION_S)),
    (_PLAN, "--direction", _BAD_NAME),
    (_PLAN, "--primitive", _BAD_NAME),
    (_PLAN, "--mode", _BAD_NAME),
    (_PLAN, "--out", _unwritable("flexlink-plan")),
    (["plan", "line"], "--points", _bad_list(4, MAX_ABS_POSITION_M)),
    (["plan"], None, _BAD_NAME),
    (["report"], None, st.sampled_from(["MISSING", "OUT"])),
    (
        ["report", "RUN"],
        "--out",
        st.one_of(_unwritable("r.html"), st.sampled_from(["OUT/r.pdf", "OUT"])),
    ),
    (["animate", "RUN"], "--scale", _bad_positive(MAX_SCALE)),
    (["animate", "RUN"], "--fps", _bad_integer(1, MAX_FPS)),
    (["animate", "RUN"], "--every", _bad_integer(1, 10**9)),
    (
        ["animate", "RUN"],
        "--out",
        st.one_of(_unwritable("a.gif"), st.sampled_from(["OUT/a.avi", "OUT"])),
    ),
    (["animate"], None, st.sampled_from(["MISSING", "OUT"])),
    (["compare", "RUN"], None, st.sampled_from(["MISSING", "OUT"])),
    (
        ["compare", "RUN", "RUN"],
        "--out",
        st.one_of(_unwritable("c.png"), st.sampled_from(["OUT/c.pdf", "OUT"])),
    ),
    (["bench", "model"], "--repeat", _bad_integer(1, MAX_BENCH_REPEATS)),
    (["bench", "model"], "--duration", _bad_positive(MAX_BENCH_DURATION_S)),
    (["bench", "plan"], "--repeats", _bad_integer(1, MAX_BENCH_REPEATS)),
]
"""Every option of ``modes``, ``simulate``, ``linearize``, ``plan``, ``report``, ``animate``,
``compare``, ``bench model`` and ``bench plan`` that takes a value (flags take none)."""

_COMMANDS = sorted({tuple(base[:2]) if base[0] == "bench" else (base[0],) for base, _, _ in CASES})


@pytest.fixture(scope="module")
def fake_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A directory that passes the existence checks of a result directory but holds no data.

    An output check that fails on it proves the output is checked before the run is read.
    """
    run = tmp_path_factory.mktemp("fake-run")
    (run / "run.nc").write_bytes(b"not read before the output is checked")
    (run / "metrics.json").write_text("{}")
    return run


def _resolve(args: list[str], run: Path, out: Path) -> list[str]:
    """Replace the placeholders RUN, OUT and MISSING of a case by real paths."""
    places = {"RUN": str(run), "OUT": str(out), "MISSING": str(out / "missing")}
    resolved = []
    for arg in args:
        for key, value in places.items():
            if arg == key or arg.startswith(f"{key}/"):
                arg = value + arg[len(key) :]
                break
        resolved.append(arg)
    return resolved


@settings(
    max_examples=250,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(data=st.data())
def test_every_bad_option_value_is_one_error_line(data, fake_run: Path, tmp_path: Path) -> None:
    base, option, bad = data.draw(st.sampled_from(CASES), label="case")
    value = data.draw(bad, label="bad value")
    out = tmp_path / "out"
    out.mkdir(exist_ok=True)
    args = [*base, value] if option is None else [*base, f"{option}={value}"]
    args = _resolve(args, fake_run, out)
    result = runner.invoke(app, args)
    assert isinstance(result.exception, SystemExit), repr(result.exception)
    assert_one_line_error(result)
    assert result.stdout == ""
    assert list(out.iterdir()) == [], "a refused command wrote something"


def _floats(low: float, high: float) -> st.SearchStrategy[str]:
    return st.floats(low, high, allow_nan=False).map(_fmt)


def _log_floats(low: float, high: float) -> st.SearchStrategy[str]:
    return st.floats(math.log10(low), math.log10(high)).map(lambda e: _fmt(10.0**e))


@st.composite
def _in_range_invocation(draw: st.DrawFn, out: Path) -> list[str]:
    """A cheap invocation whose values all lie within the documented bounds."""
    command = draw(st.sampled_from(["modes", "linearize", "simulate", "plan"]))
    if command == "plan":
        args = ["plan", "circle", "--via", str(draw(st.integers(2, 40)))]
        args += ["--center", f"{draw(_floats(0.0, 0.3))},{draw(_floats(0.35, 0.65))}"]
        args += ["--radius", draw(_log_floats(1e-3, 0.2))]
        args += ["--sweep", draw(_floats(1.0, MAX_PLAN_SWEEP_DEG))]
        args += ["--start-angle", draw(_floats(-360.0, 360.0))]
        args += ["--direction", draw(st.sampled_from(["ccw", "cw"]))]
        args += ["--kt", draw(_log_floats(0.1, 10.0)), "--kj", draw(_log_floats(1e-7, 1e-4))]
        args += ["--primitive", draw(st.sampled_from(["quintic", "cubic", "polynomial"]))]
        return [*args, "--duration", draw(_floats(0.1, 10.0)), "--json"]
    mechanism = draw(st.sampled_from(["five-bar", "four-bar", "single-link"]))
    n_q = 2 if mechanism == "five-bar" else 1
    args = [command, mechanism, "--elements", str(draw(st.integers(1, 3)))]
    where = draw(st.sampled_from(["default", "q", "at"] if n_q == 2 else ["default", "q"]))
    if where == "q":
        angles = draw(st.lists(_floats(-360.0, 360.0), min_size=n_q, max_size=n_q))
        args += ["--q", ",".join(angles)]
    elif where == "at" and command != "simulate":
        args += ["--at", f"{draw(_floats(-0.1, 0.4))},{draw(_floats(0.2, 0.7))}"]
    if command == "modes":
        args += ["--count", str(draw(st.integers(1, 40)))]
        args += [draw(st.sampled_from(["--free", "--locked"]))]
    elif command == "linearize":
        args += ["--ts", draw(_log_floats(1e-7, 10.0)), "--out", str(out / "m.npz"), "--force"]
    else:
        torques = draw(st.lists(_floats(-5.0, 5.0), min_size=n_q, max_size=n_q))
        args += ["--torque", ",".join(torques), "--duration", draw(_log_floats(1e-4, 3e-3))]
        args += ["--sample", draw(_log_floats(2e-5, 1e-3)), "--step", draw(_log_floats(2e-6, 1e-4))]
    return [*args, "--json"]


@pytest.fixture(scope="module")
def compiled_kernels() -> None:
    """Every kernel compiled beforehand: on a fresh install the first ``simulate`` says that it
    compiles, on stderr, which is not what the test below looks at."""
    warm_up()


@pytest.mark.usefixtures("compiled_kernels")
@settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(data=st.data())
def test_values_within_the_bounds_run_or_are_refused_in_one_line(data, tmp_path: Path) -> None:
    args = data.draw(_in_range_invocation(tmp_path), label="invocation")
    result = runner.invoke(app, args)
    assert isinstance(result.exception, (SystemExit, type(None))), repr(result.exception)
    if result.exit_code == 0:
        json.loads(result.stdout)
        assert result.stderr == ""
    else:  # refused (2), or a simulation that diverged and says so (4)
        assert result.exit_code in (EXIT_BAD_INPUT, EXIT_DIVERGED)
        assert_one_line_error(result, result.exit_code)


@pytest.mark.parametrize("command", _COMMANDS)
def test_every_command_is_fuzzed_and_its_help_shows_flags_as_flags(command: tuple[str, ...]):
    result = runner.invoke(app, [*command, "--help"])
    assert result.exit_code == 0, result.output
    assert "<bool>" not in result.stdout
    assert "--help" in result.stdout
    options = {opt for base, opt, _ in CASES if tuple(base[: len(command)]) == command}
    for line in result.stdout.splitlines():
        for word in line.replace("│", " ").split():
            token = word.rstrip(".,;:)")
            if token.startswith("--") and token not in {"--help", "--version"}:
                taken = token in options
                flag = token in {"--force", "--json", "--free", "--locked", "--no-damping"}
                assert taken or flag or token.startswith("--no-"), f"{token} is not fuzzed"


@pytest.mark.parametrize("args", [["--bogus"], ["modes", "five-bar", "--bogus", "1"], ["nine"]])
def test_unknown_options_and_commands_are_one_error_line(args: list[str]) -> None:
    line = assert_one_line_error(runner.invoke(app, args))
    assert "--help" in line


def test_version() -> None:
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and result.stdout.startswith("flexlink ")


def _flexlink_script() -> str:
    found = shutil.which("flexlink") or str(Path(sys.executable).with_name("flexlink"))
    if not os.access(found, os.X_OK):
        pytest.skip("the flexlink script is not installed")
    return found


@pytest.mark.parametrize(
    "args",
    [
        ["simulate", "five-bar", "--torque", "0,0", "--duration", "1", "--sample", "1e-9"],
        ["plan", "circle", "--via", "100000", "--out", "/proc/flexlink-plan"],
    ],
)
def test_installed_script_refuses_what_used_to_hang_in_one_line(args: list[str]) -> None:
    proc = subprocess.run(
        [_flexlink_script(), *args], capture_output=True, text=True, timeout=300, check=False
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    assert "Traceback" not in proc.stderr and proc.stdout == ""


@pytest.mark.parametrize(
    ("error", "code", "fragment"),
    [
        (MemoryError(), 2, "out of memory"),
        (ZeroDivisionError("division by zero"), 1, "internal error ZeroDivisionError"),
    ],
)
def test_script_entry_point_turns_any_exception_into_one_line(
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    error: BaseException,
    code: int,
    fragment: str,
) -> None:
    import flexlink.cli

    def broken() -> None:
        raise error

    monkeypatch.setattr(flexlink.cli, "app", broken)
    monkeypatch.delenv(flexlink.cli.TRACEBACK_ENV, raising=False)
    with pytest.raises(SystemExit) as exit_info:
        flexlink.cli.main()
    assert exit_info.value.code == code
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and fragment in lines[0]
    monkeypatch.setenv(flexlink.cli.TRACEBACK_ENV, "1")
    if code == 1:  # with the variable set, the bug shows its traceback
        with pytest.raises(type(error)):
            flexlink.cli.main()


def _processes_with(marker: str) -> list[str]:
    """Ids of the processes whose environment holds ``marker`` (Linux ``/proc``)."""
    found = []
    for environ in Path("/proc").glob("[0-9]*/environ"):
        with contextlib.suppress(OSError):
            if marker.encode() in environ.read_bytes():
                found.append(environ.parent.name)
    return found


def test_bad_input_on_a_cold_cache_fails_in_one_line_and_ends_the_compiling_helper(
    tmp_path: Path,
) -> None:
    if not Path("/proc/self/environ").exists():
        pytest.skip("needs Linux /proc to find the helper process")
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\n[controller]\nHp = 0\n')
    marker = f"NUMBA_CACHE_DIR={tmp_path / 'cold-cache'}"
    env = {**os.environ, "NUMBA_CACHE_DIR": marker.partition("=")[2]}
    proc = subprocess.run(
        [_flexlink_script(), "run", str(bad)], env=env, capture_output=True, text=True,
        timeout=300, check=False,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "controller.Hp" in lines[0], proc.stderr
    assert not _processes_with(marker)  # the helper that began compiling is gone too
