"""The interface every controller of the closed loop implements."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["Controller"]


@runtime_checkable
class Controller(Protocol):
    """A small, resettable discrete-time controller.

    It keeps only the internal state it needs between samples (e.g. the previous input);
    the closed-loop runner records the history.
    """

    def reset(self, w0: np.ndarray | None = None) -> None:
        """Forget the past; ``w0`` is the input applied before the first step."""
        ...

    def step(self, x_hat: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, Any]:
        """Return the input for this sample and a small info record.

        Parameters
        ----------
        x_hat : numpy.ndarray
            Current state estimate, shape (n_x,).
        reference : numpy.ndarray
            Reference over the controller's horizon, shape (Hp, n_z).
        """
        ...
