"""The metrics of a recorded run of an experiment, for the controller that ran, with its health.

The horizons recorded are those of the controller that ran (the record's ``metadata``
``"controller"``, :meth:`~flexlink.experiments.runner.Experiment.simulate`): ``Hp`` and ``Hc``
for a controller that reports them (the MPC's ``horizons``), the preview length ``horizon``
otherwise.
"""

from __future__ import annotations

from typing import Any

from flexlink.experiments.protocol import BuiltExperiment
from flexlink.results.health import assess_health
from flexlink.results.metrics import compute_metrics
from flexlink.simulation.closed_loop import ClosedLoopResult

__all__ = ["run_metrics"]


def run_metrics(experiment: BuiltExperiment, record: ClosedLoopResult) -> dict[str, Any]:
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
    ran = record.metadata.get("controller") or {}
    if "Hp" in ran:
        horizons: dict[str, Any] = {"Hp": ran["Hp"], "Hc": ran.get("Hc")}
    else:
        horizons = {"horizon": ran.get("horizon")}
    loop = experiment.loop
    metrics = compute_metrics(record, experiment.plant, experiment.trajectory, loop.Ts_s,
                              **horizons)  # fmt: skip
    limits = experiment.config.limits.model_dump()
    metrics.update(assess_health(record, metrics, limits, loop.torque_bounds))
    metrics["status"] = "complete" if record.completed else "incomplete"
    return metrics
