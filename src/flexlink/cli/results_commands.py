"""Commands that look at written results: ``animate`` and ``compare``.

Both read result directories written by ``flexlink run`` / ``flexlink paper`` (``run.nc`` and
``metrics.json``). Errors are one line on stderr with exit code 2; the output file is checked
before any work, an existing one is not overwritten without ``--force``, and files are written
atomically. ``compare`` writes its overlay figure only when ``--out`` is given.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from flexlink.atomic import check_writable_file
from flexlink.cli import app, check_range, emit, fail
from flexlink.cli.completion import complete_run_dir
from flexlink.cli.limits import MAX_ANIMATION_FRAMES, MAX_FPS, MAX_SCALE
from flexlink.errors import FlexlinkError

__all__ = ["DEFAULT_ANIMATION", "animate", "compare"]

DEFAULT_ANIMATION = "animation.gif"
"""File name of the animation inside the result directory when ``--out`` is not given."""


_AGAINST = {
    "joint_error_max_deg": "vs plan",
    "joint_error_rms_deg": "vs plan",
    "joint_tracking_error_max_deg": "vs crank reference",
    "joint_tracking_error_rms_deg": "vs crank reference",
    "cartesian_error_max_mm": "vs plan",
    "cartesian_error_rms_mm": "vs plan",
}
"""What an error metric of the comparison table is measured against."""


def _labelled(name: str) -> str:
    """A row name of the comparison table with what it is measured against, where it says."""
    base = name.removeprefix("worst over the sweep: ").split("[")[0]
    against = _AGAINST.get(base)
    return f"{name} ({against})" if against else name


@app.command()
def animate(
    run_dir: Annotated[
        Path,
        typer.Argument(
            help="Result directory (run.nc, metrics.json).", autocompletion=complete_run_dir
        ),
    ],
    scale: Annotated[
        float,
        typer.Option(
            "--scale",
            help=f"Magnification of the elastic deflection (> 0, at most {MAX_SCALE:g}; 1: true).",
        ),
    ] = 50.0,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Animation file, .gif or .mp4 (default: DIR/animation.gif)."),
    ] = None,
    fps: Annotated[
        int, typer.Option("--fps", min=1, max=MAX_FPS, help="Frames per second of the file (1/s).")
    ] = 25,
    every: Annotated[
        int,
        typer.Option(
            "--every",
            min=1,
            max=10**9,  # beyond any run's sample count; keeps the frame arithmetic in int64
            help=f"Draw every N-th recorded sample (at most {MAX_ANIMATION_FRAMES} frames).",
        ),
    ] = 10,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing file.")] = False,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print the file and frame count as one JSON object.")
    ] = False,
) -> None:
    """Animate a run: the mechanism along the path, elastic deflection magnified --scale times."""
    from flexlink.plotting.animation import (
        ANIMATION_FORMATS,
        animate_run,
        check_animation_target,
    )
    from flexlink.results.compare import check_result_dir, load_run, plant_model

    check_range(scale, "--scale", 0.0, MAX_SCALE, low_inclusive=False)
    try:
        check_result_dir(run_dir)
        target = out if out is not None else run_dir / DEFAULT_ANIMATION
        field = "--out" if out is not None else "the animation file"
        check_writable_file(target, field, force, ANIMATION_FORMATS)
        check_animation_target(target)
        run = load_run(run_dir)
        n_samples = run.dataset.sizes.get("time", 0)
        if math.ceil(n_samples / every) > MAX_ANIMATION_FRAMES:
            fail(
                f"--every {every} draws {math.ceil(n_samples / every)} frames of the "
                f"{n_samples} recorded samples, more than {MAX_ANIMATION_FRAMES}: give "
                f"--every >= {math.ceil(n_samples / MAX_ANIMATION_FRAMES)}"
            )
        frames = animate_run(run.dataset, plant_model(run), target, scale=scale, fps=fps,
                             every=every)  # fmt: skip
    except FlexlinkError as exc:
        fail(str(exc))
    payload = {"file": str(target), "frames": frames, "scale": scale, "fps": fps, "every": every}
    emit(payload, as_json, lambda p: typer.echo(f"wrote {p['file']} ({p['frames']} frames)"))


@app.command()
def compare(
    run_dirs: Annotated[
        list[Path],
        typer.Argument(
            help="Two or more result directories (run.nc, metrics.json), or sweep directories "
            "of cases with a nominal one (flexlink sweep robustness-set): their nominal run, "
            "and their worst over the cases.",
            autocompletion=complete_run_dir,
        ),
    ],
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            metavar="FILE.png",
            help="Also write an overlay figure of the joint, end-effector and elastic errors "
            "(PNG; its directory is created if missing). Without it nothing is written.",
        ),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing figure.")] = False,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print the metrics side by side as one JSON object.")
    ] = False,
) -> None:
    """Metrics of several runs side by side; with --out, an overlay figure of their errors.

    A sweep directory stands for its nominal run, with rows for the sweep's lost runs and the
    worst value of every metric over its cases.
    """
    from flexlink.results.compare import (
        add_rows,
        check_result_dir,
        compare_metrics,
        format_value,
        load_runs,
    )
    from flexlink.studies.compare import is_sweep_dir, sweep_column

    if len(run_dirs) < 2:
        fail(f"compare needs at least two result directories, got {len(run_dirs)}")
    try:
        sweeps = [is_sweep_dir(d) for d in run_dirs]
        for d, sweep in zip(run_dirs, sweeps, strict=True):
            if not sweep:
                check_result_dir(d)
        if out is not None:
            check_writable_file(out, "--out", force, (".png",))
        columns = [sweep_column(d) if sweep else None
                   for d, sweep in zip(run_dirs, sweeps, strict=True)]  # fmt: skip
        runs = load_runs([c.run_dir if c else d for c, d in zip(columns, run_dirs, strict=True)])
        table = compare_metrics(runs, labels=[d.name or str(d) for d in run_dirs])
        names = list(table["metrics"])
        extra = [c.rows(names) if c else {} for c in columns]
        add_rows(table, extra)
        if out is not None:
            from flexlink.plotting.compare import save_comparison

            save_comparison(runs, out, [r["label"] for r in table["runs"]], worst=extra)
    except FlexlinkError as exc:
        fail(str(exc))
    payload = {**table, "figure": None if out is None else str(out)}

    def human(p: dict[str, Any]) -> None:
        console = Console()
        if not console.is_terminal:
            console = Console(width=max(100, 40 + 16 * len(p["runs"])))
        grid = Table(title="metrics (true plant)")
        grid.add_column("metric", style="bold", no_wrap=True)
        for r in p["runs"]:
            grid.add_column(r["label"], justify="right")
        verdicts = [str(r["health"] or ("complete" if r["completed"] else "incomplete"))
                    for r in p["runs"]]  # fmt: skip
        grid.add_row("verdict", *verdicts)
        for name, values in p["metrics"].items():
            grid.add_row(_labelled(name), *(format_value(v) for v in values))
        console.print(grid)
        if p["figure"] is not None:
            typer.echo(f"overlay figure: {p['figure']}")

    emit(payload, as_json, human)
