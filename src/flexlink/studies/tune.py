"""Tuning with Optuna: search experiment keys for the best objective, on the sweep engine.

A tuning file names a base experiment, the keys to search and the objective::

    base = "paper"

    [tune]
    seed = 0                        # the sampler's seed and the scenarios' seeds
    trials = 20                     # trials to finish (complete or failed), over every call
    duration_s = 0.5                # optional: simulated time per run
    direction = "minimize"          # or "maximize"
    objective = "p95(cartesian_error_max_mm)"   # see flexlink.studies.objective

    [[tune.param]]                  # a searched key: bounds, log or linear scale
    key = "controller.weight_elastic"
    low = 1e2
    high = 1e5
    log = true                      # optional (default false); integer = true for int keys

    [[tune.grid]]                   # optional: the scenarios every trial runs, as a sweep's
    key = "plant.stiffness_factor"  # axes ([[tune.grid]], [[tune.random]], replicates)
    values = [0.95, 1.05]

The sampler is TPE. The study is stored in ``DIR/study.db`` (SQLite), so rerunning the same
command resumes it. Each trial is a sweep of the scenarios with the trial's values applied to the
base experiment, run by :func:`flexlink.studies.sweep.run_sweep` on the same Dask client into
``DIR/trials/<hash of the values>/`` (so a trial interrupted by a kill is resumed with the same
values and its finished runs are kept). A trial fails when one of its runs diverges or fails, when
its values are invalid for the experiment, or when the objective is not finite. Several trials run
at once when the scenarios are fewer than the workers. At the end ``DIR/best.toml`` (an
experiment file: the base with the best values, for ``flexlink run``), ``DIR/history.json`` and
``DIR/history.png`` are written.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, field_validator, model_validator

from flexlink.atomic import check_writable_directory, write_text_atomic
from flexlink.errors import ConfigurationError, FlexlinkError
from flexlink.experiments.config import ExperimentConfig
from flexlink.experiments.runner import with_overrides
from flexlink.interrupts import InterruptGuard
from flexlink.studies.engine import dask_client
from flexlink.studies.index import INDEX_FILE, read_index
from flexlink.studies.objective import Objective
from flexlink.studies.spec import (
    GridAxis,
    RandomAxis,
    SweepSettings,
    SweepSpec,
    _Key,
    _Table,
    expand_runs,
    parse_table,
    read_toml,
    resolve_base,
)
from flexlink.studies.sweep import run_sweep

__all__ = ["SearchParam", "TuneFile", "TuneSettings", "TuneSpec", "load_tuning", "run_tuning"]

STUDY_NAME = "flexlink-tune"


class SearchParam(_Table):
    """A searched experiment key: its bounds and scale."""

    key: _Key
    low: float
    high: float
    log: bool = False
    integer: bool = False

    @model_validator(mode="after")
    def _bounds(self) -> SearchParam:
        if not self.low < self.high:
            raise ValueError(f"low ({self.low}) must be < high ({self.high})")
        if self.log and self.low <= 0:
            raise ValueError(f"a log scale needs low > 0, got {self.low}")
        if self.integer and (self.low != int(self.low) or self.high != int(self.high)):
            raise ValueError("integer bounds must be whole numbers")
        return self


class TuneSettings(_Table):
    """The ``[tune]`` table."""

    seed: int = Field(ge=0)
    trials: int = Field(ge=1, le=100_000)
    duration_s: float | None = Field(None, gt=0.0)
    direction: Literal["minimize", "maximize"] = "minimize"
    objective: str = Field(min_length=1)
    param: list[SearchParam] = Field(min_length=1)
    replicates: int = Field(1, ge=1, le=10_000)
    grid: list[GridAxis] = Field(default_factory=list)
    random: list[RandomAxis] = Field(default_factory=list)

    @field_validator("objective")
    @classmethod
    def _parse(cls, text: str) -> str:
        Objective(text)  # raises ValueError with the reason
        return text

    @model_validator(mode="after")
    def _distinct(self) -> TuneSettings:
        searched = [p.key for p in self.param]
        scenario = {a.key for a in (*self.grid, *self.random)}
        for key in searched:
            if searched.count(key) > 1 or key in scenario:
                raise ValueError(f"{key} is searched twice, or both searched and a scenario axis")
        return self

    def scenarios(self) -> SweepSettings:
        """The scenarios of every trial, as a sweep's settings."""
        return SweepSettings(seed=self.seed, duration_s=self.duration_s,
                             replicates=self.replicates, grid=self.grid,
                             random=self.random)  # fmt: skip


class TuneFile(_Table):
    """A whole tuning file."""

    base: str = Field(min_length=1)
    tune: TuneSettings


@dataclass(frozen=True)
class TuneSpec:
    """A validated tuning: the file, its settings and the base experiment."""

    path: Path
    settings: TuneSettings
    base: ExperimentConfig
    base_name: str

    @property
    def objective(self) -> Objective:
        """The parsed objective."""
        return Objective(self.settings.objective)


def load_tuning(path: str | Path) -> TuneSpec:
    """Load and validate a tuning file (one-line errors naming the file and the key path).

    The bounds of every searched key are applied to the base experiment once to check them.
    """
    path = Path(path)
    spec = parse_table(TuneFile, read_toml(path, "tuning file"), str(path))
    try:
        spec.tune.scenarios()
    except ValueError as exc:  # the scenarios' own checks (joint samples, run count)
        raise ConfigurationError(f"{path}: tune: {str(exc).splitlines()[-1].strip()}") from None
    base, base_name = resolve_base(spec.base, path.parent, str(path))
    for i, p in enumerate(spec.tune.param):
        for bound in (p.low, p.high):
            value = int(bound) if p.integer else bound
            with_overrides(base, {p.key: value}, source=f"{path}: tune.param[{i}]")
    return TuneSpec(path, spec.tune, base, base_name)


def _values_dir(values: dict[str, Any]) -> str:
    text = json.dumps(values, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _suggest(trial: Any, params: list[SearchParam]) -> dict[str, Any]:
    values: dict[str, Any] = {}
    for p in params:
        if p.integer:
            values[p.key] = trial.suggest_int(p.key, int(p.low), int(p.high), log=p.log)
        else:
            values[p.key] = trial.suggest_float(p.key, p.low, p.high, log=p.log)
    return values


def _run_trial(spec: TuneSpec, values: dict[str, Any], out: Path, guard: InterruptGuard,
               client: Any) -> tuple[float | None, str, str]:  # fmt: skip
    """Run one trial's scenarios; return (value or None, reason of a failure, its directory)."""
    folder = out / "trials" / _values_dir(values)
    try:
        base = with_overrides(spec.base, values, source=f"{spec.path}: trial values {values}")
    except FlexlinkError as exc:
        return None, str(exc), str(folder)
    settings = spec.settings.scenarios()
    sweep = SweepSpec(spec.path, settings, base, spec.base_name, expand_runs(settings, base))
    outcome = run_sweep(sweep, folder, guard, client=client, report=False)
    if outcome.interrupted is not None:
        return None, "interrupted", str(folder)
    rows = read_index(folder / INDEX_FILE)
    bad = [r for r in rows if r["status"] != "complete"]
    if bad:
        why = f"{len(bad)} of {len(rows)} run(s) {bad[0]['status']}: {bad[0].get('error') or ''}"
        return None, why.strip(), str(folder)
    try:
        value = spec.objective.evaluate(rows)
    except ValueError as exc:
        raise ConfigurationError(f"{spec.path}: tune.objective: {exc}") from None
    if not math.isfinite(value):
        return None, f"objective is {value}", str(folder)
    return value, "", str(folder)


def run_tuning(
    spec: TuneSpec,
    out: Path,
    guard: InterruptGuard,
    workers: int | None = None,
    scheduler: str | None = None,
    client: Any = None,
    progress: Any = None,
) -> dict[str, Any]:
    """Run (or resume) the tuning into ``out``; return the outcome as a JSON-ready dict.

    Parameters
    ----------
    spec
        The validated tuning.
    out
        The tuning directory (``study.db``, ``trials/``, ``best.toml``, ``history.*``).
    guard
        The active signal guard of the command.
    workers, scheduler, client
        The Dask engine, as for :func:`flexlink.studies.sweep.run_sweep`.
    progress
        ``progress(n_finished, n_trials)``, called as trials finish.
    """
    import optuna
    from optuna.trial import TrialState

    start = time.perf_counter()
    check_writable_directory(out, "--out")
    out.mkdir(parents=True, exist_ok=True)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = f"sqlite:///{out / 'study.db'}"
    study = optuna.create_study(study_name=STUDY_NAME, storage=storage, load_if_exists=True,
                                direction=spec.settings.direction)  # fmt: skip
    # A resumed call must not draw the first call's values again: seed by the trials so far.
    sampler = optuna.samplers.TPESampler(seed=spec.settings.seed + len(study.trials))
    study = optuna.load_study(study_name=STUDY_NAME, storage=storage, sampler=sampler)
    for stale in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        # left by a killed call: failed, and its values tried again (their runs are kept)
        study.tell(stale.number, state=TrialState.FAIL)
        study.set_user_attr(f"stale_{stale.number}", True)
        study.enqueue_trial(stale.params)

    def finished() -> int:
        stale = {k for k in study.user_attrs if k.startswith("stale_")}
        states = (TrialState.COMPLETE, TrialState.FAIL)
        return sum(1 for t in study.get_trials(deepcopy=False, states=states)
                   if f"stale_{t.number}" not in stale)  # fmt: skip

    n_scenarios = len(expand_runs(spec.settings.scenarios(), spec.base))
    if finished() >= spec.settings.trials:  # nothing to do: no engine to start
        return _write_outputs(spec, out, study, finished(), time.perf_counter() - start, False)
    context = nullcontext(client) if client is not None else dask_client(workers, scheduler)
    with context as active, ThreadPoolExecutor(max_workers=8) as pool, guard.deferred():
        threads = sum(active.nthreads().values()) or 1
        parallel = max(1, math.ceil(threads / n_scenarios))
        running: dict[Future, Any] = {}
        while not guard.requested:
            done = finished()
            if progress is not None:
                progress(done, spec.settings.trials)
            while not guard.requested and len(running) < parallel and \
                    done + len(running) < spec.settings.trials:  # fmt: skip
                trial = study.ask()
                values = _suggest(trial, spec.settings.param)
                running[pool.submit(_run_trial, spec, values, out, guard, active)] = trial
            if not running:
                break
            ready, _ = wait(list(running), timeout=0.5, return_when=FIRST_COMPLETED)
            for future in ready:
                trial = running.pop(future)
                value, reason, folder = future.result()
                trial.set_user_attr("dir", folder)
                if reason == "interrupted":
                    continue  # left RUNNING: the next call tries these values again
                if value is None:
                    trial.set_user_attr("reason", reason)
                    study.tell(trial, state=TrialState.FAIL)
                else:
                    study.tell(trial, value)
        for future in running:
            future.result()
    return _write_outputs(spec, out, study, finished(), time.perf_counter() - start,
                          guard.requested)  # fmt: skip


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    return json.dumps(str(value))


def _base_reference(path: str) -> str:
    """A shipped experiment by its name (it survives a reinstall), any other by absolute path."""
    from flexlink.experiments.config import paper_experiment_path

    resolved = Path(path).resolve()
    if resolved.parent == paper_experiment_path().resolve().parent:
        return resolved.stem
    return str(resolved)


def best_experiment_toml(spec: TuneSpec, values: dict[str, Any], objective: float) -> str:
    """An experiment file: ``base`` the tuned experiment, with the best values."""
    lines = [f"# Tuned by flexlink tune from {spec.path}: {spec.settings.objective} = "
             f"{objective:.6g} ({spec.settings.direction})",
             f"base = {json.dumps(_base_reference(spec.base_name))}",
             f"name = {json.dumps(spec.base.name + '-tuned')}"]  # fmt: skip
    tables: dict[str, list[str]] = {}
    for key, value in values.items():
        table, _, leaf = key.rpartition(".")
        if table:
            tables.setdefault(table, []).append(f"{leaf} = {_toml_value(value)}")
        else:
            lines.append(f"{leaf} = {_toml_value(value)}")
    for table, entries in tables.items():
        lines += ["", f"[{table}]", *entries]
    return "\n".join(lines) + "\n"


def _write_outputs(spec: TuneSpec, out: Path, study: Any, n_finished: int, wall: float,
                   interrupted: bool) -> dict[str, Any]:  # fmt: skip
    from optuna.trial import TrialState

    from flexlink.plotting.studies import plot_tuning_history

    stale = {k for k in study.user_attrs if k.startswith("stale_")}
    trials = [t for t in study.get_trials(deepcopy=False)
              if f"stale_{t.number}" not in stale and t.state != TrialState.RUNNING]  # fmt: skip
    history = [{"number": t.number, "state": t.state.name, "value": t.value, "params": t.params,
                "reason": t.user_attrs.get("reason", ""), "dir": t.user_attrs.get("dir")}
               for t in trials]  # fmt: skip
    write_text_atomic(json.dumps(history, indent=2) + "\n", out / "history.json")
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    best_file = None
    best_value, best_params = None, None
    if complete:
        best = study.best_trial
        best_value, best_params = best.value, best.params
        best_file = out / "best.toml"
        write_text_atomic(best_experiment_toml(spec, best.params, best.value), best_file)
    plot_tuning_history([h["number"] for h in history], [h["value"] for h in history],
                        spec.settings.direction, spec.settings.objective,
                        out / "history.png")  # fmt: skip
    return {
        "n_trials": len(trials),
        "n_complete": len(complete),
        "n_failed": sum(1 for t in trials if t.state == TrialState.FAIL),
        "best_value": best_value,
        "best_params": best_params,
        "best_file": str(best_file) if best_file else None,
        "history_file": str(out / "history.png"),
        "wall_time_s": wall,
        "interrupted": interrupted,
        "n_finished": n_finished,
    }
