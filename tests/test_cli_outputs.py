"""A write that fails in the middle of a command leaves the output directory as it was.

The figure writers are replaced by ones that write part of their file and then fail as a full
disk would. The command must report it in one line with exit code 2 and leave neither the files
written before the failure, nor the partial file, nor any temporary file behind; files that were
there before stay untouched.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

import flexlink.cli.commands  # registers the commands (the name flexlink is used below)
import flexlink.plotting.planning
import flexlink.plotting.simulation
from conftest import assert_one_line_error
from flexlink.cli import app
from flexlink.cli.outputs import check_output_files, staged_outputs
from flexlink.cli.plan_commands import PLAN_FILES
from flexlink.errors import OutputError

runner = CliRunner()

_SIMULATE = ["simulate", "single-link", "--torque", "0.01", "--duration", "0.005"]


def _disk_full(*args: object, **kwargs: object) -> None:
    """A figure writer that writes half a file, then fails like a full disk."""
    target = next(Path(a) for a in args if isinstance(a, (str, os.PathLike)))
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_bytes(b"\x89PNG half a figure")
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _listing(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir())}


def test_simulate_that_fails_writing_its_plot_leaves_no_time_series(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(flexlink.plotting.simulation, "save_open_loop_plot", _disk_full)
    fresh = tmp_path / "fresh" / "run"
    line = assert_one_line_error(runner.invoke(app, [*_SIMULATE, "--out", str(fresh)]))
    assert "No space left on device" in line
    assert list(tmp_path.iterdir()) == []  # created for the run, removed again: nothing in it
    kept = tmp_path / "kept"
    kept.mkdir()
    (kept / "simulation.nc").write_bytes(b"an older run")
    (kept / "notes.txt").write_text("mine")
    before = _listing(kept)
    args = [*_SIMULATE, "--out", str(kept), "--force"]
    assert "No space left" in assert_one_line_error(runner.invoke(app, args))
    assert _listing(kept) == before


def test_simulate_writes_both_files_when_nothing_fails(tmp_path: Path) -> None:
    result = runner.invoke(app, [*_SIMULATE, "--out", str(tmp_path / "run"), "--json"])
    assert result.exit_code == 0, result.output
    assert sorted(_listing(tmp_path / "run")) == ["simulation.nc", "simulation.png"]


def test_plan_that_fails_on_its_last_figure_writes_none_of_its_files(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(flexlink.plotting.planning, "plot_joint_profiles", _disk_full)
    out = tmp_path / "plan"
    out.mkdir()
    line = assert_one_line_error(runner.invoke(app, ["plan", "circle", "--out", str(out)]))
    assert "No space left on device" in line
    assert _listing(out) == {}
    monkeypatch.undo()
    result = runner.invoke(app, ["plan", "circle", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert sorted(_listing(out)) == sorted(PLAN_FILES)


def test_staged_outputs_publish_all_or_nothing(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt), staged_outputs(out, ("a.txt", "b.txt")) as staged:
        staged["a.txt"].write_text("complete")
        staged["b.txt"].write_text("half")
        raise KeyboardInterrupt
    assert not out.exists()
    with staged_outputs(out, ("a.txt", "b.txt")) as staged:
        staged["a.txt"].write_text("A")
        staged["b.txt"].write_text("B")
    assert _listing(out) == {"a.txt": b"A", "b.txt": b"B"}


def test_output_files_are_checked_before_work(tmp_path: Path) -> None:
    (tmp_path / "a.txt").write_text("old")
    with pytest.raises(OutputError, match="--force"):
        check_output_files(tmp_path, ("a.txt", "b.txt"), force=False)
    assert set(check_output_files(tmp_path, ("a.txt", "b.txt"), force=True)) == {"a.txt", "b.txt"}
    (tmp_path / "b.txt").mkdir()
    with pytest.raises(OutputError, match="is a directory"):
        check_output_files(tmp_path, ("b.txt",), force=True)
    for unwritable in ("/proc/flexlink-out", "/sys/flexlink-out"):
        with pytest.raises(OutputError, match="cannot write"):
            check_output_files(unwritable, ("a.txt",), force=True)
