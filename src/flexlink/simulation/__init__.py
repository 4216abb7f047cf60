"""Simulation: the stiff plant integrator and open-loop runs."""

from flexlink.simulation.integrator import GAMMA, ros2_steps, w_inverse
from flexlink.simulation.plant import (
    DEFAULT_STEP_S,
    OpenLoopResult,
    PiecewiseConstant,
    PlantSimulator,
    simulate,
)

__all__ = [
    "DEFAULT_STEP_S",
    "GAMMA",
    "OpenLoopResult",
    "PiecewiseConstant",
    "PlantSimulator",
    "ros2_steps",
    "simulate",
    "w_inverse",
]
