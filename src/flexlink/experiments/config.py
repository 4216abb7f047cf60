"""Experiments as data: a TOML file names every part of a closed-loop run; validated by pydantic.

Every error names the file, the key path and what would be valid, and is raised before anything
runs (trajectory and gauge names included, since building the experiment checks them).

A file may start from another one: ``base = "paper"`` (a shipped name, or a path relative to the
file) takes every value of that file, and the tables and keys of this file replace or extend
them key by key. The shipped variants of the paper experiment are written this way.
"""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from flexlink.errors import ConfigurationError, FlexlinkError
from flexlink.simulation import rosw
from flexlink.simulation.sensors import DEFAULT_GAUGES

__all__ = ["ExperimentConfig", "load_experiment", "paper_experiment_path", "shipped_experiments"]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class ModelSection(_Section):
    """A mechanism model: builder name, parameter set, mesh."""

    mechanism: Literal["five-bar"] = "five-bar"
    parameter_set: str = "paper-5r"
    elements_per_link: int = Field(2, ge=1, le=16)
    stiffness_factor: float = Field(1.0, gt=0.0)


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
    duration_s: float = Field(1.0, gt=0.0)

    @model_validator(mode="after")
    def _points(self) -> TrajectorySection:
        if self.path == "line" and len(self.points_m) != 2:
            raise ValueError("a line needs points_m with exactly 2 points [[x, y], [x, y]]")
        if self.path == "polyline" and len(self.points_m) < 2:
            raise ValueError("a polyline needs points_m with at least 2 points")
        if any(len(p) != 2 for p in self.points_m):
            raise ValueError("every entry of points_m must be a point [x, y] in metres")
        return self


class SensorSection(_Section):
    """Encoders and elastic-displacement gauges."""

    encoder_counts: int = Field(2**16, ge=1)
    encoder_noise_rad: float = Field(0.0, ge=0.0)
    gauges: list[str] = Field(default_factory=lambda: list(DEFAULT_GAUGES), min_length=1)
    gauge_noise_m: float = Field(1e-6, ge=0.0)


class EstimatorSection(_Section):
    """EKF tuning (standard deviations per sample; see EstimatorSettings)."""

    process_std_u_m: float = Field(1e-7, ge=0.0)
    process_std_q_rad: float = Field(1e-7, ge=0.0)
    process_std_u_dot_m_s: float = Field(1e-3, ge=0.0)
    process_std_q_dot_rad_s: float = Field(1e-4, ge=0.0)
    initial_std_u_m: float = Field(1e-6, ge=0.0)
    initial_std_q_rad: float = Field(1e-4, ge=0.0)
    initial_std_u_dot_m_s: float = Field(1e-4, ge=0.0)
    initial_std_q_dot_rad_s: float = Field(1e-3, ge=0.0)
    measurement_noise_factor: float = Field(1.0, gt=0.0)
    substeps: int = Field(4, ge=1)


class ControllerSection(_Section):
    """MPC settings (paper eq. 1)."""

    Ts_s: float = Field(1e-3, gt=0.0)
    Hp: int = Field(5, ge=1)
    Hc: int = Field(5, ge=1)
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

    @model_validator(mode="after")
    def _consistent(self) -> ControllerSection:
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
    max_elastic_m: float = Field(0.02, gt=0.0)


class ExperimentConfig(_Section):
    """A whole closed-loop experiment."""

    name: str
    description: str = ""
    seed: int = Field(0, ge=0)  # numpy seeds must be non-negative
    plant: ModelSection = ModelSection()
    prediction_model: ModelSection = ModelSection()
    trajectory: TrajectorySection = TrajectorySection()
    sensors: SensorSection = SensorSection()
    estimator: EstimatorSection = EstimatorSection()
    controller: ControllerSection = ControllerSection()
    simulation: SimulationSection = SimulationSection()


def _one_line(text: str) -> str:
    """``text`` with line breaks and other unprintable characters escaped (one-line messages)."""
    return "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in text)


def _key(part: object) -> str:
    text = str(part)
    return text if text and text.isprintable() and "." not in text else repr(text)


def _describe(error: dict) -> str:
    path = ".".join(_key(p) for p in error["loc"]) or "(top level)"
    message = error["msg"]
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
        errors = exc.errors()
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise ConfigurationError(_one_line(f"{source}: {_describe(errors[0])}{more}")) from None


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
    return _merged(_read_document(base_path, (*chain, path)), data)


def load_experiment(path: str | Path) -> ExperimentConfig:
    """Load and validate an experiment TOML file, given by path or by a shipped name."""
    path = _experiment_path(path)
    config = parse_experiment(_read_document(path), str(path))
    from flexlink.experiments.runner import build_experiment  # deferred: heavy imports

    try:
        build_experiment(config)
    except FlexlinkError as exc:
        if isinstance(exc, ConfigurationError):
            raise
        raise ConfigurationError(_one_line(f"{path}: {exc}")) from None
    return config


def paper_experiment_path() -> Path:
    """Path of the shipped experiment file that reproduces the paper's Section 5."""
    return Path(str(resources.files("flexlink.experiments") / "data" / "paper.toml"))
