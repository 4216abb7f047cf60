"""Compiling the model and integrator kernels ahead of a run, and saying so.

The compiled kernels are cached on disk after the first compilation (numba's cache, next to the
sources), so only the first run after an installation or an upgrade compiles. A command line
calls :func:`warm_up` before it starts a run: the user learns that the pause is compilation, and
the run's own wall time excludes it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from flexlink.dynamics import compiled

__all__ = ["COMPILING_MESSAGE", "WarmUp", "kernels_cached", "warm_up"]

COMPILING_MESSAGE = "compiling the model kernels, first run only"
"""What to show while :func:`warm_up` compiles."""


@dataclass(frozen=True)
class WarmUp:
    """Outcome of :func:`warm_up`: whether anything had to be compiled, and the time it took (s)."""

    compiled: bool
    seconds: float


def _dispatchers() -> tuple:
    from flexlink.simulation import integrator, plant, rosw

    return (
        compiled.rhs,
        compiled.jacobian,
        compiled.energies,
        compiled.power_terms,
        integrator.advance_interval,
        rosw.advance_adaptive,
        plant._state_energies,
    )


def kernels_cached() -> bool:
    """True if every top-level kernel has a numba cache index on disk (no compilation expected).

    A present index may still lack the machine code for this machine or numba version; the
    result is then too optimistic, and :attr:`WarmUp.compiled` tells what happened.
    """
    for dispatcher in _dispatchers():
        try:  # numba's cache index: empty when missing or written for other sources
            if not dispatcher._cache._cache_file._load_index():
                return False
        except (AttributeError, OSError):
            return False
    return True


def warm_up(notify: Callable[[str], None] | None = None) -> WarmUp:
    """Load or compile every kernel a simulation or closed-loop run uses.

    Parameters
    ----------
    notify
        Called once with :data:`COMPILING_MESSAGE` before compiling when the on-disk cache
        is missing (for example ``print``); not called when the kernels are cached.

    Returns
    -------
    WarmUp
        Whether compilation happened (cache misses) and the wall time of the warm-up in s.
    """
    from flexlink.dynamics.model import ERLSModel
    from flexlink.mechanisms import five_bar
    from flexlink.simulation import plant, rosw
    from flexlink.simulation.integrator import advance_interval

    if notify is not None and not kernels_cached():
        notify(COMPILING_MESSAGE)
    start = time.perf_counter()
    model = ERLSModel(five_bar())
    x = model.state(np.radians([161.35, 18.65]))
    tau = np.zeros(model.n_q)
    data = model.data
    compiled.rhs(x, tau, data)
    compiled.jacobian(x, tau, data)
    compiled.energies(x, data)
    compiled.power_terms(x, tau, data)
    advance_interval(x, tau, 1e-4, 1, data, True, False)
    ws = rosw.new_workspace(model.n_x)
    stats = np.zeros(len(rosw.STAT_FIELDS), dtype=np.int64)
    rosw.advance_adaptive(x, tau, 1e-4, data, ws, 1e-4, 1e-7, 0.01, 1e-4, True, stats)
    plant._state_energies(x.reshape(1, -1), data)
    seconds = time.perf_counter() - start
    missed = any(sum(d.stats.cache_misses.values()) > 0 for d in _dispatchers())
    return WarmUp(compiled=missed, seconds=seconds)
