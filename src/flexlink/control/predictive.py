"""The paper's controller in the closed loop: velocity-form MPC, optionally behind a low-pass.

:class:`PredictiveController` implements the :class:`~flexlink.control.protocol.Controller`
step protocol around :class:`~flexlink.control.mpc.MPC`. With an
:class:`~flexlink.control.input_filter.InputFilter` the MPC predicts with the model augmented by
the filter's states (which it knows exactly: it runs the filter) and the motors get the filtered
command, clipped into the torque bounds.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from flexlink.control.input_filter import InputFilter
from flexlink.control.mpc import MPC, MPCStepInfo, PreparedModel
from flexlink.control.settings import MPCSettings

__all__ = ["PredictiveController"]


class PredictiveController:
    """MPC with reference lookahead, as a closed-loop controller.

    Parameters
    ----------
    settings
        The MPC's settings (horizons, weights, bounds, solver).
    linearization
        The first prediction model: anything with ``Ad``, ``Bd`` and ``C_z``.
    input_filter
        A low-pass between the MPC and the motors, or ``None``.
    """

    def __init__(
        self, settings: MPCSettings, linearization: Any, input_filter: InputFilter | None = None
    ) -> None:
        self.settings = settings
        self.input_filter = input_filter
        self.mpc = MPC(settings, *self._model(linearization))
        self._bounds = (settings.w_min, settings.w_max)

    @property
    def horizon(self) -> int:
        """The prediction horizon ``Hp``: rows of the reference preview."""
        return self.settings.Hp

    @property
    def failures(self) -> int:
        """QP solves that failed since the last reset (the safe fallback was applied)."""
        return self.mpc.failures

    def _model(self, lin: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.input_filter is None:
            return lin.Ad, lin.Bd, lin.C_z
        return self.input_filter.augment(lin.Ad, lin.Bd, lin.C_z)

    def _state(self, x: np.ndarray) -> np.ndarray:
        return x if self.input_filter is None else np.concatenate([x, self.input_filter.state])

    def reset(self, x0: np.ndarray, w0: np.ndarray) -> None:
        """Start at rest at the torque ``w0`` with the estimate ``x0``."""
        if self.input_filter is not None:
            self.input_filter.reset(w0)
        self.mpc.reset(w0, self._state(x0))

    def step(self, x_hat: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, MPCStepInfo]:
        """The torque for this sample and the MPC's step record."""
        w, info = self.mpc.step(self._state(x_hat), reference)
        if self.input_filter is not None:  # the motors get the filtered command, within bounds
            w = np.clip(self.input_filter.step(w), *self._bounds)
        return w, info

    def prepare_model(self, linearization: Any) -> PreparedModel:
        """The QP matrices of a new model (thread-safe: nothing changes here)."""
        return self.mpc.prepare_model(*self._model(linearization))

    def set_prepared(self, prepared: PreparedModel) -> None:
        """Swap in a model from :meth:`prepare_model`."""
        self.mpc.set_prepared(prepared)
