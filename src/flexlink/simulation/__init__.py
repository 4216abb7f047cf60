"""Simulation: the stiff plant integrator and open-loop runs."""

from flexlink.simulation.integrator import GAMMA
from flexlink.simulation.plant import (
    DEFAULT_METHOD,
    DEFAULT_STEP_S,
    METHODS,
    OpenLoopResult,
    PiecewiseConstant,
    PlantSimulator,
    simulate,
)
from flexlink.simulation.warmup import COMPILING_MESSAGE, WarmUp, kernels_cached, warm_up

__all__ = [
    "COMPILING_MESSAGE",
    "DEFAULT_METHOD",
    "DEFAULT_STEP_S",
    "GAMMA",
    "METHODS",
    "OpenLoopResult",
    "PiecewiseConstant",
    "PlantSimulator",
    "WarmUp",
    "kernels_cached",
    "simulate",
    "warm_up",
]
