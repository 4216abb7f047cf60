"""Commands that tell what there is: ``list`` (shipped experiments, sweeps, mechanisms,
parameter sets) and ``show`` (an experiment's merged settings after ``base`` and ``--set``, or
with ``--diff`` what it changes from its base)."""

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

__all__ = [
    "SetOption",
    "base_of",
    "list_command",
    "load_with_sets",
    "parse_sets",
    "read_with_sets",
    "settings_diff",
    "show",
]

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
    out: dict[str, Any] = {}
    for item in items or []:
        from flexlink.studies.spec import MAX_NESTING, check_nesting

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


def read_with_sets(file: Path, sets: list[str] | None):
    """As :func:`load_with_sets`, the experiment validated as data only: not built (which
    plans its trajectory and compiles the kinematics on a cold cache), so it takes no time."""
    from flexlink.atomic import check_path
    from flexlink.experiments.config import apply_overrides, read_experiment

    check_path(file, "experiment file")
    config = read_experiment(file)
    overrides = parse_sets(sets)
    return apply_overrides(config, overrides, f"{file} --set") if overrides else config


def _leading_sentence(path: Path) -> str:
    """The first sentence of the comment that opens a TOML file (a shipped sweep's summary)."""
    words: list[str] = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if not line.startswith("#"):
            break
        text = line.lstrip("#").strip()
        if not text or text.startswith("`"):
            break
        words.append(text)
        if text.endswith("."):
            break
    return " ".join(words).removesuffix(".")


def _shipped_sweeps() -> dict[str, str]:
    """The shipped sweep files by name, each with the first sentence of its comment."""
    from importlib import resources

    folder = resources.files("flexlink.studies") / "data"
    return {
        p.name.removesuffix(".toml"): _leading_sentence(Path(str(p)))
        for p in sorted(folder.iterdir(), key=lambda p: p.name)
        if p.name.endswith(".toml")
    }


@app.command("list")
def list_command(
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """The shipped experiments, sweeps, mechanisms and parameter sets, with their descriptions."""
    from flexlink.experiments import shipped_experiments
    from flexlink.experiments.config import read_experiment
    from flexlink.mechanisms import MECHANISMS
    from flexlink.params import available_parameter_sets, load_parameter_set

    mechanisms = {n: (f.__doc__ or "").strip().splitlines()[0] for n, f in MECHANISMS.items()}
    parameter_sets = {n: load_parameter_set(n).description for n in available_parameter_sets()}
    payload = {
        "experiments": {n: read_experiment(n).description for n in shipped_experiments()},
        "sweeps": _shipped_sweeps(),
        "mechanisms": mechanisms,
        "parameter_sets": parameter_sets,
    }

    def human(p: dict[str, Any]) -> None:
        for group, entries in p.items():
            typer.echo(group.replace("_", " ") + ":")
            for name, text in entries.items():
                typer.echo(f"  {name:24s} {text}")

    emit(payload, as_json, human)


def _experiment_file(file: Path) -> Path:
    """The file of an experiment given by path or by a shipped name."""
    from importlib import resources

    from flexlink.experiments import shipped_experiments

    if not file.is_file() and str(file) in shipped_experiments():
        return Path(str(resources.files("flexlink.experiments") / "data" / f"{file}.toml"))
    return file


def base_of(file: Path) -> tuple[str, Any]:
    """The name and the validated settings of what the experiment ``file`` changes.

    That is its ``base`` experiment (a path relative to the file's folder, or a shipped name),
    or, for a file without one, the defaults (``"defaults"``).

    Raises
    ------
    ConfigurationError
        If the file or its base cannot be read or is invalid.
    """
    from flexlink.experiments.config import parse_experiment, read_experiment

    path = _experiment_file(file)
    try:
        base = tomllib.loads(path.read_text(encoding="utf-8")).get("base")
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        base = None  # reading the experiment itself says what is wrong
    config = read_experiment(path)
    if not isinstance(base, str) or not base:
        return "defaults", parse_experiment({"name": config.name}, "defaults")
    beside = path.parent / base
    return base, read_experiment(beside if beside.is_file() else base)


def _flat(document: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in document.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def settings_diff(base: Any, config: Any) -> list[dict[str, Any]]:
    """The settings in which ``config`` differs from ``base``, as ``{key, base, value}`` rows.

    Every default is filled in on both sides; a key that has no effect on one side (a
    circle's radius on a line) is ``None`` there. ``name`` and ``description`` are left out.
    """
    old, new = _flat(experiment_document(base)), _flat(experiment_document(config))
    keys = [k for k in {**old, **new} if k not in ("name", "description")]
    return [{"key": k, "base": old.get(k), "value": new.get(k)}
            for k in keys if old.get(k) != new.get(k)]  # fmt: skip


def _cell(value: Any) -> str:
    return "–" if value is None else json.dumps(value, ensure_ascii=False)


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
    diff: Annotated[
        bool,
        typer.Option(
            "--diff",
            help="Only what the experiment (and --set) changes from its base experiment, or "
            "from the defaults when it has none: key, base value, its value.",
        ),
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """The experiment's settings after base files and --set, every default filled in (TOML)."""
    try:
        config = load_with_sets(file, sets)
        if diff:
            base_name, base = base_of(file)
    except FlexlinkError as exc:
        fail(str(exc))
    if diff:
        rows = settings_diff(base, config)
        payload = {"experiment": config.name, "base": base_name, "changes": rows}

        def human(p: dict[str, Any]) -> None:
            width = max([len("key"), *(len(r["key"]) for r in rows)])
            with_sets = " with --set" if sets else ""
            typer.echo(f"{p['experiment']}{with_sets} against {p['base']}: {len(rows)} change(s)")
            if rows:
                typer.echo(f"{'key':{width}s}  {p['base']:>16s}  {p['experiment']}")
            for r in rows:
                typer.echo(f"{r['key']:{width}s}  {_cell(r['base']):>16s}  {_cell(r['value'])}")

        emit(payload, as_json, human)
        return
    data = experiment_document(config)
    if as_json:
        typer.echo(json.dumps(data))
    else:
        typer.echo(tomli_w.dumps(data), nl=False)
