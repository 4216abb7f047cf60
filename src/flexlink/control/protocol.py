"""The step protocol every controller of the closed loop implements.

The runner (:func:`flexlink.simulation.run_closed_loop`) drives a controller sample by sample:

1. ``reset(x0, w0)`` once, with the initial estimate and the torque before the first sample;
2. every sample ``k``, after the estimator's update: ``step(x_hat, reference)`` returns the
   torque to apply and an info record. ``reference`` is the preview of the plan,
   ``(horizon, n_z)``: row ``i`` holds the planned crank angles at ``t_k + (i + 1) Ts`` in its
   first columns (zeros for the penalised elastic outputs after them).

A controller that predicts with the linearised model (:class:`ModelBasedController`) also gets
the model refreshed: every ``relinearize_every`` samples the runner calls
``prepare_model(linearization)`` (in a worker thread when the loop has a model latency: it must
not change the controller) and, ``model_latency_steps`` samples later, ``set_prepared`` with its
result, before that sample's ``step``.

The info record may be ``None``; otherwise the runner records its ``status``, ``iterations``,
``solve_time_s`` and ``solver_time_s`` when it has them. A ``failures`` attribute, if any, is
reported as the run's QP failures. Controllers keep only the state they need between samples;
the runner records the history.

The linear analyses (closed-loop poles, mismatch grids, disk margins) ask a controller for its
linear form: :func:`linear_form` returns what ``linear_form(linearization)`` of a
:class:`LinearController` gives, a :class:`LinearForm`, or ``None`` for a controller without one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["Controller", "LinearController", "LinearForm", "ModelBasedController", "linear_form"]


@runtime_checkable
class Controller(Protocol):
    """A small, resettable discrete-time controller (module docstring: the step protocol)."""

    @property
    def horizon(self) -> int:
        """Rows of the reference preview each step needs (1 for a controller without one)."""
        ...

    def reset(self, x0: np.ndarray, w0: np.ndarray) -> None:
        """Forget the past: ``x0`` is the first estimate, ``w0`` the torque held before."""
        ...

    def step(self, x_hat: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, Any]:
        """The torque for this sample (shape (n_q,)) and an info record (or ``None``).

        Parameters
        ----------
        x_hat : numpy.ndarray
            Current state estimate ``[u, q, u̇, q̇]`` in the prediction model's coordinates.
        reference : numpy.ndarray
            The preview of the plan, shape (``horizon``, n_z).
        """
        ...


@runtime_checkable
class ModelBasedController(Controller, Protocol):
    """A controller predicting with the linearised, discretised model, refreshed by the runner."""

    def prepare_model(self, linearization: Any) -> Any:
        """Everything a model swap needs, from a
        :class:`~flexlink.simulation.prediction.Linearization` (``Ad``, ``Bd``, ``C_z``,
        ``C_y``); must leave the controller unchanged."""
        ...

    def set_prepared(self, prepared: Any) -> None:
        """Make a prepared model the current one."""
        ...


@dataclass(frozen=True)
class LinearForm:
    """A controller away from its bounds, as the linear analyses need it.

    Attributes
    ----------
    law : object
        The unconstrained velocity-form law on the linearisation it was asked at:
        ``Δw(k) = −K_x [x(k) − x(k−1); C x(k)]`` (``first_move_gains``, ``output_matrix``,
        ``nx``, ``nu``: :class:`~flexlink.control.mpc.MPC`), with the input filter's states in
        ``x`` when there is one.
    settings : object
        The settings the law was built from (:class:`~flexlink.control.settings.MPCSettings`).
    Ts : float
        Sample time, s.
    input_filter : object or None
        The low-pass between the law and the motors
        (:class:`~flexlink.control.input_filter.InputFilter`), or ``None``.
    """

    law: Any
    settings: Any
    Ts: float
    input_filter: Any = None


@runtime_checkable
class LinearController(Controller, Protocol):
    """A controller with a linear form (module docstring)."""

    def linear_form(self, linearization: Any) -> LinearForm | None:
        """The controller's unconstrained law on ``linearization`` (``Ad``, ``Bd``, ``C_z``)."""
        ...


def linear_form(controller: object, linearization: Any) -> LinearForm | None:
    """``controller.linear_form(linearization)``, or ``None`` for a controller without one."""
    method = getattr(controller, "linear_form", None)
    return method(linearization) if callable(method) else None
