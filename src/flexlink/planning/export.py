"""A planned trajectory as a labelled xarray dataset, written atomically to NetCDF."""

from __future__ import annotations

import json
import os
from pathlib import Path as FilePath

import numpy as np
import xarray as xr

from flexlink.atomic import atomic_path
from flexlink.errors import OutputError, PlanningError
from flexlink.planning.trajectory import Trajectory
from flexlink.validation import positive

__all__ = ["trajectory_dataset", "write_trajectory"]


def _attr(value: object) -> object:
    if isinstance(value, bool | np.bool_):
        return int(value)
    if isinstance(value, int | float | str | np.integer | np.floating):
        return value
    if isinstance(value, list) and all(isinstance(v, int | float) for v in value):
        return np.asarray(value, dtype=float)
    return json.dumps(value)


def trajectory_dataset(trajectory: Trajectory, dt: float = 1e-3) -> xr.Dataset:
    """The joint reference sampled every ``dt`` seconds, its Cartesian reference and the path.

    Variables (dimensions): ``q``, ``qd``, ``qdd``, ``qddd`` (time, joint); ``ee_position``,
    ``ee_velocity`` (time, axis) of the ERLS following the reference; ``path_position``
    (s, axis), the exact geometric path; ``via_time``, ``via_q``, ``via_position`` (via, …).
    Every variable has a ``units`` attribute; the plan's figures are global attributes.
    """
    dt = positive(dt, "dt", PlanningError)
    n = max(2, int(np.ceil(trajectory.duration_s / dt)) + 1)
    t = np.linspace(0.0, trajectory.duration_s, n)
    smp = trajectory.sample(t)
    cart = trajectory.cartesian(t)
    s = np.linspace(0.0, 1.0, 721)
    joints = [f"q{i + 1}" for i in range(trajectory.n_q)]
    tq, ta = ("time", "joint"), ("time", "axis")
    ds = xr.Dataset(
        {
            "q": (tq, smp.q, {"units": "rad", "long_name": "crank angle reference"}),
            "qd": (tq, smp.qd, {"units": "rad/s", "long_name": "crank velocity reference"}),
            "qdd": (tq, smp.qdd, {"units": "rad/s^2", "long_name": "crank acceleration ref."}),
            "qddd": (tq, smp.qddd, {"units": "rad/s^3", "long_name": "crank jerk reference"}),
            "ee_position": (ta, cart.position_m, {"units": "m", "long_name": "end-effector"}),
            "ee_velocity": (ta, cart.velocity_m_s, {"units": "m/s"}),
            "path_position": (
                ("s", "axis"),
                trajectory.path.point(s),
                {"units": "m", "long_name": "exact geometric path"},
            ),
            "via_time": ("via", trajectory.via_times_s, {"units": "s"}),
            "via_q": (("via", "joint"), trajectory.via.q_rad, {"units": "rad"}),
            "via_position": (("via", "axis"), trajectory.via.points_m, {"units": "m"}),
            "via_s": ("via", trajectory.via.s, {"units": "1", "long_name": "path parameter"}),
        },
        coords={
            "time": ("time", t, {"units": "s"}),
            "joint": joints,
            "axis": ["x", "y"],
            "s": ("s", s, {"units": "1", "long_name": "normalised arc length"}),
            "via": np.arange(trajectory.via.count),
        },
        attrs={k: _attr(v) for k, v in trajectory.summary().items()},
    )
    ds.attrs["title"] = "flexlink planned trajectory"
    return ds


def write_trajectory(
    trajectory: Trajectory, path: str | os.PathLike[str], dt: float = 1e-3
) -> FilePath:
    """Write :func:`trajectory_dataset` to the NetCDF file ``path`` atomically; return the path.

    The data go to a temporary file in the same directory, which then replaces ``path``: the file
    is either complete or untouched.
    """
    target = FilePath(path)
    ds = trajectory_dataset(trajectory, dt)
    with atomic_path(target, mode=0o644) as tmp:  # creates the directory
        try:
            ds.to_netcdf(tmp, engine="netcdf4")
        except RuntimeError as exc:  # the NetCDF/HDF5 library's word for a write failure
            raise OutputError(f"cannot write {str(target)!r}: {exc}") from None
    return target
