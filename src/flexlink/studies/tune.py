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
command resumes it. The study records its definition (everything in the file but ``trials``):
a rerun whose definition changed (another direction, objective, searched key or bound, scenario,
duration or base experiment) is refused, unless ``force``, which starts a new study in the same
``study.db`` (the old one is kept there, never mixed with the new one; its trial folders stay).
A folder that holds a single run or a sweep is never used.

Each trial is a sweep of the scenarios with the trial's values applied to the base experiment, run
by :func:`flexlink.studies.sweep.run_sweep` on the same Dask client into
``DIR/trials/<hash of the definition and the values>/`` (so a trial interrupted by a kill is
resumed with the same values and its finished runs are kept). A trial fails when one of its runs
diverges (class ``diverged``) or fails (``user_code``, ``bad_input`` or ``bug``, as the run's
failure), when its values are invalid for the experiment (``bad_input``), or when the objective
is not finite (``objective``: a division by zero, an overflow, a metric without a value); its
reason and class are kept with it. Several trials run at once when the scenarios are fewer than
the workers. At the end ``DIR/best.toml`` (an experiment file: the base with the best values, for
``flexlink run``), ``DIR/history.json`` and ``DIR/history.png`` are written.

A tuning in which no trial completed is no success: :func:`tuning_exit_code` gives its exit code.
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

from flexlink.atomic import check_writable_directory, exists, is_directory, write_text_atomic
from flexlink.errors import (
    EXIT_BAD_INPUT,
    EXIT_BUG,
    EXIT_DIVERGED,
    EXIT_OK,
    EXIT_USER_CODE,
    ConfigurationError,
    FlexlinkError,
    OutputError,
)
from flexlink.experiments.config import ExperimentConfig
from flexlink.experiments.runner import with_overrides
from flexlink.interrupts import InterruptGuard
from flexlink.results.folders import STUDY_FILE, markers_of_other_kinds
from flexlink.studies.engine import check_scheduler_address, dask_client
from flexlink.studies.index import FAILURE_CLASSES, INDEX_FILE, read_index
from flexlink.studies.objective import Objective
from flexlink.studies.spec import (
    GridAxis,
    RandomAxis,
    SweepSettings,
    SweepSpec,
    _check_axes,
    _Key,
    _Table,
    expand_runs,
    parse_table,
    read_toml,
    resolve_base,
)
from flexlink.studies.sweep import run_sweep

__all__ = [
    "TRIAL_FAILURES",
    "SearchParam",
    "TuneFile",
    "TuneSettings",
    "TuneSpec",
    "check_tune_out",
    "load_tuning",
    "run_tuning",
    "tuning_exit_code",
]

STUDY_NAME = "flexlink-tune"
"""Name of the first study in ``study.db``; a study started with ``force`` adds ``-2``, ``-3``…"""
TRIAL_FAILURES = ("diverged", *FAILURE_CLASSES, "objective")
"""Classes of a failed trial: a run diverged, a run failed (by its class), no objective value."""
_TRIAL_EXIT_CODES = {"bug": EXIT_BUG, "user_code": EXIT_USER_CODE, "bad_input": EXIT_BAD_INPUT,
                     "objective": EXIT_BAD_INPUT, "diverged": EXIT_DIVERGED}  # fmt: skip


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

    def definition(self) -> dict[str, Any]:
        """Everything that defines the study (the file but ``trials``), JSON-ready."""
        settings = self.settings.model_dump(mode="json")
        settings.pop("trials")
        return {"base": self.base.model_dump(mode="json"), "tune": settings}

    @property
    def fingerprint(self) -> str:
        """12 hex digits of a hash of :meth:`definition`."""
        text = json.dumps(self.definition(), sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:12]


def tuning_exit_code(failed: dict[str, int], n_complete: int) -> int:
    """The exit code of a tuning from its trials (:mod:`flexlink.errors`).

    Parameters
    ----------
    failed
        Failed trials by class (:data:`TRIAL_FAILURES`).
    n_complete
        Trials with an objective value.

    Returns
    -------
    int
        A bug in a trial: 1; a user's controller or estimator that failed: 5. Otherwise 0 when a
        trial completed; when none did, the code of the failures' worst class (bad input or no
        objective value 2, diverged 4).
    """
    for name in ("bug", "user_code"):
        if failed.get(name):
            return _TRIAL_EXIT_CODES[name]
    if n_complete:
        return EXIT_OK
    for name in ("bad_input", "objective", "diverged"):
        if failed.get(name):
            return _TRIAL_EXIT_CODES[name]
    return EXIT_BAD_INPUT  # no trial at all: nothing was tuned


def check_tune_out(out: Path, cli: bool = False) -> None:
    """Fail if ``out`` cannot hold a tuning: not writable, or a single run's or a sweep's folder.

    Parameters
    ----------
    out
        The tuning directory.
    cli
        Name the command's option (``--out``) instead of the Python argument (``out``).

    Raises
    ------
    OutputError
        If ``out`` cannot be written, or holds a run or a sweep (never written into).
    """
    option = "--out" if cli else "out"
    check_writable_directory(out, option)
    if not is_directory(out, option):
        return
    for name, what in markers_of_other_kinds("tuning").items():
        if exists(out / name, option):
            raise OutputError(
                f"{option} {str(out)!r} holds {what} ({name}); a tuning is written into a folder "
                f"of its own: give another {option}"
            )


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
    scenarios = spec.tune.scenarios()  # every scenario value and the duration, checked once
    _check_axes(scenarios, base, str(path), expand_runs(scenarios, base), table="tune")
    return TuneSpec(path, spec.tune, base, base_name)


def _values_dir(values: dict[str, Any], fingerprint: str = "") -> str:
    text = json.dumps([fingerprint, values], sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _suggest(trial: Any, params: list[SearchParam]) -> dict[str, Any]:
    values: dict[str, Any] = {}
    for p in params:
        if p.integer:
            values[p.key] = trial.suggest_int(p.key, int(p.low), int(p.high), log=p.log)
        else:
            values[p.key] = trial.suggest_float(p.key, p.low, p.high, log=p.log)
    return values


@dataclass(frozen=True)
class _TrialResult:
    """What one trial gave: its value, or why it has none (reason and class)."""

    value: float | None
    reason: str
    failure: str
    folder: str


def _run_trial(spec: TuneSpec, values: dict[str, Any], out: Path, guard: InterruptGuard,
               client: Any) -> _TrialResult:  # fmt: skip
    """Run one trial's scenarios; return its value, or the reason and class of its failure."""
    folder = out / "trials" / _values_dir(values, spec.fingerprint)
    try:
        base = with_overrides(spec.base, values, source=f"{spec.path}: trial values {values}")
    except FlexlinkError as exc:
        return _TrialResult(None, str(exc), "bad_input", str(folder))
    settings = spec.settings.scenarios()
    sweep = SweepSpec(spec.path, settings, base, spec.base_name, expand_runs(settings, base))
    outcome = run_sweep(sweep, folder, guard, client=client, report=False)
    if outcome.interrupted is not None:
        return _TrialResult(None, "interrupted", "", str(folder))
    rows = read_index(folder / INDEX_FILE)
    bad = [r for r in rows if r["status"] != "complete"]
    if bad:
        failed = [r for r in bad if r["status"] == "failed"]
        first = failed[0] if failed else bad[0]
        why = f"{len(bad)} of {len(rows)} run(s) {first['status']}: {first.get('error') or ''}"
        failure = "diverged"
        if failed:
            classes = {r.get("failure") for r in failed}
            failure = next((c for c in ("bug", "user_code", "bad_input") if c in classes), "bug")
        return _TrialResult(None, why.strip(), failure, str(folder))
    try:
        value = spec.objective.evaluate(rows)
    except ValueError as exc:
        raise ConfigurationError(f"{spec.path}: tune.objective: {exc}") from None
    if not math.isfinite(value):
        return _TrialResult(None, spec.objective.explain(value), "objective", str(folder))
    return _TrialResult(value, "", "", str(folder))


def _study_names(storage: Any) -> list[str]:
    """The tuning's studies in ``storage``, oldest first."""
    import optuna

    names = [n for n in optuna.get_all_study_names(storage)
             if n == STUDY_NAME or n.startswith(f"{STUDY_NAME}-")]  # fmt: skip

    def number(name: str) -> int:
        tail = name.removeprefix(STUDY_NAME).lstrip("-")
        return int(tail) if tail.isdigit() else 1

    return sorted(names, key=number)


def _changes(old: dict[str, Any], new: dict[str, Any]) -> str:
    """What differs between two study definitions, in a few words."""
    parts = []
    old_t, new_t = old.get("tune", {}), new.get("tune", {})
    for key in ("direction", "objective"):
        if old_t.get(key) != new_t.get(key):
            parts.append(f"{key} {old_t.get(key)!r} -> {new_t.get(key)!r}")
    old_keys = [p.get("key") for p in old_t.get("param", [])]
    new_keys = [p.get("key") for p in new_t.get("param", [])]
    if old_keys != new_keys:
        parts.append(f"searched keys {old_keys} -> {new_keys}")
    elif old_t.get("param") != new_t.get("param"):
        parts.append("the searched keys' bounds or scale")
    rest = {k for k in {*old_t, *new_t} if k not in ("direction", "objective", "param")}
    if any(old_t.get(k) != new_t.get(k) for k in rest):
        parts.append("the scenarios, seed or duration")
    if old.get("base") != new.get("base"):
        parts.append("the base experiment")
    return "; ".join(parts) or "its settings"


def _open_study(spec: TuneSpec, out: Path, force: bool, cli: bool) -> Any:
    """The study of ``out/study.db`` for ``spec``: resumed, new, or refused (see module doc)."""
    import optuna

    path = out / STUDY_FILE
    flag, option = ("--force", "--out") if cli else ("force=True", "out")
    storage_url = f"sqlite:///{path}"
    definition = spec.definition()
    try:
        storage = optuna.storages.RDBStorage(storage_url)
        names = _study_names(storage)
        name = names[-1] if names else STUDY_NAME
        study = optuna.create_study(study_name=name, storage=storage, load_if_exists=True,
                                    direction=spec.settings.direction)  # fmt: skip
        stored = study.user_attrs.get("definition")
        if stored is None and study.trials:  # a study of an older flexlink: what it shows
            stored = {"tune": {"direction": study.direction.name.lower(),
                               "param": [{"key": k} for k in study.trials[0].params]}}  # fmt: skip
            known = {"tune": {"direction": definition["tune"]["direction"],
                              "param": [{"key": p["key"]} for p in
                                        definition["tune"]["param"]]}}  # fmt: skip
            stored = definition if stored == known else stored
        if stored is not None and stored != definition:
            if not force:
                raise ConfigurationError(
                    f"{option} {str(out)!r} holds another tuning ({_changes(stored, definition)}"
                    f"); give another {option}, or pass {flag} to start a new study there (the "
                    "old one is kept in study.db, not mixed with the new one)"
                )
            name = f"{STUDY_NAME}-{len(names) + 1 if names else 2}"
            study = optuna.create_study(study_name=name, storage=storage,
                                        direction=spec.settings.direction)  # fmt: skip
        study.set_user_attr("definition", definition)
    except FlexlinkError:
        raise
    except Exception as exc:  # the database's own errors (sqlalchemy, sqlite3)
        text = " ".join(str(exc).split("\n")[0].split()) or type(exc).__name__
        raise ConfigurationError(
            f"{str(path)!r} is not a readable Optuna study ({text}); move it away or give "
            f"another {option}"
        ) from None
    return name, storage


def _trial_failure(trial: Any) -> str:
    value = trial.user_attrs.get("failure")
    return value if value in TRIAL_FAILURES else "bug"


def run_tuning(
    spec: TuneSpec,
    out: Path,
    guard: InterruptGuard,
    workers: int | None = None,
    scheduler: str | None = None,
    client: Any = None,
    progress: Any = None,
    force: bool = False,
    cli: bool = False,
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
    force
        Start a new study when ``out`` holds one of another definition (see the module doc).
    cli
        Name the command's options (``--out``, ``--force``) in the messages.

    Returns
    -------
    dict
        Counts of the trials (``n_complete``, ``n_failed``, ``n_failed_by_class``), the best
        value, parameters and file, ``interrupted`` (and ``interrupted_by``: the signal's name),
        ``exit_code`` (:func:`tuning_exit_code`) and ``verdict`` (why it is no success, or
        ``""``).
    """
    import optuna
    from optuna.trial import TrialState

    start = time.perf_counter()
    check_tune_out(out, cli)
    if client is None and scheduler is not None:
        check_scheduler_address(scheduler, "--scheduler" if cli else "scheduler")
    out.mkdir(parents=True, exist_ok=True)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    name, storage = _open_study(spec, out, force, cli)
    study = optuna.load_study(study_name=name, storage=storage)
    # A resumed call must not draw the first call's values again: seed by the trials so far.
    sampler = optuna.samplers.TPESampler(seed=spec.settings.seed + len(study.trials))
    study = optuna.load_study(study_name=name, storage=storage, sampler=sampler)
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
        return _write_outputs(spec, out, study, finished(), time.perf_counter() - start, None)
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
                result = future.result()
                trial.set_user_attr("dir", result.folder)
                if result.reason == "interrupted":
                    continue  # left RUNNING: the next call tries these values again
                if result.value is None:
                    trial.set_user_attr("reason", result.reason)
                    trial.set_user_attr("failure", result.failure)
                    study.tell(trial, state=TrialState.FAIL)
                else:
                    study.tell(trial, result.value)
        for future in running:
            future.result()
    stopped = guard.interrupted() if guard.requested else None
    return _write_outputs(spec, out, study, finished(), time.perf_counter() - start,
                          stopped)  # fmt: skip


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
                   interrupted: Any) -> dict[str, Any]:  # fmt: skip
    from optuna.trial import TrialState

    from flexlink.plotting.studies import plot_tuning_history

    stale = {k for k in study.user_attrs if k.startswith("stale_")}
    trials = [t for t in study.get_trials(deepcopy=False)
              if f"stale_{t.number}" not in stale and t.state != TrialState.RUNNING]  # fmt: skip
    history = [{"number": t.number, "state": t.state.name, "value": t.value, "params": t.params,
                "reason": t.user_attrs.get("reason", ""),
                "failure": _trial_failure(t) if t.state == TrialState.FAIL else "",
                "dir": t.user_attrs.get("dir")} for t in trials]  # fmt: skip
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
    failed = [t for t in trials if t.state == TrialState.FAIL]
    by_class = {c: sum(1 for t in failed if _trial_failure(t) == c) for c in TRIAL_FAILURES}
    code = tuning_exit_code(by_class, len(complete))
    verdict = ""
    if code != EXIT_OK:
        parts = ", ".join(f"{n} {c.replace('_', ' ')}" for c, n in by_class.items() if n)
        reasons = [t.user_attrs.get("reason", "") for t in failed]
        first = next((r for r in reasons if r), "")
        head = "no trial completed" if not complete else "some trials failed"
        verdict = f"{head}: {len(failed)} of {len(trials)} failed ({parts})"
        verdict += f"; first reason: {first}" if first else ""
    return {
        "n_trials": len(trials),
        "n_complete": len(complete),
        "n_failed": len(failed),
        "n_failed_by_class": by_class,
        "exit_code": code,
        "verdict": verdict,
        "best_value": best_value,
        "best_params": best_params,
        "best_file": str(best_file) if best_file else None,
        "history_file": str(out / "history.png"),
        "wall_time_s": wall,
        "interrupted": interrupted is not None,
        "interrupted_by": interrupted.signal_name if interrupted is not None else None,
        "interrupted_exit_code": interrupted.exit_code if interrupted is not None else None,
        "n_finished": n_finished,
    }
