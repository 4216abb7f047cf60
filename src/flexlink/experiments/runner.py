"""Build the objects an experiment names and run it through the one closed-loop runner.

:func:`load_experiment` and :func:`with_overrides` validate an experiment as data
(:mod:`flexlink.experiments.config`) and then build it once, which checks what only the models
and the planner can (gauge names, a path inside the workspace).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flexlink.control import Controller
from flexlink.dynamics import ERLSModel
from flexlink.errors import ConfigurationError, FlexlinkError, ParameterError, UserCodeError
from flexlink.estimation import Estimator
from flexlink.experiments.config import (
    ExperimentConfig,
    _experiment_path,
    _one_line,
    apply_overrides,
    check_config,
    read_experiment,
)
from flexlink.experiments.kinds import CONTROLLERS, ESTIMATORS
from flexlink.experiments.models import build_model
from flexlink.planning import Circle, PlannerSettings, Polyline, Segment, Trajectory, plan
from flexlink.planning.residual_vibration import ResidualVibration
from flexlink.simulation.closed_loop import (
    MAX_SAMPLES,
    ClosedLoopResult,
    LoopSettings,
    check_run_size,
    run_closed_loop,
)
from flexlink.simulation.conditions import PlantConditions
from flexlink.simulation.prediction import PredictionModel
from flexlink.simulation.sensors import SensorSettings

if TYPE_CHECKING:
    from flexlink.experiments.result import RunResult

__all__ = [
    "Experiment",
    "build_experiment",
    "check_duration",
    "compile_closed_loop",
    "load_experiment",
    "run_experiment",
    "validate_by_building",
    "with_overrides",
]


@dataclass
class Experiment:
    """Everything needed to run an experiment, built and validated.

    ``loop`` holds the loop's sample time ``Ts_s`` and the motors' limits (``torque_min_Nm``,
    ``torque_max_Nm``, ``torque_rate_max_Nm_s``), which every controller kind is built with.
    The controller and the estimator of a run are built by the registry of their kinds
    (:meth:`make_controller`, :meth:`make_estimator`).
    """

    config: ExperimentConfig
    plant: ERLSModel | None
    prediction: ERLSModel | None
    trajectory: Trajectory
    sensors: SensorSettings
    loop: LoopSettings
    conditions: PlantConditions

    @classmethod
    def load(
        cls, source: str | Path | ExperimentConfig, overrides: dict[str, Any] | None = None
    ) -> Experiment:
        """An experiment from a file, a shipped name or a configuration, with ``overrides``.

        ``overrides`` are dotted keys (``{"plant.mass_factor": 1.1}``), validated like a file.

        Raises
        ------
        ConfigurationError
            If ``source`` is none of those, ``overrides`` no mapping of dotted keys, or a key
            or value is invalid (naming it).
        """
        config = source if isinstance(source, ExperimentConfig) else load_experiment(source)
        if overrides is not None:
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

        check_duration(duration, self.loop.Ts_s, "duration")
        if not isinstance(progress, (bool, np.bool_)):
            raise ConfigurationError(f"progress must be True or False, got {progress!r}")
        with ProgressBar(quiet=not progress) as bar:
            record = self.simulate(duration_s=duration, progress=bar, controller=controller,
                                   estimator=estimator)  # fmt: skip
        return RunResult.from_record(self, record)

    def prediction_model(
        self, model: ERLSModel | None = None, substeps: int | None = None
    ) -> PredictionModel:
        """The linearised-model factory the runner uses, with this experiment's outputs, for
        ``model`` (default: the prediction model); ``substeps`` are the steps of its
        nonlinear prediction over a sample (default: the prediction model's)."""
        loop = self.loop
        steps = {} if substeps is None else {"substeps": substeps}
        return PredictionModel(
            model or self.prediction, loop.Ts_s, self.sensors.gauges, loop.penalised_outputs,
            elastic_unit_m=loop.elastic_output_unit_m,
            end_effector_outputs=loop.outputs == "end_effector", input_substeps=loop.input_substeps,
            **steps,
        )  # fmt: skip

    def initial_estimate(self) -> np.ndarray:
        """The estimate a run starts from: the plan's first configuration, at rest, in the
        prediction model's coordinates."""
        return self.prediction.state(self.trajectory.sample(0.0).q)

    def make_controller(self) -> Controller:
        """A new controller of ``controller.kind`` for one run."""
        return CONTROLLERS.make(self.config.controller, self)

    def make_estimator(self) -> Estimator:
        """A new estimator of ``estimator.kind`` for one run."""
        return ESTIMATORS.make(self.config.estimator, self)

    def simulate(
        self,
        duration_s: float | None = None,
        progress=None,
        stop: Callable[[], bool] | None = None,
        controller: Controller | None = None,
        estimator: Estimator | None = None,
    ) -> ClosedLoopResult:
        """Run the closed loop (arguments as :func:`~flexlink.simulation.run_closed_loop`).

        The result's ``metadata`` holds the experiment's settings (``"experiment"``) and the
        controller that ran (``"controller"``: its ``kind``, the class's import path for one
        given here, and its ``horizon``).
        """
        check_duration(duration_s, self.loop.Ts_s, "duration_s")
        kind = self.config.controller.kind
        if controller is not None:
            kind = f"{type(controller).__module__}:{type(controller).__qualname__}"
        else:
            controller = self.make_controller()
        result = run_closed_loop(
            self.plant, self.prediction, self.trajectory, controller,
            self.make_estimator() if estimator is None else estimator, self.sensors, self.loop,
            duration_s=duration_s, progress=progress, stop=stop, conditions=self.conditions,
            seed=self.config.seed,
        )  # fmt: skip
        horizon = result.metadata["controller"]["horizon"]
        result.metadata["experiment"] = self.config.model_dump(mode="json")
        result.metadata["controller"] = {"kind": kind, "horizon": int(horizon)}
        if kind == self.config.controller.kind:  # the experiment's own: its horizons, if any
            result.metadata["controller"].update(getattr(controller, "horizons", {}))
        return result


def check_duration(duration: object, Ts: float, argument: str) -> None:
    """Raise unless ``duration`` (s) is ``None`` or a run of 1 to :data:`MAX_SAMPLES` samples
    of ``Ts``; the error names the Python ``argument``."""
    if duration is None:
        return
    valid = f"a time in s from {Ts:g} to {MAX_SAMPLES * Ts:g} (1 to {MAX_SAMPLES} samples)"
    if isinstance(duration, (bool, np.bool_)) or not isinstance(
        duration, (int, float, np.integer, np.floating)
    ):
        raise ConfigurationError(f"{argument} must be {valid} or None, got {duration!r}")
    try:
        seconds = float(duration)
    except OverflowError:  # an integer beyond any float
        seconds = float("inf")
    if not (np.isfinite(seconds / Ts) and 1 <= round(seconds / Ts) <= MAX_SAMPLES):
        raise ConfigurationError(f"{argument}={seconds!r}: must be {valid}")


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
    check_config(config)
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
            vibration=_vibration(config),
            k_vibration=config.trajectory.k_vibration,
        ),
        prediction.linkage,  # the controller plans with its own model of the geometry
    )
    for name in (*config.sensors.gauges, *c.penalised_outputs):
        prediction.check_output_name(name)
        plant.check_output_name(name)
    e = config.estimator
    conditions = PlantConditions(
        torque_constant_factor=config.plant.torque_constant_factor,
        disturbance=config.disturbance,
        initial=config.initial,
    )
    conditions.check_motors(plant.n_q)
    if e.perfect_state and plant.n_x != prediction.n_x:
        raise ParameterError(
            "estimator.perfect_state needs the plant and the prediction model to have the same "
            f"state (same mesh), got {plant.n_x} and {prediction.n_x} states"
        )
    loop = LoopSettings(
        **c.loop_keys(),
        **e.loop_keys(),
        **dict(config.simulation),
    )
    check_run_size(trajectory.duration_s + loop.settle_s, c.Ts_s, loop.integrator_step_s)
    CONTROLLERS.check(c)  # an import path that does not import fails now, not at the run
    ESTIMATORS.check(e)
    return Experiment(config, plant, prediction, trajectory, config.sensors, loop, conditions)


def _vibration(config: ExperimentConfig) -> ResidualVibration | None:
    """The modes the planner leaves at rest, if the trajectory table names them."""
    t = config.trajectory
    if not t.k_vibration:
        return None
    return ResidualVibration(tuple(t.vibration_modes_Hz), t.vibration_damping_ratio)


def _check_buildable(config: ExperimentConfig, source: str) -> ExperimentConfig:
    """Build ``config`` once (models, plan, names) and name ``source`` in any error."""
    try:
        validate_by_building(config)
    except FlexlinkError as exc:
        if isinstance(exc, (ConfigurationError, UserCodeError)):
            raise
        raise ConfigurationError(_one_line(f"{source}: {exc}")) from None
    return config


def load_experiment(path: str | Path) -> ExperimentConfig:
    """Load and validate an experiment TOML file, given by path or by a shipped name.

    Raises
    ------
    ConfigurationError
        Naming the file and the key, if a key does not exist, a value is invalid or the
        experiment cannot be built (a gauge the model does not have, a path outside the
        workspace).
    """
    path = _experiment_path(path)
    return _check_buildable(read_experiment(path), str(path))


def with_overrides(
    config: ExperimentConfig, overrides: dict[str, Any], source: str = "overrides"
) -> ExperimentConfig:
    """``config`` with keys replaced, validated as a file would be, and built once to check it.

    Parameters
    ----------
    config
        A validated experiment.
    overrides
        Dotted key paths and values, e.g. ``{"plant.stiffness_factor": 0.9}``.
    source
        What to name in error messages (a sweep file, ``--set``).

    Returns
    -------
    ExperimentConfig
        The changed experiment (:func:`~flexlink.experiments.config.apply_overrides`).

    Raises
    ------
    ConfigurationError
        Naming ``source`` and the key, if a key does not exist or a value is invalid.
    """
    return _check_buildable(apply_overrides(config, overrides, source), source)


def compile_closed_loop() -> None:
    """Compile (or load) the kernels of a closed-loop run: two samples of the paper's experiment.

    The plant runs with fixed ROS2 steps, so that this compiles the estimator's, the
    controller's and the kinematics' kernels without waiting for the error-controlled
    integrator; nothing is recorded or written.
    """
    config = with_overrides(load_experiment("paper"), {"simulation.method": "ros2"})
    experiment = build_experiment(config)
    experiment.simulate(duration_s=2 * config.controller.Ts_s)


def run_experiment(
    config: ExperimentConfig,
    duration_s: float | None = None,
    progress=None,
    stop: Callable[[], bool] | None = None,
) -> tuple[Experiment, ClosedLoopResult]:
    """Build and run an experiment; returns it with the recorded result.

    ``progress`` and ``stop`` are passed to :func:`~flexlink.simulation.run_closed_loop`.
    """
    exp = build_experiment(check_config(config))
    return exp, exp.simulate(duration_s=duration_s, progress=progress, stop=stop)
