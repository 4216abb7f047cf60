"""A controller and an estimator written here, plugged into the one runner from Python and from
a file."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import flexlink.cli.commands  # noqa: F401  (registers the commands)
from flexlink import Experiment
from flexlink.cli import app
from flexlink.control import Controller, ModelBasedController, PredictiveController
from flexlink.estimation import ModelBasedEstimator
from flexlink.experiments.config import experiment_document

PD_SOURCE = '''
import numpy as np


class PD:
    """Decentralised PD on the estimated crank angles; the preview's slope is the speed."""

    horizon = 2

    def __init__(self, experiment, kp=1.0, kd=0.005):
        model = experiment.prediction
        self.n_u, self.n_q, self.Ts = model.n_u, model.n_q, experiment.loop.Ts_s
        self.kp, self.kd = kp, kd
        self.steps = 0

    def reset(self, x0, w0):
        self.steps = 0

    def step(self, x_hat, reference):
        n_u, n_q = self.n_u, self.n_q
        q, qd = x_hat[n_u : n_u + n_q], x_hat[2 * n_u + n_q :]
        qd_ref = (reference[1, :n_q] - reference[0, :n_q]) / self.Ts
        self.steps += 1
        return self.kp * (reference[0, :n_q] - q) + self.kd * (qd_ref - qd), None


class NotAController:
    def __init__(self, experiment):
        pass


class EncoderEstimator:
    """The crank angles read off the encoders, their speeds by differences, no bending."""

    def __init__(self, experiment):
        model = experiment.prediction
        self.n_u, self.n_q, self.Ts = model.n_u, model.n_q, experiment.loop.Ts_s
        self.x = None

    def reset(self, x0):
        self.x = np.array(x0, dtype=float)

    def update(self, y):
        n_u, n_q = self.n_u, self.n_q
        q_before = self.x[n_u : n_u + n_q].copy()
        self.x[n_u : n_u + n_q] = y[:n_q]
        self.x[2 * n_u + n_q :] = (y[:n_q] - q_before) / self.Ts
        return self

    def predict(self, w):
        pass
'''


@pytest.fixture(scope="module")
def pd_module(tmp_path_factory: pytest.TempPathFactory):
    folder = tmp_path_factory.mktemp("user_code")
    (folder / "my_controllers.py").write_text(textwrap.dedent(PD_SOURCE))
    with pytest.MonkeyPatch.context() as patch:
        patch.syspath_prepend(str(folder))
        import my_controllers

        yield my_controllers


def test_the_runner_drives_a_controller_given_from_python(pd_module) -> None:
    exp = Experiment.load("paper")
    pd = pd_module.PD(exp)
    assert isinstance(pd, Controller) and not isinstance(pd, ModelBasedController)
    run = exp.run(duration=0.2, controller=pd)
    rec, n_u = run.record, exp.prediction.n_u
    assert run.metrics["status"] == "complete" and pd.steps == rec.t.size
    # every torque applied is the PD law on the estimate and the plan the runner handed it
    q_next = exp.trajectory.sample(rec.t + exp.loop.Ts_s).q
    qd_ref = (exp.trajectory.sample(rec.t + 2 * exp.loop.Ts_s).q - q_next) / exp.loop.Ts_s
    law = 1.0 * (q_next - rec.x_hat[:, n_u : n_u + 2]) + 0.005 * (qd_ref - rec.x_hat[:, -2:])
    np.testing.assert_allclose(rec.tau, law, rtol=1e-9, atol=1e-12)
    assert set(rec.qp_status) == {"n/a"} and run.metrics["qp_failures"] == 0


def test_the_mpc_and_the_ekf_are_built_by_the_registry_as_any_kind() -> None:
    exp = Experiment.load("paper")
    controller, estimator = exp.make_controller(), exp.make_estimator()
    assert isinstance(controller, PredictiveController)
    assert isinstance(controller, ModelBasedController)
    assert isinstance(estimator, ModelBasedEstimator)
    assert controller.settings.Ts == exp.loop.Ts_s  # the loop's sample time and limits
    assert (controller.settings.w_min, controller.settings.w_max) == ((-5.0,), (5.0,))


def _experiment_file(tmp_path: Path, controller: str) -> Path:
    path = tmp_path / "pd.toml"
    path.write_text(f'name = "pd"\nbase = "paper"\n\n[controller]\n{controller}\n')
    return path


def test_an_experiment_file_names_the_class_by_import_path(pd_module, tmp_path: Path) -> None:
    path = _experiment_file(
        tmp_path, 'kind = "my_controllers:PD"\noptions = { kp = 1.0, kd = 0.005 }'
    )
    out = tmp_path / "run"
    result = CliRunner().invoke(app, ["run", str(path), "--out", str(out), "--duration", "0.1",
                                      "--no-report", "--json"])  # fmt: skip
    assert result.exit_code in (0, 3), result.output  # 3: unhealthy, as a PD is on this arm
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "complete"


@pytest.mark.parametrize(
    ("controller", "expected"),
    [
        ('kind = "no_such_module:PD"', "controller.kind: cannot import 'no_such_module'"),
        (
            'kind = "my_controllers:Missing"',
            "controller.kind: my_controllers has no class 'Missing'",
        ),
        ('kind = "my_controllers:NotAController"', "does not follow the controller step protocol"),
        (
            'kind = "my_controllers:PD"\noptions = { gain = 3 }',
            "controller.options: my_controllers:PD",
        ),
        ('kind = "my_controllers:PD"\nHp = 10', 'controller.Hp: has no effect unless kind = "mpc"'),
        ("options = { kp = 1 }", "controller.options: has no effect unless kind names a class"),
        (
            'kind = "not a path"',
            'controller.kind: must be a built-in kind ("mpc", "pd-feedforward", '
            '"input-shaping", "lqg") or the import path of a class',
        ),
    ],
)
def test_bad_controller_kinds_are_one_line_errors(pd_module, tmp_path: Path, controller, expected):
    path = _experiment_file(tmp_path, controller)
    result = CliRunner().invoke(app, ["run", str(path), "--out", str(tmp_path / "o"),
                                      "--duration", "0.05", "--no-report"])  # fmt: skip
    assert result.exit_code == 2, result.output
    assert expected in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_the_linear_analyses_refuse_a_controller_they_do_not_know(pd_module, tmp_path) -> None:
    path = _experiment_file(tmp_path, 'kind = "my_controllers:PD"')
    for command in (["robustness", str(path)], ["poles", str(path)]):
        result = CliRunner().invoke(app, command)
        assert result.exit_code == 2 and "has no linear form" in result.stderr, result.output


def test_the_runner_hands_the_controller_what_the_estimator_estimates(pd_module) -> None:
    exp = Experiment.load("paper")
    run = exp.run(duration=0.05, estimator=pd_module.EncoderEstimator(exp))
    rec, n_u = run.record, exp.prediction.n_u
    assert run.metrics["status"] == "complete"
    np.testing.assert_array_equal(rec.x_hat[:, n_u : n_u + 2], rec.y[:, :2])
    assert np.all(np.isnan(rec.nis)) and np.all(np.isnan(rec.innovation))


def test_an_experiment_file_names_the_estimator_by_import_path(pd_module, tmp_path) -> None:
    path = tmp_path / "enc.toml"
    path.write_text(
        'name = "enc"\nbase = "paper"\n[estimator]\nkind = "my_controllers:EncoderEstimator"\n'
    )
    exp = Experiment.load(path)
    assert type(exp.make_estimator()).__name__ == "EncoderEstimator"
    inherited = experiment_document(exp.config)["estimator"]  # the EKF keys of paper dropped...
    assert inherited == {"kind": "my_controllers:EncoderEstimator", "perfect_state": False,
                         "options": {}}  # fmt: skip
    bad = tmp_path / "bad.toml"
    bad.write_text(path.read_text() + "measurement_noise_factor = 3.0\n")
    result = CliRunner().invoke(app, ["run", str(bad), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2  # ...and set ones rejected, as the EKF's own
    assert 'estimator.measurement_noise_factor: has no effect unless kind = "ekf"' in result.stderr
