"""The ``flexlink`` command line: a thin layer over the Python API.

Every command module registers its commands on :data:`app` (or :data:`bench_app`); errors from the
project's own exception base class are printed as one line on stderr with exit code 2, and so is
running out of memory. Options are checked against :mod:`flexlink.cli.limits` before any work.
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Callable
from typing import Any, NoReturn

import numpy as np
import typer
from typer.core import TyperGroup

from flexlink import __version__
from flexlink.errors import EXIT_BAD_INPUT, EXIT_USER_CODE, FlexlinkError, UserCodeError

__all__ = [
    "EXTRAS",
    "TRACEBACK_ENV",
    "FlagHelpGroup",
    "app",
    "bench_app",
    "check_range",
    "emit",
    "fail",
    "main",
    "parse_floats",
    "require_extra",
]


def _flags_without_metavar(params: list[Any]) -> None:
    """Give every boolean flag an empty metavar: help shows ``--force``, not ``--force <bool>``.

    typer 0.29 prints the type of every option in help, flags included.
    """
    for param in params:
        if getattr(param, "is_flag", False) and param.metavar is None:
            param.metavar = ""


class FlagHelpGroup(TyperGroup):
    """The command group of :data:`app`: boolean flags read as flags in every ``--help``.

    Each command (and the group itself) gets its flags' metavar emptied when the group resolves
    it, before its help or usage is formatted; parsing is unchanged.
    """

    def get_command(self, ctx: Any, cmd_name: str) -> Any:
        """Return the command ``cmd_name`` with its flags (and ``--help``) shown as flags."""
        command = super().get_command(ctx, cmd_name)
        if command is not None:
            _flags_without_metavar(command.params)
            help_option = command.get_help_option(ctx)
            if help_option is not None:
                _flags_without_metavar([help_option])
        return command

    def get_params(self, ctx: Any) -> list[Any]:
        """The group's own options, flags shown as flags."""
        params = super().get_params(ctx)
        _flags_without_metavar(params)
        return params

    def _main_shell_completion(
        self, ctx_args: Any, prog_name: str, complete_var: str | None = None
    ) -> None:
        """Answer the shell's completion request; a malformed one offers nothing."""
        from flexlink.cli.completion import quiet_completion

        # super() with its arguments: a bare super() does not work inside a lambda
        quiet_completion(
            lambda: super(FlagHelpGroup, self)._main_shell_completion(
                ctx_args, prog_name, complete_var
            )
        )

    def main(self, *args: Any, standalone_mode: bool = True, **kwargs: Any) -> Any:
        """Run the command line, usage errors as one ``error:`` line on stderr with exit code 2.

        A usage error (an unknown option, a value of the wrong type, a missing argument) then
        reads like every other error of the commands instead of typer's framed panel.
        """
        if not standalone_mode:
            return super().main(*args, standalone_mode=False, **kwargs)
        try:
            code = super().main(*args, standalone_mode=False, **kwargs)
        except typer.TyperException as exc:  # typer's usage errors (its vendored click's)
            if type(exc).__name__ != "NoArgsIsHelpError":  # help was printed: nothing to add
                ctx = getattr(exc, "ctx", None)
                where = f" (see: {ctx.command_path} --help)" if ctx is not None else ""
                message = " ".join(str(exc.format_message()).split())
                typer.echo(f"error: {message}{where}", err=True)
            sys.exit(exc.exit_code)
        except typer.Abort:
            typer.echo("error: aborted", err=True)
            sys.exit(1)
        sys.exit(code if isinstance(code, int) else 0)


app = typer.Typer(
    cls=FlagHelpGroup,
    name="flexlink",
    help="Model, simulate and control flexible-link manipulators.",
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
)
bench_app = typer.Typer(
    cls=FlagHelpGroup,
    help="Benchmarks that print measured figures (medians of repeated runs).",
)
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


def fail(message: str) -> NoReturn:
    """Print ``message`` as one line on stderr and exit with code 2."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code=2)


def parse_floats(
    text: str | None,
    option: str,
    count: int | None = None,
    max_abs: float | None = None,
    unit: str = "",
) -> list[float] | None:
    """Parse a comma-separated list of numbers given to ``option``; ``None`` passes through.

    Parameters
    ----------
    text
        The option's text.
    option
        The option's name, for the message.
    count
        The number of values required (any number when ``None``).
    max_abs
        The largest magnitude accepted for each value (finite values are always required).
    unit
        The unit of the values, for the message.

    Returns
    -------
    list of float or None
        The values.
    """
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
    if max_abs is not None and any(abs(v) > max_abs for v in values):
        fail(f"{option} values must lie between {-max_abs:g} and {max_abs:g}{unit}, got {text!r}")
    return values


def check_range(
    value: float,
    option: str,
    low: float | None = None,
    high: float | None = None,
    unit: str = "",
    low_inclusive: bool = True,
) -> float:
    """Return ``value`` if it is finite and within ``[low, high]``; otherwise fail (exit 2).

    Parameters
    ----------
    value
        The value given.
    option
        The option's name, for the message.
    low, high
        The bounds (``None``: unbounded on that side).
    unit
        The unit, appended to the numbers of the message (e.g. ``" s"``).
    low_inclusive
        Whether ``low`` itself is valid (``False``: the value must exceed it).

    Returns
    -------
    float
        ``value``.
    """
    above = low is None or (value >= low if low_inclusive else value > low)
    if math.isfinite(value) and above and (high is None or value <= high):
        return value
    if low is not None and high is not None:
        valid = f"between {low:g}{unit} and {high:g}{unit}"
        if not low_inclusive:
            valid = f"> {low:g}{unit} and <= {high:g}{unit}"
    elif low is not None:
        valid = f"{'>=' if low_inclusive else '>'} {low:g}{unit}"
    elif high is not None:
        valid = f"<= {high:g}{unit}"
    else:
        valid = "finite"
    fail(f"{option} must be {valid}, got {value:g}")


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


EXTRAS: dict[str, tuple[str, ...]] = {"studies": ("dask", "distributed", "pyarrow", "optuna")}
"""The optional extras of flexlink and the modules each installs (``pip install flexlink[X]``)."""


def _extra_message(extra: str, what: str, missing: list[str]) -> str:
    return (
        f"{what} needs the {extra} extra ({', '.join(EXTRAS[extra])}); not installed here: "
        f"{', '.join(missing)}. Install it with: pip install 'flexlink[{extra}]'"
    )


def require_extra(extra: str, what: str) -> None:
    """Fail in one line (exit code 2) unless the modules of ``extra`` can be imported.

    Parameters
    ----------
    extra
        A key of :data:`EXTRAS`.
    what
        What needs them, for the message (``"flexlink sweep"``).
    """
    import importlib.util

    missing = []
    for module in EXTRAS[extra]:
        try:
            found = importlib.util.find_spec(module) is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            missing.append(module)
    if missing:
        fail(_extra_message(extra, what, missing))


def _missing_extra(exc: ModuleNotFoundError) -> str | None:
    """The one-line message for a module of an extra that is not installed, else ``None``."""
    top = (exc.name or "").partition(".")[0]
    for extra, modules in EXTRAS.items():
        if top in modules:
            return _extra_message(extra, "this command", [top])
    return None


TRACEBACK_ENV = "FLEXLINK_TRACEBACK"
"""Environment variable: when set (to anything but empty), an internal error shows its traceback."""


def main() -> None:
    """Entry point of the ``flexlink`` script.

    Bad input (any :class:`~flexlink.errors.FlexlinkError`) and running out of memory are one
    ``error:`` line with exit code 2, a failing user-supplied controller or estimator
    (:class:`~flexlink.errors.UserCodeError`) one line with exit code 5; SIGINT or SIGTERM one
    line with exit code 130 or 143 (the codes: :mod:`flexlink.errors`). A module of an extra
    that is not installed (:data:`EXTRAS`) is one line naming the extra, exit code 2.
    Any other exception is a bug in flexlink: one line naming it, exit code 1, and its traceback
    only when ``FLEXLINK_TRACEBACK`` is set.
    """
    from flexlink.cli import commands  # noqa: F401  (registers the commands)
    from flexlink.interrupts import Interrupted, InterruptGuard

    try:
        with InterruptGuard():
            app()
    except Interrupted as exc:
        typer.echo(f"error: interrupted by {exc.signal_name}", err=True)
        sys.exit(exc.exit_code)
    except UserCodeError as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(EXIT_USER_CODE)
    except FlexlinkError as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(EXIT_BAD_INPUT)
    except ModuleNotFoundError as exc:
        message = _missing_extra(exc)
        if message is None or os.environ.get(TRACEBACK_ENV):
            _internal_error(exc)
        typer.echo(f"error: {message}", err=True)
        sys.exit(EXIT_BAD_INPUT)
    except MemoryError:
        typer.echo(
            "error: out of memory; choose a smaller mesh (--elements), a shorter duration or a "
            "longer sample period",
            err=True,
        )
        sys.exit(2)
    except Exception as exc:
        _internal_error(exc)


def _internal_error(exc: Exception) -> NoReturn:
    """A bug in flexlink: one line naming ``exc``, exit code 1; its traceback with
    ``FLEXLINK_TRACEBACK`` set."""
    if os.environ.get(TRACEBACK_ENV):
        raise exc
    text = " ".join(str(exc).split()) or "(no message)"
    typer.echo(
        f"error: internal error {type(exc).__name__}: {text} (a bug in flexlink; set "
        f"{TRACEBACK_ENV}=1 to see the traceback)",
        err=True,
    )
    sys.exit(1)
