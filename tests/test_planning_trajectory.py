"""Trajectory object (sample, preview, Cartesian reference, deviation), primitives, export, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from flexlink.cli.plan_commands import PLAN_FILES
from flexlink.errors import PlanningError
from flexlink.planning import PlannerSettings, Polyline, Segment, plan
from flexlink.planning.export import trajectory_dataset, write_trajectory


@pytest.fixture(scope="module")
def traj():
    return plan()


def test_sample_holds_outside_the_motion(traj) -> None:
    T = traj.duration_s
    before, after = traj.sample(-0.5), traj.sample(T + 0.5)
    assert np.array_equal(before.q, traj.sample(0.0).q)
    assert np.array_equal(after.q, traj.sample(T).q)
    for smp in (before, after):
        assert not smp.qd.any() and not smp.qdd.any() and not smp.qddd.any()
    many = traj.sample(np.array([-1.0, 0.5 * T, T + 1.0]))
    assert many.q.shape == (3, 2) and many.qddd.shape == (3, 2)
    assert np.allclose(many.q[1], traj.sample(0.5 * T).q)
    with pytest.raises(PlanningError, match="finite"):
        traj.sample(float("nan"))


def test_derivatives_are_consistent(traj) -> None:
    t, h = 0.37, 1e-5
    a, b, c = traj.sample(t - h), traj.sample(t), traj.sample(t + h)
    assert np.allclose((c.q - a.q) / (2 * h), b.qd, rtol=1e-6, atol=1e-6)
    assert np.allclose((c.qd - a.qd) / (2 * h), b.qdd, rtol=1e-6, atol=1e-5)
    assert np.allclose((c.qdd - a.qdd) / (2 * h), b.qddd, rtol=1e-6, atol=1e-3)


def test_preview_is_the_next_samples(traj) -> None:
    ts, n = 1e-3, 5
    pv = traj.preview(0.2, n, ts)
    assert np.allclose(pv.t, 0.2 + ts * np.arange(1, n + 1))
    assert np.allclose(pv.q, traj.sample(pv.t).q)
    tail = traj.preview(traj.duration_s - 2e-3, n, ts)  # runs past the end: holds
    assert np.allclose(tail.q[-1], traj.sample(traj.duration_s).q)
    assert np.allclose(tail.qd[-3:], 0.0)
    with pytest.raises(PlanningError):
        traj.preview(0.0, 0, ts)
    with pytest.raises(PlanningError):
        traj.preview(0.0, 5, -1e-3)


def test_cartesian_reference_matches_kinematics(traj) -> None:
    t, h = 0.41, 1e-6
    c = traj.cartesian(t)
    assert np.allclose(c.position_m, traj.linkage.end_effector(traj.sample(t).q), atol=1e-15)
    fd_v = (traj.end_effector(t + h) - traj.end_effector(t - h)) / (2 * h)
    assert np.allclose(c.velocity_m_s, fd_v, rtol=1e-6, atol=1e-8)
    fd_a = (traj.cartesian(t + h).velocity_m_s - traj.cartesian(t - h).velocity_m_s) / (2 * h)
    assert np.allclose(c.acceleration_m_s2, fd_a, rtol=1e-5, atol=1e-6)
    assert traj.cartesian(np.array([0.1, 0.2])).position_m.shape == (2, 2)
    # The end-effector starts and ends at rest on the circle's start point (0.25, 0.51).
    assert np.allclose(traj.cartesian(0.0).position_m, [0.25, 0.51], atol=1e-12)
    assert np.allclose(traj.cartesian(traj.duration_s).velocity_m_s, 0.0, atol=1e-10)


def test_path_deviation_below_10_um_and_independently_checked(traj) -> None:
    dev = traj.path_deviation
    assert 0.0 < dev.max_m < 10e-6
    t = np.linspace(0.0, traj.duration_s, 3001)
    ee = np.array([traj.linkage.end_effector(q) for q in traj.sample(t).q])
    radial = np.abs(np.hypot(ee[:, 0] - 0.15, ee[:, 1] - 0.51) - 0.10)
    assert radial.max() <= dev.max_m * (1 + 1e-6)
    assert radial.max() >= 0.8 * dev.max_m
    assert traj.summary()["max_path_deviation_m"] == dev.max_m


def test_fewer_via_points_deviate_more() -> None:
    coarse = plan(settings=PlannerSettings(n_via=12))
    assert coarse.path_deviation.max_m > 10e-6


def test_cubic_primitive_end_conditions() -> None:
    tr = plan(settings=PlannerSettings(primitive="cubic", n_via=21))
    assert tr.info.primitive == "cubic" and tr.info.constraints_satisfied
    for t in (0.0, tr.duration_s):
        assert np.allclose(tr.sample(t).qd, 0.0, atol=1e-10)
    assert np.allclose(tr.sample(tr.via_times_s).q, tr.via.q_rad, atol=1e-12)
    # Its jerk is piecewise constant (a cubic): equal at two times inside one span.
    b = tr.via_times_s
    j1 = tr.sample(b[3] + 0.2 * (b[4] - b[3])).qddd
    j2 = tr.sample(b[3] + 0.8 * (b[4] - b[3])).qddd
    assert np.allclose(j1, j2, rtol=1e-9)


def test_polynomial_primitive_end_conditions() -> None:
    tr = plan(settings=PlannerSettings(primitive="polynomial", duration_s=1.5))
    assert tr.duration_s == 1.5 and not tr.info.peaks_exact
    for t in (0.0, 1.5):
        smp = tr.sample(t)
        assert np.allclose(smp.qd, 0.0, atol=1e-12)
        assert np.allclose(smp.qdd, 0.0, atol=1e-12)
        assert np.allclose(smp.qddd, 0.0, atol=1e-10)
    assert np.allclose(tr.sample(tr.via_times_s).q, tr.via.q_rad, atol=1e-10)
    assert tr.path_deviation.max_m < 10e-6
    # 1.5 s is slow enough for the default bounds.
    assert tr.info.constraints_satisfied


def test_line_and_polyline_plans() -> None:
    line = plan(Segment((0.05, 0.45), (0.25, 0.60)), PlannerSettings(n_via=11))
    assert line.path_deviation.max_m < 1e-5
    assert np.allclose(line.end_effector(line.duration_s), [0.25, 0.60], atol=1e-12)
    poly = plan(Polyline(((0.05, 0.45), (0.25, 0.45), (0.25, 0.60))), PlannerSettings(n_via=21))
    assert poly.info.constraints_satisfied
    corner = np.isclose(poly.via.s, poly.path.corners()[1]).nonzero()[0]
    assert corner.size == 1


def test_dataset_and_atomic_file(traj, tmp_path) -> None:
    ds = trajectory_dataset(traj, dt=1e-2)
    assert ds["q"].attrs["units"] == "rad" and ds["qddd"].attrs["units"] == "rad/s^3"
    assert ds["ee_position"].attrs["units"] == "m" and ds["time"].attrs["units"] == "s"
    assert ds.sizes["joint"] == 2 and ds.sizes["via"] == traj.via.count
    out = write_trajectory(traj, tmp_path / "plan.nc", dt=1e-2)
    assert [p.name for p in tmp_path.iterdir()] == ["plan.nc"]  # no temporary left
    with xr.open_dataset(out) as back:
        assert np.allclose(back["q"].values, ds["q"].values)
        assert back.attrs["duration_s"] == pytest.approx(traj.duration_s)


def _cli():
    import flexlink.cli.commands  # noqa: F401  (registers every command on the app)
    from flexlink.cli import app

    return app


def test_cli_plan_json() -> None:
    res = CliRunner().invoke(_cli(), ["plan", "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    for key in (
        "duration_s", "n_via", "max_velocity_rad_s", "max_acceleration_rad_s2",
        "max_jerk_rad_s3", "max_path_deviation_m", "constraints_satisfied", "objective",
    ):  # fmt: skip
        assert key in data
    assert data["n_via"] == 31 and data["constraints_satisfied"] is True
    assert len(data["max_velocity_rad_s"]) == 2


def test_cli_plan_line_polyline_and_out(tmp_path) -> None:
    app = _cli()
    res = CliRunner().invoke(
        app, ["plan", "line", "--points", "0.05,0.45,0.25,0.6", "--via", "9", "--json"]
    )
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["n_via"] == 9
    res = CliRunner().invoke(
        app,
        ["plan", "circle", "--radius", "0.05", "--direction", "cw", "--via", "15",
         "--out", str(tmp_path), "--json"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(PLAN_FILES)
    assert sorted(Path(f).name for f in json.loads(res.stdout)["files"].values()) == names
    # the plan is not replaced without --force, and is with it
    (tmp_path / "plan.nc").write_bytes(b"an older plan")
    again = ["plan", "circle", "--via", "15", "--out", str(tmp_path)]
    res = CliRunner().invoke(app, again)
    assert res.exit_code == 2 and "--force" in res.stderr
    assert (tmp_path / "plan.nc").read_bytes() == b"an older plan"
    res = CliRunner().invoke(app, [*again, "--force"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "plan.nc").read_bytes()[:4] == b"\x89HDF"


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["plan", "--vmax", "0"], "--vmax must be > 0 rad/s"),
        (["plan", "--radius", "0.5"], "outside the workspace"),
        (["plan", "--via", "1"], "--via"),
        (["plan", "line", "--points", "0.1,0.5"], "exactly two points"),
        (["plan", "polyline"], "needs --points"),
    ],
)
def test_cli_bad_input_is_one_line_exit_2(args: list[str], match: str) -> None:
    res = CliRunner().invoke(_cli(), [*args, "--json"])
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and match in lines[0]


def test_cli_bench_plan_json() -> None:
    res = CliRunner().invoke(_cli(), ["bench", "plan", "--repeats", "1", "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    assert data["median_s"] > 0 and data["n_via"] == 31
