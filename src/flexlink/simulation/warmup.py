"""Compiling the model and integrator kernels ahead of a run, and saying so.

The compiled kernels are cached on disk after the first compilation (numba's cache, next to the
sources), so only the first run after an installation or an upgrade compiles. A command line
calls :func:`warm_up` before it starts a run: the user learns that the pause is compilation, and
the run's own wall time excludes it.

Compilation is single-threaded, so on a machine with more than one core :func:`warm_up` shares
it with one helper process that writes the same on-disk cache: the two halves of the model
(right-hand side, Jacobian in mass form), then the two integrators (error-controlled,
fixed-step) that call both. numba's cache is not safe for two processes that compile different
type signatures of one function at the same time (an index entry may be lost or name the
other's code): what the two compile at once is either the same entry or different functions
(the kinematics that the Jacobian and the energy kernels share takes its order as a typed
integer, and the right-hand side does not call it). If the helper fails or is slow, this
process compiles what is missing.

:func:`start_warm_up` lets the helper begin before this process's share: a run's command
line checks its input meanwhile, whose planning and inverse kinematics compile the kinematics
kernels with the signatures the Jacobian uses (the same entries, not rival ones).
"""

from __future__ import annotations

import contextlib
import os
import queue
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexlink.dynamics import compiled

__all__ = ["COMPILING_MESSAGE", "WarmUp", "WarmingUp", "kernels_cached", "start_warm_up", "warm_up"]

COMPILING_MESSAGE = "compiling the model kernels, first run only"
"""What to show while :func:`warm_up` compiles."""

HELPER_TIMEOUT_S = 600.0
"""How long :func:`warm_up` waits for each half of its helper process's work (s)."""


@dataclass(frozen=True)
class WarmUp:
    """Outcome of :func:`warm_up`.

    Attributes
    ----------
    compiled
        Whether anything had to be compiled (cache misses).
    seconds
        Wall time of the warm-up, s.
    processes
        Processes that compiled: 2 with the helper process, else 1.
    """

    compiled: bool
    seconds: float
    processes: int = 1


def _dispatchers(energy: bool = True) -> tuple:
    from flexlink.simulation import integrator, plant, rosw

    model = (
        compiled.rhs,
        compiled.jacobian_mass_form,
        compiled.solve_mass_form,
        compiled.power_terms,
    )
    integrators = (integrator.advance_interval, rosw.advance_adaptive)
    energies = (compiled.energies, plant._state_energies, plant._advance_samples) if energy else ()
    return model + integrators + energies


def kernels_cached(energy: bool = True) -> bool:
    """True if every kernel :func:`warm_up` compiles has a numba cache index on disk.

    A present index may still lack the machine code for this machine or numba version; the
    result is then too optimistic, and :attr:`WarmUp.compiled` tells what happened.

    Parameters
    ----------
    energy
        Also check the energy kernels (see :func:`warm_up`).
    """
    for dispatcher in _dispatchers(energy):
        try:  # numba's cache index: empty when missing or written for other sources
            if not dispatcher._cache._cache_file._load_index():
                return False
        except (AttributeError, OSError):
            return False
    return True


def _cache_misses(energy: bool) -> int:
    """Compilations so far in this process of the kernels :func:`warm_up` compiles."""
    return sum(sum(d.stats.cache_misses.values()) for d in _dispatchers(energy))


class _Inputs:
    """A five-bar model at rest and everything the kernels take, for compiling them."""

    def __init__(self) -> None:
        from flexlink.dynamics.factory import default_model

        model = default_model("five-bar")
        q = np.radians([161.35, 18.65])
        self.n_x = model.n_x
        self.x = model.state(q)
        self.tau = np.zeros(model.n_q)
        self.data = model.data


def _model_rhs(a: _Inputs) -> None:
    compiled.rhs(a.x, a.tau, a.data)
    compiled.power_terms(a.x, a.tau, a.data)


def _model_jacobian(a: _Inputs) -> None:
    compiled.jacobian_mass_form(a.x, a.tau, a.data)


def _adaptive(a: _Inputs) -> None:
    from flexlink.simulation import rosw

    ws, scratch = rosw.new_workspace(a.n_x), rosw.new_scratch(a.data)
    stats = np.zeros(len(rosw.STAT_FIELDS), dtype=np.int64)
    rosw.advance_adaptive(
        a.x, a.tau, 1e-4, a.data, ws, scratch, 1e-4, 1e-7, 0.01, 1e-4, True, stats
    )


def _solved_jacobian(a: _Inputs) -> None:
    compiled.jacobian(a.x, a.tau, a.data)  # for linearisations: the mass form's solve


def _fixed_step(a: _Inputs) -> None:
    from flexlink.simulation.integrator import advance_interval

    advance_interval(a.x, a.tau, 1e-4, 1, a.data, True, False)


def _energy(a: _Inputs) -> None:
    from flexlink.simulation import plant, rosw

    compiled.energies(a.x, a.data)
    plant._state_energies(a.x.reshape(1, -1), a.data)
    ws, scratch = rosw.new_workspace(a.n_x), rosw.new_scratch(a.data)
    stats = np.zeros(len(rosw.STAT_FIELDS), dtype=np.int64)
    states, energy = np.empty((2, a.n_x)), np.empty((2, 1))
    settings = (0, 1e-4, 1, 1e-4, 1e-7, True)
    bounds = np.full(a.x.size // 2 - a.tau.size, np.inf)
    plant._advance_samples(
        a.x, a.tau[None, :], 1e-4, a.data, ws, scratch, settings, stats, bounds, states, energy
    )


# (this process, the helper) in each phase; a phase's kernels call those of the phases before
_PHASES: tuple[tuple[tuple[Callable[[_Inputs], None], ...], ...], ...] = (
    ((_model_rhs,), (_model_jacobian,)),
    ((_adaptive, _solved_jacobian), (_fixed_step,)),
)


def _call(jobs: str) -> None:
    """Call the ``module:function`` names in ``jobs`` (comma-separated), without arguments."""
    import importlib

    for job in filter(None, jobs.split(",")):
        module, _, name = job.partition(":")
        getattr(importlib.import_module(module), name)()


def helper_main(extra: str = "") -> None:
    """Entry point of the helper process: its share of each phase, in step with :func:`warm_up`.

    It prints the number of each phase it finished on stdout and, before the next, waits for a
    line on stdin (the process warming up has finished its share of the phase before); it
    returns when stdin closes first.

    Parameters
    ----------
    extra
        Comma-separated ``module:function`` names called after the last phase.
    """
    inputs = _Inputs()
    for phase, (_, theirs) in enumerate(_PHASES):
        if phase > 0 and not sys.stdin.readline():
            return
        for job in theirs:
            job(inputs)
        print(phase + 1, flush=True)
    _call(extra)
    print("done", flush=True)


class _Helper:
    """The helper process, its stdout read by a thread into a queue."""

    def __init__(self, extra: str) -> None:
        import numba

        env = dict(os.environ)
        if numba.config.CACHE_DIR:
            env["NUMBA_CACHE_DIR"] = str(numba.config.CACHE_DIR)
        src = str(Path(__file__).resolve().parents[2])  # the directory holding this flexlink
        code = (
            f"import sys\nif {src!r} not in sys.path: sys.path.insert(0, {src!r})\n"
            f"from flexlink.simulation.warmup import helper_main\nhelper_main({extra!r})"
        )
        self.proc = subprocess.Popen(
            [sys.executable, "-c", code], env=env, stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
        )  # fmt: skip
        self.lines: queue.Queue[str] = queue.Queue()
        self.alive = True
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.strip())
        self.lines.put("")  # end of output

    def wait_for(self, what: str) -> None:
        """Wait until the helper prints ``what``; give up on it if it exits or times out."""
        while self.alive:
            try:
                line = self.lines.get(timeout=HELPER_TIMEOUT_S)
            except queue.Empty:
                line = ""
            if line == what:
                return
            if not line:
                self.stop()

    def go_on(self) -> None:
        """Tell the helper that this process finished the phase."""
        if self.alive:
            try:
                assert self.proc.stdin is not None
                self.proc.stdin.write("go\n")
                self.proc.stdin.flush()
            except OSError:
                self.stop()

    def stop(self, grace_s: float = 0.0) -> None:
        """End the helper, after ``grace_s`` s for it to exit by itself (this process compiles
        what it left)."""
        self.alive = False
        if self.proc.stdin is not None:
            with contextlib.suppress(OSError):  # the helper is gone: nothing to flush
                self.proc.stdin.close()
        try:
            self.proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()  # its stdout then ends, and so does the thread reading it


def _usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


class WarmingUp:
    """A warm-up under way, made by :func:`start_warm_up`: its helper process, if any, compiles
    while this process does other work (for example loading and checking a run's input, which
    compiles the kinematics), until :meth:`finish`.

    As a context manager it ends the helper on exit, whether or not :meth:`finish` was called.
    """

    def __init__(
        self, notify: Callable[[str], None] | None, energy: bool, parallel: bool, extra: str
    ) -> None:
        self._energy = energy
        cached = kernels_cached(energy)
        self.compiling = not cached
        """Whether the on-disk cache lacked a kernel when the warm-up started."""
        if notify is not None and not cached:
            notify(COMPILING_MESSAGE)
        self._misses = _cache_misses(energy)
        self._start = time.perf_counter()
        self._helper: _Helper | None = None
        if parallel and not cached and _usable_cores() > 1 and sys.executable:
            with contextlib.suppress(OSError):  # no new process here: compile alone
                self._helper = _Helper(extra)

    def finish(self) -> WarmUp:
        """Load or compile this process's share of the kernels, and what the helper left.

        Returns
        -------
        WarmUp
            Whether compilation happened (cache misses), the wall time since
            :func:`start_warm_up` in s and the number of processes that compiled.
        """
        helper = self._helper
        inputs = _Inputs()
        try:
            for phase, (mine, theirs) in enumerate(_PHASES):
                for job in mine:
                    job(inputs)
                if helper is not None:
                    helper.go_on()
                    helper.wait_for(str(phase + 1))
                for job in theirs:  # from the cache when the helper finished them
                    job(inputs)
            if self._energy:
                _energy(inputs)
            if helper is not None:
                helper.wait_for("done")
                helper.stop(grace_s=10.0)
        finally:
            self.close()
        seconds = time.perf_counter() - self._start
        missed = _cache_misses(self._energy) > self._misses
        return WarmUp(compiled=missed or helper is not None, seconds=seconds,
                      processes=1 if helper is None else 2)  # fmt: skip

    def close(self) -> None:
        """End the helper process now, if there is one (what it compiled stays cached)."""
        if self._helper is not None:
            self._helper.stop()

    def __enter__(self) -> WarmingUp:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def start_warm_up(
    notify: Callable[[str], None] | None = None,
    *,
    energy: bool = True,
    parallel: bool = True,
    extra: str = "",
) -> WarmingUp:
    """Start :func:`warm_up`: the helper process begins now, this process's share at
    :meth:`WarmingUp.finish`.

    Parameters are those of :func:`warm_up`.
    """
    return WarmingUp(notify, energy, parallel, extra)


def warm_up(
    notify: Callable[[str], None] | None = None,
    *,
    energy: bool = True,
    parallel: bool = True,
    extra: str = "",
) -> WarmUp:
    """Load or compile every model and integrator kernel a simulation or closed-loop run uses.

    Parameters
    ----------
    notify
        Called once with :data:`COMPILING_MESSAGE` before compiling when the on-disk cache
        is missing (for example ``print``); not called when the kernels are cached.
    energy
        Also the kernels only open-loop simulations call: the energies and the loop over
        output samples.
    parallel
        Share the compilation with a helper process when the cache is missing and more
        than one core is usable.
    extra
        Comma-separated ``module:function`` names that the helper process calls after the
        kernels, to compile more on its core (ignored without a helper).

    Returns
    -------
    WarmUp
        Whether compilation happened (cache misses), the wall time of the warm-up in s and
        the number of processes that compiled.
    """
    with start_warm_up(notify, energy=energy, parallel=parallel, extra=extra) as warming:
        return warming.finish()
