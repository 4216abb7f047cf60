"""A user's controller or estimator that fails is the user's error: one line naming it, the call
and the simulated time, exit code 5, an honest run folder; flexlink's own are not checked."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import flexlink
import flexlink.cli.commands  # registers the commands
from flexlink import Experiment
from flexlink.cli import app
from flexlink.errors import EXIT_BAD_INPUT, EXIT_USER_CODE, ConfigurationError, UserCodeError
from flexlink.simulation.user_code import Boundary

SOURCE = '''
import sys

import numpy as np


class Zero:
    """Zero torque: a controller that follows the protocol."""

    horizon = 1

    def __init__(self, experiment=None, value=None, after=0):
        self.value, self.after, self.k = value, after, 0

    def reset(self, x0, w0):
        self.k = 0

    def step(self, x_hat, reference):
        self.k += 1
        if self.k > self.after:
            return self.value
        return np.zeros(2), None


class StepRaises(Zero):
    def step(self, x_hat, reference):
        self.k += 1
        if self.k > 12:
            raise RuntimeError("boom")
        return np.zeros(2), None


class StepExits(Zero):
    def step(self, x_hat, reference):
        sys.exit(3)


class InitRaises(Zero):
    def __init__(self, experiment):
        raise KeyError("init boom")


class ResetRaises(Zero):
    def reset(self, x0, w0):
        raise ZeroDivisionError("reset boom")


class Horizon(Zero):
    def __init__(self, experiment=None, horizon=0):
        super().__init__(experiment)
        self.horizon = horizon


class Encoders:
    """The encoder angles as the estimate; ``bad`` replaces its record from ``after`` on."""

    def __init__(self, experiment=None, bad="none", after=0):
        self.bad, self.after, self.k = bad, after, 0

    def reset(self, x0):
        self.x = np.array(x0, dtype=float)

    def update(self, y):
        self.k += 1
        if self.k > self.after:
            if self.bad == "raise":
                raise RuntimeError("update boom")
            if self.bad == "nan":
                self.x[:] = np.nan
            if self.bad == "short":
                return type("R", (), {"x": self.x[:3]})()
            if self.bad == "none":
                return None
        return self

    def predict(self, w):
        if self.bad == "predict" and self.k > self.after:
            raise ValueError("predict boom")
'''

EXIT_SOURCE = "import sys\nsys.exit(3)\n"


@pytest.fixture(scope="module")
def user_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("user_code")
    (folder / "probe_ctrl.py").write_text(textwrap.dedent(SOURCE))
    (folder / "exits_on_import.py").write_text(EXIT_SOURCE)
    with pytest.MonkeyPatch.context() as patch:
        patch.syspath_prepend(str(folder))
        yield folder


@pytest.fixture(scope="module")
def probe(user_dir: Path):
    import probe_ctrl

    return probe_ctrl


@pytest.fixture(scope="module")
def paper() -> Experiment:
    return Experiment.load("paper")


def _file(folder: Path, table: str, body: str) -> Path:
    path = folder / f"{abs(hash(body))}.toml"
    path.write_text(f'name = "probe"\nbase = "paper"\n\n[{table}]\n{body}\n')
    return path


# ------------------------------------------------------------------------------ Python API
@pytest.mark.parametrize(
    ("value", "expected"),
    [
        ((np.array([np.nan, 0.0]), None), r"returned the torque array\(\[nan, 0\.\]\) from step"),
        ((np.array([np.inf, 0.0]), None), "returned the torque array"),
        (("abc", None), "returned the torque 'abc' from step"),
        (None, "returned None from step at t = 0.003 s, not a pair"),
        ((np.zeros(3), None), r"not 2 finite torques"),
        ((np.zeros(2, dtype=complex), None), "not 2 finite torques"),
        ((["1", "2"], None), "not 2 finite torques"),
        ((np.zeros(2), "not a record"), None),  # an info without fields: the defaults
    ],
)
def test_a_bad_torque_is_the_users_error(paper, probe, value, expected) -> None:
    controller = probe.Zero(value=value, after=3)
    if expected is None:
        assert paper.run(duration=0.01, controller=controller).metrics["status"] == "complete"
        return
    with pytest.raises(UserCodeError, match=expected) as info:
        paper.run(duration=0.01, controller=controller)
    message = str(info.value)
    assert message.startswith("controller probe_ctrl:Zero returned ")
    assert "at t = 0.003 s" in message and len(message.splitlines()) == 1


def test_what_a_controller_raises_names_it_the_call_and_the_time(paper, probe) -> None:
    with pytest.raises(UserCodeError) as info:
        paper.run(duration=0.05, controller=probe.StepRaises())
    assert str(info.value) == (
        "controller probe_ctrl:StepRaises raised RuntimeError in step at t = 0.012 s: boom"
    )
    assert isinstance(info.value.__cause__, RuntimeError)  # the user's traceback is kept
    with pytest.raises(UserCodeError, match=r"raised SystemExit in step at t = 0 s: 3"):
        paper.run(duration=0.01, controller=probe.StepExits())
    with pytest.raises(UserCodeError, match=r"ResetRaises raised ZeroDivisionError in reset"):
        paper.run(duration=0.01, controller=probe.ResetRaises())


@pytest.mark.parametrize("horizon", [0, -1, "abc", None, 2.5, True, 10**6])
def test_a_bad_horizon_is_the_users_error(paper, probe, horizon) -> None:
    with pytest.raises(UserCodeError, match=r"probe_ctrl:Horizon has horizon .*, not an integer"):
        paper.run(duration=0.01, controller=probe.Horizon(horizon=horizon))


@pytest.mark.parametrize(
    ("bad", "expected"),
    [
        ("raise", "estimator probe_ctrl:Encoders raised RuntimeError in update at t = 0.002 s"),
        ("nan", r"returned the estimate x array\(\[nan"),
        ("short", "from update at t = 0.002 s, not a record whose x holds 52 finite values"),
        ("none", "returned a record without an estimate x from update"),
        ("predict", "raised ValueError in predict at t = 0.002 s: predict boom"),
    ],
)
def test_a_failing_estimator_is_the_users_error(paper, probe, bad, expected) -> None:
    with pytest.raises(UserCodeError, match=expected):
        paper.run(duration=0.01, estimator=probe.Encoders(bad=bad, after=2))


def test_flexlinks_own_controllers_are_not_user_code(paper, probe) -> None:
    from flexlink.control.baselines import PDFeedforward

    assert not Boundary.of("controller", PDFeedforward.__new__(PDFeedforward)).user
    assert Boundary.of("controller", probe.Zero()).user
    run = Experiment.load("pd-feedforward").run(duration=0.01)
    assert run.metrics["status"] == "complete"
    assert run.record.metadata["controller"]["horizon"] >= 1


def test_the_experiment_file_names_the_class_when_it_fails(user_dir) -> None:
    exp = Experiment.load(_file(user_dir, "controller", 'kind = "probe_ctrl:InitRaises"'))
    with pytest.raises(UserCodeError) as info:
        exp.run(duration=0.01)
    assert str(info.value) == (
        "controller probe_ctrl:InitRaises raised KeyError in __init__: 'init boom'"
    )
    with pytest.raises(UserCodeError, match=r"importing module exits_on_import raised SystemExit"):
        Experiment.load(_file(user_dir, "controller", 'kind = "exits_on_import:C"'))
    # a module that does not exist is still a bad input
    with pytest.raises(ConfigurationError, match="cannot import 'no_such_module_x'"):
        Experiment.load(_file(user_dir, "controller", 'kind = "no_such_module_x:C"'))


# ---------------------------------------------------------------------------- command line
@pytest.mark.parametrize(
    ("body", "expected"),
    [
        ('kind = "probe_ctrl:StepRaises"',
         "error: controller probe_ctrl:StepRaises raised RuntimeError in step at t = 0.012 s: "
         "boom"),
        ('kind = "probe_ctrl:Horizon"\noptions = { horizon = -1 }',
         "error: controller probe_ctrl:Horizon has horizon -1, not an integer from 1 to 2000 "
         "(the rows of the reference preview each step needs)"),
        ('kind = "probe_ctrl:InitRaises"',
         "error: controller probe_ctrl:InitRaises raised KeyError in __init__: 'init boom'"),
    ],
)  # fmt: skip
def test_the_run_exits_5_with_one_line_and_an_honest_folder(user_dir, tmp_path, body, expected):
    out = tmp_path / "run"
    result = CliRunner().invoke(app, ["run", str(_file(user_dir, "controller", body)), "--out",
                                      str(out), "--duration", "0.05", "--no-report"])  # fmt: skip
    assert result.exit_code == EXIT_USER_CODE, result.output
    assert result.stderr.strip().splitlines() == [expected]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "failed" and manifest["exit_code"] == EXIT_USER_CODE
    assert manifest["reason"] == result.stderr.strip().removeprefix("error: ")
    assert manifest["files"] == [] and sorted(p.name for p in out.iterdir()) == ["manifest.json"]


def test_a_module_that_exits_on_import_is_the_users_error(user_dir, tmp_path) -> None:
    path = _file(user_dir, "controller", 'kind = "exits_on_import:C"')
    paths = [str(user_dir), *filter(None, [os.environ.get("PYTHONPATH")])]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(paths)}
    script = Path(sys.executable).with_name("flexlink")
    done = subprocess.run([str(script), "run", str(path), "--duration", "0.01", "--no-report"],
                          capture_output=True, text=True, env=env, timeout=300)  # fmt: skip
    assert done.returncode == EXIT_USER_CODE, done.stderr
    assert done.stderr.strip().splitlines() == [
        "error: controller.kind: importing module exits_on_import raised SystemExit: 3"
    ]


def test_robustness_refuses_an_estimator_it_does_not_know(user_dir) -> None:
    path = _file(user_dir, "estimator", 'kind = "probe_ctrl:Encoders"')
    result = CliRunner().invoke(app, ["robustness", str(path)])
    assert result.exit_code == EXIT_BAD_INPUT, result.output
    assert result.stderr.strip() == (
        'error: the linear analysis knows the EKF (estimator.kind = "ekf") only, got '
        "'probe_ctrl:Encoders'"
    )


# ----------------------------------------------------------------- the API's own arguments
@pytest.mark.parametrize(
    ("call", "expected"),
    [
        (lambda: flexlink.run(None), "an experiment is the name of a shipped experiment or"),
        (lambda: flexlink.run(b"paper"), "got bytes"),
        (lambda: flexlink.run("a" * 300), "File name too long"),
        (lambda: Experiment.load("paper", [("seed", 1)]),
         "overrides must be a mapping of dotted keys to values .* got list"),
        (lambda: Experiment.load("paper", {1: 2}), "every key must be a dotted key path"),
        (lambda: flexlink.run("paper", duration=-1.0), r"duration=-1\.0: must be a time in s"),
        (lambda: flexlink.run("paper", duration="abc"), "duration must be a time in s"),
        (lambda: flexlink.run("paper", duration=0.01, progress="yes"), "progress must be True"),
        (lambda: flexlink.experiments.build_experiment(None), "config must be an ExperimentConfig"),
    ],
)  # fmt: skip
def test_the_api_raises_the_projects_errors_naming_the_argument(call, expected) -> None:
    with pytest.raises(ConfigurationError, match=expected) as info:
        call()
    assert len(str(info.value).splitlines()) == 1


def test_a_report_is_not_overwritten_without_force(paper, tmp_path) -> None:
    run = paper.run(duration=0.005)
    page = tmp_path / "page.html"
    page.write_text("mine")
    with pytest.raises(ConfigurationError, match="already exists; pass force=True"):
        run.report(page)
    assert page.read_text() == "mine"
    assert run.report(page, force=True) == page and page.read_text() != "mine"
    with pytest.raises(ConfigurationError, match="path must be a file system path"):
        run.report(None)
