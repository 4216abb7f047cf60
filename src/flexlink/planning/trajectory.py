"""The planned joint-space reference: sampling, preview, Cartesian reference, path deviation.

Shape convention: a scalar time gives ``q`` of shape ``(n_q,)``; ``n`` times give ``(n, n_q)``.
Before the start (``t < 0``) and after the end (``t > duration``) the reference holds the end
configuration with zero velocity, acceleration and jerk.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Protocol

import numpy as np
from scipy.interpolate import BSpline
from scipy.optimize import minimize_scalar

from flexlink.errors import PlanningError
from flexlink.mechanisms import Linkage
from flexlink.planning.paths import Path
from flexlink.planning.via_points import ViaPoints
from flexlink.validation import finite, positive, positive_int

__all__ = [
    "CartesianSample",
    "JointLaw",
    "PathDeviation",
    "PathTimeLaw",
    "PlanInfo",
    "SplineLaw",
    "Trajectory",
    "TrajectorySample",
]


class JointLaw(Protocol):
    """Joint motion on ``[0, duration_s]``: values and the first three time derivatives."""

    duration_s: float

    def derivatives(self, t: np.ndarray) -> np.ndarray:
        """``(4, n, n_q)``: q, q̇, q̈, q⃛ at the times ``t`` (``(n,)``, inside the interval)."""
        ...


class SplineLaw:
    """A joint spline in time (the quintic or cubic interpolant through the via-points)."""

    def __init__(self, spline: BSpline) -> None:
        self.spline = spline
        knots = np.unique(spline.t)
        self.duration_s = float(knots[-1] - knots[0])
        self._d = [spline.derivative(k) if k else spline for k in range(4)]

    def derivatives(self, t: np.ndarray) -> np.ndarray:
        """q, q̇, q̈, q⃛ from the spline and its derivative splines."""
        return np.array([d(t) for d in self._d])


class PathTimeLaw:
    """A geometric joint path ``q(σ)`` traversed with a time law ``σ(t)`` (chain rule to order 3).

    Parameters
    ----------
    q_of_sigma
        Joint spline in the path parameter σ ∈ [0, 1].
    duration_s
        Duration (s).
    sigma_coefficients
        Coefficients of σ(τ), τ = t / duration, lowest power first.
    """

    def __init__(
        self, q_of_sigma: BSpline, duration_s: float, sigma_coefficients: np.ndarray
    ) -> None:
        self.q_of_sigma = q_of_sigma
        self.duration_s = float(duration_s)
        self.law = np.polynomial.Polynomial(sigma_coefficients)
        self._laws = [self.law.deriv(k) if k else self.law for k in range(4)]
        self._d = [q_of_sigma.derivative(k) if k else q_of_sigma for k in range(4)]

    def time_of(self, sigma: float) -> float:
        """Time (s) at which the law reaches path parameter ``sigma`` (monotone law)."""
        roots = (self.law - sigma).roots()
        real = roots[np.abs(roots.imag) < 1e-9].real
        tau = real[(real >= -1e-9) & (real <= 1.0 + 1e-9)]
        return float(np.clip(tau.min() if tau.size else sigma, 0.0, 1.0) * self.duration_s)

    def derivatives(self, t: np.ndarray) -> np.ndarray:
        """q, q̇, q̈, q⃛ by the chain rule through σ(t)."""
        T = self.duration_s
        tau = np.asarray(t, dtype=float) / T
        sig = [self._laws[k](tau) / T**k for k in range(4)]
        g = [d(np.clip(sig[0], 0.0, 1.0)) for d in self._d]
        s1, s2, s3 = (x[:, None] for x in sig[1:])
        q1 = g[1] * s1
        q2 = g[2] * s1**2 + g[1] * s2
        q3 = g[3] * s1**3 + 3.0 * g[2] * s1 * s2 + g[1] * s3
        return np.array([g[0], q1, q2, q3])


@dataclass(frozen=True)
class TrajectorySample:
    """Joint reference at one or several times (shapes: see the module docstring)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    qddd: np.ndarray


@dataclass(frozen=True)
class CartesianSample:
    """End-effector reference (m, m/s, m/s²) of the ERLS following the joint reference."""

    t: np.ndarray
    position_m: np.ndarray
    velocity_m_s: np.ndarray
    acceleration_m_s2: np.ndarray


@dataclass(frozen=True)
class PathDeviation:
    """Largest distance of the end-effector path (through the joint reference) from the path."""

    max_m: float
    time_s: float
    point_m: np.ndarray


@dataclass(frozen=True)
class PlanInfo:
    """How a trajectory was planned and what it achieves.

    Attributes
    ----------
    primitive
        ``"quintic"``, ``"cubic"`` or ``"polynomial"``.
    objective, time_term, jerk_term
        ``k_T N Σh + k_J Σ∫q⃛²`` and its terms (for the polynomial primitive: of its duration).
    k_time, k_jerk
        The weights.
    bounds, peaks
        ``(3, n_q)`` kinematic bounds and peaks of |q̇|, |q̈|, |q⃛| (rad/s, rad/s², rad/s³).
    constraints_satisfied
        Every peak within its bound.
    peaks_exact
        Peaks are exact polynomial extrema (splines) or from dense sampling (polynomial law).
    iterations, message, phase, time_scale
        Optimiser record (see :class:`~flexlink.planning.time_jerk.TimeJerkResult`).
    planning_time_s
        Wall-clock time of the planning (s).
    """

    primitive: str
    objective: float
    time_term: float
    jerk_term: float
    k_time: float
    k_jerk: float
    bounds: np.ndarray
    peaks: np.ndarray
    constraints_satisfied: bool
    peaks_exact: bool = True
    iterations: int = 0
    message: str = ""
    phase: str = ""
    time_scale: float = 1.0
    planning_time_s: float = 0.0


class Trajectory:
    """A planned joint reference for the controller.

    Parameters
    ----------
    law
        The joint motion (:class:`SplineLaw` or :class:`PathTimeLaw`).
    via
        The via-points it passes through.
    via_times_s
        The times (s) at which it passes them, from 0 to the duration.
    path
        The Cartesian path it was planned for.
    linkage
        The ERLS kinematics (for the Cartesian reference).
    info
        Planning record.
    """

    def __init__(
        self, law: JointLaw, via: ViaPoints, via_times_s: np.ndarray, path: Path,
        linkage: Linkage, info: PlanInfo,
    ) -> None:  # fmt: skip
        self.law = law
        self.via = via
        self.via_times_s = np.asarray(via_times_s, dtype=float)
        self.path = path
        self.linkage = linkage
        self.info = info
        self._q_end = law.derivatives(np.array([0.0, law.duration_s]))[0]

    @property
    def duration_s(self) -> float:
        """Duration of the motion (s); it starts at t = 0."""
        return self.law.duration_s

    @property
    def n_q(self) -> int:
        """Number of joints."""
        return int(self._q_end.shape[1])

    def sample(self, t: float | np.ndarray) -> TrajectorySample:
        """Reference q, q̇, q̈, q⃛ at time(s) ``t`` (s), holding still outside ``[0, duration]``."""
        arr = np.asarray(t, dtype=float)
        tt = arr.reshape(-1)
        if not np.all(np.isfinite(tt)):
            raise PlanningError(f"sample times must be finite, got {tt[~np.isfinite(tt)][:3]}")
        d = self.law.derivatives(np.clip(tt, 0.0, self.duration_s))
        before, after = tt < 0.0, tt > self.duration_s
        d[0][before] = self._q_end[0]
        d[0][after] = self._q_end[1]
        d[1:, before | after] = 0.0
        if arr.ndim == 0:
            return TrajectorySample(arr, d[0][0], d[1][0], d[2][0], d[3][0])
        return TrajectorySample(tt, d[0], d[1], d[2], d[3])

    def preview(self, t0: float, n: int, dt: float) -> TrajectorySample:
        """The next ``n`` reference samples after ``t0``: times ``t0 + dt·i``, ``i = 1..n``.

        This is the MPC's lookahead ``r(k+1), …, r(k+Hp)`` with ``t0 = k·Ts`` and ``dt = Ts``.
        """
        t0 = finite(t0, "preview t0", PlanningError)
        n = positive_int(n, "preview n", PlanningError)
        dt = positive(dt, "preview dt", PlanningError)
        return self.sample(t0 + dt * np.arange(1, n + 1))

    def cartesian(self, t: float | np.ndarray) -> CartesianSample:
        """End-effector position, velocity, acceleration of the ERLS that follows the reference."""
        smp = self.sample(t)
        q, qd, qdd = (np.atleast_2d(x) for x in (smp.q, smp.qd, smp.qdd))
        out = np.array(
            [self.linkage.end_effector_motion(a, b, c) for a, b, c in zip(q, qd, qdd, strict=True)]
        )
        if np.ndim(t) == 0:
            return CartesianSample(smp.t, out[0, 0], out[0, 1], out[0, 2])
        return CartesianSample(smp.t, out[:, 0], out[:, 1], out[:, 2])

    def end_effector(self, t: float | np.ndarray) -> np.ndarray:
        """End-effector position (m) only: ``(2,)`` or ``(n, 2)``."""
        q = np.atleast_2d(self.sample(t).q)
        p = np.array([self.linkage.end_effector(x) for x in q])
        return p[0] if np.ndim(t) == 0 else p

    def _distance_at(self, t: float) -> float:
        return float(self.path.distance(self.end_effector(float(t)))[0])

    @cached_property
    def path_deviation(self) -> PathDeviation:
        """Largest distance (m) of the end-effector path from the geometric path.

        Sampled at 16 points per interval between via-points, then refined by a bounded scalar
        search around the three largest samples.
        """
        b = self.via_times_s
        frac = np.arange(16) / 16.0
        t = np.r_[(b[:-1, None] + frac[None, :] * np.diff(b)[:, None]).ravel(), b[-1]]
        d = self.path.distance(self.end_effector(t))
        best_t, best_d = float(t[np.argmax(d)]), float(d.max())
        for i in np.argsort(d)[-3:]:
            lo, hi = t[max(i - 1, 0)], t[min(i + 1, t.size - 1)]
            if hi <= lo:
                continue
            res = minimize_scalar(
                lambda x: -self._distance_at(x), bounds=(lo, hi), method="bounded",
                options={"xatol": 1e-6 * self.duration_s},
            )  # fmt: skip
            if -res.fun > best_d:
                best_t, best_d = float(res.x), float(-res.fun)
        return PathDeviation(best_d, best_t, self.end_effector(best_t))

    def summary(self) -> dict[str, object]:
        """The figures of the plan as a JSON-ready dict (the ``flexlink plan --json`` payload)."""
        info = self.info
        return {
            "duration_s": self.duration_s,
            "n_via": self.via.count,
            "max_velocity_rad_s": info.peaks[0].tolist(),
            "max_acceleration_rad_s2": info.peaks[1].tolist(),
            "max_jerk_rad_s3": info.peaks[2].tolist(),
            "max_path_deviation_m": self.path_deviation.max_m,
            "constraints_satisfied": info.constraints_satisfied,
            "objective": info.objective,
            "primitive": info.primitive,
            "time_term": info.time_term,
            "jerk_term": info.jerk_term,
            "k_time": info.k_time,
            "k_jerk": info.k_jerk,
            "bounds": {
                "velocity_rad_s": info.bounds[0].tolist(),
                "acceleration_rad_s2": info.bounds[1].tolist(),
                "jerk_rad_s3": info.bounds[2].tolist(),
            },
            "peaks_exact": info.peaks_exact,
            "phase": info.phase,
            "iterations": info.iterations,
            "optimizer_message": info.message,
            "time_scale": info.time_scale,
            "planning_time_s": info.planning_time_s,
            "working_mode": self.via.mode,
            "path": self.path.describe(),
        }
