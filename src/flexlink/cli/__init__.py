"""The ``flexlink`` command line: a thin layer over the Python API.

Every command module registers its commands on :data:`app` (or :data:`bench_app`); errors from the
project's own exception base class are printed as one line on stderr with exit code 2.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from typing import Any

import numpy as np
import typer

from flexlink import __version__
from flexlink.errors import FlexlinkError

__all__ = ["app", "bench_app", "emit", "fail", "main", "parse_floats"]

app = typer.Typer(
    name="flexlink",
    help="Model, simulate and control flexible-link manipulators.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
bench_app = typer.Typer(help="Benchmarks that print measured figures (medians of repeated runs).")
app.add_typer(bench_app, name="bench")


def _version(value: bool) -> None:
    if value:
        typer.echo(f"flexlink {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Model, simulate and control flexible-link manipulators."""


def fail(message: str) -> None:
    """Print ``message`` as one line on stderr and exit with code 2."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code=2)


def parse_floats(text: str | None, option: str, count: int | None = None) -> list[float] | None:
    """Parse a comma-separated list of numbers given to ``option``; ``None`` passes through."""
    if text is None:
        return None
    try:
        values = [float(v) for v in text.split(",") if v.strip() != ""]
    except ValueError:
        fail(f"{option} must be comma-separated numbers, got {text!r}")
    if count is not None and len(values) != count:
        fail(f"{option} needs {count} comma-separated value(s), got {len(values)}: {text!r}")
    if not all(np.isfinite(values)):
        fail(f"{option} values must be finite, got {text!r}")
    return values


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    return value


def emit(payload: dict[str, Any], as_json: bool, human: Callable[[dict[str, Any]], None]) -> None:
    """Print ``payload`` as one JSON object (``as_json``) or through the ``human`` formatter."""
    payload = _plain(payload)
    if as_json:
        typer.echo(json.dumps(payload))
    else:
        human(payload)


def main() -> None:
    """Entry point of the ``flexlink`` script."""
    from flexlink.cli import commands  # noqa: F401  (registers the commands)

    try:
        app()
    except FlexlinkError as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(2)
