"""The ``report`` command: the self-contained interactive HTML report of a run directory."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flexlink.cli import app, fail
from flexlink.cli.completion import complete_run_dir
from flexlink.errors import FlexlinkError

__all__ = ["report"]


@app.command()
def report(
    run_dir: Annotated[
        Path,
        typer.Argument(
            help="Run directory written by `flexlink run`/`paper` (run.nc).",
            autocompletion=complete_run_dir,
        ),
    ],
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            metavar="FILE.html",
            help="Report file (default: DIR/report.html); its directory is created if missing.",
        ),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing report.")] = False,
) -> None:
    """Write one self-contained HTML file with settings, metrics and interactive plots."""
    from flexlink.atomic import check_writable_file
    from flexlink.results.manifest import check_finished
    from flexlink.results.report import REPORT_FILE, REPORT_SUFFIXES, build_report, check_run_dir

    try:
        check_finished(run_dir)  # a killed run first: its run.nc may be missing
        check_run_dir(run_dir)
        target = out if out is not None else run_dir / REPORT_FILE
        field = "--out" if out is not None else "the report"
        check_writable_file(target, field, force, REPORT_SUFFIXES)
        path = build_report(run_dir, target, force=force)
    except FlexlinkError as exc:
        fail(str(exc))
    typer.echo(f"report written to {path}")
