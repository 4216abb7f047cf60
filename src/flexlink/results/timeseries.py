"""Time series of an open-loop run as a labelled :class:`xarray.Dataset`, and its NetCDF file.

Layout of the dataset written by :func:`open_loop_dataset` (one dimension, ``time`` in s):

* one variable per state entry, named as in :attr:`ERLSModel.state_names`: the elastic
  coordinates ``u1 … un`` (m for translations, rad for rotations; ``long_name`` holds the nodal
  label such as ``L2.n1.y``), the crank angles ``q1 …`` (rad), and their rates ``u1_dot …``,
  ``q1_dot …``;
* ``tau1 …``: the torque held over the interval that starts at each sample (N m);
* one variable per observable of the model: the mid-span transverse deflections
  ``L1_mid_transverse …`` and the elastic end-effector displacement ``end_effector_x``,
  ``end_effector_y`` (m); ``end_effector_erls_x``, ``end_effector_erls_y``: the end-effector
  position of the equivalent rigid-link system (m);
* ``kinetic``, ``elastic``, ``work`` (of the torques, cumulative), ``dissipated`` (by damping,
  cumulative), all in J.

Global attributes hold the metadata passed by the caller plus ``completed`` (1 or 0), ``status``
(``"complete"`` or ``"incomplete"``), ``message`` and ``energy_drift``.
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
from flexlink.atomic import atomic_path
from flexlink.dynamics import ERLSModel
from flexlink.dynamics.dofs import KIND_ROT
from flexlink.errors import KinematicsError, OutputError
from flexlink.simulation import OpenLoopResult

__all__ = ["erls_end_effector", "open_loop_dataset", "read_dataset", "write_dataset"]


def _attr_value(value: Any) -> Any:
    """Turn a metadata value into something NetCDF can store as an attribute."""
    if isinstance(value, (bool, np.bool_)):
        return int(value)
    if isinstance(value, (int, float, str, np.integer, np.floating)):
        return value
    if isinstance(value, (list, tuple, np.ndarray)):
        arr = np.asarray(value)
        if arr.dtype.kind in "biuf":
            return arr.astype(float) if arr.dtype.kind in "bf" else arr.astype(np.int64)
        return json.dumps(np.asarray(value).tolist())
    if value is None:
        return ""
    return json.dumps(value, default=str)


def _state_units(model: ERLSModel) -> list[tuple[str, str, str]]:
    """``(name, units, long_name)`` of every state entry."""
    kinds = model.dofs.kind[model.dofs.free]
    labels = model.dofs.free_labels
    u_units = ["rad" if k == KIND_ROT else "m" for k in kinds]
    rows: list[tuple[str, str, str]] = []
    for name, unit, label in zip(model.dofs.free_names, u_units, labels, strict=True):
        rows.append((name, unit, f"elastic displacement {label}"))
    for j in range(model.n_q):
        rows.append((f"q{j + 1}", "rad", f"crank angle {j + 1} (from +x, counter-clockwise)"))
    for name, unit, label in zip(model.dofs.free_names, u_units, labels, strict=True):
        rows.append((f"{name}_dot", f"{unit}/s", f"elastic velocity {label}"))
    for j in range(model.n_q):
        rows.append((f"q{j + 1}_dot", "rad/s", f"crank angular velocity {j + 1}"))
    return rows


def erls_end_effector(model: ERLSModel, q: np.ndarray) -> np.ndarray:
    """End-effector position (m) of the rigid-link system at ``q``, without the singularity check.

    Recorded states of a run that diverged may lie close to a singular configuration, where
    :meth:`Linkage.end_effector` refuses to evaluate; the position itself is still defined.
    """
    linkage = model.linkage
    phi = linkage.angles(q, order=0, check=False).phi
    c, w = linkage.joint_expression(model.mechanism.end_effector)
    return np.asarray(c, dtype=float) + np.asarray(w, dtype=float) @ np.column_stack(
        (np.cos(phi), np.sin(phi))
    )


def _observable_series(
    model: ERLSModel, name: str, q: np.ndarray, u: np.ndarray
) -> tuple[np.ndarray, int]:
    """Samples of an observable, NaN where the configuration is rejected as (near) singular."""
    y = np.full(q.shape[0], np.nan)
    for k in range(q.shape[0]):
        try:
            y[k] = model.output_row(name, q[k]) @ u[k]
        except KinematicsError:
            continue
    return y, int(np.count_nonzero(np.isnan(y)))


def open_loop_dataset(
    model: ERLSModel, result: OpenLoopResult, metadata: Mapping[str, Any] | None = None
) -> xr.Dataset:
    """Labelled dataset of an open-loop run (layout in the module docstring).

    Parameters
    ----------
    model
        The model the run was simulated with (gives the names and units of the state).
    result
        The recorded run, complete or not.
    metadata
        Extra global attributes (e.g. mechanism, parameter set, command line settings).

    Returns
    -------
    xarray.Dataset
        The time series, with ``units`` and ``long_name`` attributes on every variable.
    """
    t = np.asarray(result.t, dtype=float)
    x = np.asarray(result.x, dtype=float)
    if x.shape != (t.size, model.n_x):
        raise ValueError(f"result.x has shape {x.shape}, expected {(t.size, model.n_x)}")
    data: dict[str, tuple] = {}
    for i, (name, unit, long_name) in enumerate(_state_units(model)):
        data[name] = ("time", x[:, i], {"units": unit, "long_name": long_name})
    tau = np.asarray(result.tau, dtype=float).reshape(t.size, model.n_q)
    for j in range(model.n_q):
        data[f"tau{j + 1}"] = (
            "time",
            tau[:, j],
            {"units": "N m", "long_name": f"torque of motor {j + 1}, held from this sample on"},
        )
    u, q, _, _ = model.split(x)
    for name in model.observables:
        what = "elastic end-effector displacement" if name.startswith("end_") else "deflection"
        attrs = {"units": "m", "long_name": f"{what} {name}"}
        y, n_missing = _observable_series(model, name, q, u)
        if n_missing:
            attrs["comment"] = (
                f"NaN at {n_missing} sample(s) whose configuration is within the singularity "
                "threshold of the linkage (observable not evaluated there)"
            )
        data[name] = ("time", y, attrs)
    erls = np.array([erls_end_effector(model, qk) for qk in q]).reshape(t.size, 2)
    for k, axis in enumerate("xy"):
        data[f"end_effector_erls_{axis}"] = (
            "time",
            erls[:, k],
            {"units": "m", "long_name": f"end-effector {axis} of the rigid-link system"},
        )
    for name, values in (
        ("kinetic", result.kinetic),
        ("elastic", result.elastic),
        ("work", result.work),
        ("dissipated", result.dissipated),
    ):
        data[name] = ("time", np.asarray(values, dtype=float), {"units": "J", "long_name": name})
    attrs: dict[str, Any] = {
        "title": f"flexlink open-loop run of the {model.mechanism.name}",
        "flexlink_version": __version__,
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "mechanism": model.mechanism.name,
        "n_elastic": model.n_u,
        "state_names": json.dumps(list(model.state_names)),
    }
    for key, value in (metadata or {}).items():
        attrs[key] = _attr_value(value)
    attrs["completed"] = int(bool(result.completed))
    attrs["status"] = "complete" if result.completed else "incomplete"
    attrs["message"] = result.message
    attrs["energy_drift"] = float(result.energy_drift) if t.size > 1 else 0.0
    ds = xr.Dataset(
        {k: xr.Variable(*v) for k, v in data.items()},
        coords={"time": ("time", t, {"units": "s", "long_name": "time"})},
        attrs=attrs,
    )
    return ds


def write_dataset(dataset: xr.Dataset, path: str | os.PathLike[str]) -> Path:
    """Write ``dataset`` to the NetCDF file ``path`` atomically.

    The file is first written to a temporary file in the same directory and then moved into
    place with :func:`os.replace`, so ``path`` is either the complete new file or untouched.

    Returns
    -------
    pathlib.Path
        The path written.
    """
    target = Path(path)
    with atomic_path(target) as tmp:
        try:
            dataset.to_netcdf(tmp, engine="netcdf4", format="NETCDF4")
        except RuntimeError as exc:  # the NetCDF/HDF5 library's word for a write failure
            raise OutputError(f"cannot write {str(target)!r}: {exc}") from None
    return target


def read_dataset(path: str | os.PathLike[str]) -> xr.Dataset:
    """Load a dataset written by :func:`write_dataset` fully into memory (the file is closed)."""
    with xr.open_dataset(path, engine="netcdf4") as ds:
        return ds.load()
