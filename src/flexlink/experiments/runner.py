"""Build the objects an experiment names and run it through the one closed-loop runner."""

from __future__ import annotations

import importlib
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flexlink.control import Controller, MPCSettings
from flexlink.dynamics import ERLSModel
from flexlink.errors import ConfigurationError, ParameterError
from flexlink.estimation import Estimator
from flexlink.experiments.config import ExperimentConfig
from flexlink.experiments.models import build_model
from flexlink.planning import Circle, PlannerSettings, Polyline, Segment, Trajectory, plan
from flexlink.simulation.closed_loop import (
    ClosedLoopResult,
    EstimatorSettings,
    LoopSettings,
    check_run_size,
    run_closed_loop,
)
from flexlink.simulation.conditions import PlantConditions
from flexlink.simulation.sensors import SensorSettings

if TYPE_CHECKING:
    from flexlink.experiments.result import RunResult

__all__ = ["Experiment", "build_experiment", "run_experiment", "validate_by_building"]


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
    conditions: PlantConditions
    controller_class: type | None = None  # the class of controller.kind, unless the MPC
    estimator_class: type | None = None  # the class of estimator.kind, unless the EKF

    @classmethod
    def load(
        cls, source: str | Path | ExperimentConfig, overrides: dict[str, Any] | None = None
    ) -> Experiment:
        """An experiment from a file, a shipped name or a configuration, with ``overrides``.

        ``overrides`` are dotted keys (``{"plant.mass_factor": 1.1}``), validated like a file.
        """
        from flexlink.experiments.config import load_experiment, with_overrides

        config = source if isinstance(source, ExperimentConfig) else load_experiment(source)
        if overrides:
            config = with_overrides(config, overrides)
        return build_experiment(config)

    def run(
        self,
        duration: float | None = None,
        progress: bool = False,
        controller: Controller | None = None,
        estimator: Estimator | None = None,
    ) -> RunResult:
        """Run the closed loop; the recorded run, its metrics and health, as a RunResult.

        Parameters
        ----------
        duration
            Simulated time in s (default: the trajectory plus the settling time).
        progress
            Show a progress bar on stderr (when it is a terminal).
        controller
            A controller to run instead of the experiment's own (any object following the
            step protocol of :mod:`flexlink.control.protocol`).
        estimator
            An estimator to run instead of the experiment's own
            (:mod:`flexlink.estimation.protocol`).
        """
        from flexlink.experiments.result import RunResult
        from flexlink.progress import ProgressBar

        with ProgressBar(quiet=not progress) as bar:
            record = self.simulate(duration_s=duration, progress=bar, controller=controller,
                                   estimator=estimator)  # fmt: skip
        return RunResult.from_record(self, record)

    def make_controller(self) -> Controller | None:
        """A new controller of ``controller.kind``, or ``None`` for the runner's MPC."""
        return self._make("controller", self.controller_class, Controller,
                          "horizon, reset(x0, w0), step(x_hat, reference)")  # fmt: skip

    def make_estimator(self) -> Estimator | None:
        """A new estimator of ``estimator.kind``, or ``None`` for the runner's EKF."""
        return self._make("estimator", self.estimator_class, Estimator,
                          "reset(x0), update(y), predict(w)")  # fmt: skip

    def _make(self, table: str, cls: type | None, protocol: type, methods: str) -> Any:
        if cls is None:
            return None
        section = getattr(self.config, table)
        try:
            made = cls(self, **section.options)
        except TypeError as exc:
            raise ConfigurationError(
                f"{table}.options: {section.kind} does not take them ({exc})".splitlines()[0]
            ) from None
        if not isinstance(made, protocol):
            raise ConfigurationError(
                f"{table}.kind: {section.kind} does not follow the {table} step protocol "
                f"({methods})"
            )
        return made

    def simulate(
        self,
        duration_s: float | None = None,
        progress=None,
        stop: Callable[[], bool] | None = None,
        controller: Controller | None = None,
        estimator: Estimator | None = None,
    ) -> ClosedLoopResult:
        """Run the closed loop (arguments as :func:`~flexlink.simulation.run_closed_loop`)."""
        result = run_closed_loop(
            self.plant, self.prediction, self.trajectory, self.mpc, self.sensors,
            self.estimator, self.loop, duration_s=duration_s, progress=progress, stop=stop,
            conditions=self.conditions, controller=controller or self.make_controller(),
            estimator=estimator or self.make_estimator(),
        )  # fmt: skip
        result.metadata["experiment"] = self.config.model_dump(mode="json")
        return result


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


_VALIDATED: dict[str, Experiment] = {}
"""The experiment the last validation built, kept for the first build of the same settings."""
_VALIDATED_LOCK = threading.Lock()


def validate_by_building(config: ExperimentConfig) -> None:
    """Build ``config`` to check it, and keep the result for its next :func:`build_experiment`.

    Loading a file and then running it would otherwise build (and plan) everything twice. Only
    the latest validated experiment is kept, and only until one build takes it.
    """
    experiment = build_experiment(config)
    with _VALIDATED_LOCK:
        _VALIDATED.clear()
        _VALIDATED[config.model_dump_json()] = experiment


def build_experiment(config: ExperimentConfig) -> Experiment:
    """Build models, plan the trajectory and create every settings object (nothing is run).

    Raises the project's errors for names or a trajectory that the models cannot accept. The
    experiment a validation of the same settings just built is handed over instead (once).
    """
    if _VALIDATED:
        with _VALIDATED_LOCK:
            kept = _VALIDATED.pop(config.model_dump_json(), None)
        if kept is not None:
            return kept
    c = config.controller
    plant, prediction = build_model(config.plant), build_model(config.prediction_model)
    trajectory = plan(
        _path(config),
        PlannerSettings(  # each key acts, or validation rejected it
            primitive=config.trajectory.primitive,
            n_via=config.trajectory.n_via,
            k_time=config.trajectory.k_time,
            k_jerk=config.trajectory.k_jerk,
            duration_s=config.trajectory.duration_s,
        ),
        prediction.linkage,  # the controller plans with its own model of the geometry
    )
    for name in (*config.sensors.gauges, *c.penalised_outputs):
        prediction.check_output_name(name)
        plant.check_output_name(name)
    n_el = len(c.penalised_outputs)
    mpc = MPCSettings(
        Ts=c.Ts_s,
        Hp=c.Hp,
        Hc=c.Hc,
        output_weights=(c.weight_q,) * prediction.n_q + (c.weight_elastic,) * n_el,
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
        gauge_bias_m=s.gauge_bias_m,
        gauge_drift_m_s=s.gauge_drift_m_s,
        dropout_probability=s.dropout_probability,
    )
    e = config.estimator.model_dump()
    substeps, perfect_state = e.pop("substeps"), e.pop("perfect_state")
    estimator_kind, _ = e.pop("kind"), e.pop("options")
    d = config.disturbance
    conditions = PlantConditions(
        torque_constant_factor=config.plant.torque_constant_factor,
        disturbance=d.kind,
        disturbance_torque_Nm=tuple(d.torque_Nm),
        disturbance_start_s=d.start_s,
        disturbance_frequency_Hz=d.frequency_Hz,
        initial_q_offset_rad=tuple(np.radians(config.initial.q_offset_deg)),
    )
    conditions.check_motors(plant.n_q)
    if perfect_state and plant.n_x != prediction.n_x:
        raise ParameterError(
            "estimator.perfect_state needs the plant and the prediction model to have the same "
            f"state (same mesh), got {plant.n_x} and {prediction.n_x} states"
        )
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
        max_elastic_rad=config.simulation.max_elastic_rad,
        penalised_outputs=tuple(c.penalised_outputs),
        ekf_substeps=substeps,
        perfect_state=perfect_state,
        input_filter_Hz=c.input_filter_Hz or None,
        input_filter_order=c.input_filter_order,
    )
    check_run_size(trajectory.duration_s + loop.settle_s, c.Ts_s, loop.integrator_step_s)
    controller_class = None if c.kind == "mpc" else _class_at(c.kind, "controller.kind")
    estimator_class = (
        None if estimator_kind == "ekf" else _class_at(estimator_kind, "estimator.kind")
    )
    return Experiment(config, plant, prediction, trajectory, mpc, sensors,
                      EstimatorSettings(**e), loop, conditions, controller_class,
                      estimator_class)  # fmt: skip


def _class_at(path: str, key: str) -> type:
    """The class named ``"package.module:Class"`` (one-line errors naming ``key``)."""
    module_name, _, name = path.partition(":")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # an ImportError, or any error the module raises on import
        raise ConfigurationError(
            f"{key}: cannot import {module_name!r} ({type(exc).__name__}: {exc})".splitlines()[0]
        ) from None
    cls = getattr(module, name, None)
    if not callable(cls):
        raise ConfigurationError(f"{key}: {module_name} has no class {name!r}")
    return cls


def run_experiment(
    config: ExperimentConfig,
    duration_s: float | None = None,
    progress=None,
    stop: Callable[[], bool] | None = None,
) -> tuple[Experiment, ClosedLoopResult]:
    """Build and run an experiment; returns it with the recorded result.

    ``progress`` and ``stop`` are passed to :func:`~flexlink.simulation.run_closed_loop`.
    """
    exp = build_experiment(config)
    return exp, exp.simulate(duration_s=duration_s, progress=progress, stop=stop)
