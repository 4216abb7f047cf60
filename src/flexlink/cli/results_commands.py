"""Commands that look at written results: ``animate`` and ``compare`` (issue 5, points 2 and 3).

Both read result directories written by ``flexlink run`` / ``flexlink paper`` (``run.nc`` and
``metrics.json``). Errors are one line on stderr with exit code 2; an existing output file is not
overwritten without ``--force``; files are written atomically.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from flexlink.cli import app, emit, fail
from flexlink.errors import FlexlinkError

__all__ = ["animate", "compare"]

DEFAULT_ANIMATION = "animation.gif"
"""File name of the animation inside the result directory when ``--out`` is not given."""
DEFAULT_COMPARISON = Path("flexlink-compare.png")
"""The overlay figure of ``compare`` when ``--out`` is not given (in the current directory)."""


def _check_target(out: Path, force: bool, suffixes: tuple[str, ...]) -> None:
    """Fail (exit 2) unless ``out`` can be written: known suffix, existing parent, --force."""
    if out.suffix.lower() not in suffixes:
        fail(f"--out {str(out)!r} must end in {' or '.join(suffixes)}")
    if out.is_dir():
        fail(f"--out {str(out)!r} is a directory; give a file name")
    if not out.parent.is_dir():
        fail(f"the directory of --out {str(out)!r} does not exist")
    if out.exists() and not force:
        fail(f"{str(out)!r} already exists; pass --force to overwrite")


@app.command()
def animate(
    run_dir: Annotated[Path, typer.Argument(help="Result directory (run.nc, metrics.json).")],
    scale: Annotated[
        float, typer.Option("--scale", help="Magnification of the elastic deflection (1: true).")
    ] = 50.0,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Animation file, .gif or .mp4 (default: DIR/animation.gif)."),
    ] = None,
    fps: Annotated[int, typer.Option("--fps", help="Frames per second of the file (1/s).")] = 25,
    every: Annotated[
        int, typer.Option("--every", help="Draw every N-th recorded sample (samples).")
    ] = 10,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing file.")] = False,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print the file and frame count as one JSON object.")
    ] = False,
) -> None:
    """Animate a run: the mechanism along the path, elastic deflection magnified --scale times."""
    from flexlink.plotting.animation import animate_run, check_animation_target
    from flexlink.results.compare import check_result_dir, load_run, plant_model

    if not (math.isfinite(scale) and scale > 0):
        fail(f"--scale must be a finite number > 0, got {scale}")
    if fps < 1:
        fail(f"--fps must be >= 1, got {fps}")
    if every < 1:
        fail(f"--every must be >= 1 sample, got {every}")
    try:
        check_result_dir(run_dir)
        target = out if out is not None else run_dir / DEFAULT_ANIMATION
        _check_target(target, force, (".gif", ".mp4"))
        check_animation_target(target)
        run = load_run(run_dir)
        frames = animate_run(run.dataset, plant_model(run), target, scale=scale, fps=fps,
                             every=every)  # fmt: skip
    except FlexlinkError as exc:
        fail(str(exc))
    payload = {"file": str(target), "frames": frames, "scale": scale, "fps": fps, "every": every}
    emit(payload, as_json, lambda p: typer.echo(f"wrote {p['file']} ({p['frames']} frames)"))


@app.command()
def compare(
    run_dirs: Annotated[
        list[Path], typer.Argument(help="Two or more result directories (run.nc, metrics.json).")
    ],
    out: Annotated[
        Path,
        typer.Option("--out", help="Overlay figure, .png (joint, end-effector, elastic errors)."),
    ] = DEFAULT_COMPARISON,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing figure.")] = False,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print the metrics side by side as one JSON object.")
    ] = False,
) -> None:
    """Metrics of several runs side by side, and an overlay figure of their errors."""
    from flexlink.plotting.compare import save_comparison
    from flexlink.results.compare import check_result_dir, compare_metrics, format_value, load_runs

    if len(run_dirs) < 2:
        fail(f"compare needs at least two result directories, got {len(run_dirs)}")
    try:
        for d in run_dirs:
            check_result_dir(d)
        _check_target(out, force, (".png",))
        runs = load_runs(run_dirs)
        table = compare_metrics(runs)
        save_comparison(runs, out, [r["label"] for r in table["runs"]])
    except FlexlinkError as exc:
        fail(str(exc))
    payload = {**table, "figure": str(out)}

    def human(p: dict[str, Any]) -> None:
        console = Console()
        if not console.is_terminal:
            console = Console(width=max(100, 40 + 16 * len(p["runs"])))
        grid = Table(title="metrics (true plant)")
        grid.add_column("metric", style="bold")
        for r in p["runs"]:
            grid.add_column(r["label"], justify="right")
        for name, values in p["metrics"].items():
            grid.add_row(name, *(format_value(v) for v in values))
        console.print(grid)
        typer.echo(f"overlay figure: {p['figure']}")

    emit(payload, as_json, human)
