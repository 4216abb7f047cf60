"""The metrics of a recorded run of an experiment, for the controller that ran, with its health.

The horizons recorded are those of the controller that ran (the record's ``metadata``
``"controller"``, :meth:`~flexlink.experiments.runner.Experiment.simulate`): ``Hp`` and ``Hc``
for the MPC, the preview length ``horizon`` for a controller of another kind.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from flexlink.results.health import assess_health
from flexlink.results.metrics import compute_metrics
from flexlink.simulation.closed_loop import ClosedLoopResult

if TYPE_CHECKING:
    from flexlink.experiments.runner import Experiment

__all__ = ["run_metrics"]


def run_metrics(experiment: Experiment, record: ClosedLoopResult) -> dict[str, Any]:
    """The metrics of a recorded run of ``experiment``, with its health verdict.

    Parameters
    ----------
    experiment
        The built experiment that ran.
    record
        Its recorded run.

    Returns
    -------
    dict
        :func:`~flexlink.results.metrics.compute_metrics`, the health verdict
        (:func:`~flexlink.results.health.assess_health`) and ``status``.
    """
    c = experiment.config.controller
    ran = record.metadata.get("controller") or {"kind": c.kind}
    if ran.get("kind") == "mpc":
        horizons: dict[str, Any] = {"Hp": c.Hp, "Hc": c.Hc}
    else:
        horizons = {"horizon": ran.get("horizon")}
    metrics = compute_metrics(record, experiment.plant, experiment.trajectory, c.Ts_s,
                              **horizons)  # fmt: skip
    bounds = (c.torque_min_Nm, c.torque_max_Nm)
    metrics.update(assess_health(record, metrics, experiment.config.limits.model_dump(), bounds))
    metrics["status"] = "complete" if record.completed else "incomplete"
    return metrics
