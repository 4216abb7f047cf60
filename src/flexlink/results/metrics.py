"""Performance figures of a closed-loop run, measured on the **true plant**.

Definitions (sample ``k`` at ``t_k``; ``x_true`` is the plant state ``[u, q, u̇, q̇]``):

* joint error ``e_q(k) = q_plan(k) − q_true(k)``, in degrees: the planned joint trajectory minus
  the true crank angle, the paper's figure (``joint_error_max_deg``, ``joint_error_rms_deg``);
* joint tracking error ``e_r(k) = q_ref(k) − q_true(k)``, in degrees: the crank reference the
  controller was given minus the true crank angle (``joint_tracking_error_max_deg``,
  ``joint_tracking_error_rms_deg``). The reference is the planned crank angle, or with the
  bending compensation the planned angle shifted on purpose so that the bent links'
  end-effector nears the path; without compensation the two errors are equal.
  ``reference_offset_max_deg`` is the largest shift, ``max_k |q_ref(k) − q_plan(k)|``;
* Cartesian error ``e_C(k) = C_ref(t_k) − C_true(k)``: the planned end-effector point (the ERLS
  end-effector at the planned crank angles, :meth:`Trajectory.end_effector`) minus the true
  end-effector position, i.e. the ERLS position at the true crank angles plus the elastic nodal
  displacement of the end-effector joint (the free coordinates labelled ``"<ee>.x"``, ``"<ee>.y"``);
  its Euclidean norm is reported in mm;
* ``elastic_max_m``: for each penalised elastic output (the controlled outputs after the crank
  angles), ``max_k |c(q_k) · u_k|`` with ``c`` from :meth:`ERLSModel.output_row`;
* ``residual_vibration_mm``: ``max ‖u_C(k)‖`` over the samples after the motion ends
  (``t_k > trajectory duration``), ``None`` if the run has no such sample;
* ``elastic_residual_max_m``: ``elastic_max_m`` over the samples after the motion ends (the
  vibration left in the penalised outputs; during the motion their peak is the quasi-static
  bending under the inertial loads), ``None`` per output if the run has no such sample;
* ``torque_rate_max_Nm_s``: per motor, ``max_k |τ(k) − τ(k−1)| / Ts`` (from zero torque before
  the first sample);
* ``controller_step_ms``: median, 99th percentile and maximum of the controller computation time
  per step (EKF update + relinearisation + QP build and solve).

Every value is a plain Python ``float``/``int``/``list``/``dict`` so the dict can be dumped as JSON.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from flexlink.dynamics import ERLSModel
from flexlink.planning import Trajectory
from flexlink.results.timeseries import erls_end_effector
from flexlink.simulation.closed_loop import ClosedLoopResult

__all__ = [
    "cartesian_error",
    "compute_metrics",
    "end_effector_elastic",
    "end_effector_true",
    "penalised_outputs_true",
]


def _finite_or_none(value: float) -> float | None:
    """``float(value)``, or ``None`` when it is not finite (JSON has no NaN)."""
    value = float(value)
    return value if np.isfinite(value) else None


def end_effector_elastic(result: ClosedLoopResult, plant: ERLSModel) -> np.ndarray:
    """Elastic displacement of the end-effector joint (m) at every sample of the true plant.

    Parameters
    ----------
    result
        The recorded closed-loop run.
    plant
        The plant model the run was simulated with.

    Returns
    -------
    numpy.ndarray
        ``(N, 2)``: the free elastic coordinates ``"<ee>.x"`` and ``"<ee>.y"`` of the plant state.
    """
    ee = plant.mechanism.end_effector
    idx = [plant.dofs.free_index(f"{ee}.{axis}") for axis in "xy"]
    u = plant.split(np.asarray(result.x_true, dtype=float))[0]
    return np.asarray(u[:, idx], dtype=float).reshape(-1, 2)


def end_effector_true(result: ClosedLoopResult, plant: ERLSModel) -> np.ndarray:
    """True end-effector position (m): ERLS position at the true ``q`` plus elastic displacement.

    Parameters
    ----------
    result
        The recorded closed-loop run.
    plant
        The plant model the run was simulated with.

    Returns
    -------
    numpy.ndarray
        ``(N, 2)`` positions in the base frame.
    """
    q = plant.split(np.asarray(result.x_true, dtype=float))[1]
    erls = np.array([erls_end_effector(plant, qk) for qk in q], dtype=float).reshape(-1, 2)
    return erls + end_effector_elastic(result, plant)


def cartesian_error(
    result: ClosedLoopResult, plant: ERLSModel, trajectory: Trajectory
) -> np.ndarray:
    """Planned minus true end-effector position (m) at every sample, ``(N, 2)``."""
    t = np.asarray(result.t, dtype=float)
    if t.size == 0:
        return np.zeros((0, 2))
    planned = np.asarray(trajectory.end_effector(t), dtype=float).reshape(-1, 2)
    return planned - end_effector_true(result, plant)


def penalised_outputs_true(result: ClosedLoopResult, plant: ERLSModel) -> dict[str, np.ndarray]:
    """The penalised elastic outputs (m) evaluated on the true plant state, by name.

    The penalised outputs are the controlled outputs ``result.z_names`` after the ``n_q`` crank
    angles; each is ``c(q_k) · u_k`` with ``c`` from :meth:`ERLSModel.output_row`.
    """
    u, q, _, _ = plant.split(np.asarray(result.x_true, dtype=float))
    out: dict[str, np.ndarray] = {}
    for name in result.z_names[plant.n_q :]:
        out[name] = np.array(
            [plant.output_row(name, qk) @ uk for qk, uk in zip(q, u, strict=True)], dtype=float
        )
    return out


def _stats_ms(step_time_s: np.ndarray) -> dict[str, float | None]:
    ms = 1e3 * np.asarray(step_time_s, dtype=float)
    ms = ms[np.isfinite(ms)]
    if ms.size == 0:
        return {"median": None, "p99": None, "max": None}
    return {
        "median": float(np.median(ms)),
        "p99": float(np.percentile(ms, 99)),
        "max": float(np.max(ms)),
    }


def compute_metrics(
    result: ClosedLoopResult,
    plant: ERLSModel,
    trajectory: Trajectory,
    Ts: float,
    Hp: int | None = None,
    Hc: int | None = None,
    *,
    horizon: int | None = None,
) -> dict[str, Any]:
    """Performance figures of a closed-loop run (definitions in the module docstring).

    Parameters
    ----------
    result
        The recorded run (complete or not: the figures cover what was recorded).
    plant
        The true plant model the run was simulated with.
    trajectory
        The planned trajectory the run tracked.
    Ts
        Sample time of the loop (s).
    Hp, Hc
        Prediction and control horizons, when the run's controller is the MPC (recorded when
        given).
    horizon
        The rows of the reference preview of another controller (its ``horizon``; recorded
        when given).

    Returns
    -------
    dict
        JSON-ready: ``joint_error_max_deg`` [n_q], ``joint_error_rms_deg`` [n_q] (against the
        plan), ``joint_tracking_error_max_deg`` [n_q], ``joint_tracking_error_rms_deg`` [n_q]
        (against the crank reference), ``reference_offset_max_deg`` [n_q],
        ``cartesian_error_max_mm``, ``cartesian_error_rms_mm``, ``elastic_max_m`` {name: m},
        ``elastic_residual_max_m`` {name: m}, ``residual_vibration_mm``, ``torque_max_Nm`` [n_q],
        ``torque_rate_max_Nm_s`` [n_q], ``trajectory_duration_s``, ``Ts_s``, ``Hp`` and ``Hc``
        or ``horizon`` (those given),
        ``qp_failures``, ``controller_step_ms`` {median, p99, max}, ``wall_time_s``,
        ``completed``, ``message``, ``nis_mean``, ``n_samples``, ``simulated_s``.
    """
    t = np.asarray(result.t, dtype=float)
    n = t.size
    n_q = plant.n_q
    q_true = plant.split(np.asarray(result.x_true, dtype=float).reshape(n, plant.n_x))[1]
    q_ref = np.asarray(result.q_ref, dtype=float).reshape(n, n_q)
    q_plan = np.asarray(result.planned_q, dtype=float).reshape(n, n_q)
    tau = np.asarray(result.tau, dtype=float).reshape(n, n_q)

    def col_max(a: np.ndarray) -> list[float | None]:
        return [_finite_or_none(v) for v in (np.max(np.abs(a), axis=0) if n else [np.nan] * n_q)]

    def col_rms(a: np.ndarray) -> list[float | None]:
        vals = np.sqrt(np.mean(a**2, axis=0)) if n else [np.nan] * n_q
        return [_finite_or_none(v) for v in vals]

    e_q_deg = np.degrees(q_plan - q_true)
    e_r_deg = np.degrees(q_ref - q_true)
    e_c_mm = 1e3 * np.linalg.norm(cartesian_error(result, plant, trajectory), axis=1)
    elastic = penalised_outputs_true(result, plant)
    u_c_mm = 1e3 * np.linalg.norm(end_effector_elastic(result, plant), axis=1)
    after = t > trajectory.duration_s
    nis = np.asarray(result.nis, dtype=float)
    nis = nis[np.isfinite(nis)]
    horizons = {"Hp": Hp, "Hc": Hc, "horizon": horizon}
    return {
        "joint_error_max_deg": col_max(e_q_deg),
        "joint_error_rms_deg": col_rms(e_q_deg),
        "joint_tracking_error_max_deg": col_max(e_r_deg),
        "joint_tracking_error_rms_deg": col_rms(e_r_deg),
        "reference_offset_max_deg": col_max(np.degrees(q_ref - q_plan)),
        "cartesian_error_max_mm": _finite_or_none(np.max(e_c_mm) if n else np.nan),
        "cartesian_error_rms_mm": _finite_or_none(np.sqrt(np.mean(e_c_mm**2)) if n else np.nan),
        "elastic_max_m": {
            name: _finite_or_none(np.max(np.abs(v)) if n else np.nan) for name, v in elastic.items()
        },
        "elastic_residual_max_m": {
            name: _finite_or_none(np.max(np.abs(v[after]))) if np.any(after) else None
            for name, v in elastic.items()
        },
        "residual_vibration_mm": (
            _finite_or_none(np.max(u_c_mm[after])) if np.any(after) else None
        ),
        "torque_max_Nm": col_max(tau),
        "torque_rate_max_Nm_s": col_max(np.diff(tau, axis=0, prepend=np.zeros((1, n_q))) / Ts),
        "trajectory_duration_s": float(trajectory.duration_s),
        "Ts_s": float(Ts),
        **{key: int(value) for key, value in horizons.items() if value is not None},
        "qp_failures": int(result.qp_failures),
        "controller_step_ms": _stats_ms(result.step_time_s),
        "wall_time_s": float(result.wall_time_s),
        "completed": bool(result.completed),
        "message": str(result.message),
        "nis_mean": _finite_or_none(np.mean(nis)) if nis.size else None,
        "n_samples": int(n),
        "simulated_s": float(t[-1] + Ts) if n else 0.0,
    }
