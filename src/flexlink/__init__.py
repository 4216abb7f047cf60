"""flexlink: model, simulate and control flexible-link manipulators."""

from __future__ import annotations

import os
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from flexlink.control import Controller
    from flexlink.estimation import Estimator
    from flexlink.experiments.config import ExperimentConfig
    from flexlink.experiments.result import RunResult

try:
    __version__ = version("flexlink")
except PackageNotFoundError:  # pragma: no cover - running from a source tree without install
    __version__ = "0.0.0"

__all__ = ["Experiment", "RunResult", "__version__", "run"]


def __getattr__(name: str):  # the API is imported on first use: `flexlink --version` stays fast
    if name == "Experiment":
        from flexlink.experiments.runner import Experiment

        return Experiment
    if name == "RunResult":
        from flexlink.experiments.result import RunResult

        return RunResult
    raise AttributeError(f"module 'flexlink' has no attribute {name!r}")


def run(
    source: str | os.PathLike[str] | ExperimentConfig,
    duration: float | None = None,
    progress: bool = False,
    controller: Controller | None = None,
    estimator: Estimator | None = None,
    **overrides: Any,
) -> RunResult:
    """Run an experiment (a shipped name, a file or a configuration); return its RunResult.

    ``flexlink.run("paper", duration=0.05)``; the other keyword arguments are overrides of
    dotted keys written with ``__``: ``flexlink.run("paper", plant__mass_factor=1.1)``.

    Parameters
    ----------
    source
        A shipped experiment's name (``"paper"``), an experiment file or an
        :class:`~flexlink.experiments.ExperimentConfig`.
    duration
        Simulated time in s (default: the trajectory plus the settling time).
    progress
        Show a progress bar on stderr (when it is a terminal).
    controller, estimator
        Objects to run instead of the experiment's own (:mod:`flexlink.control.protocol`,
        :mod:`flexlink.estimation.protocol`).
    **overrides
        Keys of the experiment, ``table__key=value``.

    Raises
    ------
    ConfigurationError
        If an argument, a key or a value is invalid (naming it and what is valid).
    UserCodeError
        If a user-supplied controller or estimator raises or returns an invalid value.
    """
    from flexlink.experiments.runner import Experiment

    changes = {key.replace("__", "."): value for key, value in overrides.items()}
    experiment = Experiment.load(source, changes)
    return experiment.run(duration=duration, progress=progress, controller=controller,
                          estimator=estimator)  # fmt: skip
