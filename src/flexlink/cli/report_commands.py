"""The ``report`` command: the self-contained interactive HTML report of a run directory."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flexlink.cli import app, fail
from flexlink.errors import FlexlinkError

__all__ = ["report"]


@app.command()
def report(
    run_dir: Annotated[
        Path, typer.Argument(help="Run directory written by `flexlink run`/`paper` (run.nc).")
    ],
    out: Annotated[
        Path | None,
        typer.Option("--out", help="Report file (default: DIR/report.html)."),
    ] = None,
) -> None:
    """Write one self-contained HTML file with settings, metrics and interactive plots."""
    from flexlink.results.report import build_report

    try:
        path = build_report(run_dir, out)
    except FlexlinkError as exc:
        fail(str(exc))
    typer.echo(f"report written to {path}")
