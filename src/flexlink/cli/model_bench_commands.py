"""``flexlink bench model``: the plant's speed, measured (medians of repeated runs).

It times ``f(x, τ)`` from compiled code, the exact Jacobian, and open-loop runs of the bench
torque at 2 and 8 elements per link, and prints the real-time factors.
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from typing import Annotated, Any

import numba
import numpy as np
import typer
from numba import njit
from threadpoolctl import threadpool_limits

from flexlink.cli import bench_app, check_range, emit, fail
from flexlink.cli.limits import MAX_BENCH_DURATION_S, MAX_BENCH_REPEATS
from flexlink.cli.model_commands import (
    _JSON_HELP,
    DEFAULT_POINT_M,
    _errors,
    _integer,
    _model,
    _number,
    _print_pairs,
)
from flexlink.dynamics import ERLSModel, compiled
from flexlink.mechanisms import inverse_kinematics
from flexlink.simulation import DEFAULT_STEP_S, PlantSimulator, rosw, simulate

__all__ = ["bench_model"]


@njit(cache=True)
def _rhs_loop(x, tau, data, n):  # pragma: no cover - compiled
    """Evaluate ``f(x, τ)`` ``n`` times from compiled code, as the integrators do (no unboxing
    per call, one workspace)."""
    out = np.empty(x.size)
    work = compiled.rhs_workspace(data)
    acc = 0.0
    for _ in range(n):
        compiled.rhs_into(out, x, tau, data, work)
        acc += out[-1]
    return acc


def _median_per_call(fn: Any, calls: int, repeat: int) -> float:
    """Median over ``repeat`` runs of the mean wall time (s) of one of ``calls`` calls."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn(calls)
        times.append((time.perf_counter() - start) / calls)
    return statistics.median(times)


def _bench_torque(t: float) -> np.ndarray:
    """Bench input: ±0.02 N m at 2 Hz, cranks in opposition (keeps the 5-R in its workspace)."""
    s = 0.02 * np.sin(2.0 * np.pi * 2.0 * t)
    return np.array([s, -s])


def _bench_run(model: ERLSModel, sim_s: float, n_rep: int, method: str) -> dict:
    """Median wall time of an open-loop run with the bench torque, and the integrator's work."""
    x0 = model.state(inverse_kinematics(model.linkage, DEFAULT_POINT_M["five-bar"]))
    plant = PlantSimulator(model, method=method)
    simulate(model, x0, _bench_torque, 0.002, track_energy=False, method=method)  # compile
    walls, run = [], None
    for _ in range(n_rep):
        start = time.perf_counter()
        run = simulate(model, x0, _bench_torque, sim_s, track_energy=False, method=method)
        walls.append(time.perf_counter() - start)
    assert run is not None
    t = 0.0
    while t < sim_s - 1e-12:  # the same run once more, through a simulator that counts
        x0, _, _ = plant.advance(x0, _bench_torque(t), 1e-3)
        t += 1e-3
    wall = statistics.median(walls)
    out = {
        "elements_per_link": model.mechanism.links[0].n_elements,
        "n_states": model.n_x,
        "simulated_s": float(run.t[-1]),
        "median_wall_s": wall,
        "sim_s_per_wall_s": float(run.t[-1]) / wall,
        "completed": bool(run.completed),
    }
    if method == "ros34pw2":
        ms = 1e3 * sim_s
        out.update({f"{k}_per_ms": v / ms for k, v in plant.stats.items()})
    return out


@bench_app.command("model")
def bench_model(
    repeat: Annotated[
        str, typer.Option("--repeat", metavar="N", help="Repeated runs per figure (medians).")
    ] = "5",
    duration: Annotated[
        str,
        typer.Option("--duration", metavar="S", help="Simulated seconds of the open-loop run."),
    ] = "1.0",
    as_json: Annotated[bool, typer.Option("--json", help=_JSON_HELP)] = False,
) -> None:
    """Time the five-bar model (24 elastic coordinates, 52 states), BLAS pinned to one thread.

    Reports medians of repeated runs, after warm-up (numba compile time excluded): one
    f(x, τ) called from Python and called inside a compiled loop (µs), one exact linearisation
    (µs), and simulated seconds per wall second of open-loop runs without energy tracking:
    the default error-controlled integrator at 2 and 8 elements per link, and fixed 50 µs ROS2
    steps at 2 (with the integrator's steps, rejections, right-hand sides, Jacobians and
    factorisations per simulated ms). Targets: 10x real time at 2 elements, 2x at 8.
    """
    with _errors():
        n_rep = _integer(repeat, "--repeat", 1, MAX_BENCH_REPEATS)
        assert n_rep is not None
        sim_s = _number(duration, "--duration")
        check_range(sim_s, "--duration", 0.0, MAX_BENCH_DURATION_S, " s", low_inclusive=False)
        model = _model("five-bar", None)
        q = inverse_kinematics(model.linkage, DEFAULT_POINT_M["five-bar"])
        rng = np.random.default_rng(0)
        x = model.state(
            q,
            u=1e-4 * rng.standard_normal(model.n_u),
            qd=[0.5, -0.3],
            ud=1e-2 * rng.standard_normal(model.n_u),
        )
        tau = np.array([0.01, -0.02])
        data = model.data
        with threadpool_limits(limits=1, user_api="blas"):
            # warm up: compile (or load from cache) every kernel used below
            compiled.rhs(x, tau, data)
            compiled.jacobian(x, tau, data)
            _rhs_loop(x, tau, data, 1)
            simulate(model, model.state(q), _bench_torque, 0.01, track_energy=False)

            def f_python(n: int) -> None:
                for _ in range(n):
                    compiled.rhs(x, tau, data)

            def jac_python(n: int) -> None:
                for _ in range(n):
                    compiled.jacobian(x, tau, data)

            f_py = _median_per_call(f_python, 2000, n_rep)
            f_jit = _median_per_call(lambda n: _rhs_loop(x, tau, data, n), 2000, n_rep)
            jac = _median_per_call(jac_python, 50, n_rep)
            runs = {
                "adaptive": _bench_run(model, sim_s, n_rep, "ros34pw2"),
                "ros2_fixed": _bench_run(model, sim_s, n_rep, "ros2"),
            }
            fine = _model("five-bar", 8)
            fine_s = min(sim_s, 0.2)
            runs["adaptive_8_elements"] = _bench_run(fine, fine_s, n_rep, "ros34pw2")
        for name, r in runs.items():
            if not r["completed"]:
                fail(f"benchmark run {name} did not complete")
        payload = {
            "mechanism": "five-bar",
            "n_elastic": model.n_u,
            "n_states": model.n_x,
            "repeat": n_rep,
            "f_median_us_python_call": 1e6 * f_py,
            "f_median_us_in_compiled_loop": 1e6 * f_jit,
            "linearization_median_us_python_call": 1e6 * jac,
            "simulation_simulated_s": runs["adaptive"]["simulated_s"],
            "simulation_median_wall_s": runs["adaptive"]["median_wall_s"],
            "simulation_sim_s_per_wall_s": runs["adaptive"]["sim_s_per_wall_s"],
            "open_loop": runs,
            "targets_sim_s_per_wall_s": {"2_elements": 10.0, "8_elements": 2.0},
            "adaptive_over_ros2_speed": runs["adaptive"]["sim_s_per_wall_s"]
            / runs["ros2_fixed"]["sim_s_per_wall_s"],
            "simulation_settings": {
                "sample_s": 1e-3,
                "method": "ros34pw2",
                "rtol": rosw.DEFAULT_RTOL,
                "atol": rosw.DEFAULT_ATOL,
                "ros2_step_s": DEFAULT_STEP_S,
                "track_energy": False,
                "torque": "+-0.02 N m sine at 2 Hz, cranks in opposition",
            },
            "blas_threads": 1,
            "machine": {
                "cpu_count": os.cpu_count(),
                "load_average_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
                "python": platform.python_version(),
                "numba": numba.__version__,
                "numpy": np.__version__,
            },
        }

    def human(p: dict[str, Any]) -> None:
        _print_pairs(
            f"five-bar model benchmark ({p['n_states']} states, medians of {p['repeat']} runs)",
            [
                ("f(x, τ), call from Python [µs]", f"{p['f_median_us_python_call']:.2f}"),
                (
                    "f(x, τ), inside a compiled loop [µs]",
                    f"{p['f_median_us_in_compiled_loop']:.2f}",
                ),
                ("linearisation A, B [µs]", f"{p['linearization_median_us_python_call']:.1f}"),
                *[
                    (f"open loop, {k} [simulated s / wall s]", f"{r['sim_s_per_wall_s']:.2f}")
                    for k, r in p["open_loop"].items()
                ],
                ("ros34pw2 / ros2 speed", f"{p['adaptive_over_ros2_speed']:.2f}"),
            ],
        )

    emit(payload, as_json, human)
