"""Build the objects an experiment names and run it through the one closed-loop runner."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexlink.control import MPCSettings
from flexlink.dynamics import ERLSModel
from flexlink.experiments.config import ExperimentConfig, ModelSection
from flexlink.mechanisms import Linkage, build_mechanism
from flexlink.params import load_parameter_set
from flexlink.planning import Circle, PlannerSettings, Polyline, Segment, Trajectory, plan
from flexlink.simulation.closed_loop import (
    ClosedLoopResult,
    EstimatorSettings,
    LoopSettings,
    run_closed_loop,
)
from flexlink.simulation.sensors import SensorSettings

__all__ = ["Experiment", "build_experiment", "run_experiment"]


@dataclass
class Experiment:
    """Everything needed to run an experiment, built and validated."""

    config: ExperimentConfig
    plant: ERLSModel | None
    prediction: ERLSModel | None
    trajectory: Trajectory
    mpc: MPCSettings
    sensors: SensorSettings
    estimator: EstimatorSettings
    loop: LoopSettings


def _model(section: ModelSection) -> ERLSModel:
    params = load_parameter_set(section.parameter_set)
    if section.stiffness_factor != 1.0:
        params = params.stiffened(section.stiffness_factor)
    return ERLSModel(build_mechanism(section.mechanism, params, section.elements_per_link))


def _path(cfg: ExperimentConfig):
    t = cfg.trajectory
    if t.path == "circle":
        return Circle(
            center_m=tuple(t.center_m),
            radius_m=t.radius_m,
            start_angle_rad=float(np.radians(t.start_angle_deg)),
            direction=t.direction,
        )
    if t.path == "line":
        return Segment(tuple(t.points_m[0]), tuple(t.points_m[1]))
    return Polyline(tuple(tuple(p) for p in t.points_m))


def build_experiment(config: ExperimentConfig) -> Experiment:
    """Build models, plan the trajectory and create every settings object (nothing is run).

    Raises the project's errors for names or a trajectory that the models cannot accept.
    """
    c = config.controller
    pred_mech = build_mechanism(
        config.prediction_model.mechanism,
        load_parameter_set(config.prediction_model.parameter_set),
        config.prediction_model.elements_per_link,
    )
    build_mechanism(
        config.plant.mechanism,
        load_parameter_set(config.plant.parameter_set),
        config.plant.elements_per_link,
    )
    trajectory = plan(
        _path(config),
        PlannerSettings(
            primitive=config.trajectory.primitive,
            n_via=config.trajectory.n_via,
            k_time=config.trajectory.k_time,
            k_jerk=config.trajectory.k_jerk,
            duration_s=config.trajectory.duration_s,
        ),
        Linkage(pred_mech),
    )
    plant, prediction = _model(config.plant), _model(config.prediction_model)
    for name in (*config.sensors.gauges, *c.penalised_outputs):
        prediction.check_output_name(name)
        plant.check_output_name(name)
    n_el = len(c.penalised_outputs)
    mpc = MPCSettings(
        Ts=c.Ts_s,
        Hp=c.Hp,
        Hc=c.Hc,
        output_weights=(c.weight_q,) * pred_mech.n_q + (c.weight_elastic,) * n_el,
        input_weights=c.input_weight,
        w_min=c.torque_min_Nm,
        w_max=c.torque_max_Nm,
        w_rate_max=c.torque_rate_max_Nm_s,
        terminal=c.terminal,
        terminal_factor=c.terminal_factor,
        solver=c.solver,
    )
    s = config.sensors
    sensors = SensorSettings(
        encoder_counts=s.encoder_counts,
        encoder_noise_rad=s.encoder_noise_rad,
        gauges=tuple(s.gauges),
        gauge_noise_m=s.gauge_noise_m,
        seed=config.seed,
    )
    e = config.estimator.model_dump()
    substeps = e.pop("substeps")
    loop = LoopSettings(
        relinearize_every=c.relinearize_every,
        model_latency_steps=c.model_latency_steps,
        settle_s=config.simulation.settle_s,
        delay_steps=c.delay_steps,
        integrator_step_s=config.simulation.integrator_step_s,
        integrator_method=config.simulation.method,
        integrator_rtol=config.simulation.rtol,
        integrator_atol=config.simulation.atol,
        max_elastic_m=config.simulation.max_elastic_m,
        penalised_outputs=tuple(c.penalised_outputs),
        ekf_substeps=substeps,
    )
    return Experiment(config, plant, prediction, trajectory, mpc, sensors,
                      EstimatorSettings(**e), loop)  # fmt: skip


def run_experiment(
    config: ExperimentConfig, duration_s: float | None = None, progress=None
) -> tuple[Experiment, ClosedLoopResult]:
    """Build and run an experiment; returns it with the recorded result."""
    exp = build_experiment(config)
    result = run_closed_loop(
        exp.plant, exp.prediction, exp.trajectory, exp.mpc, exp.sensors, exp.estimator,
        exp.loop, duration_s=duration_s, progress=progress,
    )  # fmt: skip
    result.metadata["experiment"] = config.model_dump(mode="json")
    return exp, result
