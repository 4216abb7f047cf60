"""Hostile but realistic input on the study surfaces: every case is one ``error:`` line with the
exit code of its class, no traceback, no false success and no lost data.

Long names and paths, deeply nested values, objectives that fail in a trial, a corrupt study
database, scheduler addresses that are not one, odd summaries for ``compare``, completion
requests that cannot be answered, studies with no result, reruns whose definition changed, a
sweep into a run's folder, SIGTERM during ``tune``, and the reasons of unhealthy runs.

In-process runs use one local cluster of threads (kernels compiled once) and simulate 10–20 ms;
the commands that start their own cluster (``tune`` through the installed script) take seconds.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

import flexlink.cli.commands  # noqa: F401  (registers the commands)
import flexlink.cli.completion as completion
import flexlink.studies.sweep as sweep_module
from conftest import assert_one_line_error
from flexlink.cli import app
from flexlink.errors import (
    EXIT_BAD_INPUT,
    EXIT_BUG,
    EXIT_DIVERGED,
    EXIT_OK,
    EXIT_USER_CODE,
    ConfigurationError,
    UserCodeError,
)
from flexlink.interrupts import InterruptGuard
from flexlink.studies import load_sweep, run_sweep
from flexlink.studies.compare import WORST_METRICS
from flexlink.studies.engine import RunTask, dask_client, execute_run, failure_class
from flexlink.studies.index import INDEX_FILE, read_index, scalar_metrics, write_index
from flexlink.studies.objective import Objective
from flexlink.studies.report import HEADLINE_METRICS, metric_label
from flexlink.studies.sweep import study_exit_code
from flexlink.studies.tune import load_tuning, run_tuning, tuning_exit_code

runner = CliRunner()

LONG_NAME = "n" * 300
LONG_PATH = "/tmp/" + "/".join(["p" * 200] * 25)

SWEEP = """
base = "paper"
[sweep]
seed = 0
duration_s = {duration}
[[sweep.grid]]
key = "{key}"
values = {values}
"""

TUNE = """
base = "paper"
[tune]
seed = 1
trials = {trials}
duration_s = 0.01
direction = "{direction}"
objective = "{objective}"
[[tune.param]]
key = "{key}"
low = {low}
high = {high}
"""


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def _sweep(tmp_path: Path, key: str = "plant.stiffness_factor", values: str = "[0.97, 1.03]",
           duration: float = 0.01, name: str = "sweep.toml") -> Path:  # fmt: skip
    return _write(tmp_path / name, SWEEP.format(key=key, values=values, duration=duration))


def _tune(tmp_path: Path, name: str = "tune.toml", **changes) -> Path:
    values = {"trials": 1, "direction": "minimize", "objective": "max(cartesian_error_max_mm)",
              "key": "controller.weight_elastic", "low": 1e2, "high": 1e4, **changes}  # fmt: skip
    return _write(tmp_path / name, TUNE.format(**values))


@pytest.fixture(scope="module")
def client():
    """A local cluster of two worker threads in this process."""
    with dask_client(2, processes=False) as c:
        yield c


def _flexlink() -> str:
    exe = shutil.which("flexlink") or str(Path(sys.executable).parent / "flexlink")
    if not Path(exe).exists():
        pytest.skip("the flexlink script is not installed")
    return exe


# 1. names and paths longer than the operating system accepts ------------------------------


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (["run", "paper", "--duration", "0.01", "--out", LONG_NAME], "--out"),
        (["run", "paper", "--duration", "0.01", "--out", LONG_PATH], "--out"),
        (["run", f"{LONG_NAME}.toml"], "experiment file"),
        (["show", LONG_PATH], "experiment file"),
        (["robustness", f"{LONG_NAME}.toml"], "experiment file"),
        (["sweep", "robustness-quick", "--out", LONG_NAME], "--out"),
        (["sweep", f"{LONG_NAME}.toml", "--out", "x"], "sweep file"),
        (["sweep", LONG_PATH, "--out", "x"], "sweep file"),
        (["tune", f"{LONG_NAME}.toml", "--out", "x"], "tuning file"),
        (["compare", LONG_NAME, LONG_NAME], "result directory"),
        (["compare", LONG_PATH, LONG_PATH], "result directory"),
    ],
)
def test_names_and_paths_too_long_are_one_line_errors(args, field, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    line = assert_one_line_error(runner.invoke(app, args))
    assert line.startswith(f"error: {field} ") and ("at most 255" in line or "at most 4096" in line)
    assert len(line) < 400
    assert list(tmp_path.iterdir()) == []


def test_a_tune_out_too_long_writes_nothing(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    path = _tune(tmp_path)
    line = assert_one_line_error(runner.invoke(app, ["tune", str(path), "--out", LONG_NAME]))
    assert "--out" in line and "at most 255" in line
    assert [p.name for p in tmp_path.iterdir()] == ["tune.toml"]


def test_a_sweep_base_too_long_names_the_key(tmp_path: Path) -> None:
    path = _write(tmp_path / "s.toml", f'base = "{LONG_NAME}"\n[sweep]\nseed = 0\n')
    line = assert_one_line_error(runner.invoke(app, ["sweep", str(path), "--out", "x"]))
    assert f"{path}: base" in line and "at most 255" in line


# 2. deeply nested values ---------------------------------------------------------------------


@pytest.mark.parametrize("depth", [40, 3000])
def test_deeply_nested_arrays_in_study_files_and_set_are_one_line_errors(tmp_path, depth) -> None:
    deep = "[" * depth + "1" + "]" * depth
    sweep = _sweep(tmp_path, values=deep)
    line = assert_one_line_error(runner.invoke(app, ["sweep", str(sweep), "--out", "x"]))
    assert str(sweep) in line and "at most 32" in line
    tune = _write(tmp_path / "t.toml", _tune(tmp_path).read_text() + "[[tune.grid]]\n"
                  f'key = "plant.stiffness_factor"\nvalues = {deep}\n')  # fmt: skip
    line = assert_one_line_error(runner.invoke(app, ["tune", str(tune), "--out", "x"]))
    assert str(tune) in line and "at most 32" in line
    line = assert_one_line_error(runner.invoke(app, ["show", "paper", "--set", f"seed={deep}"]))
    assert "--set seed" in line and "at most 32" in line
    assert not (tmp_path / "x").exists()


# 3. objectives that fail in a trial, a corrupt study -------------------------------------------


def test_objective_arithmetic_is_ieee_and_explained() -> None:
    runs = [{"a": 1.0, "b": None, "c": "text"}, {"a": 2.0, "b": 1.0, "c": True}]
    assert Objective("1 / (max(a) - max(a))").evaluate(runs) == float("inf")
    assert Objective("max(a) ** 10000").evaluate(runs) == float("inf")
    value = Objective("(min(a) - 3) ** 0.5").evaluate(runs)  # complex in Python: NaN here
    assert value != value
    assert Objective("max(b)").evaluate(runs) != Objective("max(b)").evaluate(runs)
    assert Objective("max(c)").evaluate(runs) != Objective("max(c)").evaluate(runs)
    assert "division by zero" in Objective("a").explain(float("inf"))
    with pytest.raises(ValueError, match="not a finite float"):
        Objective("max(a) * 1e999")


def test_a_trial_whose_objective_fails_is_a_failed_trial_and_no_success(tmp_path, client) -> None:
    path = _tune(
        tmp_path,
        trials=2,
        objective="1 / (max(cartesian_error_max_mm) - max(cartesian_error_max_mm))",
    )
    with InterruptGuard() as guard:
        outcome = run_tuning(load_tuning(path), tmp_path / "out", guard, client=client)
    assert (outcome["n_complete"], outcome["n_failed"]) == (0, 2)
    assert outcome["n_failed_by_class"]["objective"] == 2
    assert outcome["exit_code"] == EXIT_BAD_INPUT and "no trial completed" in outcome["verdict"]
    history = json.loads((tmp_path / "out" / "history.json").read_text())
    assert all(h["state"] == "FAIL" and "division by zero" in h["reason"] for h in history)
    assert not (tmp_path / "out" / "best.toml").exists()


def test_a_corrupt_study_db_is_one_line_and_left_as_it_was(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    garbage = b"SQLite format 3\x00" + os.urandom(2000)
    (out / "study.db").write_bytes(garbage)
    result = runner.invoke(app, ["tune", str(_tune(tmp_path)), "--out", str(out)])
    line = assert_one_line_error(result)
    assert "study.db" in line and "not a readable Optuna study" in line
    assert (out / "study.db").read_bytes() == garbage
    assert [p.name for p in out.iterdir()] == ["study.db"]


def test_a_tuning_with_a_run_too_short_is_refused_before_any_trial(tmp_path: Path) -> None:
    path = _write(tmp_path / "t.toml", _tune(tmp_path).read_text().replace("0.01", "1e-9"))
    line = assert_one_line_error(runner.invoke(app, ["tune", str(path), "--out", "o"]))
    assert "tune.duration_s" in line
    with pytest.raises(ConfigurationError, match=r"tune\.duration_s"):
        load_tuning(path)


# 4. scheduler addresses ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("address", "expected"),
    [
        ("notanaddress", "is not a scheduler address"),
        ("http://host:8786", "is not a scheduler address"),
        ("", "is not a scheduler address"),
        ("tcp://127.0.0.1:notaport", "the port must be a number"),
        ("tcp://127.0.0.1:99999", "the port must be a number"),
        ("tcp://no-such-host.invalid:8786", "unknown host"),
        ("tcp://127.0.0.1:1", "no scheduler answers there"),
    ],
)
def test_a_scheduler_address_that_is_not_one_fails_at_once(tmp_path, address, expected) -> None:
    out = tmp_path / "out"
    for command in (["sweep", str(_sweep(tmp_path))], ["tune", str(_tune(tmp_path))]):
        result = runner.invoke(app, [*command, "--out", str(out), "--scheduler", address])
        line = assert_one_line_error(result)
        assert line.startswith("error: --scheduler ") and expected in line
    assert not out.exists()


# 5. compare on odd sweep folders --------------------------------------------------------------


@pytest.fixture(scope="module")
def nominal_sweep(tmp_path_factory, client) -> Path:
    """A sweep of one nominal case and one other (10 ms runs)."""
    folder = tmp_path_factory.mktemp("nominal")
    path = _write(folder / "cases.toml", 'base = "paper"\n[sweep]\nseed = 0\nduration_s = 0.01\n'
                  '[[sweep.case]]\nname = "nominal"\n[[sweep.case]]\nname = "soft"\n'
                  'set = { "plant.stiffness_factor" = 0.95 }\n')  # fmt: skip
    with InterruptGuard() as guard:
        outcome = run_sweep(load_sweep(path), folder / "out", guard, client=client, report=False)
    assert outcome.n_done == 2
    return folder / "out"


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        (b"[]", "holds a JSON list, not an object"),
        (b"\xff\xfe\x00 not utf-8", "is not UTF-8 text"),
        (b"{not json", "cannot read"),
        (b"[" * 5000 + b"]" * 5000, "nests too deeply"),
    ],
)
def test_compare_on_a_sweep_whose_summary_is_not_one(nominal_sweep, tmp_path, content,
                                                     expected) -> None:  # fmt: skip
    bad = tmp_path / "bad"
    shutil.copytree(nominal_sweep, bad)
    (bad / "summary.json").write_bytes(content)
    line = assert_one_line_error(runner.invoke(app, ["compare", str(nominal_sweep), str(bad)]))
    assert "summary.json" in line and expected in line


def test_compare_on_a_sweep_whose_summary_holds_odd_types(nominal_sweep, tmp_path) -> None:
    odd = tmp_path / "odd"
    shutil.copytree(nominal_sweep, odd)
    summary = json.loads((odd / "summary.json").read_text())
    summary["n_runs"] = "many"
    summary["counts"] = ["x"]
    table = summary["nominal_against_worst"]
    table["cases_with_lost_runs"] = 5
    for name, entry in list(table["metrics"].items())[:4]:
        table["metrics"][name] = {"worst": "huge"} if name.endswith("1") else [entry]
    (odd / "summary.json").write_text(json.dumps(summary))
    metrics_file = next((odd / "runs").iterdir()) / "metrics.json"
    metrics = json.loads(metrics_file.read_text())
    metrics.update(health={"odd": 1}, cartesian_error_max_mm="abc",
                   residual_vibration_mm=[[1.0, [2.0]], {"x": None}])  # fmt: skip
    for run_dir in (odd / "runs").iterdir():
        (run_dir / "metrics.json").write_text(json.dumps(metrics))
    figure = tmp_path / "cmp.png"
    for extra in ([], ["--json", "--out", str(figure)]):
        result = runner.invoke(app, ["compare", str(nominal_sweep), str(odd), *extra])
        assert result.exit_code == 0, result.output
        assert "Traceback" not in result.output
    assert figure.read_bytes()[:4] == b"\x89PNG"
    table = json.loads(result.stdout)["metrics"]
    assert table["runs"] == [2, 0]


def test_compare_on_metrics_nested_too_deeply(nominal_sweep, tmp_path) -> None:
    deep = tmp_path / "deep"
    shutil.copytree(next((nominal_sweep / "runs").iterdir()), deep)
    (deep / "metrics.json").write_text('{"a": ' + "[" * 500 + "]" * 500 + "}")
    run_dir = next((nominal_sweep / "runs").iterdir())
    line = assert_one_line_error(runner.invoke(app, ["compare", str(run_dir), str(deep)]))
    assert "metrics.json" in line and "levels deep" in line


# 6. completion ---------------------------------------------------------------------------------


def _complete(words: str, cword: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "_FLEXLINK_COMPLETE": "complete_bash", "COMP_WORDS": words,
           "COMP_CWORD": cword}  # fmt: skip
    return subprocess.run([_flexlink()], env=env, cwd=cwd, capture_output=True, text=True,
                          timeout=120)  # fmt: skip


@pytest.mark.parametrize("cword", ["abc", "", "1.5"])
def test_completion_with_a_bad_comp_cword_offers_nothing(tmp_path: Path, cword: str) -> None:
    done = _complete("flexlink run pa", cword, tmp_path)
    assert (done.returncode, done.stdout, done.stderr) == (0, "", "")


def test_completion_of_unreadable_or_impossible_paths_offers_nothing(tmp_path, monkeypatch) -> None:
    (tmp_path / "closed").mkdir()
    (tmp_path / "closed" / "rig.toml").write_text("")
    real_is_dir = Path.is_dir

    def is_dir(self: Path) -> bool:  # what a folder without permission does (the tests run as
        if "closed" in self.parts:  # root on CI, which reads every folder)
            raise PermissionError(13, "Permission denied", str(self))
        return real_is_dir(self)

    monkeypatch.setattr(Path, "is_dir", is_dir)
    monkeypatch.chdir(tmp_path)
    assert completion.complete_run_dir("closed/") == []
    assert completion.complete_experiment("closed/r") == []
    assert completion.complete_run_dir("") == []  # "closed" itself cannot be tested: left out
    for text in ("\x00", "a\x00/b", f"{LONG_NAME}/", f"{LONG_PATH}/x"):
        assert completion.complete_experiment(text) == [n for n in
                                                        completion.complete_experiment("")
                                                        if n.startswith(text)]  # fmt: skip
        assert completion.complete_run_dir(text) == []


# 7. false successes ----------------------------------------------------------------------------


def test_exit_codes_of_studies_by_outcome_class() -> None:
    none = {"user_code": 0, "bad_input": 0, "bug": 0}
    assert study_exit_code(none, 3, 1) == EXIT_OK
    assert study_exit_code(none, 0, 2) == EXIT_DIVERGED
    assert study_exit_code({**none, "user_code": 1}, 3, 0) == EXIT_USER_CODE
    assert study_exit_code({**none, "bad_input": 1}, 3, 0) == EXIT_BAD_INPUT
    assert study_exit_code({**none, "bad_input": 1, "bug": 1}, 0, 0) == EXIT_BUG
    assert tuning_exit_code({"diverged": 2}, 0) == EXIT_DIVERGED
    assert tuning_exit_code({"objective": 2}, 0) == EXIT_BAD_INPUT
    assert tuning_exit_code({"diverged": 2}, 1) == EXIT_OK
    assert tuning_exit_code({"user_code": 1}, 5) == EXIT_USER_CODE
    assert failure_class(UserCodeError("x")) == "user_code"
    assert failure_class(ConfigurationError("x")) == "bad_input"
    assert failure_class(KeyError("x")) == "bug"


def test_a_sweep_in_which_every_run_diverged_exits_4(tmp_path: Path, client, monkeypatch) -> None:
    path = _sweep(tmp_path, key="simulation.max_elastic_m", values="[1e-9, 2e-9]")
    with InterruptGuard() as guard:
        outcome = run_sweep(load_sweep(path), tmp_path / "out", guard, client=client,
                            report=False)  # fmt: skip
    assert (outcome.n_diverged, outcome.n_complete, outcome.exit_code) == (2, 0, EXIT_DIVERGED)
    assert "no run completed" in outcome.verdict()
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["counts"]["diverged"] == 2
    assert {r["outcome"] for r in summary["reasons"]} == {"diverged"}
    assert all("diverged" in r["why"] for r in summary["reasons"])
    # the command says so, with the same code (the runs are found done: no cluster started)
    result = runner.invoke(app, ["sweep", str(path), "--out", str(tmp_path / "out"),
                                 "--no-report"])  # fmt: skip
    assert result.exit_code == EXIT_DIVERGED
    assert "no run completed" in result.stderr and "2 diverged" in result.stdout


def _user_code_fails(task):
    """A run whose user-supplied controller failed (module level: Dask pickles it)."""
    return {
        "run_id": task.run_id,
        "status": "failed",
        "failure": "user_code",
        "metrics": {},
        "error": "controller probe:StepRaises raised RuntimeError in step at t = 0 s",
    }


def test_failed_runs_are_counted_by_class_and_give_its_exit_code(tmp_path, client,
                                                                 monkeypatch) -> None:  # fmt: skip
    spec = load_sweep(_sweep(tmp_path))
    # a run whose settings the experiment rejects on its worker: a failure of class bad_input
    task = RunTask("r", spec.base, {"plant.stiffness_factor": "soft"}, str(tmp_path / "r"),
                   0.01, "test")  # fmt: skip
    summary = execute_run(task)
    assert (summary["status"], summary["failure"]) == ("failed", "bad_input")
    monkeypatch.setattr(sweep_module, "execute_run", _user_code_fails)
    with InterruptGuard() as guard:
        outcome = run_sweep(spec, tmp_path / "out", guard, client=client, retries=0,
                            report=False)  # fmt: skip
    assert outcome.n_failed_by_class == {"user_code": 2, "bad_input": 0, "bug": 0}
    assert outcome.exit_code == EXIT_USER_CODE and "2 user code" in outcome.verdict()
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["counts"]["failed_user_code"] == 2
    assert {r["failure"] for r in summary["reasons"]} == {"user_code"}
    rows = read_index(tmp_path / "out" / INDEX_FILE)
    assert {r["failure"] for r in rows} == {"user_code"}


def test_a_tuning_rerun_with_another_definition_is_refused_unless_force(tmp_path, client) -> None:
    out = tmp_path / "out"
    first = _tune(tmp_path)
    with InterruptGuard() as guard:
        assert run_tuning(load_tuning(first), out, guard, client=client)["n_complete"] == 1
        for change in ({"direction": "maximize"}, {"key": "controller.weight_q", "low": 1e3,
                                                   "high": 1e5}):  # fmt: skip
            other = _tune(tmp_path, "other.toml", **change)
            with pytest.raises(ConfigurationError, match="holds another tuning") as info:
                run_tuning(load_tuning(other), out, guard, client=client)
            assert "force=True" in str(info.value)
        result = runner.invoke(app, ["tune", str(other), "--out", str(out)])
        assert "--force" in assert_one_line_error(result)
        forced = run_tuning(load_tuning(other), out, guard, client=client, force=True)
        history = json.loads((out / "history.json").read_text())
    assert forced["n_trials"] == 1 and len(history) == 1  # the new study only, never mixed
    assert list(history[0]["params"]) == ["controller.weight_q"]
    assert len(list((out / "trials").iterdir())) == 2  # the first study's trial is kept


# 8. data losses --------------------------------------------------------------------------------


def test_a_sweep_into_a_run_folder_is_refused_and_the_run_untouched(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    for name, text in (("manifest.json", '{"status": "complete"}'), ("report.html", "mine")):
        (run_dir / name).write_text(text)
    path = _sweep(tmp_path)
    for extra in ([], ["--force"]):
        line = assert_one_line_error(runner.invoke(app, ["sweep", str(path), "--out",
                                                         str(run_dir), *extra]))  # fmt: skip
        assert "holds a run of `flexlink run`" in line
    line = assert_one_line_error(runner.invoke(app, ["tune", str(_tune(tmp_path)), "--out",
                                                     str(run_dir)]))  # fmt: skip
    assert "holds a run of `flexlink run`" in line
    assert sorted(p.name for p in run_dir.iterdir()) == ["manifest.json", "report.html"]
    assert (run_dir / "report.html").read_text() == "mine"


def test_a_sweep_rerun_whose_grid_changed_is_refused_unless_force(tmp_path, client) -> None:
    out = tmp_path / "out"
    with InterruptGuard() as guard:
        run_sweep(load_sweep(_sweep(tmp_path)), out, guard, client=client)
        before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
        old_ids = {r["run_id"] for r in read_index(out / INDEX_FILE)}
        changed = _sweep(tmp_path, values="[0.97, 1.1]", name="changed.toml")
        line = assert_one_line_error(runner.invoke(app, ["sweep", str(changed), "--out",
                                                         str(out)]))  # fmt: skip
        assert "holds another sweep" in line and "--force" in line
        with pytest.raises(ConfigurationError, match="force=True"):
            run_sweep(load_sweep(changed), out, guard, client=client)
        assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
        outcome = run_sweep(load_sweep(changed), out, guard, client=client, force=True)
    assert (outcome.n_runs, outcome.n_skipped, outcome.n_done) == (2, 1, 1)
    new_ids = {r["run_id"] for r in read_index(out / INDEX_FILE)}
    assert len(new_ids) == 2 and len(new_ids & old_ids) == 1  # the index: this sweep's runs only
    assert {p.name for p in (out / "runs").iterdir()} == old_ids | new_ids  # nothing removed
    assert json.loads((out / "summary.json").read_text())["n_runs"] == 2


# 9. SIGTERM during tune ------------------------------------------------------------------------


def test_sigterm_during_tune_exits_143_with_one_line(tmp_path: Path) -> None:
    path = _write(tmp_path / "t.toml", _tune(tmp_path, trials=200).read_text()
                  .replace("duration_s = 0.01", "duration_s = 0.2"))  # fmt: skip
    out = tmp_path / "out"
    proc = subprocess.Popen([_flexlink(), "tune", str(path), "--out", str(out), "--workers", "1",
                             "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip
    deadline = time.monotonic() + 120
    while not (out / "trials").is_dir() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signal.SIGTERM, stderr
    lines = stderr.strip().splitlines()
    assert lines == ["error: interrupted by SIGTERM; rerun to resume"], stderr


# 10, 11. reasons of verdicts, both joint errors, the estimator's verdict ----------------------


def test_unhealthy_runs_name_their_reasons_in_index_summary_and_report(tmp_path, client) -> None:
    path = _sweep(tmp_path, key="limits.joint_error_max_deg", values="[1e-6, 10.0]")
    with InterruptGuard() as guard:
        outcome = run_sweep(load_sweep(path), tmp_path / "out", guard, client=client)
    assert (outcome.n_unhealthy, outcome.n_healthy, outcome.exit_code) == (1, 1, EXIT_OK)
    rows = {r["limits.joint_error_max_deg"]: r for r in read_index(tmp_path / "out" / INDEX_FILE)}
    reason = rows[1e-6]["health_reasons"]
    assert "joint_error_max_deg" in reason and rows[10.0]["health_reasons"] == ""
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["reasons"] == [{"run_id": rows[1e-6]["run_id"], "outcome": "unhealthy",
                                   "why": reason}]  # fmt: skip
    report = (tmp_path / "out" / "report.html").read_text(encoding="utf-8")
    import html

    assert html.escape(reason) in report
    for name in ("joint_tracking_error_max_deg_1", "joint_tracking_error_rms_deg_2",
                 "joint_error_max_deg_1"):  # fmt: skip
        assert all(isinstance(r.get(name), float) for r in rows.values()), name
    import pyarrow.parquet as pq

    schema = pq.read_schema(tmp_path / "out" / INDEX_FILE)
    if "estimator_consistent" in schema.names:
        assert str(schema.field("estimator_consistent").type) == "bool"


def test_both_joint_errors_are_listed_and_labelled() -> None:
    assert {"joint_tracking_error_max_deg_1", "joint_error_max_deg_1"} <= set(HEADLINE_METRICS)
    assert {"joint_tracking_error_max_deg", "joint_error_max_deg"} <= set(WORST_METRICS)
    assert "vs plan" in metric_label("joint_error_max_deg_1")
    assert "vs crank reference" in metric_label("joint_tracking_error_max_deg_2")
    flat = scalar_metrics({"estimator_consistent": None, "joint_tracking_error_max_deg": [1, 2],
                           "nis": {"consistent": True, "mean": 4.0}})  # fmt: skip
    assert flat == {"estimator_consistent": None, "joint_tracking_error_max_deg_1": 1.0,
                    "joint_tracking_error_max_deg_2": 2.0, "nis_consistent": True,
                    "nis_mean": 4.0}  # fmt: skip


def test_a_nullable_boolean_metric_is_a_boolean_column(tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    rows = [{"run_id": "a", "estimator_consistent": True, "x": 1.0},
            {"run_id": "b", "estimator_consistent": None, "x": False},
            {"run_id": "c", "estimator_consistent": False, "x": None}]  # fmt: skip
    write_index(rows, tmp_path / INDEX_FILE)
    schema = pq.read_schema(tmp_path / INDEX_FILE)
    assert str(schema.field("estimator_consistent").type) == "bool"
    assert str(schema.field("x").type) == "double"
    assert [r["estimator_consistent"] for r in read_index(tmp_path / INDEX_FILE)] == [
        True,
        None,
        False,
    ]
