"""What the metrics, the run's result and the writer of its directory read of the experiment
that ran: :class:`RanExperiment`.

:class:`flexlink.experiments.runner.Experiment` is one. Typing their argument with this protocol
spares them an import of the runner, which imports them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from flexlink.dynamics import ERLSModel
    from flexlink.planning import Trajectory

__all__ = ["RanExperiment"]


class RanExperiment(Protocol):
    """The experiment a run was made of.

    Attributes
    ----------
    config
        The experiment's settings (:class:`flexlink.experiments.config.ExperimentConfig`).
    plant, prediction
        The simulated plant and the controller's prediction model.
    trajectory
        The planned motion.
    """

    config: Any
    plant: ERLSModel
    prediction: ERLSModel
    trajectory: Trajectory
