"""``flexlink plan`` (plan a Cartesian path) and ``flexlink bench plan`` (planning time)."""

from __future__ import annotations

import math
import statistics
import time
from enum import StrEnum
from pathlib import Path as FilePath
from typing import Annotated, Any

import typer

from flexlink.cli import app, bench_app, check_range, emit, fail, parse_floats
from flexlink.cli.limits import (
    MAX_ABS_ANGLE_DEG,
    MAX_ABS_POSITION_M,
    MAX_BENCH_REPEATS,
    MAX_PLAN_DURATION_S,
    MAX_PLAN_SWEEP_DEG,
    MAX_VIA_POINTS,
)
from flexlink.cli.outputs import check_output_files, staged_outputs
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
from flexlink.plotting.planning import PLANNING_FIGURES

__all__ = ["PLAN_DATA", "PLAN_FILES", "bench_plan_command", "plan_command"]

PLAN_DATA = "plan.nc"
"""The trajectory file of ``plan --out DIR`` (NetCDF)."""
PLAN_FILES = (PLAN_DATA, *PLANNING_FIGURES.values())
"""The files ``plan --out DIR`` writes: the trajectory and the three figures."""

_WEIGHT_RANGE = (1e-15, 1e15)
"""Accepted range of ``--kt`` and ``--kj`` (defaults 1 and 5e-6): far wider than any useful
tuning, narrow enough that the optimiser's arithmetic does not overflow."""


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


def _bound(text: str | None, option: str, default: float, unit: str) -> tuple[float, ...]:
    values = parse_floats(text, option)
    if values is None:
        return (default,)
    if len(values) not in (1, 2):
        fail(f"{option} takes one value or one per joint (2), got {len(values)}: {text!r}")
    for value in values:
        check_range(value, option, 0.0, None, unit, low_inclusive=False)
    return tuple(values)


def _path(
    shape: Shape, center: str | None, radius: float | None, start_angle_deg: float,
    sweep_deg: float, direction: str, points: str | None,
) -> Path:  # fmt: skip
    if shape is Shape.circle:
        if points is not None:
            fail("--points is for line and polyline; a circle takes --center and --radius")
        c = parse_floats(center, "--center", 2, MAX_ABS_POSITION_M, " m")
        c = c or list(PAPER_CIRCLE_CENTER_M)
        if direction not in ("ccw", "cw"):
            fail(f"--direction must be ccw or cw, got {direction!r}")
        if radius is not None:
            check_range(radius, "--radius", 0.0, MAX_ABS_POSITION_M, " m", low_inclusive=False)
        check_range(start_angle_deg, "--start-angle", -MAX_ABS_ANGLE_DEG, MAX_ABS_ANGLE_DEG, " deg")
        check_range(sweep_deg, "--sweep", 0.0, MAX_PLAN_SWEEP_DEG, " deg", low_inclusive=False)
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
    flat = parse_floats(points, "--points", None, MAX_ABS_POSITION_M, " m")
    if len(flat) % 2:
        fail(f"--points needs (x, y) pairs, got {len(flat)} number(s): {points!r}")
    pts = [(flat[i], flat[i + 1]) for i in range(0, len(flat), 2)]
    if len(pts) > MAX_VIA_POINTS:  # every corner is a via-point
        fail(f"--points gives {len(pts)} points; at most {MAX_VIA_POINTS} are allowed")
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
    via: Annotated[
        int,
        typer.Option(
            "--via", min=2, max=MAX_VIA_POINTS, help="Number of via-points, start and end included."
        ),
    ] = DEFAULT_N_VIA,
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
        float,
        typer.Option(
            "--duration",
            help=f"Duration (s) of the polynomial primitive (> 0, <= {MAX_PLAN_DURATION_S:g}).",
        ),
    ] = 1.0,
    mode: Annotated[str, typer.Option("--mode", help="IK working mode.")] = DEFAULT_WORKING_MODE,
    out: Annotated[
        FilePath | None,
        typer.Option(
            "--out",
            metavar="DIR",
            help=f"Directory for the trajectory and figures ({', '.join(PLAN_FILES)}); created "
            "if missing.",
        ),
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Overwrite existing plan files in --out.")
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Plan a Cartesian path into a joint trajectory (default: the paper's circle)."""
    for value, option in ((kt, "--kt"), (kj, "--kj")):
        check_range(value, option, *_WEIGHT_RANGE)
    check_range(duration, "--duration", 0.0, MAX_PLAN_DURATION_S, " s", low_inclusive=False)
    try:
        path = _path(shape, center, radius, start_angle, sweep, direction, points)
        targets = check_output_files(out, PLAN_FILES, force) if out is not None else {}
        bounds = KinematicBounds(
            _bound(vmax, "--vmax", DEFAULT_VELOCITY_RAD_S, " rad/s"),
            _bound(amax, "--amax", DEFAULT_ACCELERATION_RAD_S2, " rad/s²"),
            _bound(jmax, "--jmax", DEFAULT_JERK_RAD_S3, " rad/s³"),
        )
        settings = PlannerSettings(
            primitive=primitive.value, n_via=via, k_time=kt, k_jerk=kj, bounds=bounds,
            duration_s=duration, mode=mode,
        )  # fmt: skip
        traj = plan(path, settings)
        payload = traj.summary()
        if out is not None:
            if traj.duration_s > MAX_PLAN_DURATION_S:
                fail(
                    f"the planned trajectory lasts {traj.duration_s:.4g} s; --out samples it "
                    f"every millisecond and takes at most {MAX_PLAN_DURATION_S:g} s: raise the "
                    "bounds (--vmax, --amax, --jmax) or lower --kj"
                )
            payload["files"] = _write_plan(traj, out, targets)
    except FlexlinkError as exc:
        fail(str(exc))
    emit(payload, as_json, _human)


def _write_plan(traj: Any, out: FilePath, targets: dict[str, FilePath]) -> dict[str, str]:
    """Write the trajectory and its figures into ``out``: all four files, or none."""
    from flexlink.planning.export import write_trajectory
    from flexlink.plotting.planning import save_planning_figures

    with staged_outputs(out, PLAN_FILES) as staged:
        write_trajectory(traj, staged[PLAN_DATA])
        save_planning_figures(traj, staged[PLAN_DATA].parent)
    files = {"data": str(targets[PLAN_DATA])}
    files.update({name: str(targets[file]) for name, file in PLANNING_FIGURES.items()})
    return files


@bench_app.command("plan")
def bench_plan_command(
    repeats: Annotated[
        int, typer.Option("--repeats", min=1, max=MAX_BENCH_REPEATS, help="Number of timed runs.")
    ] = 5,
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
