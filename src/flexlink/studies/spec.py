"""Sweep files: their schema, their validation, and their expansion into runs with stable ids.

A sweep file names a base experiment and the axes to vary::

    base = "paper"                 # a shipped experiment name, or a path relative to this file

    [sweep]
    seed = 0                       # every run's seed and every random sample derive from it
    duration_s = 0.5               # optional: simulated time per run (default: the whole run)
    replicates = 1                 # optional: runs per parameter point, each with its own seed

    [[sweep.grid]]                 # a grid axis: these values, in this order
    key = "plant.stiffness_factor"
    values = [0.9, 1.0, 1.1]

    [[sweep.random]]               # a random axis; random axes are drawn jointly, sample by sample
    key = "sensors.gauge_noise_m"
    distribution = "lognormal"     # "uniform" (low, high) | "normal" (mean, std)
    median = 1e-6                  #   | "lognormal" (median, sigma: the std of its log)
    sigma = 0.5
    samples = 4

    [[sweep.case]]                 # named cases: each sets several keys at once
    name = "soft-heavy"
    set = { "plant.stiffness_factor" = 0.8, "plant.mass_factor" = 1.2 }

The runs are the cases (in file order; one case with no keys when there are none) times the
Cartesian product of the grid axes (in file order, the last axis fastest) with the random samples,
times the replicates. Cases give a study one group of changes at a time around a nominal case
(``set = {}``); the index names each run's case in the ``case`` column. Sample ``i`` of the
random axes is drawn from a generator seeded with ``(seed, i)``, so adding samples keeps the
earlier ones. Unless an axis sets ``seed`` itself, a run's experiment seed is derived from the
sweep seed, its parameters (its case's name included) and its replicate. A run's id is a short
hash of the base experiment's settings, its overrides (seed included) and its duration: the same
file gives the same runs with the same ids, which is how a rerun finds the runs already done.

Every error is one line naming the file and the key path, like the experiment files' errors; an
axis value that the experiment rejects is reported with the axis and the experiment key.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from flexlink.atomic import check_path, is_file
from flexlink.errors import ConfigurationError, FlexlinkError
from flexlink.experiments.config import ExperimentConfig
from flexlink.experiments.runner import load_experiment, with_overrides

__all__ = [
    "CASE_AXIS",
    "MAX_NESTING",
    "MAX_RUNS",
    "Case",
    "GridAxis",
    "LognormalAxis",
    "NormalAxis",
    "RandomAxis",
    "RunSpec",
    "SweepFile",
    "SweepSettings",
    "SweepSpec",
    "UniformAxis",
    "check_nesting",
    "derive_seed",
    "expand_runs",
    "load_sweep",
    "parse_table",
    "read_toml",
    "resolve_base",
    "run_id",
    "shipped_sweeps",
    "sweep_path",
]

MAX_RUNS = 100_000
"""Largest number of runs one sweep may expand to (a typo in ``samples`` fails fast)."""
CASE_AXIS = "case"
"""The index column that names each run's ``[[sweep.case]]``."""
MAX_NESTING = 32
"""Deepest nesting of arrays and tables accepted in a study file or a ``--set`` value."""


class _Table(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


_Key = Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z0-9_]+)*$")]


class GridAxis(_Table):
    """A grid axis: an experiment key and the values it takes, in order."""

    key: _Key
    values: list[Any] = Field(min_length=1)

    @model_validator(mode="after")
    def _distinct(self) -> GridAxis:
        seen = [json.dumps(v, sort_keys=True) for v in self.values]
        if len(set(seen)) != len(seen):
            raise ValueError(f"values of {self.key} must be distinct")
        return self


class _RandomBase(_Table):
    key: _Key
    samples: int = Field(ge=1, le=MAX_RUNS)

    def draw(self, rng: np.random.Generator) -> float:
        """One value of this axis from ``rng``."""
        raise NotImplementedError


class UniformAxis(_RandomBase):
    """Uniform on ``[low, high)``."""

    distribution: Literal["uniform"]
    low: float
    high: float

    @model_validator(mode="after")
    def _order(self) -> UniformAxis:
        if not self.low < self.high:
            raise ValueError(f"low ({self.low}) must be < high ({self.high})")
        return self

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high))


class NormalAxis(_RandomBase):
    """Normal with ``mean`` and standard deviation ``std``."""

    distribution: Literal["normal"]
    mean: float
    std: float = Field(gt=0.0)

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.normal(self.mean, self.std))


class LognormalAxis(_RandomBase):
    """Log-normal with ``median`` and ``sigma``, the standard deviation of the value's log."""

    distribution: Literal["lognormal"]
    median: float = Field(gt=0.0)
    sigma: float = Field(gt=0.0)

    def draw(self, rng: np.random.Generator) -> float:
        return float(self.median * np.exp(rng.normal(0.0, self.sigma)))


RandomAxis = Annotated[
    UniformAxis | NormalAxis | LognormalAxis, Field(discriminator="distribution")
]


def _flatten(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"plant": {"mass_factor": 1.1}}`` → ``{"plant.mass_factor": 1.1}`` (dotted keys kept)."""
    flat: dict[str, Any] = {}
    for key, value in table.items():
        path = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{path}."))
        else:
            flat[path] = value
    return flat


class Case(_Table):
    """A named case: experiment keys set together (``set = {}`` is the base experiment)."""

    name: Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.+-]+$")]
    set: dict[str, Any] = Field(default_factory=dict)

    @field_validator("set", mode="after")
    @classmethod
    def _keys(cls, value: dict[str, Any]) -> dict[str, Any]:
        flat = _flatten(value)
        for key in flat:
            GridAxis(key=key, values=[0])  # the same key rules as an axis
        return flat


class SweepSettings(_Table):
    """The ``[sweep]`` table."""

    seed: int = Field(ge=0)
    duration_s: float | None = Field(None, gt=0.0)
    replicates: int = Field(1, ge=1, le=MAX_RUNS)
    grid: list[GridAxis] = Field(default_factory=list)
    random: list[RandomAxis] = Field(default_factory=list)
    case: list[Case] = Field(default_factory=list)

    @model_validator(mode="after")
    def _axes(self) -> SweepSettings:
        keys = [a.key for a in (*self.grid, *self.random)]
        for key in keys:
            if keys.count(key) > 1:
                raise ValueError(f"{key} is swept by more than one axis")
        names = [c.name for c in self.case]
        for case in self.case:
            if names.count(case.name) > 1:
                raise ValueError(f"case name {case.name!r} is used more than once")
            for key in case.set:
                if key in keys:
                    raise ValueError(f"case {case.name!r} sets {key}, which an axis sweeps")
        if self.random and len({a.samples for a in self.random}) > 1:
            raise ValueError(
                "every [[sweep.random]] axis must have the same samples (they are drawn jointly)"
            )
        n = self.replicates * (self.random[0].samples if self.random else 1)
        n *= max(len(self.case), 1)
        for axis in self.grid:
            n *= len(axis.values)
        if n > MAX_RUNS:
            raise ValueError(f"the sweep expands to {n} runs; at most {MAX_RUNS}")
        return self


class SweepFile(_Table):
    """A whole sweep file."""

    base: str = Field(min_length=1)
    sweep: SweepSettings


def check_nesting(value: Any, source: str, limit: int = MAX_NESTING) -> Any:
    """Return ``value`` if its arrays and tables nest at most ``limit`` levels deep.

    Deeper values are no setting of an experiment; refusing them here keeps every later step
    (validation, hashing, the experiment's own checks) away from Python's recursion limit.

    Parameters
    ----------
    value
        A parsed TOML value or document.
    source
        What holds it (a file, ``--set KEY``), for the message.
    limit
        The deepest nesting accepted.

    Returns
    -------
    Any
        ``value``.

    Raises
    ------
    ConfigurationError
        If the value nests deeper, naming the key path where it does.
    """
    stack: list[tuple[Any, int, str]] = [(value, 0, "")]
    while stack:
        item, depth, where = stack.pop()
        if isinstance(item, dict):
            children = [(v, f"{where}.{k}" if where else str(k)) for k, v in item.items()]
        elif isinstance(item, (list, tuple)):
            children = [(v, f"{where}[{i}]") for i, v in enumerate(item)]
        else:
            continue
        if depth >= limit:
            where = where if len(where) <= 60 else f"{where[:60]}..."
            raise ConfigurationError(_one_line(
                f"{source}: {where or '(top level)'}: arrays and tables nest more than {limit} "
                f"levels deep; at most {limit} are valid"
            ))  # fmt: skip
        stack.extend((child, depth + 1, path) for child, path in children)
    return value


def read_toml(path: Path, what: str) -> dict:
    """The TOML document of ``path``; one-line :class:`ConfigurationError` otherwise."""
    if not is_file(path, what):
        raise ConfigurationError(f"{what} {path} does not exist")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigurationError(_one_line(f"{path}: not valid TOML ({exc})")) from None
    except RecursionError:
        raise ConfigurationError(_one_line(
            f"{path}: arrays or tables nest too deeply to read; at most {MAX_NESTING} levels "
            "are valid"
        )) from None  # fmt: skip
    except OSError as exc:
        raise ConfigurationError(_one_line(f"cannot read {path}: {exc.strerror}")) from None
    return check_nesting(data, str(path))


def _one_line(text: str) -> str:
    return "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in text)


def _loc(loc: tuple) -> str:
    parts: list[str] = []
    for part in loc:
        if isinstance(part, int):
            parts[-1:] = [f"{parts[-1]}[{part}]" if parts else f"[{part}]"]
        elif isinstance(part, str) and part in ("uniform", "normal", "lognormal") and parts:
            continue  # the member of the discriminated union
        elif isinstance(part, str) and ("[" in part or "-" in part):
            continue
        else:
            parts.append(str(part))
    return ".".join(parts) or "(top level)"


def parse_table(model: type[BaseModel], data: dict, source: str) -> Any:
    """Validate ``data`` with ``model``; a one-line error naming ``source`` and the key path."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        error = exc.errors()[0]
        message = error["msg"].removeprefix("Value error, ")
        if error["type"] == "extra_forbidden":
            message = "unknown key"
        elif error["type"] == "missing":
            message = "missing required key"
        elif error["type"] == "union_tag_invalid":
            message = "distribution must be 'uniform', 'normal' or 'lognormal'"
        elif error["type"] == "literal_error":
            message = message.replace("Input should be", "must be")
        more = f" (and {exc.error_count() - 1} more)" if exc.error_count() > 1 else ""
        text = f"{source}: {_loc(error['loc'])}: {message}{more}"
        raise ConfigurationError(_one_line(text)) from None


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: its id, its place, and the experiment keys it overrides."""

    run_id: str
    index: int
    overrides: dict[str, Any]
    replicate: int
    case: str = ""

    def axis_value(self, axis: str) -> Any:
        """This run's value of a swept key, or its case's name for ``"case"``."""
        return self.case if axis == CASE_AXIS else self.overrides[axis]


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: the file, its settings, the base experiment and every run."""

    path: Path
    settings: SweepSettings
    base: ExperimentConfig
    base_name: str
    runs: tuple[RunSpec, ...]

    @property
    def axes(self) -> list[str]:
        """``"case"`` if the sweep has cases, then the swept keys, grid axes first, in order."""
        keys = [a.key for a in (*self.settings.grid, *self.settings.random)]
        return [CASE_AXIS, *keys] if self.settings.case else keys

    @property
    def duration_s(self) -> float | None:
        """Simulated time per run (``None``: the experiment's own)."""
        return self.settings.duration_s


def _digest(payload: Any) -> str:
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def derive_seed(sweep_seed: int, parameters: dict[str, Any], replicate: int) -> int:
    """The experiment seed of a run: a hash of the sweep seed, its parameters and replicate."""
    return int(_digest([sweep_seed, parameters, replicate])[:8], 16) & 0x7FFFFFFF


def run_id(base: ExperimentConfig, overrides: dict[str, Any], duration_s: float | None) -> str:
    """The stable id of a run: 12 hex digits of a hash of everything that defines it."""
    return _digest([base.model_dump(mode="json"), overrides, duration_s])[:12]


def expand_runs(settings: SweepSettings, base: ExperimentConfig) -> tuple[RunSpec, ...]:
    """Every run of the sweep, in order (grid product, then random samples, then replicates)."""
    grids = [[(a.key, v) for v in a.values] for a in settings.grid]
    n_samples = settings.random[0].samples if settings.random else 1
    samples = []
    for i in range(n_samples):
        rng = np.random.default_rng([settings.seed, i])
        samples.append([(a.key, a.draw(rng)) for a in settings.random])
    swept = {a.key for a in (*settings.grid, *settings.random)}
    swept |= {key for case in settings.case for key in case.set}
    runs = []
    for case in settings.case or [None]:
        for point in itertools.product(*grids, samples):
            parameters = dict(itertools.chain(point[:-1], point[-1]))
            if case is not None:
                parameters = {CASE_AXIS: case.name, **case.set, **parameters}
            for rep in range(settings.replicates):
                overrides = {k: v for k, v in parameters.items() if k != CASE_AXIS}
                if "seed" not in swept:
                    overrides["seed"] = derive_seed(settings.seed, parameters, rep)
                rid = run_id(base, overrides, settings.duration_s)
                runs.append(RunSpec(rid, len(runs), overrides, rep, case.name if case else ""))
    return tuple(runs)


def _check_axes(settings: SweepSettings, base: ExperimentConfig, source: str,
                runs: tuple[RunSpec, ...], table: str = "sweep") -> None:  # fmt: skip
    """Apply each grid value, and the extremes of each random axis, to the base experiment
    (errors name ``table``: ``sweep``, or ``tune`` for a tuning's scenarios)."""
    from flexlink.simulation.closed_loop import check_run_size

    checks: list[tuple[str, str, Any]] = []
    for i, axis in enumerate(settings.grid):
        checks += [(f"{table}.grid[{i}]", axis.key, v) for v in axis.values]
    for i, axis in enumerate(settings.random):
        drawn = [r.overrides[axis.key] for r in runs]
        checks += [(f"{table}.random[{i}]", axis.key, v) for v in {min(drawn), max(drawn)}]
    for where, key, value in checks:
        with_overrides(base, {key: value}, source=f"{source}: {where}")
    for i, case in enumerate(settings.case):
        with_overrides(base, case.set, source=f"{source}: sweep.case[{i}] ({case.name})")
    if settings.duration_s is not None:
        try:
            check_run_size(settings.duration_s, base.controller.Ts_s,
                           base.simulation.integrator_step_s)  # fmt: skip
        except FlexlinkError as exc:
            raise ConfigurationError(_one_line(f"{source}: {table}.duration_s: {exc}")) from None


def resolve_base(name: str, folder: Path, source: str) -> tuple[ExperimentConfig, str]:
    """The base experiment named in a study file (a path relative to ``folder``, or shipped)."""
    from flexlink.experiments.config import _experiment_path

    check_path(name, f"{source}: base")
    check_path(folder / name, f"{source}: base")
    path = _experiment_path(name, folder)
    if not is_file(path, f"{source}: base"):
        path = _experiment_path(name)
    try:
        return load_experiment(path), str(path)
    except ConfigurationError as exc:
        raise ConfigurationError(_one_line(f"{source}: base: {exc}")) from None


def shipped_sweeps() -> list[str]:
    """Names of the sweep files shipped with flexlink (``robustness-quick``)."""
    folder = resources.files("flexlink.studies") / "data"
    return sorted(p.name.removesuffix(".toml") for p in folder.iterdir()
                  if p.name.endswith(".toml"))  # fmt: skip


def sweep_path(name: str | Path) -> Path:
    """The file of a study given by path or by the name of a shipped one."""
    path = check_path(name, "sweep file")
    if not is_file(path, "sweep file") and str(name) in shipped_sweeps():
        path = Path(str(resources.files("flexlink.studies") / "data" / f"{name}.toml"))
    return path


def load_sweep(path: str | Path) -> SweepSpec:
    """Load and validate a sweep file and expand it into its runs.

    Parameters
    ----------
    path
        The sweep TOML file, or the name of a shipped one.

    Returns
    -------
    SweepSpec
        The validated sweep with every run.

    Raises
    ------
    ConfigurationError
        One line naming the file and the key path.
    """
    path = sweep_path(path)
    data = read_toml(path, "sweep file")
    spec = parse_table(SweepFile, data, str(path))
    base, base_name = resolve_base(spec.base, path.parent, str(path))
    runs = expand_runs(spec.sweep, base)
    _check_axes(spec.sweep, base, str(path), runs)
    return SweepSpec(path, spec.sweep, base, base_name, runs)
