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
from flexlink.simulation.warmup import (
    COMPILING_MESSAGE,
    WarmingUp,
    WarmUp,
    kernels_cached,
    start_warm_up,
    warm_up,
)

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
    "WarmingUp",
    "kernels_cached",
    "simulate",
    "start_warm_up",
    "warm_up",
]
