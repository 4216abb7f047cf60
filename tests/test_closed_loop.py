"""Closed loop and experiments: a step in joint space, the paper file, bad experiment files."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import flexlink.cli.commands  # noqa: F401
from flexlink.cli import app
from flexlink.control import MPCSettings
from flexlink.dynamics import ERLSModel
from flexlink.errors import ConfigurationError
from flexlink.experiments import build_experiment, load_experiment, paper_experiment_path
from flexlink.simulation.closed_loop import LoopSettings, run_closed_loop
from flexlink.simulation.sensors import SensorSettings


def _mpc_and_ekf(model, trajectory, settings, loop, sensors=None):
    """The MPC of ``settings`` and the EKF with the default tuning, on ``model``, as the
    experiment's registry builds them."""
    from flexlink.control import PredictiveController
    from flexlink.estimation import EKFTuning, ModelEKF
    from flexlink.simulation.prediction import PredictionModel
    from flexlink.simulation.sensors import Sensors, SensorSettings

    sensors = sensors or SensorSettings()
    x0 = model.state(trajectory.sample(0.0).q)

    def linearized():
        pred = PredictionModel(model, loop.Ts_s, tuple(sensors.gauges), loop.penalised_outputs)
        pred.linearize(x0, np.zeros(model.n_q))
        return pred

    variances = Sensors(model, sensors).noise_variances()
    return (PredictiveController(settings, linearized(), loop.input_filter(model.n_q)),
            ModelEKF(linearized(), EKFTuning(), variances, x0))  # fmt: skip


class _Step:
    """A joint-space step of 0.5° on both cranks at t = 0.02 s (a duck-typed trajectory)."""

    duration_s = 0.05

    def __init__(self, q0: np.ndarray) -> None:
        self.q0 = q0

    def _q(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(t)
        return self.q0 + np.radians(0.5) * (t[:, None] >= 0.02)

    def sample(self, t):
        q = self._q(t)
        out = type("S", (), {})()
        out.q = q[0] if np.ndim(t) == 0 else q
        out.qd = np.zeros_like(out.q)
        return out

    def preview(self, t0, n, dt):
        out = type("S", (), {})()
        out.q = self._q(t0 + dt * np.arange(1, n + 1))
        return out


def test_short_closed_loop_run_tracks_a_joint_step(five_bar_model: ERLSModel) -> None:
    q0 = np.radians([161.35, 18.65])
    settings = MPCSettings(Ts=1e-3, output_weights=(4e4, 4e4, 2e3, 2e3), w_min=-5, w_max=5,
                           w_rate_max=2000)  # fmt: skip
    loop = LoopSettings(relinearize_every=5, settle_s=0.1)
    result = run_closed_loop(
        five_bar_model, five_bar_model, _Step(q0),
        *_mpc_and_ekf(five_bar_model, _Step(q0), settings, loop), SensorSettings(), loop=loop,
    )  # fmt: skip
    assert result.completed and result.qp_failures == 0
    q = five_bar_model.split(result.x_true)[1]  # crank angles, whatever the mesh
    error = np.degrees(result.q_ref - q)
    assert np.abs(error[:10]).max() < 0.03  # holds still until the step enters the lookahead
    # within 12 % of the 0.5° step at the end: the error-controlled plant shows a small
    # 3-sample oscillation of this tuning (0.049° at rtol = 1e-6) that the numerical damping of
    # fixed 50 µs ROS2 steps had hidden (0.0125°; 0.035° at 12.5 µs)
    assert np.abs(error[-20:]).max() < 0.06
    assert np.abs(error[-20:].mean(axis=0)).max() < 0.02  # and centred on the new angles
    assert np.abs(result.tau).max() <= 5.0 + 1e-9  # torque bound respected


def test_paper_experiment_file_loads_and_validates() -> None:
    config = load_experiment(paper_experiment_path())
    assert (config.controller.Hp, config.controller.Hc) == (30, 5)
    assert config.controller.weight_q == 4e4 and config.controller.weight_elastic == 6.1e5
    exp = build_experiment(config)
    assert 0.5 < exp.trajectory.duration_s < 2.0


@pytest.mark.parametrize(
    ("name", "differences"),
    [
        ("paper-fine-plant", {("plant", "elements_per_link"): 4}),
        ("paper-no-elastic-cost", {("controller", "weight_elastic"): 0.0}),
        ("paper-hp5", {("controller", "Hp"): 5}),
        (
            "robust",
            {
                ("controller", "input_filter_Hz"): 40.0,
                ("controller", "terminal"): "riccati",
                ("controller", "input_weight"): 10.0,
                ("controller", "input_smoothing_Hz"): 2000.0,
                ("controller", "elastic_reference"): "planned",
                ("controller", "inertia_adaptation_s"): 0.3,
                ("controller", "bending_compensation"): 0.5,
                ("limits", "joint_error_max_deg"): False,
                ("limits", "joint_tracking_error_max_deg"): 0.12,
            },
        ),
    ],
)
def test_paper_variants_differ_from_the_paper_in_their_own_settings(name: str, differences) -> None:
    paper = load_experiment("paper").model_dump()
    variant = load_experiment(name).model_dump()
    for (section, key), value in differences.items():
        assert variant[section][key] == value != paper[section][key]
        variant[section][key] = paper[section][key]
    variant["name"], variant["description"] = paper["name"], paper["description"]
    assert variant == paper


def test_reduced_length_paper_run_completes(tmp_path: Path) -> None:
    out = tmp_path / "paper"
    res = CliRunner().invoke(app, ["paper", "--out", str(out), "--duration", "0.15", "--json"])
    assert res.exit_code == 0, res.output
    assert (out / "metrics.json").is_file() and (out / "run.nc").is_file()
    assert len(list(out.glob("*.png"))) >= 6
    import json

    metrics = json.loads(res.stdout.strip().splitlines()[-1])
    assert metrics["qp_failures"] == 0
    assert max(metrics["joint_error_max_deg"]) < 0.12


_PAPER = paper_experiment_path().read_text()


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (("[controller]", "[controller]\nbogus = 1"), "controller.bogus: unknown key"),
        (("\nHc = 5", "\nHc = 31"), "Hc"),
        (("Ts_s = 1e-3", "Ts_s = 0.0"), "controller.Ts_s"),
        (("weight_q = 4e4", "weight_q = -1.0"), "controller.weight_q"),
        (("torque_min_Nm = -5.0", "torque_min_Nm = 6.0"), "torque_min_Nm"),
        (("Hp = 30 ", 'Hp = "thirty" '), "controller.Hp"),
        (('gauges = ["L2_mid_transverse", "L3_mid_transverse"]', 'gauges = ["L9_mid"]'), "L9_mid"),
        (("radius_m = 0.10", "radius_m = 0.5"), "outside the workspace"),
        (('name = "paper"\n', ""), "name: missing required key"),
    ],
)
def test_bad_experiment_files_are_rejected_before_running(tmp_path: Path, edit, message) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(_PAPER.replace(*edit, 1))
    assert _PAPER.replace(*edit, 1) != _PAPER
    with pytest.raises(ConfigurationError, match=message) as info:
        load_experiment(path)
    assert str(path) in str(info.value)
    res = CliRunner().invoke(app, ["run", str(path)])
    assert res.exit_code != 0


@functools.cache
def _shipped_run(name: str) -> tuple[object, object, dict]:
    """Run a shipped experiment once per session: ``(experiment, result, metrics)``."""
    from flexlink.experiments import run_experiment
    from flexlink.results.metrics import compute_metrics

    exp, result = run_experiment(load_experiment(name))
    c = exp.config.controller
    return exp, result, compute_metrics(result, exp.plant, exp.trajectory, c.Ts_s, c.Hp, c.Hc)


@pytest.mark.parametrize("name", ["paper", "paper-fine-plant"])
def test_headline_holds_over_the_whole_circle(name: str) -> None:
    """The paper's headline on the true plant with noise on: joint errors never above 0.12°,
    also with a plant meshed finer (4 elements per link) than the prediction model (2)."""
    exp, result, metrics = _shipped_run(name)
    assert result.completed
    assert result.t[-1] > exp.trajectory.duration_s  # the whole circle and the settling
    assert max(metrics["joint_error_max_deg"]) < 0.12
    assert metrics["qp_failures"] == 0
    # EKF consistency: 4 for a consistent filter of 4 measurements. With the measurement-noise
    # factor 2.5 the filter is over-confident: NIS mean 5.6-6.8 (paper) and 5.6-7.3 (fine plant)
    # over seeds 0-4; a diverging or badly mismatched filter is tens to thousands
    assert 3.0 < metrics["nis_mean"] < 8.0


def test_elastic_terms_suppress_the_vibration() -> None:
    """The paper's claim: with the elastic terms in the cost the end-effector vibrates less
    after the motion and deviates less from the path than without them."""
    with_terms = _shipped_run("paper")[2]
    without = _shipped_run("paper-no-elastic-cost")[2]
    # measured over seeds 0-4: residual vibration 0.62-0.68 of the run without the terms, the
    # penalised outputs' 0.58-0.69, the end-effector error's RMS 0.78
    assert with_terms["residual_vibration_mm"] < 0.75 * without["residual_vibration_mm"]
    for name, residual in with_terms["elastic_residual_max_m"].items():
        assert residual < 0.75 * without["elastic_residual_max_m"][name], name
    assert with_terms["cartesian_error_rms_mm"] < 0.9 * without["cartesian_error_rms_mm"]
    assert max(without["joint_error_max_deg"]) < 0.12


def test_diverging_run_stops_and_writes_what_it_recorded(tmp_path: Path) -> None:
    text = _PAPER.replace("max_elastic_m = 0.02", "max_elastic_m = 1e-4", 1)
    path = tmp_path / "diverging.toml"
    path.write_text(text)
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["run", str(path), "--out", str(out), "--json"])
    assert res.exit_code == 4  # diverged
    assert "incomplete" in res.output
    import xarray as xr

    with xr.open_dataset(out / "run.nc") as ds:
        assert int(ds.attrs["completed"]) == 0
        assert ds.sizes["time"] < 1270


def test_background_relinearisation_gives_the_same_run(five_bar_model: ERLSModel) -> None:
    """The worker thread only moves work off the critical path: the run is identical."""
    from flexlink.planning import plan_paper_circle

    traj = plan_paper_circle()
    settings = MPCSettings(Ts=1e-3, output_weights=(4e4, 4e4, 2e3, 2e3), w_min=-5, w_max=5,
                           w_rate_max=2000)  # fmt: skip
    runs = []
    for background in (True, False):
        loop = LoopSettings(relinearize_every=5, background=background)
        parts = _mpc_and_ekf(five_bar_model, traj, settings, loop)
        runs.append(run_closed_loop(five_bar_model, five_bar_model, traj, *parts,
                                    SensorSettings(), loop, duration_s=0.06))  # fmt: skip
    np.testing.assert_array_equal(runs[0].tau, runs[1].tau)
    np.testing.assert_array_equal(runs[0].x_true, runs[1].x_true)


def test_other_paths_are_tracked_as_well(tmp_path: Path) -> None:
    """Not only the paper's circle: a straight line and a polyline with corners."""
    from flexlink.experiments import run_experiment
    from flexlink.results.metrics import compute_metrics

    paths = {
        "line": 'path = "line"\npoints_m = [[0.05, 0.45], [0.25, 0.58]]',
        "polyline": 'path = "polyline"\npoints_m = [[0.10, 0.45], [0.22, 0.50], [0.15, 0.60]]',
    }
    for name, path in paths.items():
        file = tmp_path / f"{name}.toml"
        file.write_text(f'base = "paper"\nname = "{name}"\n[trajectory]\n{path}\n')
        exp, result = run_experiment(load_experiment(file))
        c = exp.config.controller
        metrics = compute_metrics(result, exp.plant, exp.trajectory, exp.loop.Ts_s, c.Hp,
                                  c.Hc)  # fmt: skip
        assert result.completed, name
        assert max(metrics["joint_error_max_deg"]) < 0.12, name
        assert metrics["qp_failures"] == 0, name


def test_long_horizon_with_a_delayed_model_tracks_the_circle(five_bar_model: ERLSModel) -> None:
    """A 30-sample horizon with the model put in force 2 samples late stays on the circle.

    The model must be linearised at the torque that produced the state it is linearised at:
    linearised at the torque just computed instead, this run diverged at t ≈ 0.26 s.
    """
    from flexlink.planning import plan_paper_circle

    traj = plan_paper_circle()
    settings = MPCSettings(Ts=1e-3, Hp=30, Hc=5, output_weights=(4e4, 4e4, 2e3, 2e3), w_min=-5,
                           w_max=5, w_rate_max=2000)  # fmt: skip
    loop = LoopSettings(relinearize_every=5, model_latency_steps=2, perfect_state=True)
    result = run_closed_loop(
        five_bar_model, five_bar_model, traj, *_mpc_and_ekf(five_bar_model, traj, settings, loop),
        SensorSettings(), loop, duration_s=0.35,
    )  # fmt: skip
    assert result.completed and result.qp_failures == 0
    error = np.degrees(result.q_ref - five_bar_model.split(result.x_true)[1])
    assert np.abs(error).max() < 0.03


def test_an_experiment_file_can_start_from_another(tmp_path: Path) -> None:
    """``base`` takes every value of the other file; tables merge key by key."""
    (tmp_path / "parent.toml").write_text(_PAPER.replace('name = "paper"', 'name = "parent"', 1))
    child = tmp_path / "child.toml"
    child.write_text('base = "parent.toml"\nname = "child"\n\n[controller]\nHc = 3\n')
    loaded = load_experiment(child).model_dump()
    expected = load_experiment("paper").model_dump()
    expected["name"], expected["controller"]["Hc"] = "child", 3
    assert loaded == expected


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('base = "nowhere"\nname = "x"\n', "base: experiment 'nowhere' does not exist"),
        ('base = "loop.toml"\nname = "x"\n', "base: 'loop.toml' leads back to this file"),
        ('base = 3\nname = "x"\n', "base: must be the name or path of an experiment file"),
    ],
)
def test_a_bad_base_is_rejected(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "loop.toml"
    path.write_text(text)
    with pytest.raises(ConfigurationError, match=message) as info:
        load_experiment(path)
    assert str(path) in str(info.value)


def test_the_closed_loop_does_not_depend_on_the_plant_tolerance() -> None:
    """A 100 times tighter plant tolerance moves the cranks by less than one encoder count."""
    from flexlink import Experiment

    default = Experiment.load("paper").run(duration=0.3)
    tight = Experiment.load("paper", {"simulation.rtol": 1e-6, "simulation.atol": 1e-9})
    tight = tight.run(duration=0.3)
    n_u = default.experiment.plant.n_u
    q_default = default.record.x_true[:, n_u : n_u + 2]
    q_tight = tight.record.x_true[:, n_u : n_u + 2]
    count = 2 * np.pi / default.experiment.config.sensors.encoder_counts
    assert np.abs(q_default - q_tight).max() < count
    for key in ("cartesian_error_max_mm", "residual_vibration_mm"):
        if default.metrics[key] is not None:
            assert default.metrics[key] == pytest.approx(tight.metrics[key], rel=0.02), key


def test_loading_and_running_an_experiment_plans_it_once(monkeypatch) -> None:
    import flexlink.experiments.runner as runner

    plans = []

    def counted(*args, **kwargs):
        plans.append(args[0])
        return plan(*args, **kwargs)

    plan = runner.plan
    monkeypatch.setattr(runner, "plan", counted)
    exp = runner.Experiment.load("paper")  # validated by building it: the build is kept
    assert len(plans) == 1
    assert runner.build_experiment(exp.config) is not exp  # handed over once only
    assert len(plans) == 2


def test_both_joint_errors_are_measured_with_the_compensated_reference() -> None:
    """With the bending compensation the run records the crank reference the controller was
    given (the plan shifted by a fraction of the predicted bending) as ``q_ref``, the plan as
    ``q_plan`` and the true cranks as ``q_true``; the joint error is measured against the plan
    and the joint tracking error against the reference."""
    from flexlink import Experiment
    from flexlink.planning.bending_compensation import BendingCompensation

    exp = Experiment.load("robust")
    run = exp.run(duration=0.3)
    ds, metrics = run.dataset, run.metrics
    t = ds["time"].values
    loop = exp.loop
    compensation = BendingCompensation(
        exp.prediction, exp.trajectory, loop.Ts_s, loop.penalised_outputs,
        loop.elastic_output_unit_m, loop.bending_compensation, True,
    )  # fmt: skip
    np.testing.assert_allclose(ds["q_ref"].values, compensation.cranks(t)[0], atol=1e-14)
    np.testing.assert_allclose(ds["q_plan"].values, exp.trajectory.sample(t).q, atol=1e-14)
    q_true = exp.plant.split(ds["x_true"].values)[1]
    np.testing.assert_array_equal(ds["q_true"].values, q_true)
    np.testing.assert_allclose(ds["joint_error"].values, ds["q_plan"].values - q_true, atol=1e-15)
    np.testing.assert_allclose(ds["joint_tracking_error"].values, ds["q_ref"].values - q_true,
                               atol=1e-15)  # fmt: skip
    offset = np.degrees(np.abs(ds["q_ref"].values - ds["q_plan"].values)).max(axis=0)
    assert offset.min() > 0.01  # the shift is not negligible
    np.testing.assert_allclose(metrics["reference_offset_max_deg"], offset, rtol=1e-12)
    error = np.degrees(np.abs(ds["joint_error"].values)).max(axis=0)
    np.testing.assert_allclose(metrics["joint_error_max_deg"], error, rtol=1e-12)
    tracking = np.degrees(np.abs(ds["joint_tracking_error"].values)).max(axis=0)
    np.testing.assert_allclose(metrics["joint_tracking_error_max_deg"], tracking, rtol=1e-12)
    rms = np.degrees(np.sqrt(np.mean(ds["joint_tracking_error"].values ** 2, axis=0)))
    np.testing.assert_allclose(metrics["joint_tracking_error_rms_deg"], rms, rtol=1e-12)
    # the cranks follow their reference far more closely than the plan they were moved from
    assert max(tracking) < 0.5 * max(error)
