"""Open-loop simulation of the ERLS plant: torque inputs, sampling, energy bookkeeping."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit

from flexlink.dynamics import ERLSModel, compiled
from flexlink.errors import ParameterError
from flexlink.simulation import rosw
from flexlink.simulation.divergence import DEFAULT_MAX_ELASTIC_RAD, DivergenceCheck
from flexlink.simulation.integrator import METHODS as FIXED_METHODS
from flexlink.simulation.integrator import advance_interval
from flexlink.validation import finite_array, positive

__all__ = [
    "DEFAULT_METHOD",
    "DEFAULT_STEP_S",
    "METHODS",
    "POLL_SAMPLES",
    "OpenLoopResult",
    "PiecewiseConstant",
    "PlantSimulator",
    "simulate",
]

DEFAULT_STEP_S = 5e-5
"""Step of the fixed-step methods: 50 µs (step-size convergence is shown in the tests)."""

POLL_SAMPLES = 50
"""Output samples :func:`simulate` advances in one compiled call, between polls of ``stop``."""

DEFAULT_METHOD = "ros34pw2"
"""The default integrator: error-controlled ROS34PW2 (see :mod:`flexlink.simulation.rosw`)."""

METHODS = (DEFAULT_METHOD, *FIXED_METHODS)
"""Integration methods: ``"ros34pw2"`` (adaptive), ``"ros2"`` and ``"trapezoidal"`` (fixed step)."""


@dataclass(frozen=True)
class PiecewiseConstant:
    """Torque samples ``values`` (n × n_q) held for ``period_s`` each; the last is held after."""

    values: np.ndarray
    period_s: float

    def __post_init__(self) -> None:
        positive(self.period_s, "period_s")
        if np.asarray(self.values).ndim != 2:
            raise ParameterError("torque samples must be an (n, n_q) array")

    def __call__(self, t: float) -> np.ndarray:
        i = min(int(np.floor(t / self.period_s + 1e-9)), len(self.values) - 1)
        return np.asarray(self.values[max(i, 0)], dtype=float)


TorqueInput = np.ndarray | list[float] | Callable[[float], np.ndarray] | PiecewiseConstant


class PlantSimulator:
    """Advances the ERLS plant over intervals with the torque held (zero-order hold).

    The default method, ROS34PW2, controls the local error of every step to ``rtol`` and
    ``atol`` and chooses its steps inside each interval (:mod:`flexlink.simulation.rosw`); its
    Jacobian, iteration matrix and step proposal carry over from one interval to the next, so
    the interval length sets when the torque changes, not the accuracy. The fixed-step methods
    evaluate the exact Jacobian at the start of every interval and take steps of ``step_s``.

    Parameters
    ----------
    model
        The plant model.
    step_s
        Step of the fixed-step methods in seconds (unused by ROS34PW2).
    track_energy
        Accumulate the work of the torques and the energy dissipated by damping.
    method
        ``"ros34pw2"`` (error-controlled, L-stable, default), ``"ros2"`` (fixed step, L-stable)
        or ``"trapezoidal"`` (fixed step, non-dissipative), see :mod:`flexlink.simulation.rosw`
        and :mod:`flexlink.simulation.integrator`.
    rtol, atol
        Relative and absolute tolerances of the local error of ROS34PW2 (``atol`` in m or rad
        for the displacements and angles, ``atol`` per 0.3 ms for the crank speeds). Lower
        ``atol`` for links whose deflections are far below it (much stiffer than the paper's).

    Attributes
    ----------
    stats
        Counters of ROS34PW2 since construction: accepted and rejected steps, right-hand-side
        evaluations, Jacobians and factorisations of the iteration matrix.
    """

    def __init__(
        self,
        model: ERLSModel,
        step_s: float = DEFAULT_STEP_S,
        track_energy: bool = False,
        method: str = DEFAULT_METHOD,
        rtol: float = rosw.DEFAULT_RTOL,
        atol: float = rosw.DEFAULT_ATOL,
    ) -> None:
        if method not in METHODS:
            raise ParameterError(
                f"integrator method must be one of {', '.join(METHODS)}, got {method!r}"
            )
        self.model = model
        self.step_s = positive(step_s, "integrator step_s")
        self.track_energy = bool(track_energy)
        self.method = method
        self.rtol = positive(rtol, "integrator rtol")
        self.atol = positive(atol, "integrator atol")
        self._workspace = rosw.new_workspace(model.n_x)
        self._scratch = rosw.new_scratch(model.data)
        self._stats = np.zeros(len(rosw.STAT_FIELDS), dtype=np.int64)

    @property
    def stats(self) -> dict[str, int]:
        """Counters of the error-controlled integrator (see the class docstring)."""
        return {k: int(v) for k, v in zip(rosw.STAT_FIELDS, self._stats, strict=True)}

    def advance(
        self, x: np.ndarray, tau: np.ndarray, duration: float
    ) -> tuple[np.ndarray, float, float]:
        """State after ``duration`` s under the constant torque ``tau``; work and dissipation."""
        if self.method == DEFAULT_METHOD:
            return rosw.advance_adaptive(
                np.asarray(x, dtype=float), np.asarray(tau, dtype=float), float(duration),
                self.model.data, self._workspace, self._scratch, self.rtol, self.atol,
                rosw.DEFAULT_JAC_DQ_RAD, float(duration), self.track_energy, self._stats,
            )  # fmt: skip
        n = max(1, round(duration / self.step_s))
        h = duration / n
        return advance_interval(
            x, tau, h, n, self.model.data, self.track_energy, self.method == "trapezoidal"
        )

    def advance_samples(
        self, x: np.ndarray, taus: np.ndarray, sample_s: float, bounds: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, int]:
        """:meth:`advance` over consecutive intervals of ``sample_s`` s, in one compiled call.

        Parameters
        ----------
        x
            State at the start.
        taus
            Torques, one row per interval.
        sample_s
            Length of each interval (s).
        bounds
            Largest admissible ``|u_i|`` per elastic coordinate
            (:attr:`~flexlink.simulation.divergence.DivergenceCheck.bounds`).

        Returns
        -------
        states : numpy.ndarray
            ``x`` and the state after each interval, ``(len(taus) + 1, n_x)``.
        energy : numpy.ndarray
            Work of the inputs and energy dissipated in each interval, ``(2, len(taus))``
            (zero unless ``track_energy``).
        done : int
            Intervals that ended within ``bounds``: all of them, or the index of the interval
            after which the state (in ``states[done + 1]``) left them; the rows after it are
            not set.
        """
        adaptive = self.method == DEFAULT_METHOD
        n_steps = 1 if adaptive else max(1, round(sample_s / self.step_s))
        settings = (
            0 if adaptive else 1 if self.method == "ros2" else 2, sample_s / n_steps, n_steps,
            self.rtol, self.atol, self.track_energy,
        )  # fmt: skip
        taus = np.ascontiguousarray(taus, dtype=float)
        states = np.empty((len(taus) + 1, self.model.n_x))
        energy = np.zeros((2, len(taus)))
        done = _advance_samples(
            np.asarray(x, dtype=float), taus, float(sample_s), self.model.data,
            self._workspace, self._scratch, settings, self._stats, bounds, states, energy,
        )  # fmt: skip
        return states, energy, int(done)


@njit(cache=True, nogil=True)
def _advance_samples(x, taus, sample_s, data, ws, scratch, settings, stats, bounds, xs, energy):
    """The loop of :meth:`PlantSimulator.advance_samples`; returns ``done``.

    ``settings`` is ``(method, h, n_steps, rtol, atol, track_energy)`` with ``method`` 0 for
    ROS34PW2, 1 for ROS2 and 2 for the trapezoidal rule (``h`` and ``n_steps`` per interval).
    """
    method, h, n_steps, rtol, atol, track_energy = settings
    xs[0] = x
    n_u = bounds.size
    for i in range(taus.shape[0]):
        tau = taus[i]
        if method == 0:
            x, w, d = rosw.advance_adaptive(
                x, tau, sample_s, data, ws, scratch, rtol, atol,
                rosw.DEFAULT_JAC_DQ_RAD, sample_s, track_energy, stats,
            )  # fmt: skip
        else:
            x, w, d = advance_interval(x, tau, h, n_steps, data, track_energy, method == 2)
        xs[i + 1] = x
        energy[0, i] = w
        energy[1, i] = d
        if not np.all(np.isfinite(x)):
            return i
        for j in range(n_u):
            if abs(x[j]) > bounds[j]:
                return i
    return taus.shape[0]


@dataclass(frozen=True)
class OpenLoopResult:
    """Samples of an open-loop run; energies in J, ``work`` and ``dissipated`` cumulative."""

    t: np.ndarray
    x: np.ndarray
    tau: np.ndarray
    kinetic: np.ndarray
    elastic: np.ndarray
    work: np.ndarray
    dissipated: np.ndarray
    completed: bool
    message: str = ""

    @property
    def total_energy(self) -> np.ndarray:
        """Kinetic plus elastic energy (J)."""
        return self.kinetic + self.elastic

    @property
    def energy_drift(self) -> float:
        """Largest energy-balance error ``|ΔE − W + D|`` divided by the largest total energy."""
        e = self.total_energy
        balance = e - e[0] - self.work + self.dissipated
        scale = max(float(np.max(np.abs(e))), 1e-300)
        return float(np.max(np.abs(balance)) / scale)


def _torque_function(torque: TorqueInput, n_q: int) -> Callable[[float], np.ndarray]:
    if callable(torque):
        return lambda t: finite_array(torque(t), "torque", n_q)
    constant = finite_array(torque, "torque", n_q)
    return lambda t: constant


@njit(cache=True, nogil=True)
def _state_energies(xs, data):
    """Kinetic and elastic energy (J) of each state (row) of ``xs``, in one compiled call.

    ``data`` is the model's :class:`~flexlink.dynamics.compiled.ModelData`; returns two arrays
    of ``len(xs)`` values, as :func:`flexlink.dynamics.compiled.energies` gives them one by one.
    """
    n = xs.shape[0]
    kinetic = np.empty(n)
    elastic = np.empty(n)
    for i in range(n):
        kinetic[i], elastic[i] = compiled.energies(xs[i], data)
    return kinetic, elastic


def simulate(
    model: ERLSModel,
    x0: np.ndarray,
    torque: TorqueInput,
    duration: float,
    sample_s: float = 1e-3,
    step_s: float = DEFAULT_STEP_S,
    track_energy: bool = True,
    max_elastic_m: float | None = None,
    method: str = DEFAULT_METHOD,
    rtol: float = rosw.DEFAULT_RTOL,
    atol: float = rosw.DEFAULT_ATOL,
    max_elastic_rad: float = DEFAULT_MAX_ELASTIC_RAD,
    stop: Callable[[], bool] | None = None,
) -> OpenLoopResult:
    """Simulate the plant from ``x0`` for ``duration`` s; outputs every ``sample_s`` s.

    ``torque`` is a constant (one value per actuator), a function of time, or
    :class:`PiecewiseConstant` samples; it is sampled at the start of each output interval and
    held over it. ``method``, ``rtol``, ``atol`` and ``step_s`` select the integrator (see
    :class:`PlantSimulator`); with the default error-controlled method ``sample_s`` sets only
    the output times and the torque's sampling, not the accuracy. The run stops early, marked
    incomplete, if the state becomes non-finite, an elastic translation exceeds
    ``max_elastic_m`` (default: a tenth of the shortest link) or an elastic rotation
    ``max_elastic_rad``, or when ``stop()`` (polled every :data:`POLL_SAMPLES` output samples)
    returns true.
    """
    duration = positive(duration, "duration")
    sample_s = positive(sample_s, "sample_s")
    x = finite_array(x0, "initial state x0", model.n_x)
    model.linkage.angles(x[model.n_u : model.n_u + model.n_q], order=0)
    tau_of = _torque_function(torque, model.n_q)
    if max_elastic_m is None:
        max_elastic_m = 0.1 * min(k.length_m for k in model.mechanism.links)
    n = max(1, round(duration / sample_s))
    plant = PlantSimulator(model, step_s, track_energy, method, rtol, atol)
    diverged = DivergenceCheck(model, max_elastic_m, max_elastic_rad)
    states, taus, energy = [x[None, :]], [], [np.zeros((2, 1))]
    completed, message = True, ""
    i = 0
    while i < n:
        if stop is not None and stop():
            completed, message = False, f"interrupted at t = {i * sample_s:.6g} s"
            break
        count = min(POLL_SAMPLES, n - i)
        chunk = np.array([tau_of((i + k) * sample_s) for k in range(count)])
        xs_c, energy_c, done = plant.advance_samples(x, chunk, sample_s, diverged.bounds)
        states.append(xs_c[1 : done + 1])
        taus.append(chunk[: done + 1])  # with the torque of an interval that diverged
        energy.append(energy_c[:, :done])
        if done < count:
            reason = diverged(xs_c[done + 1]) or "the state left its bounds"
            t_stop = (i + done + 1) * sample_s
            completed, message = False, f"diverged at t = {t_stop:.6g} s: {reason}"
            break
        x = xs_c[done]
        i += count
    xs_arr = np.concatenate(states)
    # the torque of each sample's interval; the last sample holds the one before it
    tail = taus[-1][-1:] if taus else tau_of(0.0)[None, :]
    tau_arr = np.concatenate([*taus, tail])[: len(xs_arr)]
    work, dissipated = np.cumsum(np.concatenate(energy, axis=1), axis=1)
    kinetic, elastic = _state_energies(xs_arr, model.data)
    return OpenLoopResult(
        t=sample_s * np.arange(len(xs_arr)),
        x=xs_arr,
        tau=tau_arr,
        kinetic=kinetic,
        elastic=elastic,
        work=work,
        dissipated=dissipated,
        completed=completed,
        message=message,
    )
