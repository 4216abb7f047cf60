"""Experiments as data: TOML files, their validation, and running them."""

from flexlink.experiments.config import (
    ExperimentConfig,
    paper_experiment_path,
    shipped_experiments,
)
from flexlink.experiments.runner import (
    Experiment,
    build_experiment,
    load_experiment,
    run_experiment,
    with_overrides,
)

__all__ = [
    "Experiment",
    "ExperimentConfig",
    "build_experiment",
    "load_experiment",
    "paper_experiment_path",
    "run_experiment",
    "shipped_experiments",
    "with_overrides",
]
