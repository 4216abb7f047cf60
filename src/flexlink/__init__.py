"""flexlink: model, simulate and control flexible-link manipulators."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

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


def run(source, duration: float | None = None, progress: bool = False, controller=None,
        estimator=None, **overrides):  # fmt: skip
    """Run an experiment (a shipped name, a file or a configuration); return its RunResult.

    ``flexlink.run("paper", duration=0.05)``; ``controller`` and ``estimator`` run others than
    the experiment's (:mod:`flexlink.control.protocol`, :mod:`flexlink.estimation.protocol`);
    the other keyword arguments are overrides of dotted keys written with ``__``:
    ``flexlink.run("paper", plant__mass_factor=1.1)``.
    """
    from flexlink.experiments.runner import Experiment

    changes = {key.replace("__", "."): value for key, value in overrides.items()}
    experiment = Experiment.load(source, changes)
    return experiment.run(duration=duration, progress=progress, controller=controller,
                          estimator=estimator)  # fmt: skip
