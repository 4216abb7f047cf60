"""Bounds on command-line inputs: each limit once, with the reason it has the value it has.

The commands check their options against these bounds before any long computation. A value
outside them is one ``error:`` line naming the option and the valid range, exit code 2. The
limits are generous: each one only refuses what would run out of memory, take far too long, or
mean nothing physically. The timings were measured on the project's 2-core machine.
"""

from __future__ import annotations

import math

__all__ = [
    "MAX_ABS_ANGLE_DEG",
    "MAX_ABS_POSITION_M",
    "MAX_ABS_TORQUE_N_M",
    "MAX_ANIMATION_FRAMES",
    "MAX_BENCH_DURATION_S",
    "MAX_BENCH_REPEATS",
    "MAX_ELEMENTS_PER_LINK",
    "MAX_FPS",
    "MAX_PLAN_DURATION_S",
    "MAX_PLAN_SWEEP_DEG",
    "MAX_RECORDED_VALUES",
    "MAX_SCALE",
    "MAX_SIMULATION_ESTIMATE_S",
    "MAX_TS_S",
    "MAX_VIA_POINTS",
    "MIN_TS_S",
    "estimated_step_s",
    "max_integrator_steps",
]

MAX_ELEMENTS_PER_LINK = 64
"""Beam elements per link. At 64 the five-bar has 1540 states: its modes take 0.3 s and its
exact linearisation 1.1 s, and each doubling costs about 8 times more (dense matrices). At 10000 a
single mass matrix would need terabytes."""

MAX_ABS_ANGLE_DEG = 360.0
"""Crank angles (``--q``): one full turn either way covers every configuration."""

MAX_ABS_POSITION_M = 100.0
"""Cartesian positions (``--at``, ``--center``, ``--points``, ``--radius``): far beyond any
workspace (the paper's links are 0.2–0.3 m), small enough that squares do not overflow."""

MAX_ABS_TORQUE_N_M = 1000.0
"""Motor torques (``--torque``): the paper's motors give under 2 N m; larger values only make the
run leave the workspace at once."""

MAX_SIMULATION_ESTIMATE_S = 900.0
"""Estimated computing time of one ``simulate`` run (15 minutes), from :func:`estimated_step_s`.
A longer run is a study, not a command-line call; the message gives the largest duration."""

MAX_RECORDED_VALUES = 25_000_000
"""Output samples times states of one ``simulate`` run: 200 MB of float64 held in memory (and
about as much again in the NetCDF file); at the paper's 52 states, 480 000 samples."""

MIN_TS_S = 1e-7
"""Shortest ``linearize --ts``: far below the plant integrator's 50 µs step and any controller's
sample time."""

MAX_TS_S = 10.0
"""Longest ``linearize --ts``: far beyond any controller's sample time."""

MAX_VIA_POINTS = 200
"""Via-points of ``plan --via``: the time-jerk optimisation has one variable per interval and its
cost grows with their cube; 31 (the default) keep the path within 0.3 µm of the circle."""

MAX_PLAN_DURATION_S = 600.0
"""Duration of a planned trajectory (``--duration`` of the polynomial primitive, or the result of
very low bounds): the plan is sampled every millisecond for export, 600 000 samples."""

MAX_PLAN_SWEEP_DEG = 360.0
"""Swept angle of a circle (``--sweep``): one full turn, as :class:`flexlink.planning.Circle`
accepts."""

MAX_BENCH_REPEATS = 100
"""Repeated runs of a benchmark: medians are stable after a handful."""

MAX_BENCH_DURATION_S = 10.0
"""Simulated seconds of the ``bench model`` open-loop run (about 5 s of computing each)."""

MAX_FPS = 100
"""Frames per second of an animation: GIF players do not show more."""

MAX_SCALE = 1e6
"""Magnification of the elastic deflection in ``animate`` (true deflections are micrometres)."""

MAX_ANIMATION_FRAMES = 5000
"""Frames of one animation: each takes about 0.05 s to draw; 5000 frames are several minutes of
computing and of film at 25 frames per second."""

_STEP_OVERHEAD_S = 4e-5
_STEP_CUBIC_S = 4e-11


def estimated_step_s(n_states: int) -> float:
    """Estimated wall time (s) of one integrator step of a model with ``n_states`` states.

    Measured on the project's machine: 42 µs at 52 states (the paper's five-bar), 2.5 ms at 388,
    18 ms at 772 and 0.15 s at 1540; a fixed overhead plus the cubic cost of the dense solve.
    """
    return _STEP_OVERHEAD_S + _STEP_CUBIC_S * float(n_states) ** 3


def max_integrator_steps(n_states: int) -> int:
    """Largest number of integrator steps of one ``simulate`` run for ``n_states`` states."""
    return max(1, math.floor(MAX_SIMULATION_ESTIMATE_S / estimated_step_s(n_states)))
