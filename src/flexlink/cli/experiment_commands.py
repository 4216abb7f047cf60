"""Commands on closed-loop experiments: ``run``, ``paper``, ``poles`` and ``bench control``."""

from __future__ import annotations

import statistics
import sys
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from flexlink.cli import app, bench_app, emit, fail, parse_floats
from flexlink.cli.catalog_commands import SetOption, load_with_sets, read_with_sets
from flexlink.cli.completion import complete_experiment
from flexlink.errors import EXIT_USER_CODE, FlexlinkError, UserCodeError
from flexlink.experiments import load_experiment, paper_experiment_path
from flexlink.interrupts import Interrupted, InterruptGuard
from flexlink.progress import ProgressBar, Working

__all__ = ["bench_control", "paper", "poles", "robustness", "run"]

CLOSED_LOOP_KERNELS = "flexlink.experiments.runner:compile_closed_loop"
"""Compiled by the warm-up's helper process after the model's kernels, before a run."""


def _after_the_loop(out: Path | None, report: bool) -> str:
    """What a run does once its loop has ended, for the progress bar."""
    if out is None:
        return "computing the metrics ..."
    return f"writing run.nc, the figures{', report.html' if report else ''} and metrics.json ..."


def _run(
    file: Path,
    out: Path | None,
    force: bool,
    as_json: bool,
    duration: float | None,
    report: bool = True,
    quiet: bool = False,
    sets: list[str] | None = None,
) -> None:
    """Validate, run into ``out`` and report; exit codes as :mod:`flexlink.experiments.output`.

    On a cold cache the input is first checked as data (bad input is then one line, before any
    word on compiling); then the experiment is built, whose planning compiles the kinematics,
    while the warm-up's helper compiles the model: both under one line with the elapsed time.
    """
    from flexlink.experiments.output import check_output_dir, run_into
    from flexlink.simulation import COMPILING_MESSAGE, start_warm_up
    from flexlink.simulation.closed_loop import check_run_size

    def check(config) -> None:
        if duration is not None:
            check_run_size(duration, config.controller.Ts_s,
                           config.simulation.integrator_step_s, "--duration")  # fmt: skip
        if out is not None:
            check_output_dir(out, force)

    with InterruptGuard() as guard:
        try:
            # on a cold cache, the helper process compiles while the input is checked here
            with start_warm_up(energy=False, extra=CLOSED_LOOP_KERNELS) as warming:
                if warming.compiling:  # say why the first run pauses; its wall time excludes it
                    check(read_with_sets(file, sets))
                    with Working(COMPILING_MESSAGE):
                        config = load_with_sets(file, sets)
                        done = warming.finish()
                    typer.echo(f"compiled in {done.seconds:.1f} s", err=True)
                else:
                    config = load_with_sets(file, sets)
                    check(config)
            with ProgressBar(quiet, then=_after_the_loop(out, report)) as bar:
                outcome = run_into(config, out, guard, duration, report=report, progress=bar)
        except UserCodeError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(code=EXIT_USER_CODE) from None
        except FlexlinkError as exc:
            fail(str(exc))
        except Interrupted as exc:
            where = f"; {out} is incomplete (see its manifest.json)" if out is not None else ""
            typer.echo(f"error: interrupted by {exc.signal_name}{where}", err=True)
            raise typer.Exit(code=exc.exit_code) from None
    if outcome.interrupted is not None:
        where = f"; what it recorded is in {out}" if out is not None and outcome.files else ""
        typer.echo(f"error: {outcome.reason or 'interrupted'}{where}", err=True)
        raise typer.Exit(code=outcome.exit_code)

    def human(m: dict) -> None:
        from flexlink.results.summary import summary_table

        typer.echo(summary_table(m, config.limits.model_dump()))
        if out is not None:
            typer.echo(f"results and figures in {out} (exact values in metrics.json)")

    emit(outcome.metrics, as_json, human)
    if outcome.metrics.get("estimator_warning"):
        typer.echo(f"warning: {outcome.metrics['estimator_warning']}", err=True)
    if outcome.status == "incomplete":
        typer.echo(f"error: run incomplete: {outcome.reason}", err=True)
    elif outcome.metrics.get("health") == "unhealthy":
        typer.echo(f"error: run unhealthy: {outcome.reason}", err=True)
    if outcome.exit_code:
        raise typer.Exit(code=outcome.exit_code)


_At = Annotated[
    float, typer.Option("--at", help="Time on the trajectory whose configuration is used, s.")
]
_ExperimentFile = Annotated[
    Path,
    typer.Argument(
        help="Experiment TOML file, or the name of a shipped experiment.",
        autocompletion=complete_experiment,
    ),
]
_Force = Annotated[bool, typer.Option("--force", help="Overwrite existing results.")]
_Duration = Annotated[
    float | None, typer.Option("--duration", help="Simulated time in s (default: all).")
]
_Json = Annotated[bool, typer.Option("--json", help="Print metrics as one JSON object.")]
_NoReport = Annotated[bool, typer.Option("--no-report", help="Do not write report.html to --out.")]
_Quiet = Annotated[
    bool, typer.Option("--quiet", help="No progress bar (off anyway when not a terminal).")
]


def _checked_run(file: Path, out: Path | None, force: bool, as_json: bool,
                 duration: float | None, no_report: bool, quiet: bool,
                 sets: list[str] | None) -> None:  # fmt: skip
    if duration is not None and not duration > 0:
        fail(f"--duration must be > 0 s, got {duration}")
    _run(file, out, force, as_json, duration, report=not no_report, quiet=quiet, sets=sets)


@app.command()
def run(
    file: _ExperimentFile,
    out: Annotated[Path | None, typer.Option("--out", help="Output directory.")] = None,
    force: _Force = False,
    duration: _Duration = None,
    as_json: _Json = False,
    no_report: _NoReport = False,
    quiet: _Quiet = False,
    sets: SetOption = None,
) -> None:
    """Run any experiment file; write metrics.json, run.nc, the figures and report.html to --out."""
    _checked_run(file, out, force, as_json, duration, no_report, quiet, sets)


@app.command()
def paper(
    out: Annotated[Path | None, typer.Option("--out", help="Output directory.")] = Path(
        "flexlink-paper"
    ),
    force: _Force = False,
    duration: _Duration = None,
    as_json: _Json = False,
    no_report: _NoReport = False,
    quiet: _Quiet = False,
    sets: SetOption = None,
) -> None:
    """Reproduce the paper's Section 5 (the shipped experiment file) into --out."""
    _checked_run(paper_experiment_path(), out, force, as_json, duration, no_report, quiet, sets)


@app.command()
def poles(
    file: _ExperimentFile,
    at: _At = 0.0,
    count: Annotated[int, typer.Option("--count", help="Pole pairs to list.")] = 6,
    as_json: _Json = False,
) -> None:
    """Closed-loop poles of the experiment's MPC on its prediction model, at rest.

    The prediction model is linearised at rest in the planned configuration at --at; the MPC's
    unconstrained law closes the loop with a perfect state. Lists the least-damped pole pairs.
    """
    from flexlink.control import closed_loop_poles
    from flexlink.experiments import build_experiment
    from flexlink.experiments.robustness import controller_linear_form

    if count < 1:
        fail(f"--count must be >= 1, got {count}")
    config = load_experiment(file)
    exp = build_experiment(config)
    duration = exp.trajectory.duration_s
    if not 0.0 <= at <= duration:
        fail(f"--at must lie within the trajectory, [0, {duration:.4g}] s, got {at}")
    model = exp.prediction
    q = exp.trajectory.sample(at).q
    pred = exp.prediction_model()
    lin = pred.compute(model.state(q), np.zeros(model.n_q))
    try:
        form = controller_linear_form(exp, lin)
    except FlexlinkError as exc:
        fail(str(exc))
    result = closed_loop_poles(form.settings, lin.Ad, lin.Bd, lin.C_z)
    payload = {
        "experiment": exp.config.name,
        "at_s": at,
        "q_deg": np.degrees(q).tolist(),
        "Hp": form.settings.Hp,
        "Hc": form.settings.Hc,
        "spectral_radius": result.spectral_radius,
        "stable": result.spectral_radius < 1.0,
        "poles": result.pairs(count),
    }

    def human(p: dict) -> None:
        verdict = "stable" if p["stable"] else "UNSTABLE"
        typer.echo(f"{p['experiment']}: Hp = {p['Hp']}, Hc = {p['Hc']}, at t = {p['at_s']} s; "
                   f"spectral radius {p['spectral_radius']:.6f} ({verdict})")  # fmt: skip
        typer.echo(f"{'|λ|':>10s} {'f (Hz)':>10s} {'ζ':>10s} {'τ (s)':>10s}")
        for r in p["poles"]:
            typer.echo(f"{r['modulus']:10.6f} {r['frequency_Hz']:10.2f} "
                       f"{r['damping_ratio']:10.5f} {r['time_constant_s']:10.4g}")  # fmt: skip

    emit(payload, as_json, human)


def _factors(text: str, option: str) -> list[float]:
    values = parse_floats(text, option)
    if not values or len(values) > 25 or not all(0.1 <= v <= 10.0 for v in values):
        fail(f"{option} must be 1 to 25 comma-separated factors between 0.1 and 10, got {text!r}")
    return values


@app.command()
def robustness(
    file: _ExperimentFile,
    at: _At = 0.5,
    stiffness: Annotated[
        str, typer.Option("--stiffness", metavar="F,F,...", help="plant.stiffness_factor values.")
    ] = "0.8,0.9,1.0,1.1,1.2",
    mass: Annotated[
        str, typer.Option("--mass", metavar="F,F,...", help="plant.mass_factor values.")
    ] = "0.8,0.9,1.0,1.1,1.2",
    sets: SetOption = None,
    as_json: _Json = False,
) -> None:
    """Stability over a stiffness × mass grid of plants, and disk margins at the motors.

    The controller's model and a mismatched plant are linearised at rest in the planned
    configuration at --at; the unconstrained MPC and the stationary Kalman filter of the
    experiment close the loop. A spectral radius >= 1 marks a plant the loop cannot hold.
    """
    from flexlink.experiments import build_experiment
    from flexlink.experiments.robustness import require_ekf, robustness_summary

    try:
        config = load_with_sets(file, sets)
        axes = {"plant.stiffness_factor": _factors(stiffness, "--stiffness"),
                "plant.mass_factor": _factors(mass, "--mass")}  # fmt: skip
        require_ekf(config)  # before anything is built
        summary = robustness_summary(build_experiment(config), at, axes)
    except FlexlinkError as exc:
        fail(str(exc))
    payload = {"experiment": config.name, **summary}

    def human(p: dict) -> None:
        typer.echo(f"{p['experiment']}: spectral radius of the loop with the Kalman filter "
                   f"(and with a perfect state) at t = {p['at_s']} s, plants meshed with "
                   f"{p['elements_per_link']} elements per link")  # fmt: skip
        mass_values = p["values"][1]
        typer.echo("E factor \\ mass " + " ".join(f"{m:>17g}" for m in mass_values))
        for e, row, row_p in zip(p["values"][0], p["spectral_radius"],
                                 p["spectral_radius_perfect_state"], strict=True):  # fmt: skip
            cells = " ".join(f"{r:8.5f}{'!' if r >= 1 else ' '}({rp:6.4f})"
                             for r, rp in zip(row, row_p, strict=True))  # fmt: skip
            typer.echo(f"{e:>16g} {cells}")
        m = p["margins"]
        if not m["stable"]:
            typer.echo("nominal loop unstable: no margins")
            return
        multi = m["multiloop"]
        typer.echo(
            f"disk margin at the motors (both at once): ±{multi['gain_margin_db']:.2f} dB, "
            f"±{multi['phase_margin_deg']:.1f}° (worst at {multi['frequency_Hz']:.1f} Hz)"
        )
        for j, one in enumerate(m["loop_at_a_time"], start=1):
            typer.echo(
                f"  motor {j} alone: ±{one['gain_margin_db']:.2f} dB, "
                f"±{one['phase_margin_deg']:.1f}° (at {one['frequency_Hz']:.1f} Hz)"
            )

    emit(payload, as_json, human)


@bench_app.command("control")
def bench_control(
    repeat: Annotated[int, typer.Option("--repeat", help="Number of runs (median).")] = 3,
    duration: Annotated[float, typer.Option("--duration", help="Simulated s per run.")] = 1.27,
    background: Annotated[
        bool,
        typer.Option(
            "--background/--no-background",
            help="Relinearise in the worker thread (default) or on the loop's thread.",
        ),
    ] = True,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Controller step (measurement to torque) of the paper run, per part, and the bare QP solve;
    where a whole sample's time goes, and the run's simulated seconds per wall second.

    The parts add up to the step: EKF update, putting a new model in force, reference lookup,
    QP vector formation (and the rest of the MPC step), QP solve call, and the relinearisation
    when it runs on the loop's thread (``--no-background``). ``qp_solver`` is the time daqp
    itself reports for the solve (inside ``qp_solve``). A sample's mean wall time is split into
    the measurement, the controller step, the plant, the EKF's prediction and the rest. Target
    of the whole run: 5x real time.
    """

    from flexlink.experiments.runner import build_experiment
    from flexlink.simulation.closed_loop import SAMPLE_PARTS, STEP_PARTS, run_closed_loop

    if repeat < 1 or not duration > 0:
        fail("--repeat must be >= 1 and --duration > 0")
    exp = build_experiment(load_experiment(paper_experiment_path()))
    loop = exp.loop.model_copy(update={"background": background})

    def run(seconds: float):
        return run_closed_loop(
            exp.plant, exp.prediction, exp.trajectory, exp.make_controller(),
            exp.make_estimator(), exp.sensors, loop, duration_s=seconds, seed=exp.config.seed,
        )  # fmt: skip

    run(0.02)  # warm up (compilation)
    names = ("step", *STEP_PARTS, "qp_solver")
    stats: dict[str, list[tuple[float, float]]] = {k: [] for k in names}
    walls, simulated = [], []
    sample_us: dict[str, list[float]] = {k: [] for k in SAMPLE_PARTS}
    for _ in range(repeat):
        result = run(duration)
        for k in SAMPLE_PARTS:
            sample_us[k].append(float(np.mean(result.sample_parts_s[k])) * 1e6)
        simulated.append(len(result.t) * exp.loop.Ts_s)
        series = {"step": result.step_time_s, **result.step_parts_s}
        for k in names:
            v = np.asarray(series[k], dtype=float) * 1e6
            stats[k].append((float(np.nanmedian(v)), float(np.nanpercentile(v, 99))))
        walls.append(result.wall_time_s)
    us = {
        k: {
            "median": statistics.median(m for m, _ in v),
            "p99": statistics.median(p for _, p in v),
        }
        for k, v in stats.items()
    }
    payload = {
        "controller_step_ms_median": us["step"]["median"] * 1e-3,
        "controller_step_ms_p99": us["step"]["p99"] * 1e-3,
        "parts_us": {k: us[k] for k in STEP_PARTS},
        "qp_solver_us": us["qp_solver"],
        "background": background,
        "Ts_ms": exp.loop.Ts_s * 1e3,
        "Hp": exp.config.controller.Hp,
        "Hc": exp.config.controller.Hc,
        "sample_mean_us": {k: statistics.median(v) for k, v in sample_us.items()},
        "run_wall_time_s": statistics.median(walls),
        "simulated_s": statistics.median(simulated),
        "run_sim_s_per_wall_s": statistics.median(simulated) / statistics.median(walls),
        "target_run_sim_s_per_wall_s": 5.0,
        "repeat": repeat,
    }

    def human(m: dict) -> None:
        typer.echo(f"{'part':28s} {'median µs':>10s} {'p99 µs':>10s}")
        rows = [("controller step", us["step"])] + [(k, us[k]) for k in STEP_PARTS]
        rows.append(("  qp_solver (bare daqp)", us["qp_solver"]))
        for k, v in rows:
            typer.echo(f"{k:28s} {v['median']:10.1f} {v['p99']:10.1f}")
        typer.echo(f"{'sample part':28s} {'mean µs':>10s}")
        for k, v in m["sample_mean_us"].items():
            typer.echo(f"{'  ' + k:28s} {v:10.1f}")
        typer.echo(f"{'  whole sample':28s} {sum(m['sample_mean_us'].values()):10.1f}")
        for k in ("background", "Ts_ms", "Hp", "Hc", "run_wall_time_s", "simulated_s",
                  "run_sim_s_per_wall_s", "target_run_sim_s_per_wall_s", "repeat"):  # fmt: skip
            typer.echo(f"{k:28s} {m[k]:.4g}" if isinstance(m[k], float) else f"{k:28s} {m[k]}")

    emit(payload, as_json, human)
    sys.stdout.flush()
