"""Robustness of an experiment's controller before any simulation: mismatch grids and margins.

The prediction model and a mismatched plant (the experiment with its ``[plant]`` keys changed,
e.g. ``stiffness_factor`` and ``mass_factor``) are linearised at rest in the planned
configuration at a time of the trajectory and discretised at ``Ts``; the unconstrained MPC law and
the stationary Kalman filter of the experiment's noise settings close the loop around the plant
(:mod:`flexlink.control.robustness`). The controller gives its law as its linear form
(:func:`~flexlink.control.protocol.linear_form`): a controller without one has no such analysis.
A spectral radius ≥ 1 means the mismatch destabilises the loop near that configuration; the disk
margins say how much gain and phase change at the motors the nominal loop tolerates.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from flexlink.control import MPC, LinearForm, linear_form
from flexlink.control.analysis import closed_loop_matrix
from flexlink.control.input_filter import InputFilter
from flexlink.control.robustness import disk_margins, estimator_loop_matrix, input_loop
from flexlink.errors import ConfigurationError, FlexlinkError, ParameterError
from flexlink.estimation.stationary import steady_state_kalman_gain
from flexlink.experiments.config import ExperimentConfig, PlantSection
from flexlink.experiments.models import build_model
from flexlink.experiments.protocol import BuiltExperiment
from flexlink.simulation.sensors import Sensors

__all__ = [
    "GRID_FACTORS",
    "LinearizedLoop",
    "controller_linear_form",
    "input_margins",
    "linearized_loop",
    "mismatch_grid",
    "require_ekf",
    "robustness_or_reason",
    "robustness_summary",
]

GRID_FACTORS = (0.8, 0.9, 1.0, 1.1, 1.2)
"""Default stiffness and mass factors of the plant grid: a rig known to ±20 %."""


@dataclass(frozen=True)
class LinearizedLoop:
    """The controller's linear model at one configuration, its linear law and its Kalman gain.

    With an input filter the model and every plant carry the filter's states after their own
    (the controller knows them exactly: zero process noise). ``Ts`` is the sample time.
    """

    mpc: MPC
    A: np.ndarray
    B: np.ndarray
    C_y: np.ndarray
    L: np.ndarray
    q: np.ndarray
    experiment: BuiltExperiment
    at_s: float
    Ts: float
    input_filter: InputFilter | None = None

    def plant(self, model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(A_p, B_p, C_yp)`` of ``model`` linearised at rest at :attr:`q`."""
        n = self.A.shape[0] - (self.input_filter.n_states if self.input_filter else 0)
        if model.n_x != n:
            raise ParameterError(
                f"the mismatched plant must be meshed like the prediction model ({n} states), "
                f"got {model.n_x}: set plant.elements_per_link to the model's"
            )
        x = model.state(self.q)
        lin = self.experiment.prediction_model(model).compute(x, np.zeros(model.n_q))
        if self.input_filter is None:
            return lin.Ad, lin.Bd, lin.C_y
        return self.input_filter.augment(*lin.sub_sample_model(), lin.C_y)


def controller_linear_form(experiment: BuiltExperiment, linearization: object) -> LinearForm:
    """The linear form of the experiment's controller on ``linearization`` (what the linear
    analyses close the loop with).

    Raises
    ------
    ConfigurationError
        If the controller of ``controller.kind`` has no linear form
        (:func:`~flexlink.control.protocol.linear_form`).
    """
    form = linear_form(experiment.make_controller(), linearization)
    if form is None:
        kind = experiment.config.controller.kind
        raise ConfigurationError(
            f"the linear analysis needs a controller with a linear form (as the MPC's, "
            f'controller.kind = "mpc"): controller.kind = {kind!r} has no linear form'
        )
    return form


def require_ekf(config: ExperimentConfig) -> None:
    """Raise unless the experiment's estimator is the EKF, whose stationary Kalman filter these
    analyses close the loop with (another estimator's would be a wrong answer, not its own)."""
    if config.estimator.kind != "ekf":
        raise ConfigurationError(
            'the linear analysis knows the EKF (estimator.kind = "ekf") only, got '
            f"{config.estimator.kind!r}"
        )


def linearized_loop(exp: BuiltExperiment, at_s: float | None = 0.0) -> LinearizedLoop:
    """The built experiment's controller and filter, linearised at rest at time ``at_s`` of the
    plan (``None``: the middle of the plan).

    Raises
    ------
    ConfigurationError
        If the estimator is not the EKF (:func:`require_ekf`) or the controller has no linear
        form (:func:`controller_linear_form`).
    """
    config = exp.config
    require_ekf(config)
    duration = exp.trajectory.duration_s
    at_s = 0.5 * duration if at_s is None else at_s
    if not 0.0 <= at_s <= duration:
        raise ParameterError(
            f"at_s (--at) must lie within the trajectory, [0, {duration:.4g}] s, got {at_s}"
        )
    q = exp.trajectory.sample(at_s).q
    model = exp.prediction
    lin = exp.prediction_model(model).compute(model.state(q), np.zeros(model.n_q))
    form = controller_linear_form(exp, lin)
    tuning = config.estimator  # the EKF's (require_ekf)
    noise = Sensors(model, exp.sensors).noise_variances() * tuning.measurement_noise_factor
    process = tuning.block_vector("process", model.n_u, model.n_q)
    filt = form.input_filter
    A, B, C_y = lin.Ad, lin.Bd, lin.C_y
    if filt is not None:  # the filter's states are known exactly: no process noise
        A, B, C_y = filt.augment(*lin.sub_sample_model(), C_y)
        process = np.concatenate([process, np.zeros(filt.n_states)])
    L = steady_state_kalman_gain(A, C_y, process, np.maximum(noise, 1e-18))
    return LinearizedLoop(form.law, A, B, C_y, L, q, exp, at_s, form.Ts, filt)


def _radius(M: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def mismatch_grid(
    experiment: BuiltExperiment,
    axes: dict[str, list[float]],
    at_s: float = 0.0,
) -> dict[str, Any]:
    """Spectral radii of the loop over a grid of plant keys (two axes, e.g. E and mass factors).

    Parameters
    ----------
    experiment
        The built experiment.
    axes
        Two ``{key: values}`` entries of experiment keys (e.g. ``plant.stiffness_factor`` and
        ``plant.mass_factor``); each grid point sets both, replacing the experiment's values.
    at_s
        Time on the trajectory whose configuration is linearised.

    Returns
    -------
    dict
        ``keys``, ``values`` per axis, ``spectral_radius`` (with the Kalman filter, as the
        simulator runs) and ``spectral_radius_perfect_state``, both indexed ``[i0][i1]``.
    """
    return _grid(linearized_loop(experiment, at_s), experiment.config, axes)


def _grid(loop: LinearizedLoop, config: ExperimentConfig, axes: dict[str, list[float]]) -> dict:
    if len(axes) != 2:
        raise ParameterError(f"the grid needs two axes, got {len(axes)}")
    for key in axes:
        if not key.startswith("plant."):
            raise ParameterError(f"grid axis {key!r}: only [plant] keys change the linear plant")
    (key0, values0), (key1, values1) = axes.items()
    with_filter = np.zeros((len(values0), len(values1)))
    perfect = np.zeros_like(with_filter)
    for i, v0 in enumerate(values0):
        for j, v1 in enumerate(values1):
            changes = {key0.removeprefix("plant."): v0, key1.removeprefix("plant."): v1}
            section = {**config.plant.model_dump(exclude_unset=True), **changes}
            try:
                plant = build_model(PlantSection.model_validate(section))
            except ValueError as exc:  # pydantic's and the project's errors
                raise ConfigurationError(f"robustness grid: {exc}".splitlines()[0]) from None
            A_p, B_p, C_yp = loop.plant(plant)
            with_filter[i, j] = _radius(
                estimator_loop_matrix(loop.mpc, loop.A, loop.B, loop.C_y, loop.L, (A_p, B_p, C_yp))
            )
            perfect[i, j] = _radius(closed_loop_matrix(loop.mpc, A_p, B_p))
    return {
        "keys": [key0, key1],
        "values": [list(values0), list(values1)],
        "at_s": loop.at_s,
        "q_deg": np.degrees(loop.q).tolist(),
        "spectral_radius": with_filter.tolist(),
        "spectral_radius_perfect_state": perfect.tolist(),
    }


def input_margins(experiment: BuiltExperiment, at_s: float = 0.0) -> dict[str, Any]:
    """Disk margins at the motors of the nominal loop (MPC and Kalman filter on the model)."""
    return _margins(linearized_loop(experiment, at_s), _plant_meshed_like_the_model(experiment))


def _plant_meshed_like_the_model(experiment: BuiltExperiment):
    """The experiment's plant, meshed like its prediction model (a finer plant cannot be
    compared with the model state by state)."""
    config = experiment.config
    mesh = config.prediction_model.elements_per_link
    if config.plant.elements_per_link == mesh:
        return experiment.plant
    section = {**config.plant.model_dump(exclude_unset=True), "elements_per_link": mesh}
    return build_model(PlantSection.model_validate(section))


def _margins(loop: LinearizedLoop, plant) -> dict[str, Any]:
    A_p, B_p, C_yp = loop.plant(plant)
    A_o, B_o, C_o = input_loop(loop.mpc, loop.A, loop.B, loop.C_y, loop.L, (A_p, B_p, C_yp))
    margins = disk_margins(A_o, B_o, C_o, loop.Ts)
    return {
        "at_s": loop.at_s,
        "stable": margins["stable"],
        "multiloop": margins["multiloop"].as_dict(),
        "loop_at_a_time": [m.as_dict() for m in margins["loop_at_a_time"]],
    }


def robustness_summary(
    experiment: BuiltExperiment,
    at_s: float | None = None,
    axes: dict[str, list[float]] | None = None,
) -> dict[str, Any]:
    """The mismatch grid and the disk margins of an experiment, from one linearised loop.

    Parameters
    ----------
    experiment
        The built experiment.
    at_s
        Time on the trajectory whose configuration is linearised (default: its middle).
    axes
        Two ``[plant]`` keys and their values (default: stiffness and mass factors
        :data:`GRID_FACTORS`).

    Returns
    -------
    dict
        What :func:`mismatch_grid` returns, with ``margins`` (:func:`input_margins`) and
        ``elements_per_link``: the grid's plants are meshed like the prediction model, since a
        finer plant cannot be compared with it state by state.
    """
    config = experiment.config
    require_ekf(config)  # before any model is built
    mesh = config.prediction_model.elements_per_link
    if config.plant.elements_per_link != mesh:
        config = config.model_copy(
            update={"plant": config.plant.model_copy(update={"elements_per_link": mesh})}
        )
    if axes is None:
        axes = {key: list(GRID_FACTORS) for key in ("plant.stiffness_factor", "plant.mass_factor")}
    loop = linearized_loop(experiment, at_s)
    margins = _margins(loop, _plant_meshed_like_the_model(experiment))
    return {**_grid(loop, config, axes), "margins": margins, "elements_per_link": mesh}


def robustness_or_reason(experiment: BuiltExperiment) -> dict[str, Any]:
    """:func:`robustness_summary`, or ``{"unavailable": reason}`` when the experiment has none
    (another controller or estimator than the MPC and the EKF, or a loop that cannot be
    linearised): what a run's report shows."""
    try:
        return robustness_summary(experiment)
    except (FlexlinkError, KeyError, TypeError, ValueError, OSError) as exc:
        return {"unavailable": str(exc)}
