"""Commands that tell what there is: ``list`` (shipped experiments, mechanisms, parameter sets)
and ``show`` (an experiment's merged settings after ``base`` and ``--set``)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Annotated, Any

import tomli_w
import typer

from flexlink.cli import app, emit, fail
from flexlink.cli.completion import complete_experiment
from flexlink.errors import ConfigurationError, FlexlinkError
from flexlink.experiments.config import experiment_document

__all__ = ["SetOption", "list_command", "parse_sets", "show"]

SetOption = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        metavar="KEY=VALUE",
        help="Override a key of the experiment, e.g. --set plant.mass_factor=1.1 (a TOML value; "
        "text without quotes is a string); repeatable.",
    ),
]


def parse_sets(items: list[str] | None) -> dict[str, Any]:
    """``["a.b=1.5", "c=x"]`` as ``{"a.b": 1.5, "c": "x"}``: values read as TOML, else text.

    Raises
    ------
    ConfigurationError
        If an item has no ``=`` or no key, or its value nests arrays or tables too deeply.
    """
    from flexlink.studies.spec import MAX_NESTING, check_nesting

    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigurationError(f"--set {item!r}: expected KEY=VALUE, e.g. seed=3")
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()
        except RecursionError:
            raise ConfigurationError(
                f"--set {key}: arrays or tables nest too deeply to read; at most {MAX_NESTING} "
                "levels are valid"
            ) from None
        out[key] = check_nesting(value, f"--set {key}")
    return out


def load_with_sets(file: Path, sets: list[str] | None):
    """The validated experiment of ``file`` with the ``--set`` overrides applied.

    ``file`` is checked first (:func:`flexlink.atomic.check_path`): a name or path longer than
    the operating system accepts is one error naming the experiment file.
    """
    from flexlink.atomic import check_path
    from flexlink.experiments import load_experiment, with_overrides

    check_path(file, "experiment file")
    config = load_experiment(file)
    overrides = parse_sets(sets)
    return with_overrides(config, overrides, f"{file} --set") if overrides else config


@app.command("list")
def list_command(
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """The shipped experiments, mechanisms and parameter sets, with their descriptions."""
    from flexlink.experiments import load_experiment, shipped_experiments
    from flexlink.mechanisms import MECHANISMS
    from flexlink.params import available_parameter_sets, load_parameter_set

    mechanisms = {n: (f.__doc__ or "").strip().splitlines()[0] for n, f in MECHANISMS.items()}
    parameter_sets = {n: load_parameter_set(n).description for n in available_parameter_sets()}
    payload = {
        "experiments": {n: load_experiment(n).description for n in shipped_experiments()},
        "mechanisms": mechanisms,
        "parameter_sets": parameter_sets,
    }

    def human(p: dict[str, Any]) -> None:
        for group, entries in p.items():
            typer.echo(group.replace("_", " ") + ":")
            for name, text in entries.items():
                typer.echo(f"  {name:24s} {text}")

    emit(payload, as_json, human)


@app.command()
def show(
    file: Annotated[
        Path,
        typer.Argument(
            help="Experiment TOML file, or the name of a shipped experiment.",
            autocompletion=complete_experiment,
        ),
    ],
    sets: SetOption = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """The experiment's settings after base files and --set, every default filled in (TOML)."""
    try:
        config = load_with_sets(file, sets)
    except FlexlinkError as exc:
        fail(str(exc))
    data = experiment_document(config)
    if as_json:
        typer.echo(json.dumps(data))
    else:
        typer.echo(tomli_w.dumps(data), nl=False)
