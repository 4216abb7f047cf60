"""The interface every state estimator of the closed loop implements."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["Estimator"]


@runtime_checkable
class Estimator(Protocol):
    """A small, resettable discrete-time state estimator.

    It keeps only its current estimate (and covariance); the closed-loop runner records the
    history.
    """

    @property
    def x(self) -> np.ndarray:
        """Current state estimate."""
        ...

    def reset(self, x0: np.ndarray, P0: np.ndarray | None = None) -> None:
        """Restart from the estimate ``x0`` (and covariance ``P0``, if the estimator has one)."""
        ...

    def step(self, w: np.ndarray, y: np.ndarray) -> Any:
        """Advance one sample with the input ``w`` held over it, then correct with ``y``."""
        ...
