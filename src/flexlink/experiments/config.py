"""Experiments as data: a TOML file names every part of a closed-loop run; validated by pydantic.

Every error names the file, the key path and what would be valid, and is raised before anything
runs (trajectory and gauge names included, since building the experiment checks them).

A file may start from another one: ``base = "paper"`` (a shipped name, or a path relative to the
file) takes every value of that file, and the tables and keys of this file replace or extend
them key by key. The shipped variants of the paper experiment are written this way. A relative
``parameter_set`` path resolves against the file that names it.

Every key is honoured or rejected: a key that has no effect with the other settings (a circle's
radius on a line, ``duration_s`` with the time-jerk planner, ``terminal_factor`` without a
terminal cost, …) is an error when given, and is dropped when only inherited from a ``base``.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from flexlink.errors import ConfigurationError, FlexlinkError
from flexlink.simulation import rosw
from flexlink.simulation.sensors import DEFAULT_GAUGES

__all__ = [
    "ExperimentConfig",
    "experiment_document",
    "experiment_keys_in_effect",
    "load_experiment",
    "paper_experiment_path",
    "shipped_experiments",
    "with_overrides",
]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


_Condition = tuple[str, Callable[[Any], bool], str]
_Positive = Annotated[float, Field(gt=0.0)]
_Fraction = Annotated[float, Field(ge=0.0, le=1.0)]
_EKF_ONLY_KEYS = (
    *(f"{kind}_std_{block}" for kind in ("process", "initial")
      for block in ("u_m", "q_rad", "u_dot_m_s", "q_dot_rad_s")),
    "measurement_noise_factor",
    "substeps",
)  # fmt: skip
_MPC_ONLY_KEYS = ("Hp", "Hc", "weight_q", "weight_elastic", "input_weight",
                  "torque_rate_max_Nm_s", "solver", "terminal", "input_filter_Hz")  # fmt: skip
_CONDITIONAL_KEYS: dict[str, dict[str, _Condition]] = {
    "trajectory": {
        **{
            key: ("path", lambda v: v == "circle", 'path = "circle"')
            for key in ("center_m", "radius_m", "start_angle_deg", "direction")
        },
        "points_m": ("path", lambda v: v in ("line", "polyline"), 'path = "line" or "polyline"'),
        "duration_s": (
            "primitive",
            lambda v: v == "polynomial",
            'primitive = "polynomial" (the time-jerk planners choose the duration from k_time '
            "and k_jerk)",
        ),
    },
    **{
        table: {"payload_node": ("payload_kg", lambda v: v > 0, "payload_kg > 0")}
        for table in ("plant", "prediction_model")
    },
    "disturbance": {
        **{
            key: ("kind", lambda v: v != "none", 'kind = "constant", "step" or "sine"')
            for key in ("torque_Nm", "start_s")
        },
        "frequency_Hz": ("kind", lambda v: v == "sine", 'kind = "sine"'),
    },
    "estimator": {
        **{
            key: ("kind", lambda v: v == "ekf", 'kind = "ekf" (the EKF\'s own setting)')
            for key in _EKF_ONLY_KEYS
        },
        "options": ("kind", lambda v: v != "ekf", 'kind names a class ("package.module:Class")'),
    },
    "controller": {
        **{
            key: ("kind", lambda v: v == "mpc", 'kind = "mpc" (the MPC\'s own setting)')
            for key in _MPC_ONLY_KEYS
        },
        "options": ("kind", lambda v: v != "mpc", 'kind names a class ("package.module:Class")'),
        "terminal_factor": ("terminal", lambda v: v != "none", 'terminal = "output" or "dare"'),
        "input_filter_order": (
            "input_filter_Hz",
            lambda v: v is not False,
            "input_filter_Hz is a frequency",
        ),
        "model_latency_steps": (
            "relinearize_every",
            lambda v: v != 0,
            "relinearize_every > 0 (0 linearises once)",
        ),
    },
}
"""Keys that only act with some value of another key of their table: key -> (that key, test,
what it must be)."""


def _check_kind(kind: str, builtin: str) -> None:
    """A ``kind`` is the built-in one or an import path ``package.module:Class``."""
    if not re.fullmatch(rf"{builtin}|[A-Za-z_][\w.]*:[A-Za-z_]\w*", kind):
        raise ValueError(
            f'kind must be "{builtin}" or the import path of a class, "package.module:Class"; '
            f"got {kind!r}"
        )


def _no_ignored_keys(section: BaseModel, table: str) -> None:
    """Raise if a key given explicitly in ``section`` has no effect with its other values."""
    for key, (selector, applies, needs) in _CONDITIONAL_KEYS[table].items():
        if key in section.model_fields_set and not applies(getattr(section, selector)):
            raise ValueError(f"{key} has no effect unless {needs}; remove it")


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
    """``merged`` without the keys inherited from a base file that have no effect in it."""
    out = dict(merged)
    for table, rules in _CONDITIONAL_KEYS.items():
        if not isinstance(out.get(table), dict):
            continue
        fields = _SECTIONS[table].model_fields
        values = out[table]
        mine = own.get(table) if isinstance(own.get(table), dict) else {}
        kept = {}
        for key, value in values.items():
            rule = rules.get(key)
            if rule is not None and key not in mine:
                selector, applies, _ = rule
                try:
                    if not applies(values.get(selector, fields[selector].default)):
                        continue
                except TypeError:  # an invalid selector value: validation reports it
                    pass
            kept[key] = value
        out[table] = kept
    return out


class ModelSection(_Section):
    """A mechanism model: builder name, parameter set, mesh, and changes to the parameter set.

    The factors and errors model what a real rig differs by from its drawing; each applies to
    the model of its own table only (``[plant]`` or ``[prediction_model]``).
    """

    mechanism: Literal["five-bar"] = "five-bar"
    parameter_set: str = "paper-5r"
    elements_per_link: int = Field(2, ge=1, le=16)
    stiffness_factor: float = Field(1.0, gt=0.0)  # × Young's modulus
    mass_factor: float = Field(1.0, gt=0.0)  # × mass per unit length of the links
    rayleigh_alpha_factor: float = Field(1.0, ge=0.0)  # × Rayleigh α (mass-proportional)
    rayleigh_beta_factor: float = Field(1.0, ge=0.0)  # × Rayleigh β (stiffness-proportional)
    link_length_errors_m: list[float] = Field(default_factory=list)  # + each link length, m
    rotor_inertia_kg_m2: list[Annotated[float, Field(ge=0.0)]] | None = None  # per motor
    payload_kg: float = Field(0.0, ge=0.0)  # a point mass at payload_node
    payload_node: str = ""  # a moving joint or inner node ("L2.n1"); default: the end-effector

    @model_validator(mode="after")
    def _relevant(self) -> ModelSection:
        _no_ignored_keys(self, "plant")
        return self


class PlantSection(ModelSection):
    """The simulated plant: a model, and how the motors turn commands into torques."""

    torque_constant_factor: float = Field(1.0, gt=0.0)  # applied = factor × commanded torque


class DisturbanceSection(_Section):
    """A torque added to the motors' torques on the plant (the controller does not know it)."""

    kind: Literal["none", "constant", "step", "sine"] = "none"
    torque_Nm: list[float] = Field(default_factory=lambda: [0.0, 0.0])  # amplitude per motor
    start_s: float = Field(0.0, ge=0.0)  # onset (the step's time)
    frequency_Hz: float = Field(1.0, gt=0.0, le=500.0)  # of the sine (held at Ts: keep << 1/Ts)

    @model_validator(mode="after")
    def _relevant(self) -> DisturbanceSection:
        _no_ignored_keys(self, "disturbance")
        return self


class InitialSection(_Section):
    """The plant's initial state, relative to the start of the plan (the EKF is not told)."""

    q_offset_deg: list[float] = Field(default_factory=lambda: [0.0, 0.0])  # per crank, degrees


class TrajectorySection(_Section):
    """The Cartesian task and its planner."""

    path: Literal["circle", "line", "polyline"] = "circle"
    center_m: list[float] = Field(
        default_factory=lambda: [0.150, 0.510], min_length=2, max_length=2
    )
    radius_m: float = Field(0.10, gt=0.0)
    start_angle_deg: float = 0.0
    direction: Literal[1, -1] = 1
    points_m: list[list[float]] = Field(default_factory=list)
    primitive: Literal["quintic", "cubic", "polynomial"] = "quintic"
    n_via: int = Field(31, ge=2, le=200)  # beyond ~200 planning takes minutes
    k_time: float = Field(1.0, gt=0.0)
    k_jerk: float = Field(5e-6, gt=0.0)
    duration_s: float = Field(1.0, gt=0.0, le=600.0)  # of the polynomial time law only

    @model_validator(mode="after")
    def _points(self) -> TrajectorySection:
        _no_ignored_keys(self, "trajectory")
        if self.path == "line" and len(self.points_m) != 2:
            raise ValueError("a line needs points_m with exactly 2 points [[x, y], [x, y]]")
        if self.path == "polyline" and len(self.points_m) < 2:
            raise ValueError("a polyline needs points_m with at least 2 points")
        if any(len(p) != 2 for p in self.points_m):
            raise ValueError("every entry of points_m must be a point [x, y] in metres")
        return self


class SensorSection(_Section):
    """Encoders and elastic-displacement gauges, with the errors of real ones."""

    encoder_counts: int = Field(2**16, ge=2)  # counts per revolution (14 bit: 16384)
    encoder_noise_rad: float = Field(0.0, ge=0.0)
    gauges: list[str] = Field(default_factory=lambda: list(DEFAULT_GAUGES), min_length=1)
    gauge_noise_m: float = Field(1e-6, ge=0.0)  # standard deviation of white noise
    gauge_bias_m: float = Field(0.0)  # constant offset of every gauge reading
    gauge_drift_m_s: float = Field(0.0)  # offset growing linearly with time
    dropout_probability: float = Field(0.0, ge=0.0, lt=1.0)  # a reading repeats the last one


class EstimatorSection(_Section):
    """The estimator: the EKF (standard deviations per sample; see EstimatorSettings) by
    default, or a class named by import path, built as ``Class(experiment, **options)`` and
    following :mod:`flexlink.estimation.protocol`. ``perfect_state`` applies to every kind."""

    kind: str = "ekf"
    options: dict[str, Any] = Field(default_factory=dict)  # keyword arguments of another kind
    process_std_u_m: float = Field(1e-7, ge=0.0)
    process_std_q_rad: float = Field(1e-7, ge=0.0)
    process_std_u_dot_m_s: float = Field(1e-3, ge=0.0)
    process_std_q_dot_rad_s: float = Field(1e-4, ge=0.0)
    initial_std_u_m: float = Field(1e-6, ge=0.0)
    initial_std_q_rad: float = Field(1e-4, ge=0.0)
    initial_std_u_dot_m_s: float = Field(1e-4, ge=0.0)
    initial_std_q_dot_rad_s: float = Field(1e-3, ge=0.0)
    measurement_noise_factor: float = Field(1.0, gt=0.0)
    substeps: int = Field(4, ge=1, le=1000)
    perfect_state: bool = False  # the controller sees the true state (the EKF still runs)

    @model_validator(mode="after")
    def _kind(self) -> EstimatorSection:
        _check_kind(self.kind, "ekf")
        _no_ignored_keys(self, "estimator")
        return self


class ControllerSection(_Section):
    """The controller: the paper's MPC (eq. 1) by default, or a class named by import path.

    ``kind = "package.module:Class"`` builds ``Class(experiment, **options)``, which must follow
    the step protocol of :mod:`flexlink.control.protocol`; the MPC's own keys then have no
    effect. ``Ts_s``, the torque bounds, the relinearisation period and latency, the delay and
    the penalised outputs (the rows of the reference preview) apply to every kind.
    """

    kind: str = "mpc"
    options: dict[str, Any] = Field(default_factory=dict)  # keyword arguments of another kind
    Ts_s: float = Field(1e-3, ge=1e-5, le=0.1)  # 10 µs .. 100 ms: the structure is 15 Hz-kHz
    Hp: int = Field(5, ge=1, le=500)  # prediction matrices grow as Hp²; 500 samples ~ 0.5 s
    Hc: int = Field(5, ge=1, le=100)  # QP variables: Hc per motor
    weight_q: float = Field(4e4, ge=0.0)
    weight_elastic: float = Field(2e3, ge=0.0)
    penalised_outputs: list[str] = Field(default_factory=lambda: list(DEFAULT_GAUGES))
    input_weight: float = Field(1.0, gt=0.0)
    torque_min_Nm: float = -5.0
    torque_max_Nm: float = 5.0
    torque_rate_max_Nm_s: float = Field(2000.0, gt=0.0)
    relinearize_every: int = Field(10, ge=0)
    model_latency_steps: int = Field(2, ge=0)
    solver: Literal["daqp", "quadprog"] = "daqp"
    terminal: Literal["none", "output", "dare"] = "none"
    terminal_factor: float = Field(1.0, gt=0.0)
    delay_steps: Literal[0, 1] = 0
    input_filter_Hz: _Positive | Literal[False] = False  # low-pass between MPC and motors
    input_filter_order: int = Field(2, ge=1, le=4)  # of the Butterworth filter

    @model_validator(mode="after")
    def _consistent(self) -> ControllerSection:
        _check_kind(self.kind, "mpc")
        _no_ignored_keys(self, "controller")
        if self.Hc > self.Hp:
            raise ValueError(f"Hc ({self.Hc}) must be <= Hp ({self.Hp})")
        if self.relinearize_every and self.model_latency_steps > self.relinearize_every:
            raise ValueError(
                f"model_latency_steps ({self.model_latency_steps}) must be <= relinearize_every "
                f"({self.relinearize_every})"
            )
        if not self.torque_min_Nm < self.torque_max_Nm:
            raise ValueError(
                f"torque_min_Nm ({self.torque_min_Nm}) must be < torque_max_Nm "
                f"({self.torque_max_Nm})"
            )
        if not (math.isfinite(self.torque_min_Nm) and math.isfinite(self.torque_max_Nm)):
            raise ValueError("torque bounds must be finite")
        return self


class SimulationSection(_Section):
    """Plant integration and run length."""

    integrator_step_s: float = Field(5e-5, gt=0.0)  # fixed-step methods only
    method: Literal["ros34pw2", "ros2", "trapezoidal"] = "ros34pw2"
    rtol: float = Field(rosw.DEFAULT_RTOL, gt=0.0, lt=1.0)
    atol: float = Field(rosw.DEFAULT_ATOL, gt=0.0)
    settle_s: float = Field(0.3, ge=0.0)
    max_elastic_m: float = Field(0.02, gt=0.0)  # a larger elastic translation stops the run
    max_elastic_rad: float = Field(0.2, gt=0.0)  # a larger elastic rotation stops the run


class LimitsSection(_Section):
    """What a completed run must achieve to be healthy; ``false`` switches a check off.

    A completed run that breaks one is reported ``unhealthy`` (``flexlink run`` exits with 3).
    """

    joint_error_max_deg: _Positive | Literal[False] = 0.12  # the paper's bound
    cartesian_error_max_mm: _Positive | Literal[False] = 1.5
    saturated_fraction_max: _Fraction | Literal[False] = 0.05
    nis_band: Literal["sample", "mean", False] = "sample"
    nis_probability: float = Field(0.99, gt=0.0, lt=1.0)
    nis_from_s: float = Field(0.05, ge=0.0)  # the filter's start-up transient is left out


class ExperimentConfig(_Section):
    """A whole closed-loop experiment."""

    name: str
    description: str = ""
    seed: int = Field(0, ge=0)  # numpy seeds must be non-negative
    plant: PlantSection = PlantSection()
    prediction_model: ModelSection = ModelSection()
    trajectory: TrajectorySection = TrajectorySection()
    sensors: SensorSection = SensorSection()
    estimator: EstimatorSection = EstimatorSection()
    controller: ControllerSection = ControllerSection()
    disturbance: DisturbanceSection = DisturbanceSection()
    initial: InitialSection = InitialSection()
    simulation: SimulationSection = SimulationSection()
    limits: LimitsSection = LimitsSection()


_SECTIONS: dict[str, type[_Section]] = {
    "plant": PlantSection,
    "prediction_model": ModelSection,
    "trajectory": TrajectorySection,
    "controller": ControllerSection,
    "estimator": EstimatorSection,
    "disturbance": DisturbanceSection,
}


def _one_line(text: str) -> str:
    """``text`` with line breaks and other unprintable characters escaped (one-line messages)."""
    return "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in text)


def _key(part: object) -> str:
    text = str(part)
    return text if text and text.isprintable() and "." not in text else repr(text)


def _describe(error: dict) -> str:
    loc = error["loc"]
    if len(loc) > 1 and isinstance(loc[-1], str) and ("-" in loc[-1] or "[" in loc[-1]):
        loc = loc[:-1]  # the member of a union ("constrained-float", "literal[False]")
    path = ".".join(_key(p) for p in loc) or "(top level)"
    message = error["msg"].removeprefix("Value error, ")
    if error["type"] == "extra_forbidden":
        message = "unknown key"
    elif error["type"] == "missing":
        message = "missing required key"
    if error["type"] == "literal_error":
        message = message.replace("Input should be", "must be")
    return f"{path}: {message}"


def parse_experiment(data: dict, source: str) -> ExperimentConfig:
    """Validate a parsed TOML document; raise :class:`ConfigurationError` naming ``source``."""
    try:
        return ExperimentConfig.model_validate(data)
    except ValidationError as exc:
        described = [_describe(e) for e in exc.errors()]
        first_key = described[0].split(": ", 1)[0]
        same = [d.split(": ", 1)[1] for d in described if d.split(": ", 1)[0] == first_key]
        rest = len(described) - len(same)  # errors of a union's members share their key
        more = f" (and {rest} more)" if rest else ""
        text = f"{source}: {first_key}: {', or '.join(same)}{more}"
        raise ConfigurationError(_one_line(text)) from None


def shipped_experiments() -> list[str]:
    """Names of the experiment files shipped with flexlink (``paper``, ``paper-fine-plant``, …)."""
    folder = resources.files("flexlink.experiments") / "data"
    return sorted(
        p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml")
    )


def _experiment_path(name: str | Path, relative_to: Path | None = None) -> Path:
    """The file of an experiment given by path (relative to ``relative_to``) or shipped name."""
    path = Path(name)
    if relative_to is not None and not path.is_absolute():
        path = relative_to / path
    if not path.is_file() and str(name) in shipped_experiments():
        path = Path(str(resources.files("flexlink.experiments") / "data" / f"{name}.toml"))
    return path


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
            f"experiment file {path} does not exist (shipped experiments: "
            f"{', '.join(shipped_experiments())})"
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


def _check_buildable(config: ExperimentConfig, source: str) -> ExperimentConfig:
    """Build ``config`` once (models, plan, names) and name ``source`` in any error."""
    from flexlink.experiments.runner import validate_by_building  # deferred: heavy imports

    try:
        validate_by_building(config)
    except FlexlinkError as exc:
        if isinstance(exc, ConfigurationError):
            raise
        raise ConfigurationError(_one_line(f"{source}: {exc}")) from None
    return config


def load_experiment(path: str | Path) -> ExperimentConfig:
    """Load and validate an experiment TOML file, given by path or by a shipped name."""
    path = _experiment_path(path)
    return _check_buildable(parse_experiment(_read_document(path), str(path)), str(path))


def with_overrides(
    config: ExperimentConfig, overrides: dict[str, Any], source: str = "overrides"
) -> ExperimentConfig:
    """``config`` with keys replaced, validated as a file would be.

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
        The changed experiment (its trajectory planned once to check it).

    Raises
    ------
    ConfigurationError
        Naming ``source`` and the key, if a key does not exist or a value is invalid.
    """
    own: dict[str, Any] = {}
    for path, value in overrides.items():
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
    data = _drop_inherited_ignored(merged, own)
    return _check_buildable(parse_experiment(data, source), source)


def paper_experiment_path() -> Path:
    """Path of the shipped experiment file that reproduces the paper's Section 5."""
    return Path(str(resources.files("flexlink.experiments") / "data" / "paper.toml"))
