"""Model commands of the CLI: ``modes``, ``simulate`` and ``linearize`` (``bench model``:
:mod:`flexlink.cli.model_bench_commands`).

Default configurations (when neither ``--q`` nor ``--at`` is given): the five-bar with its
end-effector at the centre of the paper's circle, (0.15, 0.51) m, in the default working mode
("elbows out": θ1 ≈ 161.35°, θ4 ≈ 18.65°); the four-bar with its crank at 60°; the single link at
0°. Every mechanism is built from its default parameter set (:data:`DEFAULT_PARAMETER_SETS`).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text

from flexlink.atomic import check_writable_file
from flexlink.cli import app, check_range, emit, fail, parse_floats
from flexlink.cli.completion import complete_mechanism
from flexlink.cli.limits import (
    MAX_ABS_ANGLE_DEG,
    MAX_ABS_POSITION_M,
    MAX_ABS_TORQUE_N_M,
    MAX_ELEMENTS_PER_LINK,
    MAX_RECORDED_VALUES,
    MAX_SIMULATION_ESTIMATE_S,
    MAX_TS_S,
    MIN_TS_S,
    estimated_step_s,
    max_integrator_steps,
)
from flexlink.cli.outputs import check_output_files, staged_outputs
from flexlink.dynamics import ERLSModel, linearize_model, modal_analysis
from flexlink.dynamics.dofs import KIND_ROT
from flexlink.dynamics.factory import DEFAULT_PARAMETER_SETS, default_model
from flexlink.errors import EXIT_DIVERGED, FlexlinkError
from flexlink.interrupts import InterruptGuard
from flexlink.mechanisms import (
    DEFAULT_WORKING_MODE,
    MECHANISMS,
    inverse_kinematics,
)
from flexlink.progress import Working
from flexlink.results.timeseries import erls_end_effector
from flexlink.simulation import (
    COMPILING_MESSAGE,
    DEFAULT_STEP_S,
    METHODS,
    OpenLoopResult,
    kernels_cached,
    rosw,
    simulate,
    warm_up,
)

__all__ = [
    "DEFAULT_PARAMETER_SETS",
    "DEFAULT_POINT_M",
    "DEFAULT_Q_DEG",
    "NETCDF_NAME",
    "PLOT_NAME",
    "linearize_command",
    "modes",
    "simulate_command",
]

DEFAULT_POINT_M: dict[str, tuple[float, float]] = {"five-bar": (0.15, 0.51)}
"""Default end-effector position (m) of mechanisms placed by inverse kinematics."""

DEFAULT_Q_DEG: dict[str, tuple[float, ...]] = {"four-bar": (60.0,), "single-link": (0.0,)}
"""Default crank angles (deg) of the other mechanisms."""

NETCDF_NAME = "simulation.nc"
"""Name of the time-series file ``simulate --out DIR`` writes."""

PLOT_NAME = "simulation.png"
"""Name of the plot ``simulate --out DIR`` writes."""

_MECH_HELP = f"Mechanism: {', '.join(MECHANISMS)}."
_Mechanism = Annotated[
    str, typer.Argument(help=_MECH_HELP, show_default=False, autocompletion=complete_mechanism)
]
_Q_HELP = (
    "Crank angles in degrees, comma-separated, one per actuated joint (absolute, from +x, "
    "counter-clockwise); default: see the command help."
)
_ELEMENTS_HELP = (
    f"Number of beam elements per link (integer, 1 to {MAX_ELEMENTS_PER_LINK}); default: the "
    "parameter set's."
)
_JSON_HELP = "Print one JSON object on stdout instead of a table."


# ---------------------------------------------------------------------------------- helpers
def _warm_up_visibly(as_json: bool) -> None:
    """Compile (or load) the kernels first, saying so on stderr when it compiles."""
    if not kernels_cached():
        with Working(COMPILING_MESSAGE):  # alive, with the elapsed time
            report = warm_up()
        if not as_json or report.compiled:
            typer.echo(f"compiled in {report.seconds:.1f} s", err=True)


@contextlib.contextmanager
def _errors() -> Iterator[None]:
    """Turn a project error into the one-line ``error: ...`` message with exit code 2."""
    try:
        yield
    except FlexlinkError as exc:
        fail(str(exc))


def _number(text: str, option: str) -> float:
    values = parse_floats(text, option, 1)
    assert values is not None
    return values[0]


def _integer(
    text: str | None, option: str, minimum: int = 1, maximum: int | None = None
) -> int | None:
    if text is None:
        return None
    valid = (
        f"an integer >= {minimum}" if maximum is None else f"an integer from {minimum} to {maximum}"
    )
    try:
        value = int(text)
    except ValueError:
        fail(f"{option} must be {valid}, got {text!r}")
    if value < minimum or (maximum is not None and value > maximum):
        fail(f"{option} must be {valid}, got {value}")
    return value


def _elements(text: str | None) -> int | None:
    return _integer(text, "--elements", 1, MAX_ELEMENTS_PER_LINK)


def _model(mechanism: str, elements: int | None, damping: bool = True) -> ERLSModel:
    if mechanism not in MECHANISMS:
        fail(f"unknown mechanism {mechanism!r}; valid: {', '.join(MECHANISMS)}")
    return default_model(mechanism, elements, damped=damping)


def _configuration(model: ERLSModel, q_text: str | None, at_text: str | None) -> np.ndarray:
    """Crank angles (rad) from ``--q`` (deg) or ``--at`` (m), or the default configuration."""
    name = model.mechanism.name
    if q_text is not None and at_text is not None:
        fail("give either --q or --at, not both")
    if q_text is not None:
        q_deg = parse_floats(q_text, "--q", model.n_q, MAX_ABS_ANGLE_DEG, " deg")
        assert q_deg is not None
        q = np.radians(q_deg)
    elif at_text is not None or name in DEFAULT_POINT_M:
        point = (
            parse_floats(at_text, "--at", 2, MAX_ABS_POSITION_M, " m")
            if at_text is not None
            else DEFAULT_POINT_M[name]
        )
        if name != "five-bar":
            fail(f"--at (inverse kinematics) is available for the five-bar only, not for {name}")
        q = inverse_kinematics(model.linkage, point, DEFAULT_WORKING_MODE)
    else:
        q = np.radians(DEFAULT_Q_DEG[name])
    model.linkage.angles(q, order=0)  # raises if the loop cannot close or is singular
    return np.asarray(q, dtype=float)


def _print_pairs(title: str, rows: list[tuple[str, str]]) -> None:
    table = Table(title=title, show_header=False)
    table.add_column("quantity", style="bold")
    table.add_column("value")
    for key, value in rows:
        table.add_row(Text(key), Text(value))
    Console().print(table)


def _fmt(values: list[float], digits: int = 6) -> str:
    return ", ".join(f"{v:.{digits}g}" for v in values)


_Q = Annotated[str | None, typer.Option("--q", metavar="DEG,DEG", help=_Q_HELP)]
_At = Annotated[
    str | None,
    typer.Option(
        "--at",
        metavar="X,Y",
        help="End-effector position in metres, placed by inverse kinematics in the default "
        "working mode (five-bar only; elbows out).",
    ),
]
_Elements = Annotated[str | None, typer.Option("--elements", metavar="N", help=_ELEMENTS_HELP)]


# ---------------------------------------------------------------------------------- modes
@app.command()
def modes(
    mechanism: _Mechanism,
    q: _Q = None,
    at: _At = None,
    elements: _Elements = None,
    free: Annotated[
        bool,
        typer.Option(
            "--free/--locked",
            help="Motors free (zero torque, cranks may turn) or locked (crank angles held).",
        ),
    ] = False,
    count: Annotated[
        str | None,
        typer.Option(
            "--count", metavar="K", help="Report only the K lowest frequencies (Hz); default all."
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help=_JSON_HELP)] = False,
) -> None:
    """Natural frequencies (Hz) of small vibrations about a rest configuration.

    Default configuration: five-bar with the end-effector at (0.15, 0.51) m (the centre of the
    paper's circle), four-bar with the crank at 60 deg, single link at 0 deg.
    """
    with _errors():
        n_el = _elements(elements)
        k = _integer(count, "--count")
        model = _model(mechanism, n_el)
        config = _configuration(model, q, at)
        condition = "free" if free else "locked"
        result = modal_analysis(model, config, condition)
        freqs = result.frequencies_hz
        if k is not None:
            if k > freqs.size:
                fail(f"--count must be between 1 and {freqs.size} for this mesh, got {k}")
            freqs = freqs[:k]
        payload = {
            "mechanism": mechanism,
            "q_deg": np.round(np.degrees(config), 10),
            "condition": condition,
            "n_elastic": model.n_u,
            "elements_per_link": model.mechanism.links[0].n_elements,
            "end_effector_m": model.linkage.end_effector(config),
            "frequencies_hz": freqs,
        }

    def human(p: dict[str, Any]) -> None:
        console = Console()
        console.print(
            Text(
                f"{p['mechanism']}: natural frequencies with the motors {p['condition']}\n"
                f"q = [{_fmt(p['q_deg'])}] deg, "
                f"end-effector at [{_fmt(p['end_effector_m'], 4)}] m, "
                f"{p['n_elastic']} elastic coordinates "
                f"({p['elements_per_link']} elements per link)"
            )
        )
        table = Table()
        table.add_column("mode", justify="right")
        table.add_column("frequency [Hz]", justify="right")
        for i, f in enumerate(p["frequencies_hz"], start=1):
            table.add_row(str(i), f"{f:.4f}")
        console.print(table)

    emit(payload, as_json, human)


# ---------------------------------------------------------------------------------- simulate
def _simulate_payload(model: ERLSModel, result: OpenLoopResult) -> dict[str, Any]:
    u_end, q_end, _, _ = model.split(result.x[-1])
    elastic_ee = np.array(
        [model.output_row(f"end_effector_{axis}", q_end) @ u_end for axis in "xy"]
    )
    translations = model.dofs.kind[model.dofs.free] != KIND_ROT
    u_all = model.split(result.x)[0][:, translations]
    return {
        "mechanism": model.mechanism.name,
        "t_end": float(result.t[-1]),
        "q_deg": np.round(np.degrees(q_end), 10),
        "end_effector_m": erls_end_effector(model, q_end) + elastic_ee,
        "elastic_max_m": float(np.max(np.abs(u_all))) if u_all.size else 0.0,
        "energy_drift": result.energy_drift,
        "completed": result.completed,
        "message": result.message,
    }


@app.command("simulate")
def simulate_command(
    mechanism: _Mechanism,
    torque: Annotated[
        str,
        typer.Option(
            "--torque",
            metavar="T1,T2",
            help="Constant motor torques in N m, comma-separated, one per actuator "
            "(positive turns the crank counter-clockwise).",
            show_default=False,
        ),
    ],
    duration: Annotated[
        str,
        typer.Option("--duration", metavar="S", help="Simulated time in seconds (> 0)."),
    ],
    q: _Q = None,
    elements: _Elements = None,
    no_damping: Annotated[
        bool,
        typer.Option(
            "--no-damping", help="Set the Rayleigh damping constants α (1/s) and β (s) to 0."
        ),
    ] = False,
    sample: Annotated[
        str, typer.Option("--sample", metavar="S", help="Output sample period in seconds.")
    ] = "0.001",
    method: Annotated[
        str,
        typer.Option(
            "--method",
            metavar="NAME",
            help="Integrator: ros34pw2 (error-controlled, L-stable; default), ros2 (fixed "
            "step, L-stable) or trapezoidal (fixed step, non-dissipative).",
        ),
    ] = "ros34pw2",
    rtol: Annotated[
        str,
        typer.Option(
            "--rtol", metavar="R", help="Relative tolerance of the local error (ros34pw2)."
        ),
    ] = str(rosw.DEFAULT_RTOL),
    atol: Annotated[
        str,
        typer.Option(
            "--atol",
            metavar="A",
            help="Absolute tolerance of the local error (ros34pw2): m or rad for the "
            "displacements and angles, per 0.3 ms for the crank speeds.",
        ),
    ] = str(rosw.DEFAULT_ATOL),
    step: Annotated[
        str,
        typer.Option("--step", metavar="S", help="Step in seconds of ros2 and trapezoidal."),
    ] = str(DEFAULT_STEP_S),
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            metavar="DIR",
            help=f"Directory to write {NETCDF_NAME} (time series, SI units) and {PLOT_NAME} "
            "(crank angles in deg, mid-span deflections in mm); created if missing.",
        ),
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Overwrite existing result files in --out.")
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help=_JSON_HELP)] = False,
) -> None:
    """Open-loop run from rest, undeformed, under constant torques.

    The start configuration defaults as for the modes command. Prints the final time (s),
    crank angles (deg), end-effector position including its elastic displacement (m), the
    largest elastic nodal translation of the run (m) and the energy-balance error relative to
    the largest total energy. Exits with code 1 (after writing what was recorded) if the run
    diverges.
    """
    with _errors():
        t_end = check_range(_number(duration, "--duration"), "--duration", 0.0, None, " s", False)
        sample_s = check_range(_number(sample, "--sample"), "--sample", 0.0, None, " s", False)
        step_s = check_range(_number(step, "--step"), "--step", 0.0, None, " s", False)
        if method not in METHODS:
            fail(f"--method must be one of {', '.join(METHODS)}, got {method!r}")
        rtol_v, atol_v = _number(rtol, "--rtol"), _number(atol, "--atol")
        if not 0 < rtol_v < 1:
            fail(f"--rtol must be in (0, 1), got {rtol_v:g}")
        if atol_v <= 0:
            fail(f"--atol must be > 0, got {atol_v:g}")
        n_el = _elements(elements)
        model = _model(mechanism, n_el, damping=not no_damping)
        tau = parse_floats(torque, "--torque", model.n_q, MAX_ABS_TORQUE_N_M, " N m")
        sample_s = min(sample_s, t_end)
        # the adaptive method's cost is about that of 50 µs ROS2 steps (fewer steps, more stages)
        _check_simulation_size(model.n_x, t_end, sample_s, step_s)
        config = _configuration(model, q, None)
        files: dict[str, Path] = {}
        if out is not None:
            files = check_output_files(out, (NETCDF_NAME, PLOT_NAME), force)
        _warm_up_visibly(as_json)  # after every check of the input: bad input fails at once
        guard = InterruptGuard.active()
        with guard.deferred() if guard is not None else contextlib.nullcontext():
            result = simulate(
                model,
                model.state(config),
                np.asarray(tau, dtype=float),
                t_end,
                sample_s=sample_s,
                step_s=step_s,
                track_energy=True,
                method=method,
                rtol=rtol_v,
                atol=atol_v,
                stop=(lambda: guard.requested) if guard is not None else None,
            )
        payload = _simulate_payload(model, result)
        payload["integrator"] = {"method": method, "rtol": rtol_v, "atol": atol_v}
        if method != "ros34pw2":
            payload["integrator"] = {"method": method, "step_s": step_s}
        if out is not None:
            _write_outputs(model, result, out, mechanism, config, tau, t_end, no_damping)
            payload["files"] = {
                "netcdf": str(files[NETCDF_NAME]),
                "plot": str(files[PLOT_NAME]),
            }

    def human(p: dict[str, Any]) -> None:
        rows = [
            ("t_end [s]", f"{p['t_end']:.6g}"),
            ("q [deg]", _fmt(p["q_deg"])),
            ("end-effector [m]", _fmt(p["end_effector_m"])),
            ("largest elastic translation [m]", f"{p['elastic_max_m']:.4g}"),
            ("energy drift [-]", f"{p['energy_drift']:.3g}"),
            ("completed", str(p["completed"])),
        ]
        rows += [(f"file ({k})", v) for k, v in p.get("files", {}).items()]
        _print_pairs(f"{p['mechanism']} open-loop run", rows)

    if guard is not None and guard.requested:  # what was recorded is written: now stop
        raise guard.interrupted()
    emit(payload, as_json, human)
    if not result.completed:
        where = f"; recorded samples written to {out}" if out is not None else ""
        typer.echo(f"error: simulation did not complete: {result.message}{where}", err=True)
        raise typer.Exit(code=EXIT_DIVERGED)


def _check_simulation_size(n_states: int, t_end: float, sample_s: float, step_s: float) -> None:
    """Refuse a run that would take too long or hold too much in memory (exit 2, before work).

    The integrator takes ``round(sample / step)`` steps (at least one) per output sample, as
    :meth:`flexlink.simulation.PlantSimulator.advance` does.
    """
    n_samples = max(1, round(t_end / sample_s))
    per_sample = max(1, round(sample_s / step_s))
    steps = n_samples * per_sample
    allowed = max_integrator_steps(n_states)
    if steps > allowed:
        longest = allowed // per_sample * sample_s
        # below the step, each output sample costs one (shorter) step: --sample sets the count
        longer = "--sample" if sample_s < step_s else "--step"
        fail(
            f"--duration {t_end:g} s at --sample {sample_s:g} s and --step {step_s:g} s needs "
            f"{steps:,} integrator steps, about {steps * estimated_step_s(n_states) / 60:.3g} "
            f"min of computing for {n_states} states; at most {allowed:,} steps "
            f"({MAX_SIMULATION_ESTIMATE_S / 60:g} min) are allowed: give --duration <= "
            f"{longest:.3g} s, a longer {longer}, or fewer --elements"
        )
    if (n_samples + 1) * n_states > MAX_RECORDED_VALUES:
        longest = (MAX_RECORDED_VALUES // n_states - 1) * sample_s
        fail(
            f"--duration {t_end:g} s at --sample {sample_s:g} s records {n_samples + 1:,} "
            f"samples of {n_states} states, more than the {MAX_RECORDED_VALUES:,} values "
            f"allowed in memory: give --duration <= {longest:.3g} s or a longer --sample"
        )


def _write_outputs(
    model: ERLSModel,
    result: OpenLoopResult,
    out: Path,
    mechanism: str,
    config: np.ndarray,
    tau: list[float],
    duration: float,
    no_damping: bool,
) -> None:
    """Write the NetCDF time series and the PNG plot into ``out``: both files, or neither."""
    from flexlink.plotting.simulation import save_open_loop_plot
    from flexlink.results.timeseries import open_loop_dataset, write_dataset

    mech = model.mechanism
    metadata = {
        "parameter_set": DEFAULT_PARAMETER_SETS[mechanism],
        "elements_per_link": mech.links[0].n_elements,
        "rayleigh_alpha_per_s": mech.rayleigh_alpha_per_s,
        "rayleigh_beta_s": mech.rayleigh_beta_s,
        "damping": "off" if no_damping else "on",
        "q0_deg": np.degrees(config),
        "torque_N_m": tau,
        "duration_requested_s": duration,
        "initial_state": "at rest, undeformed",
    }
    dataset = open_loop_dataset(model, result, metadata)
    with staged_outputs(out, (NETCDF_NAME, PLOT_NAME)) as staged:
        write_dataset(dataset, staged[NETCDF_NAME])
        save_open_loop_plot(dataset, staged[PLOT_NAME])


# ---------------------------------------------------------------------------------- linearize
@app.command("linearize")
def linearize_command(
    mechanism: _Mechanism,
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            metavar="FILE.npz",
            help="File to write the model to (NumPy .npz with labelled states, inputs and "
            "outputs; SI units); its directory is created if missing.",
            show_default=False,
        ),
    ],
    q: _Q = None,
    at: _At = None,
    elements: _Elements = None,
    ts: Annotated[
        str | None,
        typer.Option(
            "--ts",
            metavar="S",
            help="Sample time in seconds (> 0) for a zero-order-hold discrete model; "
            "default: continuous time.",
        ),
    ] = None,
    outputs: Annotated[
        str | None,
        typer.Option(
            "--outputs",
            metavar="NAME,NAME",
            help="Output names, comma-separated: state names (q1, u7, q1_dot), nodal labels "
            "(C.x) or observables (L2_mid_transverse, end_effector_x; m); default: crank "
            "angles (rad), every link's mid-span deflection and the end-effector's (m).",
        ),
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Overwrite FILE.npz if it exists.")
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help=_JSON_HELP)] = False,
) -> None:
    """Export the model linearised at rest (zero torque) as a labelled state-space .npz file.

    States x = (u, q, u_dot, q_dot) in m or rad, m/s or rad/s, inputs the motor torques tau1...
    (N m), outputs as --outputs. Load it with flexlink.dynamics.LinearModel.from_npz (and
    .to_statespace() for python-control) or numpy.load. The configuration defaults as for the
    modes command.
    """
    with _errors():
        check_writable_file(out, "--out", force, (".npz",))
        ts_s = None if ts is None else _number(ts, "--ts")
        if ts_s is not None:
            check_range(ts_s, "--ts", MIN_TS_S, MAX_TS_S, " s")
        names = None
        if outputs is not None:
            names = [n.strip() for n in outputs.split(",") if n.strip()]
            if not names:
                fail("--outputs needs at least one output name")
        n_el = _elements(elements)
        model = _model(mechanism, n_el)
        config = _configuration(model, q, at)
        lin = linearize_model(model, config, outputs=names, Ts=ts_s)
        lin.to_npz(out)
        payload = {
            "mechanism": mechanism,
            "q_deg": np.round(np.degrees(config), 10),
            "end_effector_m": model.linkage.end_effector(config),
            "time": "discrete" if lin.is_discrete else "continuous",
            "Ts_s": lin.Ts,
            "n_states": lin.n_states,
            "inputs": lin.input_names,
            "outputs": lin.output_names,
            "file": str(out),
        }

    def human(p: dict[str, Any]) -> None:
        time_text = "continuous" if p["Ts_s"] is None else f"discrete (ZOH, Ts = {p['Ts_s']:g} s)"
        _print_pairs(
            f"{p['mechanism']} linearised at rest",
            [
                ("q [deg]", _fmt(p["q_deg"])),
                ("end-effector [m]", _fmt(p["end_effector_m"], 4)),
                ("time", time_text),
                ("states", str(p["n_states"])),
                ("inputs", ", ".join(p["inputs"])),
                ("outputs", ", ".join(p["outputs"])),
                ("file", p["file"]),
            ],
        )

    emit(payload, as_json, human)
