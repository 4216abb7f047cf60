"""``flexlink plan`` (plan a Cartesian path) and ``flexlink bench plan`` (planning time)."""

from __future__ import annotations

import math
import statistics
import time
from enum import StrEnum
from pathlib import Path as FilePath
from typing import Annotated, Any

import typer

from flexlink.cli import app, bench_app, emit, fail, parse_floats
from flexlink.errors import FlexlinkError
from flexlink.mechanisms import DEFAULT_WORKING_MODE
from flexlink.planning import (
    DEFAULT_ACCELERATION_RAD_S2,
    DEFAULT_JERK_RAD_S3,
    DEFAULT_K_JERK,
    DEFAULT_K_TIME,
    DEFAULT_N_VIA,
    DEFAULT_VELOCITY_RAD_S,
    PAPER_CIRCLE_CENTER_M,
    PAPER_CIRCLE_RADIUS_M,
    Circle,
    KinematicBounds,
    Path,
    PlannerSettings,
    Polyline,
    Segment,
    plan,
)

__all__ = ["bench_plan_command", "plan_command"]


class Shape(StrEnum):
    """Path shapes of ``flexlink plan``."""

    circle = "circle"
    line = "line"
    polyline = "polyline"


class Primitive(StrEnum):
    """Trajectory primitives."""

    quintic = "quintic"
    cubic = "cubic"
    polynomial = "polynomial"


def _bound(text: str | None, option: str, default: float) -> tuple[float, ...]:
    values = parse_floats(text, option)
    if values is None:
        return (default,)
    if len(values) not in (1, 2):
        fail(f"{option} takes one value or one per joint (2), got {len(values)}: {text!r}")
    return tuple(values)


def _path(
    shape: Shape, center: str | None, radius: float | None, start_angle_deg: float,
    sweep_deg: float, direction: str, points: str | None,
) -> Path:  # fmt: skip
    if shape is Shape.circle:
        if points is not None:
            fail("--points is for line and polyline; a circle takes --center and --radius")
        c = parse_floats(center, "--center", 2) or list(PAPER_CIRCLE_CENTER_M)
        if direction not in ("ccw", "cw"):
            fail(f"--direction must be ccw or cw, got {direction!r}")
        return Circle(
            center_m=(c[0], c[1]),
            radius_m=PAPER_CIRCLE_RADIUS_M if radius is None else radius,
            start_angle_rad=math.radians(start_angle_deg),
            direction=1 if direction == "ccw" else -1,
            sweep_rad=math.radians(sweep_deg),
        )
    if center is not None or radius is not None:
        fail(f"--center and --radius are for circles; a {shape.value} takes --points")
    if points is None:
        fail(f"a {shape.value} needs --points x1,y1,x2,y2[,...] (m)")
    flat = parse_floats(points, "--points")
    if len(flat) % 2:
        fail(f"--points needs (x, y) pairs, got {len(flat)} number(s): {points!r}")
    pts = [(flat[i], flat[i + 1]) for i in range(0, len(flat), 2)]
    if shape is Shape.line:
        if len(pts) != 2:
            fail(f"a line needs exactly two points (x1,y1,x2,y2), got {len(pts)}")
        return Segment(pts[0], pts[1])
    return Polyline(tuple(pts))


def _human(payload: dict[str, Any]) -> None:
    rows = [
        ("primitive", f"{payload['primitive']} ({payload['phase']})"),
        ("duration", f"{payload['duration_s']:.4f} s"),
        ("via-points", str(payload["n_via"])),
    ]
    for label, key, unit in (
        ("peak velocity", "max_velocity_rad_s", "rad/s"),
        ("peak acceleration", "max_acceleration_rad_s2", "rad/s²"),
        ("peak jerk", "max_jerk_rad_s3", "rad/s³"),
    ):
        rows.append((label, ", ".join(f"{v:.4g}" for v in payload[key]) + f" {unit}"))
    rows += [
        ("max path deviation", f"{payload['max_path_deviation_m'] * 1e6:.3f} µm"),
        ("constraints satisfied", str(payload["constraints_satisfied"])),
        ("objective", f"{payload['objective']:.6g}"),
    ]
    rows += [(f"wrote {name}", file) for name, file in payload.get("files", {}).items()]
    width = max(len(r[0]) for r in rows)
    for label, value in rows:
        typer.echo(f"{label:<{width}}  {value}")


@app.command("plan")
def plan_command(
    shape: Annotated[Shape, typer.Argument(help="Path shape.")] = Shape.circle,
    center: Annotated[
        str | None, typer.Option("--center", help="Circle centre X,Y (m) [0.150,0.510].")
    ] = None,
    radius: Annotated[
        float | None, typer.Option("--radius", help="Circle radius (m) [0.10].")
    ] = None,
    start_angle: Annotated[
        float, typer.Option("--start-angle", help="Circle start angle (deg).")
    ] = 0.0,
    sweep: Annotated[
        float, typer.Option("--sweep", help="Swept angle of the circle (deg).")
    ] = 360.0,
    direction: Annotated[str, typer.Option("--direction", help="ccw or cw.")] = "ccw",
    points: Annotated[
        str | None, typer.Option("--points", help="Line/polyline points x1,y1,x2,y2,... (m).")
    ] = None,
    via: Annotated[int, typer.Option("--via", help="Number of via-points (>= 2).")] = DEFAULT_N_VIA,
    kt: Annotated[float, typer.Option("--kt", help="Weight k_T of the time.")] = DEFAULT_K_TIME,
    kj: Annotated[float, typer.Option("--kj", help="Weight k_J of the jerk.")] = DEFAULT_K_JERK,
    vmax: Annotated[
        str | None,
        typer.Option("--vmax", help=f"Velocity bound(s), rad/s [{DEFAULT_VELOCITY_RAD_S}]."),
    ] = None,
    amax: Annotated[
        str | None,
        typer.Option(
            "--amax", help=f"Acceleration bound(s), rad/s² [{DEFAULT_ACCELERATION_RAD_S2}]."
        ),
    ] = None,
    jmax: Annotated[
        str | None, typer.Option("--jmax", help=f"Jerk bound(s), rad/s³ [{DEFAULT_JERK_RAD_S3}].")
    ] = None,
    primitive: Annotated[
        Primitive, typer.Option("--primitive", help="Trajectory primitive.")
    ] = Primitive.quintic,
    duration: Annotated[
        float, typer.Option("--duration", help="Duration (s) of the polynomial primitive.")
    ] = 1.0,
    mode: Annotated[str, typer.Option("--mode", help="IK working mode.")] = DEFAULT_WORKING_MODE,
    out: Annotated[
        FilePath | None, typer.Option("--out", help="Directory for the data file and figures.")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Plan a Cartesian path into a joint trajectory (default: the paper's circle)."""
    path = _path(shape, center, radius, start_angle, sweep, direction, points)
    try:
        bounds = KinematicBounds(
            _bound(vmax, "--vmax", DEFAULT_VELOCITY_RAD_S),
            _bound(amax, "--amax", DEFAULT_ACCELERATION_RAD_S2),
            _bound(jmax, "--jmax", DEFAULT_JERK_RAD_S3),
        )
        settings = PlannerSettings(
            primitive=primitive.value, n_via=via, k_time=kt, k_jerk=kj, bounds=bounds,
            duration_s=duration, mode=mode,
        )  # fmt: skip
        traj = plan(path, settings)
        payload = traj.summary()
        if out is not None:
            from flexlink.planning.export import write_trajectory
            from flexlink.plotting.planning import save_planning_figures

            files = {"data": write_trajectory(traj, out / "plan.nc")}
            files.update(save_planning_figures(traj, out))
            payload["files"] = {k: str(v) for k, v in files.items()}
    except FlexlinkError as exc:
        fail(str(exc))
    emit(payload, as_json, _human)


@bench_app.command("plan")
def bench_plan_command(
    repeats: Annotated[int, typer.Option("--repeats", min=1, help="Number of timed runs.")] = 5,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Time planning the paper's circle with the default settings (median of the runs)."""
    try:
        start = time.perf_counter()
        traj = plan()
        cold = time.perf_counter() - start
        times, with_report = [], []
        for _ in range(repeats):
            start = time.perf_counter()
            traj = plan()
            mid = time.perf_counter()
            summary = traj.summary()  # includes the path-deviation evaluation
            end = time.perf_counter()
            times.append(mid - start)
            with_report.append(end - start)
    except FlexlinkError as exc:
        fail(str(exc))
    payload = {
        "benchmark": "plan paper circle (defaults)",
        "repeats": repeats,
        "median_s": statistics.median(times),
        "min_s": min(times),
        "max_s": max(times),
        "first_run_s": cold,
        "median_with_report_s": statistics.median(with_report),
        "target_s": 2.0,
        "duration_s": summary["duration_s"],
        "n_via": summary["n_via"],
        "iterations": summary["iterations"],
        "max_path_deviation_m": summary["max_path_deviation_m"],
        "constraints_satisfied": summary["constraints_satisfied"],
    }

    def human(p: dict[str, Any]) -> None:
        typer.echo(
            f"plan paper circle: median {p['median_s'] * 1e3:.1f} ms over {p['repeats']} runs "
            f"(min {p['min_s'] * 1e3:.1f}, max {p['max_s'] * 1e3:.1f}; first run "
            f"{p['first_run_s'] * 1e3:.1f} ms; with report {p['median_with_report_s'] * 1e3:.1f}"
            f" ms); target < {p['target_s']} s"
        )

    emit(payload, as_json, human)
