"""Simulation: the stiff plant integrator and open-loop runs."""

from flexlink.simulation.integrator import GAMMA, integrate_steps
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
    "integrate_steps",
    "simulate",
]
