"""Feedback while flexlink works, what ``list`` and ``show --diff`` tell, and the studies extra.

The terminal cases run in a pseudo-terminal (:mod:`pty`); nothing here asserts how long
anything takes.
"""

from __future__ import annotations

import io
import json
import os
import pty
import re
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

import flexlink.cli.commands  # noqa: F401
import flexlink.cli.experiment_commands as experiment_commands
from conftest import assert_one_line_error
from flexlink.cli import app
from flexlink.cli.catalog_commands import settings_diff
from flexlink.experiments.config import experiment_document, read_experiment
from flexlink.progress import ProgressBar, Working
from flexlink.simulation import COMPILING_MESSAGE, warm_up

runner = CliRunner()


def _in_a_terminal(code: str) -> str:
    """What ``code`` (Python) writes on a pseudo-terminal, escape sequences removed."""
    main, child = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-c", textwrap.dedent(code)], stdin=child,
                            stdout=child, stderr=child, close_fds=True)  # fmt: skip
    os.close(child)
    chunks = []
    while True:
        try:
            data = os.read(main, 4096)
        except OSError:  # the child closed its end
            break
        if not data:
            break
        chunks.append(data)
    proc.wait(timeout=120)
    os.close(main)
    text = b"".join(chunks).decode("utf-8", errors="replace")
    return re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "\n", text)


# ------------------------------------------------------------------------------------ Working
def test_working_prints_a_start_line_and_then_periodic_lines_when_not_a_terminal() -> None:
    stream = io.StringIO()
    with Working("compiling things", interval_s=0.01, stream=stream) as work:
        assert not work.on_terminal
        assert stream.getvalue() == "compiling things ...\n"
        for _ in range(1000):  # until two periodic lines are out
            if stream.getvalue().count("\n") >= 3:
                break
            time.sleep(0.01)
    lines = stream.getvalue().splitlines()
    assert len(lines) >= 3
    assert all(re.fullmatch(r"compiling things \.\.\. \d+ s", line) for line in lines[1:])
    after = stream.getvalue()
    time.sleep(0.05)
    assert stream.getvalue() == after  # nothing after the block, and no line at its end


def test_working_on_a_terminal_shows_the_elapsed_time_updating_and_erases_it() -> None:
    shown = _in_a_terminal("""
        import time
        from flexlink.progress import Working
        with Working("compiling things") as work:
            assert work.on_terminal
            time.sleep(2.5)
        print("after")
    """)
    assert "compiling things ..." in shown
    elapsed = set(re.findall(r"compiling things \.\.\.\s*(\d+:\d\d:\d\d)", shown))
    assert len(elapsed) >= 2, shown  # the elapsed time is redrawn as it grows
    assert shown.rstrip().endswith("after")


# -------------------------------------------------------------------------------- ProgressBar
@pytest.fixture
def terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    """rich takes stderr for a terminal."""
    monkeypatch.setenv("TTY_COMPATIBLE", "1")
    monkeypatch.setenv("FORCE_COLOR", "1")


@pytest.mark.usefixtures("terminal")
def test_progress_bar_is_filled_at_the_last_report_and_shows_what_follows() -> None:
    with ProgressBar(quiet=False, then="writing files ...") as bar:
        for k in range(0, 300, 50):  # a run of 300 samples reports every 50: last at 250
            assert not bar.finished
            bar(k * 1e-3, 0.3)
        assert bar.finished
        task = bar._bar.tasks[0]
        assert task.completed == task.total == 0.3
        console = bar._bar.console
        with console.capture() as capture:
            console.print(bar._bar.get_renderable())
        assert "writing files ..." in capture.get()
        bar(0.3, 0.3)  # a report after the end changes nothing
        assert bar._bar.tasks[0].completed == 0.3


@pytest.mark.usefixtures("terminal")
def test_progress_bar_reaching_its_total_finishes_and_phase_can_be_called() -> None:
    with ProgressBar(quiet=False, what="runs", then="writing the index ...") as bar:
        bar(0, 4)
        assert not bar.finished
        bar(4, 4)
        assert bar.finished
    with ProgressBar(quiet=False) as bar:  # without ``then`` the bar only counts
        bar(0.0, 0.1)
        bar(0.05, 0.1)
        assert not bar.finished
        bar.phase("computing the metrics ...")
        assert bar.finished and bar._bar.tasks[0].completed == 0.1
    with ProgressBar(quiet=True, then="x") as bar:  # off: calls do nothing
        bar(1.0, 1.0)
        bar.phase("y")


# ------------------------------------------------------------------------- compiling, the CLI
def test_a_cold_cache_is_announced_before_the_experiment_is_built(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import flexlink.simulation.warmup as warmup

    warm_up()  # the kernels are on disk: "compiling" below loads them
    events: list[str] = []
    load = experiment_commands.load_with_sets

    class Recorded(Working):
        def __enter__(self) -> Working:
            events.append("notice")
            return super().__enter__()

    def recorded_load(*args: object) -> object:
        events.append("build")
        return load(*args)

    monkeypatch.setattr(warmup, "kernels_cached", lambda energy=True: False)
    monkeypatch.setattr(experiment_commands, "Working", Recorded)
    monkeypatch.setattr(experiment_commands, "load_with_sets", recorded_load)
    result = runner.invoke(app, ["run", "paper", "--duration", "0.02", "--json"])
    assert result.exit_code == 0, result.output
    assert events == ["notice", "build"]
    lines = result.stderr.strip().splitlines()
    assert lines[0] == f"{COMPILING_MESSAGE} ..."
    assert re.fullmatch(r"compiled in \d+\.\d s", lines[-1])
    assert json.loads(result.stdout)["n_samples"] == 20
    # bad input on a cold cache: one line, and no word on compiling
    result = runner.invoke(app, ["run", "paper", "--set", "controller.Hp=0"])
    assert "controller.Hp" in assert_one_line_error(result)
    result = runner.invoke(app, ["run", "paper", "--duration", "1e9"])
    assert "duration" in assert_one_line_error(result)


def test_a_warm_cache_says_nothing_on_compiling() -> None:
    warm_up()
    result = runner.invoke(app, ["run", "paper", "--duration", "0.02", "--json"])
    assert result.exit_code == 0, result.output
    assert "compil" not in result.stderr


# ------------------------------------------------------------------------------ list and show
def test_list_shows_the_shipped_sweeps_with_their_first_sentence() -> None:
    from flexlink.studies import shipped_sweeps

    result = runner.invoke(app, ["list", "--json"])
    assert result.exit_code == 0, result.output
    sweeps = json.loads(result.stdout)["sweeps"]
    assert sorted(sweeps) == shipped_sweeps()
    assert sweeps["robustness-quick"].startswith("A quick robustness sweep of the paper")
    assert all(text and not text.endswith(".") for text in sweeps.values())
    human = runner.invoke(app, ["list"]).stdout
    assert "sweeps:" in human and "robustness-set" in human


def _flat(document: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in document.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = value
    return out


def test_show_diff_lists_exactly_the_keys_an_experiment_changes_from_its_base() -> None:
    result = runner.invoke(app, ["show", "robust", "--diff", "--json"])
    assert result.exit_code == 0, result.output
    shown = json.loads(result.stdout)
    assert shown["experiment"] == "robust" and shown["base"] == "paper"
    rows = {r["key"]: (r["base"], r["value"]) for r in shown["changes"]}
    assert rows["controller.input_weight"] == (1.0, 10.0)
    assert rows["controller.terminal"] == ("none", "riccati")
    base = _flat(experiment_document(read_experiment("paper")))
    mine = _flat(experiment_document(read_experiment("robust")))
    for key in {*base, *mine} - {"name", "description"}:  # every other key is the same
        assert (key in rows) == (base.get(key) != mine.get(key)), key
    human = runner.invoke(app, ["show", "robust", "--diff"]).stdout.splitlines()
    assert human[0] == f"robust against paper: {len(rows)} change(s)"
    assert any(line.split()[:3] == ["controller.input_weight", "1.0", "10.0"] for line in human)


def test_show_diff_without_a_base_compares_with_the_defaults_and_takes_set(
    tmp_path: Path,
) -> None:
    result = runner.invoke(app, ["show", "paper", "--diff", "--json", "--set", "seed=4"])
    assert result.exit_code == 0, result.output
    shown = json.loads(result.stdout)
    assert shown["base"] == "defaults"
    assert {"key": "seed", "base": 0, "value": 4} in shown["changes"]
    assert {"key": "controller.Hp", "base": 5, "value": 30} in shown["changes"]
    child = tmp_path / "child.toml"  # a base beside the file
    (tmp_path / "mine.toml").write_text('base = "paper"\nname = "mine"\n')
    child.write_text('base = "mine.toml"\nname = "child"\nseed = 9\n')
    shown = json.loads(runner.invoke(app, ["show", str(child), "--diff", "--json"]).stdout)
    assert shown["base"] == "mine.toml" and shown["changes"] == [
        {"key": "seed", "base": 0, "value": 9}
    ]
    same = settings_diff(read_experiment("paper"), read_experiment("paper"))
    assert same == []
    assert "does not exist" in assert_one_line_error(runner.invoke(app, ["show", "x", "--diff"]))


# ------------------------------------------------------------------------------ studies extra
_WITHOUT_STUDIES = (
    "import sys\n"
    "for name in ('dask', 'distributed', 'pyarrow', 'optuna'):\n"
    "    sys.modules[name] = None  # as if not installed\n"
    "sys.argv = ['flexlink', *sys.argv[1:]]\n"
    "from flexlink.cli import main\n"
    "main()\n"
)


def _flexlink_without_studies(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", _WITHOUT_STUDIES, *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300, check=False)  # fmt: skip


def test_without_the_studies_extra_a_run_works_and_a_sweep_names_the_extra(
    tmp_path: Path,
) -> None:
    done = _flexlink_without_studies(
        "run", "paper", "--duration", "0.02", "--out", "run", "--json", cwd=tmp_path
    )
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "run" / "report.html").is_file()
    # --set and compare read sweep-file syntax and study summaries, not the engine
    done = _flexlink_without_studies(
        "run", "paper", "--duration", "0.02", "--set", "seed=3", "--json", cwd=tmp_path
    )
    assert done.returncode == 0, done.stderr
    done = _flexlink_without_studies("compare", "run", "run", "--json", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    for command in (["sweep", "robustness-quick", "--out", "s"], ["tune", "t.toml", "--out", "t"]):
        done = _flexlink_without_studies(*command, cwd=tmp_path)
        assert done.returncode == 2, done.stderr
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and "pip install 'flexlink[studies]'" in lines[0], done.stderr
        assert lines[0].startswith(f"error: flexlink {command[0]} needs the studies extra")
