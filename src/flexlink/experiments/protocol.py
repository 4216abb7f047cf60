"""What the registry's factories, the metrics, the run's result and the writer of its directory
read of a built experiment: :class:`BuiltExperiment`.

:class:`flexlink.experiments.runner.Experiment` is one. Typing their argument with this protocol
spares them an import of the runner, which imports them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    import numpy as np

    from flexlink.dynamics import ERLSModel
    from flexlink.planning import Trajectory
    from flexlink.simulation.closed_loop import LoopSettings
    from flexlink.simulation.prediction import PredictionModel
    from flexlink.simulation.sensors import SensorSettings

__all__ = ["BuiltExperiment"]


class BuiltExperiment(Protocol):
    """A built experiment, ready to run or having run.

    Attributes
    ----------
    config
        The experiment's validated settings (:class:`flexlink.experiments.config.ExperimentConfig`).
    plant, prediction
        The simulated plant and the controller's prediction model.
    trajectory
        The planned motion.
    sensors, loop
        The sensors' and the loop's settings.
    """

    config: Any
    plant: ERLSModel
    prediction: ERLSModel
    trajectory: Trajectory
    sensors: SensorSettings
    loop: LoopSettings

    def prediction_model(
        self, model: ERLSModel | None = None, substeps: int | None = None
    ) -> PredictionModel:
        """A new linearised-model factory with the experiment's outputs."""
        ...

    def initial_estimate(self) -> np.ndarray:
        """The estimate a run starts from: the plan's first configuration, at rest."""
        ...

    def make_controller(self) -> Any:
        """A new controller of the experiment's ``controller.kind``."""
        ...
