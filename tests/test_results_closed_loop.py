"""Outputs of a closed-loop run: metrics, run.nc / metrics.json, paper figures.

These tests never run the closed loop: they build a synthetic :class:`ClosedLoopResult` by hand
(the 5-R at rest at the paper's start configuration, a known crank offset from the reference, and
known elastic displacements at the end-effector and at the couplers' mid-nodes) and check the
outputs against values computed here independently.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from flexlink.dynamics import ERLSModel
from flexlink.mechanisms import inverse_kinematics
from flexlink.plotting.paper_figures import FIGURE_FILES, paper_figures
from flexlink.results.closed_loop_io import (
    planned_crank_angles,
    read_closed_loop,
    read_metrics,
    write_closed_loop,
)
from flexlink.results.metrics import compute_metrics, end_effector_true
from flexlink.simulation.closed_loop import ClosedLoopResult

TS = 1e-3
N = 200
DURATION = 0.1  # the motion "ends" here; samples with t > DURATION are the residual phase
OFFSET = np.array([1e-3, -2e-3])  # q_ref − q_true (rad)
U_C_MOTION = np.array([1e-4, -2e-4])  # elastic end-effector displacement during the motion (m)
U_C_RESIDUAL = 5e-5  # amplitude of the residual end-effector vibration (m)
U_L2_MID = np.array([3e-4, 4e-4])  # nodal translation of the mid-node of link 2 (m)
U_L3_MID = np.array([-6e-4, 1e-4])
TAU = np.array([0.5, -1.5])
TAU_PEAK = 2.5  # one sample of motor 1


class HoldStill:
    """Stand-in for a :class:`~flexlink.planning.Trajectory` that holds the crank angles still."""

    def __init__(self, model: ERLSModel, q: np.ndarray, duration_s: float) -> None:
        self.model, self.q, self.duration_s = model, np.asarray(q, dtype=float), duration_s

    def end_effector(self, t: float | np.ndarray) -> np.ndarray:
        p = self.model.linkage.end_effector(self.q)
        return p if np.ndim(t) == 0 else np.tile(p, (np.size(t), 1))


@pytest.fixture(scope="module")
def case(five_bar_model: ERLSModel) -> dict:
    """A synthetic run and the inputs it was built from."""
    m = five_bar_model
    q_true = inverse_kinematics(m.linkage, np.array([0.25, 0.51]))  # start of the paper's circle
    q_ref = q_true + OFFSET
    t = TS * np.arange(N)
    after = t > DURATION
    u_c = np.tile(U_C_MOTION, (N, 1))
    decay = U_C_RESIDUAL * np.exp(-(t - DURATION) / 0.02) * np.cos(2 * np.pi * 40 * (t - DURATION))
    u_c[after] = np.column_stack((decay, 0.5 * decay))[after]
    x = np.zeros((N, m.n_x))
    d = m.dofs
    for k in range(N):
        u = np.zeros(m.n_u)
        u[d.free_index("C.x")], u[d.free_index("C.y")] = u_c[k]
        # L2 vibrates at a quarter of its amplitude after the motion, L3 keeps its deflection
        u[d.free_index("L2.n1.x")], u[d.free_index("L2.n1.y")] = U_L2_MID * (
            0.25 if after[k] else 1
        )
        u[d.free_index("L3.n1.x")], u[d.free_index("L3.n1.y")] = U_L3_MID
        x[k] = m.state(q_true, u=u)
    tau = np.tile(TAU, (N, 1))
    tau[37, 0] = TAU_PEAK
    step = np.linspace(0.2e-3, 1.2e-3, N)
    y_names = ("q1", "q2", "L2_mid_transverse", "L3_mid_transverse")
    result = ClosedLoopResult(
        t=t,
        x_true=x,
        x_hat=x + 1e-9,
        q_ref=np.tile(q_ref, (N, 1)),
        qd_ref=np.zeros((N, 2)),
        y=np.zeros((N, 4)) + np.arange(4),
        innovation=np.full((N, 4), 1e-6),
        tau=tau,
        qp_status=np.array(["optimal"] * N),
        qp_iterations=np.ones(N, dtype=int),
        step_time_s=step,
        nis=np.full(N, 4.0),
        trace_p=np.full(N, 1e-6),
        y_names=y_names,
        z_names=y_names,
        qp_failures=0,
        completed=True,
        message="",
        trajectory_duration_s=DURATION,
        wall_time_s=0.42,
    )
    traj = HoldStill(m, q_ref, DURATION)
    return {"model": m, "result": result, "traj": traj, "q_true": q_true, "q_ref": q_ref,
            "u_c": u_c, "after": after, "step": step}  # fmt: skip


@pytest.fixture(scope="module")
def metrics(case: dict) -> dict:
    return compute_metrics(case["result"], case["model"], case["traj"], TS, 5, 4)


def test_joint_errors_are_planned_minus_true(metrics: dict) -> None:
    np.testing.assert_allclose(metrics["joint_error_max_deg"], np.degrees(np.abs(OFFSET)))
    np.testing.assert_allclose(metrics["joint_error_rms_deg"], np.degrees(np.abs(OFFSET)))


def test_cartesian_error_includes_elastic_displacement(case: dict, metrics: dict) -> None:
    lk = case["model"].linkage
    planned = lk.end_effector(case["q_ref"])
    true = lk.end_effector(case["q_true"]) + case["u_c"]
    np.testing.assert_allclose(end_effector_true(case["result"], case["model"]), true, atol=1e-12)
    err_mm = 1e3 * np.linalg.norm(planned - true, axis=1)
    assert metrics["cartesian_error_max_mm"] == pytest.approx(err_mm.max(), rel=1e-9)
    assert metrics["cartesian_error_rms_mm"] == pytest.approx(np.sqrt(np.mean(err_mm**2)), rel=1e-9)
    # the crank offset alone moves the end-effector by about |S_C · offset|
    s_c = lk.end_effector_sensitivity(case["q_true"])
    assert err_mm[0] == pytest.approx(1e3 * np.linalg.norm(s_c @ OFFSET - U_C_MOTION), rel=5e-3)


def test_elastic_max_is_the_transverse_mid_span_displacement(case: dict, metrics: dict) -> None:
    phi = case["model"].linkage.angles(case["q_true"], order=0).phi
    for name, link, u in (("L2_mid_transverse", 1, U_L2_MID), ("L3_mid_transverse", 2, U_L3_MID)):
        transverse = -np.sin(phi[link]) * u[0] + np.cos(phi[link]) * u[1]
        assert metrics["elastic_max_m"][name] == pytest.approx(abs(transverse), rel=1e-9)
    assert set(metrics["elastic_max_m"]) == {"L2_mid_transverse", "L3_mid_transverse"}


def test_residual_vibration_counts_only_after_the_motion(case: dict, metrics: dict) -> None:
    expected = 1e3 * np.linalg.norm(case["u_c"][case["after"]], axis=1).max()
    assert metrics["residual_vibration_mm"] == pytest.approx(expected, rel=1e-12)
    residual, peak = metrics["elastic_residual_max_m"], metrics["elastic_max_m"]
    assert residual["L2_mid_transverse"] == pytest.approx(0.25 * peak["L2_mid_transverse"])
    assert residual["L3_mid_transverse"] == pytest.approx(peak["L3_mid_transverse"])
    assert metrics["residual_vibration_mm"] < 1e3 * np.linalg.norm(U_C_MOTION)


def test_other_metrics(case: dict, metrics: dict) -> None:
    assert metrics["torque_max_Nm"] == pytest.approx([TAU_PEAK, abs(TAU[1])])
    ms = 1e3 * case["step"]
    assert metrics["controller_step_ms"] == pytest.approx(
        {"median": np.median(ms), "p99": np.percentile(ms, 99), "max": ms.max()}
    )
    assert metrics["trajectory_duration_s"] == DURATION
    assert (metrics["Ts_s"], metrics["Hp"], metrics["Hc"]) == (TS, 5, 4)
    assert metrics["qp_failures"] == 0 and metrics["completed"] is True
    assert metrics["wall_time_s"] == 0.42 and metrics["nis_mean"] == pytest.approx(4.0)
    json.dumps(metrics, allow_nan=False)  # JSON-ready


def test_no_residual_phase_gives_none(case: dict) -> None:
    traj = HoldStill(case["model"], case["q_ref"], 10.0)
    m = compute_metrics(case["result"], case["model"], traj, TS, 5, 5)
    assert m["residual_vibration_mm"] is None


def test_netcdf_round_trip(case: dict, metrics: dict, tmp_path: Path) -> None:
    model, result = case["model"], case["result"]
    settings = {"controller": {"Ts": TS, "Hp": 5}, "seed": 3, "plant": "five-bar"}
    nc, js = write_closed_loop(result, model, model, tmp_path / "run", settings, metrics)
    assert nc.name == "run.nc" and js.name == "metrics.json"
    assert not [p for p in nc.parent.iterdir() if p.name.endswith(".tmp")]
    ds = read_closed_loop(tmp_path / "run")
    assert list(ds["state"].values) == list(model.state_names)
    # the estimate shares the plant's coordinates: their difference is the estimation error
    assert ds["x_hat"].dims == ds["x_true"].dims == ("time", "state")
    assert (ds["x_hat"] - ds["x_true"]).shape == result.x_true.shape
    assert ds.attrs["Conventions"].startswith("CF-")
    np.testing.assert_array_equal(ds["x_true"].values, result.x_true)
    np.testing.assert_array_equal(ds["x_hat"].values, result.x_hat)
    np.testing.assert_array_equal(ds["tau"].values, result.tau)
    np.testing.assert_array_equal(ds["q_ref"].values, result.q_ref)
    # no plan recorded apart: the reference is the plan, and files without q_plan read so
    np.testing.assert_array_equal(ds["q_plan"].values, result.q_ref)
    np.testing.assert_array_equal(planned_crank_angles(ds.drop_vars("q_plan")), result.q_ref)
    np.testing.assert_array_equal(ds["time"].values, result.t)
    assert list(ds["qp_status"].values) == list(result.qp_status)
    for name in ds.data_vars:  # a unit, or one per entry: never a unit that is not one
        attrs = ds[name].attrs
        assert "units" in attrs or attrs.get("units_coordinate") in ds.coords or name == "trace_p"
        assert attrs.get("units") != "mixed", name
    assert ds["x_true"].attrs["units_coordinate"] == "state_units"
    assert ds["time"].attrs["units"] == "s"
    assert ds["tau"].attrs["units"] == "N m"
    assert ds["q_ref"].attrs["units"] == "rad"
    assert ds["controller_step_time"].attrs["units"] == "s"
    units = dict(zip(ds["state"].values, ds["state_units"].values, strict=True))
    assert units["q1"] == "rad" and units["q2_dot"] == "rad/s"
    assert units[model.dofs.free_names[model.dofs.free_index("C.x")]] == "m"
    assert list(ds["measurement_units"].values) == ["rad", "rad", "m", "m"]
    assert json.loads(ds.attrs["settings"]) == settings
    assert ds.attrs["completed"] == 1 and ds.attrs["status"] == "complete"
    np.testing.assert_allclose(
        ds["end_effector_true"].values, end_effector_true(result, model), atol=1e-15
    )
    assert read_metrics(tmp_path / "run") == json.loads(json.dumps(metrics))


def test_incomplete_run_is_marked(case: dict, metrics: dict, tmp_path: Path) -> None:
    from dataclasses import replace

    bad = replace(case["result"], completed=False, message="diverged at t = 0.2 s")
    write_closed_loop(bad, case["model"], case["model"], tmp_path, {}, metrics)
    ds = read_closed_loop(tmp_path)
    assert ds.attrs["completed"] == 0 and ds.attrs["status"] == "incomplete"
    assert "diverged" in ds.attrs["message"]


def test_paper_figures_are_written(case: dict, tmp_path: Path) -> None:
    paths = paper_figures(case["result"], case["model"], case["traj"], tmp_path / "fig")
    assert [p.name for p in paths] == list(FIGURE_FILES.values())
    for p in paths:
        assert p.stat().st_size > 0
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in (tmp_path / "fig").iterdir() if p.name.endswith(".tmp")]


def test_an_estimate_in_other_coordinates_gets_its_own_labels(case: dict, tmp_path: Path) -> None:
    from dataclasses import replace

    from flexlink.experiments.config import ModelSection
    from flexlink.experiments.models import build_model

    coarse = build_model(ModelSection(elements_per_link=1))
    result = case["result"]
    estimate = np.zeros((result.t.size, coarse.n_x))
    write_closed_loop(replace(result, x_hat=estimate), case["model"], coarse, tmp_path, {}, {})
    ds = read_closed_loop(tmp_path)
    assert ds["x_hat"].dims == ("time", "state_hat")
    assert list(ds["state_hat"].values) == list(coarse.state_names)
    assert ds["x_hat"].attrs["units_coordinate"] == "state_hat_units"
    assert len(ds["state_hat_units"]) == coarse.n_x != case["model"].n_x
