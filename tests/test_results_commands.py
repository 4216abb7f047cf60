"""Tests of ``flexlink animate``, ``flexlink compare`` and the progress bar of ``run``/``paper``."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

import flexlink.cli.commands  # noqa: F401  (registers the commands)
from conftest import assert_one_line_error
from flexlink.cli import app
from flexlink.experiments import load_experiment, paper_experiment_path, run_experiment
from flexlink.plotting.animation import deformed_links
from flexlink.progress import ProgressBar
from flexlink.results.closed_loop_io import write_closed_loop
from flexlink.results.compare import flatten_metrics, format_value
from flexlink.results.metrics import compute_metrics

runner = CliRunner()
DURATION_S = 0.1  # 100 samples at Ts = 1 ms


def invoke(*args: str):
    """Run the CLI in-process with ``args``."""
    return runner.invoke(app, [str(a) for a in args])


def _write_run(out: Path, seed: int, weight_q: float) -> dict:
    """A short paper run with another seed and joint weight, written as a result directory."""
    config = load_experiment(paper_experiment_path())
    config = config.model_copy(
        update={
            "seed": seed,
            "controller": config.controller.model_copy(update={"weight_q": weight_q}),
        }
    )
    exp, result = run_experiment(config, duration_s=DURATION_S)
    c = config.controller
    metrics = compute_metrics(result, exp.plant, exp.trajectory, c.Ts_s, c.Hp, c.Hc)
    write_closed_loop(
        result, exp.plant, exp.prediction, out, config.model_dump(mode="json"), metrics
    )
    return metrics


@pytest.fixture(scope="module")
def result_dirs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """Two result directories: the paper settings, and another seed with a 4x lower joint weight."""
    root = tmp_path_factory.mktemp("results")
    a, b = root / "paper", root / "soft"
    _write_run(a, seed=0, weight_q=4e4)
    _write_run(b, seed=7, weight_q=1e4)
    return a, b


# ----------------------------------------------------------------------------------- compare
def test_compare_json_table_holds_each_runs_metrics_side_by_side(result_dirs, tmp_path) -> None:
    a, b = result_dirs
    fig = tmp_path / "overlay.png"
    result = invoke("compare", a, b, "--out", fig, "--json")
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    assert [r["label"] for r in payload["runs"]] == ["paper", "soft"]
    assert [r["path"] for r in payload["runs"]] == [str(a), str(b)]
    ma = json.loads((a / "metrics.json").read_text())
    mb = json.loads((b / "metrics.json").read_text())
    table = payload["metrics"]
    assert table["cartesian_error_max_mm"] == [
        ma["cartesian_error_max_mm"],
        mb["cartesian_error_max_mm"],
    ]
    assert table["joint_error_max_deg[2]"] == [
        ma["joint_error_max_deg"][1],
        mb["joint_error_max_deg"][1],
    ]
    assert table["elastic_max_m.L3_mid_transverse"] == [
        ma["elastic_max_m"]["L3_mid_transverse"],
        mb["elastic_max_m"]["L3_mid_transverse"],
    ]
    assert table["controller_step_ms.median"] == [
        ma["controller_step_ms"]["median"],
        mb["controller_step_ms"]["median"],
    ]
    assert table["n_samples"] == [100, 100]
    # the settings differ, so do the results
    assert table["joint_error_rms_deg[1]"][0] != table["joint_error_rms_deg[1]"][1]
    assert set(table) == set(flatten_metrics(ma))
    assert payload["figure"] == str(fig)
    with Image.open(fig) as im:
        assert im.format == "PNG" and im.size[0] > 500


def test_compare_prints_a_rich_table_with_the_formatted_values(
    result_dirs, tmp_path, monkeypatch
) -> None:
    a, b = result_dirs
    monkeypatch.chdir(tmp_path)
    result = invoke("compare", a, b)
    assert result.exit_code == 0, result.output
    assert list(tmp_path.iterdir()) == []  # without --out nothing is written, here or elsewhere
    assert "overlay figure" not in result.stdout
    ma = json.loads((a / "metrics.json").read_text())
    mb = json.loads((b / "metrics.json").read_text())
    rows = {line.split("│")[1].strip().split(" (")[0]: line
            for line in result.stdout.splitlines() if "│" in line}  # fmt: skip
    assert "cartesian_error_max_mm (vs plan)" in result.stdout  # what the error is measured against
    row = rows["cartesian_error_max_mm"].split("│")
    assert [c.strip() for c in row[2:4]] == [
        format_value(ma["cartesian_error_max_mm"]),
        format_value(mb["cartesian_error_max_mm"]),
    ]
    assert "paper" in result.stdout and "soft" in result.stdout


def test_compare_without_out_writes_no_figure(result_dirs, tmp_path, monkeypatch) -> None:
    a, b = result_dirs
    monkeypatch.chdir(tmp_path)
    for _ in range(2):  # a second call behaves the same: there is nothing to overwrite
        result = invoke("compare", a, b, "--json")
        assert result.exit_code == 0, result.output
        assert json.loads(result.stdout)["figure"] is None
    assert list(tmp_path.iterdir()) == []
    assert sorted(p.name for p in a.iterdir()) == sorted(p.name for p in b.iterdir())


@pytest.mark.parametrize("command", ["compare", "animate"])
@pytest.mark.parametrize("where", ["/proc", "/sys"])
def test_unwritable_output_is_one_line_before_any_work(result_dirs, command, where) -> None:
    a, b = result_dirs
    if command == "compare":
        args = ["compare", a, b, "--out", f"{where}/flexlink-compare.png"]
    else:
        args = ["animate", a, "--out", f"{where}/flexlink-animation.gif"]
    line = assert_one_line_error(invoke(*args))
    assert "cannot write" in line and where in line


def test_format_value() -> None:
    assert format_value(None) == "—"
    assert format_value(True) == "yes"
    assert format_value(300) == "300"
    assert format_value(0.000123456) == "0.0001235"
    assert format_value(math.inf) == "inf"


def test_compare_errors_are_one_line_with_exit_2(result_dirs, tmp_path) -> None:
    a, b = result_dirs
    assert "does not exist" in assert_one_line_error(invoke("compare", a, tmp_path / "missing"))
    assert "not a result directory" in assert_one_line_error(invoke("compare", a, tmp_path))
    assert "at least two" in assert_one_line_error(invoke("compare", a))
    assert ".png" in assert_one_line_error(invoke("compare", a, b, "--out", tmp_path / "c.pdf"))
    fig = tmp_path / "exists.png"
    fig.write_bytes(b"keep me")
    assert "--force" in assert_one_line_error(invoke("compare", a, b, "--out", fig))
    assert fig.read_bytes() == b"keep me"
    assert invoke("compare", a, b, "--out", fig, "--force").exit_code == 0
    assert fig.read_bytes()[:4] == b"\x89PNG"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left


# ----------------------------------------------------------------------------------- animate
def test_animate_writes_a_gif_with_one_frame_per_drawn_sample(result_dirs, tmp_path) -> None:
    a, _ = result_dirs
    run_dir = tmp_path / "run"
    shutil.copytree(a, run_dir)
    result = invoke("animate", run_dir, "--every", "20", "--scale", "80", "--json")
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    gif = run_dir / "animation.gif"
    assert payload["file"] == str(gif) and payload["frames"] == 5  # samples 0, 20, 40, 60, 80
    with Image.open(gif) as im:
        assert im.format == "GIF"
        assert im.n_frames == 5
    # not overwritten without --force, replaced with it
    before = gif.read_bytes()
    assert "--force" in assert_one_line_error(invoke("animate", run_dir, "--every", "20"))
    assert gif.read_bytes() == before
    out = tmp_path / "all.gif"
    result = invoke("animate", run_dir, "--every", "7", "--fps", "10", "--out", out)
    assert result.exit_code == 0, result.output
    with Image.open(out) as im:
        assert im.n_frames == math.ceil(100 / 7)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_animate_errors_are_one_line_with_exit_2(result_dirs, tmp_path) -> None:
    a, _ = result_dirs
    assert "does not exist" in assert_one_line_error(invoke("animate", tmp_path / "missing"))
    assert "not a result directory" in assert_one_line_error(invoke("animate", tmp_path))
    for bad in ("0", "-3", "nan", "inf"):
        assert "--scale" in assert_one_line_error(invoke("animate", a, "--scale", bad))
    assert "--every" in assert_one_line_error(invoke("animate", a, "--every", "0"))
    assert "--fps" in assert_one_line_error(invoke("animate", a, "--fps", "0"))
    assert ".gif or .mp4" in assert_one_line_error(
        invoke("animate", a, "--out", tmp_path / "x.avi")
    )
    if shutil.which("ffmpeg") is None:
        message = assert_one_line_error(invoke("animate", a, "--out", tmp_path / "x.mp4"))
        assert "ffmpeg" in message and ".gif" in message
    assert not (a / "animation.gif").exists()


def test_deformed_links_follow_the_nodes_and_bend_between_them(five_bar_model) -> None:
    model = five_bar_model
    d = model.dofs
    q = np.array([np.radians(161.35), np.radians(18.65)])
    rng = np.random.default_rng(3)
    u = 1e-3 * rng.standard_normal(model.n_u)
    scale = 40.0
    shapes, rigid = deformed_links(model, q, u, scale, points_per_element=9)
    flat, _ = deformed_links(model, q, np.zeros(model.n_u), scale, points_per_element=9)
    u_full = np.zeros(d.n_full)
    u_full[d.free] = u
    joints = model.linkage.joint_positions(q)
    per_element = 8  # points added per element after the first node
    for k, link in enumerate(model.mechanism.links):
        n_el = link.n_elements
        assert shapes[k].shape == (1, 1 + per_element * n_el, 2)
        np.testing.assert_allclose(flat[k], rigid[k], atol=1e-15)
        np.testing.assert_allclose(rigid[k][0, 0], joints[link.start], atol=1e-12)
        np.testing.assert_allclose(rigid[k][0, -1], joints[link.end], atol=1e-12)
        for j, (ix, iy, _) in enumerate(d.node_dofs[k]):
            node = shapes[k][0, j * per_element]
            expected = rigid[k][0, j * per_element] + scale * u_full[[ix, iy]]
            np.testing.assert_allclose(node, expected, atol=1e-12)
        # between the nodes the cubic shape functions bend the line: not the straight chord
        first = shapes[k][0, : per_element + 1]
        chord = np.linspace(first[0], first[-1], per_element + 1)
        assert np.max(np.linalg.norm(first - chord, axis=1)) > 1e-4


# ----------------------------------------------------------------------------------- progress
def test_progress_bar_only_on_a_terminal_and_not_when_quiet(monkeypatch) -> None:
    monkeypatch.delenv("FORCE_COLOR", raising=False)
    monkeypatch.delenv("TTY_COMPATIBLE", raising=False)
    with ProgressBar(quiet=False) as bar:  # pytest captures stderr: not a terminal
        bar(0.5, 1.0)
        assert bar._bar is None
    monkeypatch.setenv("TTY_COMPATIBLE", "1")
    monkeypatch.setenv("FORCE_COLOR", "1")
    with ProgressBar(quiet=False) as bar:
        assert bar._bar is not None
        bar(0.25, 1.0)
        bar(0.5, 1.0)
        task = bar._bar.tasks[0]
        assert task.total == 1.0 and task.completed == 0.5
    assert ProgressBar(quiet=True)._bar is None


def test_run_json_output_stays_one_json_object_with_or_without_quiet() -> None:
    for extra in ([], ["--quiet"]):
        result = invoke("run", paper_experiment_path(), "--duration", "0.05", "--json", *extra)
        assert result.exit_code == 0, result.output
        assert json.loads(result.stdout)["n_samples"] == 50
