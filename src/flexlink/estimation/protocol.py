"""The step protocol every state estimator of the closed loop implements.

Every sample ``k`` the runner (:func:`flexlink.simulation.run_closed_loop`) calls
``update(y)`` with the new measurement ``[encoder angles, gauge readings]`` and hands the
record's ``x`` (the estimate ``[u, q, u̇, q̇]`` in the prediction model's coordinates) to the
controller; after the torque went out and the plant moved, ``predict(w)`` with the torque held
over the interval. ``reset(x0)`` starts it at the plan's first configuration, at rest.

The record of ``update`` must have ``x``; the runner also records its ``innovation`` (one entry
per measurement), ``nis`` and ``trace_P`` when it has them (NaN otherwise). An estimator that
cannot go on raises :class:`~flexlink.errors.SimulationError` from ``predict``: the run stops
there, with the reason.

An estimator that propagates with the runner's linearised prediction model
(:class:`ModelBasedEstimator`, the EKF's covariance) gets each relinearised model through
``set_model(linearization)`` when it comes into force, after that sample's ``update``.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["Estimator", "ModelBasedEstimator"]


@runtime_checkable
class Estimator(Protocol):
    """A small, resettable discrete-time state estimator (module docstring: the protocol)."""

    def reset(self, x0: np.ndarray) -> None:
        """Restart from the estimate ``x0``."""
        ...

    def update(self, y: np.ndarray) -> Any:
        """Correct with the measurement ``y``; a record with the estimate ``x``."""
        ...

    def predict(self, w: np.ndarray) -> Any:
        """Advance one sample with the torque ``w`` held over it."""
        ...


@runtime_checkable
class ModelBasedEstimator(Estimator, Protocol):
    """An estimator propagating with the linearised model, refreshed by the runner."""

    def set_model(self, linearization: Any) -> None:
        """Make a :class:`~flexlink.simulation.prediction.Linearization` (``Ad``, ``Bd``,
        ``C_z``, ``C_y``) the model in force."""
        ...
