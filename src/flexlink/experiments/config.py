"""Experiments as data: a TOML file names every part of a closed-loop run; validated by pydantic.

Every error names the file, the key path and what would be valid, and is raised before anything
runs: this module validates the data; :func:`flexlink.experiments.load_experiment` and
:func:`~flexlink.experiments.with_overrides` also build the experiment once, which checks the
trajectory and the gauge names.

A file may start from another one: ``base = "paper"`` (a shipped name, or a path relative to the
file) takes every value of that file, and the tables and keys of this file replace or extend
them key by key. The shipped variants of the paper experiment are written this way. A relative
``parameter_set`` path resolves against the file that names it.

Every key is honoured or rejected: a key that has no effect with the other settings (a circle's
radius on a line, ``duration_s`` with the time-jerk planner, ``terminal_factor`` without a
terminal cost, a key of another controller ``kind``, …) is an error when given, and is dropped
when only inherited from a ``base``. The ``[controller]`` and ``[estimator]`` tables and their
kinds are in :mod:`flexlink.experiments.kinds`.
"""

from __future__ import annotations

import os
import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

from pydantic import Field, ValidationError, model_validator

from flexlink.errors import ConfigurationError
from flexlink.experiments.kinds import (
    CONTROLLERS,
    ESTIMATORS,
    ControllerTable,
    EKFEstimator,
    EstimatorTable,
    Kinds,
    MPCController,
)
from flexlink.experiments.tables import Condition, Table
from flexlink.settings import Settings
from flexlink.simulation.conditions import Disturbance, InitialOffset, MotorGain
from flexlink.simulation.loop_settings import PlantIntegration
from flexlink.simulation.sensors import SensorSettings

__all__ = [
    "ExperimentConfig",
    "apply_overrides",
    "check_config",
    "experiment_document",
    "experiment_keys_in_effect",
    "paper_experiment_path",
    "parse_experiment",
    "read_experiment",
    "shipped_experiments",
]

_Positive = Annotated[float, Field(gt=0.0)]
_Fraction = Annotated[float, Field(ge=0.0, le=1.0)]
# a rig differs from its drawing by per cent, not by three orders of magnitude: beyond, it is
# another machine (and at 1e300 the model's matrices overflow)
_Factor = Annotated[float, Field(ge=1e-3, le=1e3)]
_DampingFactor = Annotated[float, Field(ge=0.0, le=1e3)]


def experiment_document(config: ExperimentConfig) -> dict[str, Any]:
    """Every setting of ``config`` as a plain document that validates back to it (as a file).

    Defaults are filled in; keys that have no effect with the other settings are left out.
    """
    return experiment_keys_in_effect(config.model_dump(mode="json", exclude_none=True))


def experiment_keys_in_effect(document: dict[str, Any]) -> dict[str, Any]:
    """``document`` without the keys that have no effect with its other values (e.g. stored
    settings, which hold every key)."""
    return _drop_inherited_ignored(document, {})


def _drop_inherited_ignored(merged: dict, own: dict) -> dict:
    """``merged`` without the keys inherited from a base file that have no effect in it: those
    of another ``kind`` of its table, and those that other keys of their table switch off."""
    out = dict(merged)
    for table, section in _TABLES.items():
        if not isinstance(out.get(table), dict):
            continue
        values = out[table]
        mine = own.get(table) if isinstance(own.get(table), dict) else {}
        if isinstance(section, Kinds):
            section = section.member(values)
            if section is None:  # an invalid kind: validation reports it
                continue
            values = {k: v for k, v in values.items() if k in section.model_fields or k in mine}
        out[table] = section.keys_in_effect(values, mine)
    return out


class ModelSection(Table):
    """A mechanism model: builder name, parameter set, mesh, and changes to the parameter set.

    The factors and errors model what a real rig differs by from its drawing; each applies to
    the model of its own table only (``[plant]`` or ``[prediction_model]``).
    """

    mechanism: Literal["five-bar"] = "five-bar"
    parameter_set: str = "paper-5r"
    elements_per_link: int = Field(2, ge=1, le=16)
    stiffness_factor: _Factor = 1.0  # × Young's modulus
    mass_factor: _Factor = 1.0  # × mass per unit length of the links
    rayleigh_alpha_factor: _DampingFactor = 1.0  # × Rayleigh α (mass-proportional)
    rayleigh_beta_factor: _DampingFactor = 1.0  # × Rayleigh β (stiffness-proportional)
    link_length_errors_m: list[float] = Field(default_factory=list)  # + each link length, m
    # per motor; 1 kg m² is a hub of a metre's radius, 100 × the links' own inertia
    rotor_inertia_kg_m2: list[Annotated[float, Field(ge=0.0, le=1.0)]] | None = None
    payload_kg: float = Field(0.0, ge=0.0, le=100.0)  # a point mass; 100 × the links' mass
    payload_node: str = ""  # a moving joint or inner node ("L2.n1"); default: the end-effector

    conditional_keys: ClassVar[Mapping[str, Condition]] = {
        "payload_node": ("payload_kg", lambda v: v > 0, "payload_kg > 0")
    }


class PlantSection(MotorGain, ModelSection):
    """The simulated plant: a model, and how the motors turn commands into torques
    (:class:`~flexlink.simulation.conditions.MotorGain`)."""


DisturbanceSection = Disturbance
"""The ``[disturbance]`` table: the plant conditions' own declaration,
:class:`~flexlink.simulation.conditions.Disturbance`."""

InitialSection = InitialOffset
"""The ``[initial]`` table: :class:`~flexlink.simulation.conditions.InitialOffset`."""


class TrajectorySection(Table):
    """The Cartesian task and its planner."""

    path: Literal["circle", "line", "polyline"] = "circle"
    center_m: list[float] = Field(
        default_factory=lambda: [0.150, 0.510], min_length=2, max_length=2
    )
    radius_m: float = Field(0.10, gt=0.0)
    start_angle_deg: float = Field(0.0, ge=-360.0, le=360.0)  # one turn either way
    direction: Literal[1, -1] = 1
    points_m: list[list[float]] = Field(default_factory=list)
    primitive: Literal["quintic", "cubic", "polynomial"] = "quintic"
    n_via: int = Field(31, ge=2, le=200)  # beyond ~200 planning takes minutes
    # the planner's weights: their ratio sets the motion's duration (5e-6: ≈ 1 s); beyond
    # [1e-9, 1e9] its least-squares fits are singular (k_jerk = 1e300)
    k_time: float = Field(1.0, ge=1e-9, le=1e9)
    k_jerk: float = Field(5e-6, ge=1e-9, le=1e9)
    # of the polynomial time law only: 10 ms (10 samples at 1 kHz) to 10 min
    duration_s: float = Field(1.0, ge=0.01, le=600.0)
    # the structure's modes: 15 Hz to kHz (0.1 Hz .. 10 kHz)
    vibration_modes_Hz: list[Annotated[float, Field(ge=0.1, le=1e4)]] = Field(default_factory=list)
    vibration_damping_ratio: float = Field(0.01, ge=0.0, lt=1.0)  # of those modes
    k_vibration: float = Field(0.0, ge=0.0)  # per rad² of residual vibration (0: off)

    conditional_keys: ClassVar[Mapping[str, Condition]] = {
        **{
            key: ("path", lambda v: v == "circle", 'path = "circle"')
            for key in ("center_m", "radius_m", "start_angle_deg", "direction")
        },
        "points_m": ("path", lambda v: v in ("line", "polyline"), 'path = "line" or "polyline"'),
        "vibration_modes_Hz": ("k_vibration", lambda v: v > 0, "k_vibration > 0"),
        "vibration_damping_ratio": ("k_vibration", lambda v: v > 0, "k_vibration > 0"),
        "duration_s": (
            "primitive",
            lambda v: v == "polynomial",
            'primitive = "polynomial" (the time-jerk planners choose the duration from k_time '
            "and k_jerk)",
        ),
    }

    @model_validator(mode="after")
    def _points(self) -> TrajectorySection:
        if self.path == "line" and len(self.points_m) != 2:
            raise ValueError("a line needs points_m with exactly 2 points [[x, y], [x, y]]")
        if self.path == "polyline" and len(self.points_m) < 2:
            raise ValueError("a polyline needs points_m with at least 2 points")
        if any(len(p) != 2 for p in self.points_m):
            raise ValueError("every entry of points_m must be a point [x, y] in metres")
        if self.k_vibration > 0 and not self.vibration_modes_Hz:
            raise ValueError(
                "k_vibration > 0 needs vibration_modes_Hz: the modes to leave at rest, e.g. "
                "[15.5, 18.0] (`flexlink modes`)"
            )
        if self.k_vibration > 0 and self.primitive == "polynomial":
            raise ValueError('k_vibration needs primitive = "quintic" or "cubic"')
        return self


SensorSection = SensorSettings
"""The ``[sensors]`` table: the sensors' own declaration,
:class:`~flexlink.simulation.sensors.SensorSettings`."""


SimulationSection = PlantIntegration
"""The ``[simulation]`` table: the loop's own declaration,
:class:`~flexlink.simulation.loop_settings.PlantIntegration`."""


class LimitsSection(Table):
    """What a completed run must achieve to be healthy; ``false`` switches a check off.

    A completed run that breaks one is reported ``unhealthy`` (``flexlink run`` exits with 3).
    Each limit bounds the metric of its name (:data:`flexlink.results.health.LIMITS`): the
    joint error against the plan, or against the crank reference, the end-effector error, the
    residual vibration, the saturated share of the samples and the failed QP solves. The
    estimator's consistency is a verdict of its own (a warning) unless
    ``require_consistent_estimator``.
    """

    joint_error_max_deg: _Positive | Literal[False] = 0.12  # against the plan: the paper's bound
    joint_tracking_error_max_deg: _Positive | Literal[False] = False  # against the reference
    cartesian_error_max_mm: _Positive | Literal[False] = 1.5
    residual_vibration_max_mm: _Positive | Literal[False] = False
    saturated_fraction_max: _Fraction | Literal[False] = 0.05
    qp_failures_max: Annotated[int, Field(ge=0)] | Literal[False] = 0
    require_consistent_estimator: bool = False
    # the consistency test (flexlink.results.consistency): its band's probability, and the
    # filter's start-up transient left out
    nis_probability: float = Field(0.95, ge=0.5, le=0.9999)
    nis_from_s: float = Field(0.05, ge=0.0, le=3600.0)

    @model_validator(mode="before")
    @classmethod
    def _removed_keys(cls, data: Any) -> Any:
        if isinstance(data, Mapping) and "nis_band" in data:
            raise ValueError(
                "nis_band was removed: the estimator's consistency is its own verdict "
                "(estimator_consistent, a test that allows for correlated innovations); "
                "set require_consistent_estimator = true to make it a limit"
            )
        return data


class ExperimentConfig(Table):
    """A whole closed-loop experiment."""

    name: str
    description: str = ""
    seed: int = Field(0, ge=0)  # numpy seeds must be non-negative
    plant: PlantSection = PlantSection()
    prediction_model: ModelSection = ModelSection()
    trajectory: TrajectorySection = TrajectorySection()
    sensors: SensorSettings = SensorSettings()
    estimator: EstimatorTable = EKFEstimator()
    controller: ControllerTable = MPCController()
    disturbance: Disturbance = Disturbance()
    initial: InitialOffset = InitialOffset()
    simulation: PlantIntegration = PlantIntegration()
    limits: LimitsSection = LimitsSection()


_TABLES: dict[str, type[Settings] | Kinds] = {
    "plant": PlantSection,
    "prediction_model": ModelSection,
    "trajectory": TrajectorySection,
    "controller": CONTROLLERS,
    "estimator": ESTIMATORS,
    "disturbance": Disturbance,
}
"""The tables whose keys may have no effect with their other values (or their ``kind``)."""


def _check_sine(config: ExperimentConfig) -> ExperimentConfig:
    """Raise unless a sine disturbance lies below the Nyquist frequency of the loop's sample
    time (it is held over each sample: above, it is another frequency)."""
    d, Ts = config.disturbance, config.controller.Ts_s
    if d.kind == "sine" and not d.frequency_Hz < 0.5 / Ts:
        raise ConfigurationError(
            f"disturbance.frequency_Hz must be below the Nyquist frequency of controller.Ts_s, "
            f"{0.5 / Ts:g} Hz, got {d.frequency_Hz:g}"
        )
    return config


def _one_line(text: str) -> str:
    """``text`` with line breaks and other unprintable characters escaped (one-line messages)."""
    return "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in text)


def _key(part: object) -> str:
    text = str(part)
    return text if text and text.isprintable() and "." not in text else repr(text)


def _describe(error: dict) -> str:
    loc = error["loc"]
    kinds = _TABLES.get(loc[0]) if loc else None
    if not isinstance(kinds, Kinds):
        kinds = None
    elif len(loc) > 1 and loc[1] in kinds.tags:
        loc = (loc[0], *loc[2:])  # the member of the table's kind
    if len(loc) > 1 and isinstance(loc[-1], str) and ("-" in loc[-1] or "[" in loc[-1]):
        loc = loc[:-1]  # the member of a union ("constrained-float", "literal[False]")
    path = ".".join(_key(p) for p in loc) or "(top level)"
    message = error["msg"].removeprefix("Value error, ")
    if error["type"] == "extra_forbidden":
        needs = kinds.owners(loc[1]) if kinds is not None and len(loc) == 2 else None
        message = f"has no effect unless {needs}; remove it" if needs else "unknown key"
    elif error["type"] == "kind":  # a kind that selects no member of its table
        path += ".kind"
        kind = error["input"].get("kind") if isinstance(error["input"], dict) else None
        message = f"{message}; got {kind!r}"
    elif error["type"] == "missing":
        message = "missing required key"
    if error["type"] == "literal_error":
        message = message.replace("Input should be", "must be")
    return f"{path}: {message}"


def parse_experiment(data: dict, source: str) -> ExperimentConfig:
    """Validate a parsed TOML document; raise :class:`ConfigurationError` naming ``source``."""
    try:
        config = ExperimentConfig.model_validate(data)
    except ValidationError as exc:
        described = [_describe(e) for e in exc.errors()]
        first_key = described[0].split(": ", 1)[0]
        same = [d.split(": ", 1)[1] for d in described if d.split(": ", 1)[0] == first_key]
        rest = len(described) - len(same)  # errors of a union's members share their key
        more = f" (and {rest} more)" if rest else ""
        text = f"{source}: {first_key}: {', or '.join(same)}{more}"
        raise ConfigurationError(_one_line(text)) from None
    except RecursionError:
        raise ConfigurationError(f"{source}: a value is nested too deeply") from None
    try:
        return _check_sine(config)
    except ConfigurationError as exc:
        raise ConfigurationError(_one_line(f"{source}: {exc}")) from None


def shipped_experiments() -> list[str]:
    """Names of the experiment files shipped with flexlink (``paper``, ``paper-fine-plant``, …)."""
    folder = resources.files("flexlink.experiments") / "data"
    return sorted(
        p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml")
    )


def _experiment_path(name: str | Path, relative_to: Path | None = None) -> Path:
    """The file of an experiment given by path (relative to ``relative_to``) or shipped name.

    Raises
    ------
    ConfigurationError
        If ``name`` is no path, or one the system refuses (a name over 255 bytes, a path over
        4096, a NUL character).
    """
    if not isinstance(name, (str, os.PathLike)):
        raise ConfigurationError(
            "an experiment is the name of a shipped experiment or the path of an experiment "
            f"file, got {type(name).__name__} {_shortened(repr(name))}"
        )
    path = Path(name)
    if relative_to is not None and not path.is_absolute():
        path = relative_to / path
    try:
        is_file = path.is_file()
    except (OSError, ValueError) as exc:  # a name too long, a NUL character
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise ConfigurationError(
            _one_line(f"experiment file {_shortened(str(path))}: {reason}")
        ) from None
    if not is_file and str(name) in shipped_experiments():
        path = Path(str(resources.files("flexlink.experiments") / "data" / f"{name}.toml"))
    return path


def _shortened(text: str, limit: int = 80) -> str:
    """``text``, its middle cut out past ``limit`` characters."""
    return text if len(text) <= limit else f"{text[: limit // 2]}…{text[-limit // 2 :]}"


def _merged(base: dict, override: dict) -> dict:
    """``base`` with ``override`` applied: tables merge key by key, other values replace."""
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merged(out[key], value)
        else:
            out[key] = value
    return out


def _resolve_parameter_sets(data: dict, folder: Path) -> dict:
    """``data`` with relative ``parameter_set`` file paths made relative to ``folder``."""
    out = dict(data)
    for table in ("plant", "prediction_model"):
        section = out.get(table)
        if isinstance(section, dict) and isinstance(section.get("parameter_set"), str):
            value = Path(section["parameter_set"])
            if value.suffix == ".toml" and not value.is_absolute():
                out[table] = {**section, "parameter_set": str(folder / value)}
    return out


def _read_document(path: Path, chain: tuple[Path, ...] = ()) -> dict:
    """The TOML document of ``path`` with its ``base`` files applied (the validated input)."""
    if not path.is_file():
        raise ConfigurationError(
            _one_line(
                f"experiment file {_shortened(str(path))} does not exist (shipped experiments: "
                f"{', '.join(shipped_experiments())})"
            )
        )
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigurationError(_one_line(f"{path}: not valid TOML ({exc})")) from None
    except OSError as exc:
        raise ConfigurationError(_one_line(f"cannot read {path}: {exc.strerror}")) from None
    except RecursionError:
        raise ConfigurationError(f"{path}: not valid TOML (nested too deeply)") from None
    data = _resolve_parameter_sets(data, path.parent)
    if "base" not in data:
        return data
    base = data.pop("base")
    if not isinstance(base, str) or not base:
        raise ConfigurationError(
            _one_line(f"{path}: base: must be the name or path of an experiment file, got {base!r}")
        )
    base_path = _experiment_path(base, path.parent)
    if base_path.resolve() in {p.resolve() for p in (*chain, path)}:
        raise ConfigurationError(_one_line(f"{path}: base: {base!r} leads back to this file"))
    if not base_path.is_file():
        raise ConfigurationError(
            _one_line(
                f"{path}: base: experiment {base!r} does not exist (shipped experiments: "
                f"{', '.join(shipped_experiments())})"
            )
        )
    merged = _merged(_read_document(base_path, (*chain, path)), data)
    return _drop_inherited_ignored(merged, data)


def read_experiment(path: str | Path) -> ExperimentConfig:
    """Read and validate an experiment TOML file, given by path or by a shipped name, as data
    (:func:`flexlink.experiments.load_experiment` also builds it once to check it)."""
    path = _experiment_path(path)
    return parse_experiment(_read_document(path), str(path))


def apply_overrides(
    config: ExperimentConfig, overrides: dict[str, Any], source: str = "overrides"
) -> ExperimentConfig:
    """``config`` with keys replaced, validated as data as a file would be
    (:func:`flexlink.experiments.with_overrides` also builds it once to check it).

    Parameters
    ----------
    config
        A validated experiment.
    overrides
        Dotted key paths and values, e.g. ``{"plant.stiffness_factor": 0.9}``.
    source
        What to name in error messages (a sweep file, ``--set``).

    Returns
    -------
    ExperimentConfig
        The changed experiment. Keys it inherits from ``config`` that have no effect with the
        new values (those of another ``kind``, a circle's on a line) are dropped.

    Raises
    ------
    ConfigurationError
        Naming ``source`` and the key, if a key does not exist or a value is invalid; naming
        the argument if ``config`` is no experiment or ``overrides`` no mapping of dotted keys.
    """
    check_config(config)
    if not isinstance(overrides, Mapping):
        raise ConfigurationError(
            "overrides must be a mapping of dotted keys to values (e.g. "
            f"{{'plant.mass_factor': 1.1}}), got {type(overrides).__name__}"
        )
    own: dict[str, Any] = {}
    for path, value in overrides.items():
        if not isinstance(path, str):
            raise ConfigurationError(
                f"overrides: every key must be a dotted key path (a str such as "
                f"'plant.mass_factor'), got {type(path).__name__} {_shortened(repr(path))}"
            )
        keys = path.split(".")
        if not all(keys):
            raise ConfigurationError(_one_line(f"{source}: {path!r} is not a dotted key path"))
        table = own
        for depth, key in enumerate(keys[:-1]):
            table = table.setdefault(key, {})
            if not isinstance(table, dict):
                where = ".".join(keys[: depth + 1])
                raise ConfigurationError(_one_line(f"{source}: {path}: {where} is not a table"))
        table[keys[-1]] = value
    merged = _merged(config.model_dump(exclude_unset=True), own)
    return parse_experiment(_drop_inherited_ignored(merged, own), source)


def check_config(config: object, argument: str = "config") -> ExperimentConfig:
    """``config`` if it is an :class:`ExperimentConfig`, else an error naming ``argument``."""
    if not isinstance(config, ExperimentConfig):
        raise ConfigurationError(
            f"{argument} must be an ExperimentConfig (from load_experiment), got "
            f"{type(config).__name__}"
        )
    return config


def paper_experiment_path() -> Path:
    """Path of the shipped experiment file that reproduces the paper's Section 5."""
    return Path(str(resources.files("flexlink.experiments") / "data" / "paper.toml"))
