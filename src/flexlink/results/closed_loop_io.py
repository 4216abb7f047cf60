"""Files of a closed-loop run: ``run.nc`` (the recorded time series) and ``metrics.json``.

Layout of the dataset written by :func:`closed_loop_dataset` (coordinate ``time`` in s):

* ``x_true`` (``time``, ``state``): the plant state ``[u, q, u̇, q̇]``, the ``state`` coordinate
  holding :attr:`ERLSModel.state_names` of the plant, ``state_units`` the unit of each entry and
  ``state_long_name`` its meaning (nodal label of every elastic coordinate);
* ``x_hat``: the EKF estimate. On ``state`` too when the prediction model has the plant's
  coordinates, so ``ds.x_hat - ds.x_true`` is the estimation error; otherwise (a plant meshed
  finer) on ``state_hat``, labelled with the prediction model's state names
  (``state_hat_units``, ``state_hat_long_name``);
* ``q_ref`` (rad) and ``qd_ref`` (rad/s): the crank reference the controller was given (the
  planned crank angles, shifted by the bending compensation if any); ``q_plan`` (rad): the
  planned crank angles; ``q_true`` (rad): the true crank angles; ``tau`` (N m, held from the
  sample on); ``joint_error`` (rad, planned minus true crank angle) and ``joint_tracking_error``
  (rad, reference minus true crank angle); all (``time``, ``joint``);
* ``y`` and ``innovation`` (``time``, ``measurement``): the measurements and the EKF innovations,
  ``measurement_units`` per entry;
* ``z_elastic_true`` (``time``, ``penalised``, m): the penalised elastic outputs on the true plant;
* ``end_effector_true`` and ``end_effector_elastic`` (``time``, ``axis``, m): the true end-effector
  position (ERLS position plus elastic displacement) and its elastic part;
* ``qp_status`` (text), ``qp_iterations``, ``controller_step_time`` (s), ``nis`` (1),
  ``trace_p`` (mixed units: trace of the EKF covariance over the state);
* with the inertia adaptation, ``inertia_error`` (``time``, ``joint``, 1): the estimated
  fraction of the plan's computed torque the rig needs beyond it, at each sample.

Every variable has a ``units`` attribute (UDUNITS strings), except those whose entries have
different units (the states, the measurements, the innovations): they name the coordinate that
gives the unit of each entry in the attribute ``units_coordinate``. ``trace_p`` sums entries of
mixed units and has none. The dataset follows the CF conventions (``Conventions = "CF-1.10"``).

Global attributes: ``settings`` (the experiment settings as JSON), ``metrics`` (JSON),
``z_names`` and ``state_names`` (JSON lists), ``completed`` (1 or 0), ``status``, ``message``,
``qp_failures``, ``trajectory_duration_s``, ``wall_time_s``, plus the result's ``metadata``.

Every file is written atomically: to a temporary file in the same directory, then moved into place
with :func:`os.replace`.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from flexlink import __version__
from flexlink.atomic import write_text_atomic
from flexlink.dynamics import ERLSModel
from flexlink.dynamics.dofs import KIND_ROT
from flexlink.results.metrics import (
    end_effector_elastic,
    end_effector_true,
    penalised_outputs_true,
)
from flexlink.results.timeseries import (
    _attr_value,
    _state_units,
    read_dataset,
    write_dataset,
)
from flexlink.simulation.closed_loop import ClosedLoopResult

__all__ = [
    "METRICS_FILE",
    "RUN_FILE",
    "closed_loop_dataset",
    "planned_crank_angles",
    "read_closed_loop",
    "read_metrics",
    "write_closed_loop",
    "write_metrics",
]

RUN_FILE = "run.nc"
"""Name of the time-series file in a run directory."""
METRICS_FILE = "metrics.json"
"""Name of the metrics file in a run directory."""


def planned_crank_angles(dataset: xr.Dataset) -> np.ndarray:
    """The planned crank angles of a run's dataset (rad), ``(time, joint)``: ``q_plan``, or
    ``q_ref`` in files that predate it, where the two were the same."""
    return np.asarray(dataset["q_plan" if "q_plan" in dataset else "q_ref"].values, dtype=float)


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return str(value)


def _measurement_units(plant: ERLSModel, names: tuple[str, ...]) -> list[str]:
    """Unit of every measured quantity: rad for crank angles and elastic rotations, else m."""
    cranks = {f"q{j + 1}" for j in range(plant.n_q)}
    kinds = plant.dofs.kind[plant.dofs.free]
    units = []
    for name in names:
        if name in cranks:
            units.append("rad")
        elif name in plant.dofs.free_names or name in plant.dofs.free_labels:
            units.append("rad" if kinds[plant.dofs.free_index(name)] == KIND_ROT else "m")
        else:
            units.append("m")
    return units


def closed_loop_dataset(
    result: ClosedLoopResult,
    plant: ERLSModel,
    prediction: ERLSModel,
    settings: Mapping[str, Any] | None = None,
    metrics: Mapping[str, Any] | None = None,
) -> xr.Dataset:
    """Labelled dataset of a closed-loop run (layout in the module docstring).

    Parameters
    ----------
    result
        The recorded run, complete or not.
    plant, prediction
        The true plant and the controller's model (they label the true and estimated states).
    settings
        The experiment settings, stored as JSON in the attribute ``settings``.
    metrics
        The run's metrics (:func:`flexlink.results.metrics.compute_metrics`), stored as JSON.

    Returns
    -------
    xarray.Dataset
        The time series with ``units`` and ``long_name`` on every variable.
    """
    t = np.asarray(result.t, dtype=float)
    n = t.size
    n_q = plant.n_q
    x_true = np.asarray(result.x_true, dtype=float).reshape(n, plant.n_x)
    x_hat = np.asarray(result.x_hat, dtype=float).reshape(n, prediction.n_x)
    y_names = tuple(result.y_names)
    penalised = tuple(result.z_names[n_q:])
    rows_true = _state_units(plant)
    rows_hat = _state_units(prediction)
    joints = [f"q{j + 1}" for j in range(n_q)]
    q_true = plant.split(x_true)[1]
    q_ref = np.asarray(result.q_ref, dtype=float).reshape(n, n_q)
    q_plan = np.asarray(result.planned_q, dtype=float).reshape(n, n_q)

    def var(dims: tuple[str, ...], values: Any, units: str | None, long_name: str, **extra: str):
        attrs = {"long_name": long_name, **extra}
        if units is not None:  # None: entries of different units (see units_coordinate)
            attrs["units"] = units
        return xr.Variable(dims, values, attrs)

    mixed = None
    hat = "state" if tuple(prediction.state_names) == tuple(plant.state_names) else "state_hat"
    z_true = penalised_outputs_true(result, plant)
    data = {
        "x_true": var(("time", "state"), x_true, mixed, "true plant state [u, q, u_dot, q_dot]",
                      units_coordinate="state_units"),
        "x_hat": var(("time", hat), x_hat, mixed,
                     "EKF estimate of the state (prediction-model coordinates)",
                     units_coordinate=f"{hat}_units"),
        "q_ref": var(("time", "joint"), q_ref, "rad", "crank reference"),
        "qd_ref": var(("time", "joint"), np.asarray(result.qd_ref, dtype=float).reshape(n, n_q),
                      "rad/s", "crank reference rate"),
        "q_plan": var(("time", "joint"), q_plan, "rad", "planned crank angle"),
        "q_true": var(("time", "joint"), q_true, "rad", "true crank angle"),
        "joint_error": var(("time", "joint"), q_plan - q_true, "rad",
                           "joint error: planned minus true crank angle"),
        "joint_tracking_error": var(("time", "joint"), q_ref - q_true, "rad",
                                    "joint tracking error: crank reference minus true crank angle"),
        "tau": var(("time", "joint"), np.asarray(result.tau, dtype=float).reshape(n, n_q), "N m",
                   "motor torque, held from this sample on"),
        "y": var(("time", "measurement"),
                 np.asarray(result.y, dtype=float).reshape(n, len(y_names)), mixed,
                 "measurements (encoders quantised, gauges noisy)",
                 units_coordinate="measurement_units"),
        "innovation": var(("time", "measurement"),
                          np.asarray(result.innovation, dtype=float).reshape(n, len(y_names)),
                          mixed, "EKF innovation (measurement minus prediction)",
                          units_coordinate="measurement_units"),
        "z_elastic_true": var(("time", "penalised"),
                              np.column_stack([z_true[p] for p in penalised]) if penalised
                              else np.zeros((n, 0)),
                              "m", "penalised elastic outputs on the true plant"),
        "end_effector_true": var(("time", "axis"), end_effector_true(result, plant), "m",
                                 "true end-effector position (ERLS plus elastic displacement)"),
        "end_effector_elastic": var(("time", "axis"), end_effector_elastic(result, plant), "m",
                                    "elastic displacement of the end-effector joint"),
        "qp_status": var(("time",), np.asarray(result.qp_status, dtype=str).astype(object), "1",
                         "QP solver status of the MPC step"),
        "qp_iterations": var(("time",), np.asarray(result.qp_iterations, dtype=np.int64), "1",
                             "QP solver iterations"),
        "controller_step_time": var(("time",), np.asarray(result.step_time_s, dtype=float), "s",
                                    "controller computation time (EKF + relinearisation + QP)"),
        "nis": var(("time",), np.asarray(result.nis, dtype=float), "1",
                   "normalised innovation squared"),
        "trace_p": var(("time",), np.asarray(result.trace_p, dtype=float), None,
                       "trace of the EKF state covariance (sum over entries of mixed units)"),
    }  # fmt: skip
    inertia = np.asarray(result.inertia_error, dtype=float)
    if inertia.size:
        data["inertia_error"] = var(("time", "joint"), inertia.reshape(n, n_q), "1",
                                    "estimated inertia error: the fraction of the plan's "
                                    "computed torque the rig needs beyond it")  # fmt: skip
    coords = {
        "time": ("time", t, {"units": "s", "long_name": "time of sample k"}),
        "state": ("state", [r[0] for r in rows_true], {"long_name": "plant state entry"}),
        "state_units": ("state", [r[1] for r in rows_true]),
        "state_long_name": ("state", [r[2] for r in rows_true]),
        "joint": ("joint", joints),
        "measurement": ("measurement", list(y_names)),
        "measurement_units": ("measurement", _measurement_units(plant, y_names)),
        "penalised": ("penalised", list(penalised)),
        "axis": ("axis", ["x", "y"]),
    }
    if hat == "state_hat":
        coords["state_hat"] = ("state_hat", [r[0] for r in rows_hat],
                               {"long_name": "estimated entry"})  # fmt: skip
        coords["state_hat_units"] = ("state_hat", [r[1] for r in rows_hat])
        coords["state_hat_long_name"] = ("state_hat", [r[2] for r in rows_hat])
    attrs: dict[str, Any] = {
        "Conventions": "CF-1.10",
        "title": f"flexlink closed-loop run of the {plant.mechanism.name}",
        "flexlink_version": __version__,
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "mechanism": plant.mechanism.name,
        "state_names": json.dumps(list(plant.state_names)),
        "prediction_state_names": json.dumps(list(prediction.state_names)),
        "z_names": json.dumps(list(result.z_names)),
        "y_names": json.dumps(list(y_names)),
    }
    for key, value in (result.metadata or {}).items():
        attrs[key] = _attr_value(value)
    attrs["settings"] = json.dumps(dict(settings or {}), default=_json_default)
    attrs["metrics"] = json.dumps(dict(metrics or {}), default=_json_default)
    attrs["qp_failures"] = int(result.qp_failures)
    attrs["trajectory_duration_s"] = float(result.trajectory_duration_s)
    attrs["wall_time_s"] = float(result.wall_time_s)
    attrs["completed"] = int(bool(result.completed))
    attrs["status"] = "complete" if result.completed else "incomplete"
    attrs["message"] = str(result.message)
    return xr.Dataset(data, coords=coords, attrs=attrs)


def write_closed_loop(
    result: ClosedLoopResult,
    plant: ERLSModel,
    prediction: ERLSModel,
    out_dir: str | os.PathLike[str],
    settings: Mapping[str, Any],
    metrics: Mapping[str, Any],
) -> tuple[Path, Path]:
    """Write ``DIR/run.nc`` and ``DIR/metrics.json`` of a closed-loop run, each atomically.

    Parameters
    ----------
    result
        The recorded run (an incomplete run is written too, marked ``completed = 0``).
    plant, prediction
        The true plant and the controller's model.
    out_dir
        The run directory (created if missing).
    settings
        The experiment settings (stored as JSON in the NetCDF attribute ``settings``).
    metrics
        The metrics dict (:func:`flexlink.results.metrics.compute_metrics`).

    Returns
    -------
    tuple of pathlib.Path
        ``(run.nc, metrics.json)``.
    """
    out = Path(out_dir)
    ds = closed_loop_dataset(result, plant, prediction, settings, metrics)
    nc = write_dataset(ds, out / RUN_FILE)
    return nc, write_metrics(metrics, out)


def write_metrics(metrics: Mapping[str, Any], out_dir: str | os.PathLike[str]) -> Path:
    """Write ``DIR/metrics.json`` atomically (missing directories are created)."""
    text = json.dumps(dict(metrics), indent=2, default=_json_default, allow_nan=False) + "\n"
    return write_text_atomic(text, Path(out_dir) / METRICS_FILE)


def read_closed_loop(run_dir: str | os.PathLike[str]) -> xr.Dataset:
    """Load ``run_dir/run.nc`` fully into memory (``settings``/``metrics`` attrs stay JSON)."""
    return read_dataset(Path(run_dir) / RUN_FILE)


def read_metrics(run_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """Load ``run_dir/metrics.json``."""
    return json.loads((Path(run_dir) / METRICS_FILE).read_text(encoding="utf-8"))
