"""The paper's controller in the closed loop: velocity-form MPC, optionally behind a low-pass.

:class:`PredictiveController` implements the :class:`~flexlink.control.protocol.Controller`
step protocol around :class:`~flexlink.control.mpc.MPC`. With an
:class:`~flexlink.control.input_filter.InputFilter` the MPC predicts with the model augmented by
the filter's states (which it knows exactly: it runs the filter) and the motors get the filtered
command, clipped into the torque bounds. With the Riccati terminal cost, the state the plan asks
for at the end of the horizon comes from the reference preview
(:func:`~flexlink.control.mpc.planned_increment_map`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from flexlink.control.input_filter import InputFilter
from flexlink.control.mpc import MPC, MPCStepInfo, PreparedModel, planned_increment_map
from flexlink.control.protocol import LinearForm
from flexlink.control.settings import MPCSettings
from flexlink.errors import ConfigurationError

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
        self._terminal_reference = self._terminal_map(linearization)
        self.mpc = MPC(settings)
        self.mpc.set_model(*self._model(linearization), self._terminal_reference)
        self._bounds = (settings.w_min, settings.w_max)

    @property
    def horizon(self) -> int:
        """The prediction horizon ``Hp``: rows of the reference preview."""
        return self.settings.Hp

    @property
    def horizons(self) -> dict[str, int]:
        """The prediction and control horizons, ``{"Hp": …, "Hc": …}``."""
        return {"Hp": self.settings.Hp, "Hc": self.settings.Hc}

    @property
    def failures(self) -> int:
        """QP solves that failed since the last reset (the safe fallback was applied)."""
        return self.mpc.failures

    def _terminal_map(self, lin: Any) -> np.ndarray | None:
        """The plan's state increment at ``k+Hp`` from the preview (Riccati terminal only)."""
        if self.settings.terminal != "riccati":
            return None
        n_q = lin.Bd.shape[1]  # one motor per crank
        n_u = lin.Ad.shape[0] // 2 - n_q
        n_extra = self.input_filter.n_states if self.input_filter is not None else 0
        return planned_increment_map(
            n_u, n_q, self.settings.Hp, lin.C_z.shape[0], self.settings.Ts, n_extra
        )

    def _model(self, lin: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.input_filter is None:
            return lin.Ad, lin.Bd, lin.C_z
        n = self.input_filter.substeps
        if n == 1:
            return self.input_filter.augment(lin.Ad, lin.Bd, lin.C_z)
        gains = getattr(lin, "input_gains", None)
        if gains is None or gains.shape[0] != n:
            raise ConfigurationError(
                f"the input filter runs {n} times per sample: the prediction model must be "
                f"linearised over {n} sub-intervals (PredictionModel input_substeps)"
            )
        return self.input_filter.augment(lin.Ad_sub, lin.Bd_sub, lin.C_z)

    def _state(self, x: np.ndarray) -> np.ndarray:
        return x if self.input_filter is None else np.concatenate([x, self.input_filter.state])

    def reset(self, x0: np.ndarray, w0: np.ndarray) -> None:
        """Start at rest at the torque ``w0`` with the estimate ``x0``."""
        if self.input_filter is not None:
            self.input_filter.reset(w0)
        self.mpc.reset(w0, self._state(x0))

    def step(self, x_hat: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, MPCStepInfo]:
        """The torque for this sample (one row per sub-interval when the drive smooths the
        filter's output) and the MPC's step record."""
        w, info = self.mpc.step(self._state(x_hat), reference)
        if self.input_filter is not None:  # the motors get the filtered command, within bounds
            w = np.clip(self.input_filter.step(w), *self._bounds)
            if self.input_filter.substeps == 1:
                w = w[0]
        return w, info

    def prepare_model(self, linearization: Any) -> PreparedModel:
        """The QP matrices of a new model (thread-safe: nothing changes here)."""
        return self.mpc.prepare_model(*self._model(linearization), self._terminal_reference)

    def set_prepared(self, prepared: PreparedModel) -> None:
        """Swap in a model from :meth:`prepare_model`."""
        self.mpc.set_prepared(prepared)

    def linear_form(self, linearization: Any) -> LinearForm:
        """The unconstrained MPC on ``linearization``, through the input filter if any
        (:class:`~flexlink.control.protocol.LinearForm`); nothing here changes."""
        law = MPC(self.settings)
        law.set_model(*self._model(linearization), self._terminal_reference)
        return LinearForm(law, self.settings, self.settings.Ts, self.input_filter)
