"""The minimum time-jerk planner of Gasparetto & Zanotto (2007).

Each joint is interpolated through the via-points by a spline with knots at the via-point times
(degree 5: zero velocity and acceleration at both ends; degree 3: zero velocity, for comparison).
The time intervals ``h_i`` minimise

    f(h) = k_T · N · Σ_i h_i  +  k_J · Σ_j ∫ q⃛_j(t)² dt

(``N`` the number of joints) subject to ``|q̇_j| ≤ v_j``, ``|q̈_j| ≤ a_j``, ``|q⃛_j| ≤ j_j`` and
``h_i > 0``, solved by SciPy's SLSQP in two phases:

1. without the kinematic bounds (only ``h_i > 0``), from uniform intervals of the duration that is
   optimal for that shape (``f`` scales as ``k_T N T + k_J J₁ T⁻⁵``); the gradient is exact (see
   :func:`~flexlink.planning.splines.jerk_integral_gradient`) for the quintic;
2. only if the exact check shows a bound violated: with the bounds imposed at ``samples_per_span``
   points of every span (smooth constraints ``1 − (x/x_max)² ≥ 0``), starting from phase 1's result
   slowed down uniformly until feasible.

Every result is then checked exactly (extrema of the piecewise polynomials); if the sampled
constraints let a peak between samples exceed a bound, the whole motion is slowed down uniformly by
the smallest factor that restores every bound (a uniform time scaling keeps the path and the end
conditions and scales the k-th derivative by ``λ⁻ᵏ``). A run that does not converge raises
:class:`~flexlink.errors.PlanningError` with the optimiser's message.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import BSpline
from scipy.optimize import minimize
from threadpoolctl import threadpool_limits

from flexlink.errors import PlanningError
from flexlink.planning.residual_vibration import ResidualVibration
from flexlink.planning.splines import (
    interpolating_spline,
    jerk_integral,
    jerk_integral_gradient,
    peak_abs,
)
from flexlink.validation import finite_array, positive, positive_int

__all__ = [
    "DEFAULT_ACCELERATION_RAD_S2",
    "DEFAULT_JERK_RAD_S3",
    "DEFAULT_K_JERK",
    "DEFAULT_K_TIME",
    "DEFAULT_VELOCITY_RAD_S",
    "KinematicBounds",
    "TimeJerkResult",
    "bound_ratio",
    "optimise_intervals",
]

DEFAULT_K_TIME = 1.0
"""Weight of the execution time (1/s): ``k_T`` in ``k_T N Σh + k_J Σ∫q⃛²``."""
DEFAULT_K_JERK = 5e-6
"""Weight of the squared jerk (s⁵/rad²). With ``k_T = 1`` the paper's circle takes ≈ 0.97 s: the
unconstrained optimum scales as ``T ∝ (k_J / k_T)^(1/6)``, and ``k_T / k_J = 2·10⁵`` is the ratio
that makes the circle the fast (≈ 1 s), extensive motion of the paper."""
DEFAULT_VELOCITY_RAD_S = 6.0
"""Default crank speed bound (rad/s, ≈ 57 rpm). The default circle peaks at ≈ 3.5 rad/s."""
DEFAULT_ACCELERATION_RAD_S2 = 80.0
"""Default crank acceleration bound (rad/s²). The default circle peaks at ≈ 33 rad/s²."""
DEFAULT_JERK_RAD_S3 = 2000.0
"""Default crank jerk bound (rad/s³). The default circle peaks at ≈ 540 rad/s³."""

_ABS_TOL = 1e-9  # relative slack of the exact bound check (round-off)


def _per_joint(values: tuple[float, ...] | float, field_name: str) -> tuple[float, ...]:
    arr = finite_array(
        np.atleast_1d(np.asarray(values, dtype=float)), field_name, error=PlanningError
    )
    if arr.size == 0:
        raise PlanningError(f"{field_name} needs at least one value")
    for i, v in enumerate(arr):
        positive(float(v), f"{field_name}[{i}]", PlanningError)
    return tuple(float(v) for v in arr)


@dataclass(frozen=True)
class KinematicBounds:
    """Per-joint bounds on ``|q̇|``, ``|q̈|`` and ``|q⃛|``; one value applies to every joint.

    Parameters
    ----------
    velocity_rad_s, acceleration_rad_s2, jerk_rad_s3
        Positive bounds (rad/s, rad/s², rad/s³), a single value or one per joint.
    """

    velocity_rad_s: tuple[float, ...] | float = DEFAULT_VELOCITY_RAD_S
    acceleration_rad_s2: tuple[float, ...] | float = DEFAULT_ACCELERATION_RAD_S2
    jerk_rad_s3: tuple[float, ...] | float = DEFAULT_JERK_RAD_S3

    def __post_init__(self) -> None:
        for name in ("velocity_rad_s", "acceleration_rad_s2", "jerk_rad_s3"):
            object.__setattr__(self, name, _per_joint(getattr(self, name), f"bounds.{name}"))

    def as_array(self, n_q: int) -> np.ndarray:
        """Bounds as a ``(3, n_q)`` array (rows: velocity, acceleration, jerk)."""
        rows = []
        for name in ("velocity_rad_s", "acceleration_rad_s2", "jerk_rad_s3"):
            v = getattr(self, name)
            if len(v) not in (1, n_q):
                raise PlanningError(f"bounds.{name} needs 1 or {n_q} values, got {len(v)}")
            rows.append(np.broadcast_to(np.array(v), (n_q,)))
        return np.array(rows, dtype=float)


def bound_ratio(peaks: np.ndarray, bounds: np.ndarray) -> float:
    """Smallest uniform slow-down factor λ ≥ 0 that brings ``peaks`` (``(3, n_q)``) within bounds.

    A slow-down by λ scales velocity by 1/λ, acceleration by 1/λ², jerk by 1/λ³.
    """
    r = peaks / bounds
    return float(max(r[0].max(), np.sqrt(r[1].max()), np.cbrt(r[2].max())))


@dataclass(frozen=True)
class TimeJerkResult:
    """Outcome of :func:`optimise_intervals`.

    Attributes
    ----------
    intervals_s
        Optimal ``h_i`` (s), shape ``(n_via − 1,)``.
    spline
        The joint spline through the via-points at ``t_i = Σ_{k<i} h_k``.
    objective, time_term, jerk_term
        ``f = k_T N Σh + k_J Σ∫q⃛²`` and its two terms.
    peaks
        Exact peaks ``(3, n_q)`` of ``|q̇|``, ``|q̈|``, ``|q⃛|``.
    bounds
        The bounds ``(3, n_q)``.
    constraints_satisfied
        Every peak within its bound (relative round-off slack 1e-9).
    phase
        ``"unconstrained"`` (bounds inactive) or ``"constrained"``.
    iterations, message
        SLSQP iterations (both phases) and the final message.
    time_scale
        Uniform slow-down applied after the exact check (1.0 if none was needed).
    """

    intervals_s: np.ndarray
    spline: BSpline
    objective: float
    time_term: float
    jerk_term: float
    peaks: np.ndarray
    bounds: np.ndarray
    constraints_satisfied: bool
    phase: str
    iterations: int
    message: str
    time_scale: float = 1.0

    @property
    def duration_s(self) -> float:
        """Total duration ``Σ h_i`` (s)."""
        return float(self.intervals_s.sum())


class _Problem:
    """Objective, gradient and sampled constraints in scaled variables ``x = h / h_ref``."""

    def __init__(
        self, q: np.ndarray, degree: int, k_time: float, k_jerk: float, bounds: np.ndarray,
        samples_per_span: int,
    ) -> None:  # fmt: skip
        self.q, self.degree = q, degree
        self.k_time, self.k_jerk = k_time, k_jerk
        self.n_q = q.shape[1]
        self.bounds = bounds
        self.tau = np.arange(samples_per_span) / samples_per_span
        self.h_ref = 1.0
        self.f_ref = 1.0

    def spline(self, h: np.ndarray) -> BSpline:
        return interpolating_spline(np.r_[0.0, np.cumsum(h)], self.q, self.degree)

    def terms(self, h: np.ndarray) -> tuple[float, float, BSpline]:
        s = self.spline(h)
        return self.k_time * self.n_q * float(h.sum()), self.k_jerk * jerk_integral(s), s

    def fun(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        h = x * self.h_ref
        time_term, jerk_term, s = self.terms(h)
        f = (time_term + jerk_term) / self.f_ref
        if self.degree == 5:
            grad_j = jerk_integral_gradient(s)
        else:  # no variational shortcut for the cubic: central differences
            grad_j = np.empty_like(h)
            for i in range(h.size):
                step = 1e-6 * h[i]
                hp, hm = h.copy(), h.copy()
                hp[i] += step
                hm[i] -= step
                grad_j[i] = (jerk_integral(self.spline(hp)) - jerk_integral(self.spline(hm))) / (
                    2.0 * step
                )
        grad = (self.k_time * self.n_q + self.k_jerk * grad_j) * self.h_ref / self.f_ref
        return f, grad

    def constraints(self, x: np.ndarray) -> np.ndarray:
        """``1 − (x/x_max)²`` at every sample, joint and derivative order (≥ 0 when feasible)."""
        h = x * self.h_ref
        s = self.spline(h)
        t = np.r_[0.0, np.cumsum(h)]
        tp = np.r_[(t[:-1, None] + self.tau[None, :] * h[:, None]).ravel(), t[-1]]
        out = [1.0 - (s(tp, d) / self.bounds[d - 1]) ** 2 for d in (1, 2, 3)]
        return np.concatenate([o.ravel() for o in out])

    def constraint_jacobian(self, x: np.ndarray) -> np.ndarray:
        """Forward-difference Jacobian of :meth:`constraints`."""
        g0 = self.constraints(x)
        jac = np.empty((g0.size, x.size))
        for i in range(x.size):
            step = 1e-7 * max(1.0, abs(x[i]))
            xp = x.copy()
            xp[i] += step
            jac[:, i] = (self.constraints(xp) - g0) / step
        return jac


def _check_q(q_via: np.ndarray) -> np.ndarray:
    q = np.asarray(q_via, dtype=float)
    if q.ndim == 1:
        q = q[:, None]
    if q.ndim != 2 or q.shape[0] < 2:
        raise PlanningError(f"need at least two via-points, got {q.shape[0] if q.ndim else 0}")
    if not np.all(np.isfinite(q)):
        raise PlanningError("via-point joint values must be finite")
    if np.all(np.abs(np.diff(q, axis=0)).sum(axis=1) == 0.0):
        raise PlanningError("all via-points coincide: there is no motion to plan")
    return q


def optimise_intervals(
    q_via: np.ndarray,
    k_time: float = DEFAULT_K_TIME,
    k_jerk: float = DEFAULT_K_JERK,
    bounds: KinematicBounds | None = None,
    degree: int = 5,
    max_iterations: int = 500,
    samples_per_span: int = 8,
    vibration: ResidualVibration | None = None,
    k_vibration: float = 0.0,
) -> TimeJerkResult:
    """Optimal via-point time intervals for the time-jerk objective (see the module docstring).

    Parameters
    ----------
    q_via
        Joint values at the via-points (rad), shape ``(n_via, n_q)``, ``n_via ≥ 2``.
    k_time, k_jerk
        Positive weights of the execution time and of the squared jerk.
    bounds
        Kinematic bounds (default :class:`KinematicBounds`).
    degree
        5 (the time-jerk planner) or 3 (cubic-spline primitive, same objective).
    max_iterations
        SLSQP iteration limit of each phase.
    samples_per_span
        Points per span at which the bounds are imposed in phase 2.
    vibration, k_vibration
        With both (``k_vibration > 0``, per rad²), a third phase redistributes the intervals at
        the duration found, minimising ``k_J Σ∫q⃛² + k_V V`` with ``V`` the residual vibration
        of :class:`~flexlink.planning.residual_vibration.ResidualVibration`, under the bounds.

    Raises
    ------
    PlanningError
        For bad input or when SLSQP does not converge (with its message).
    """
    q = _check_q(q_via)
    with threadpool_limits(limits=1):  # tiny dense problems: threaded BLAS only adds overhead
        result = _optimise(q, k_time, k_jerk, bounds, degree, max_iterations, samples_per_span)
        if vibration is None or not k_vibration:
            return result
        k_vibration = positive(k_vibration, "k_vibration", PlanningError)
        return _redistribute(q, result, k_jerk, degree, vibration, k_vibration, max_iterations,
                             samples_per_span)  # fmt: skip


def _optimise(
    q: np.ndarray, k_time: float, k_jerk: float, bounds: KinematicBounds | None, degree: int,
    max_iterations: int, samples_per_span: int,
) -> TimeJerkResult:  # fmt: skip
    k_time = positive(k_time, "k_time", PlanningError)
    k_jerk = positive(k_jerk, "k_jerk", PlanningError)
    max_iterations = positive_int(max_iterations, "max_iterations", PlanningError)
    samples_per_span = positive_int(samples_per_span, "samples_per_span", PlanningError)
    bnd = (bounds or KinematicBounds()).as_array(q.shape[1])
    prob = _Problem(q, degree, k_time, k_jerk, bnd, samples_per_span)
    n = q.shape[0] - 1

    # Phase 1 start: uniform intervals of the optimal duration for that shape.
    uniform = np.full(n, 1.0 / n)
    j1 = jerk_integral(prob.spline(uniform))
    duration0 = (5.0 * k_jerk * j1 / (k_time * q.shape[1])) ** (1.0 / 6.0) if j1 > 0 else 1.0
    prob.h_ref = duration0 / n
    x0 = np.ones(n)
    prob.f_ref = sum(prob.terms(x0 * prob.h_ref)[:2])
    lower = 1e-6
    res = minimize(
        prob.fun, x0, jac=True, method="SLSQP", bounds=[(lower, None)] * n,
        options={"maxiter": max_iterations, "ftol": 1e-12},
    )  # fmt: skip
    if not res.success:
        raise PlanningError(
            f"time-jerk optimisation (phase 1, without bounds) did not converge after {res.nit} "
            f"iteration(s): {res.message} (SLSQP status {res.status})"
        )
    iterations = int(res.nit)
    h = res.x * prob.h_ref
    phase = "unconstrained"
    spline = prob.spline(h)
    peaks = np.array([peak_abs(spline, d) for d in (1, 2, 3)])
    if bound_ratio(peaks, bnd) > 1.0 + _ABS_TOL:
        phase = "constrained"
        lam = bound_ratio(peaks, bnd)
        x1 = res.x * lam
        res = minimize(
            prob.fun, x1, jac=True, method="SLSQP", bounds=[(lower, None)] * n,
            constraints=[{"type": "ineq", "fun": prob.constraints,
                          "jac": prob.constraint_jacobian}],
            options={"maxiter": max_iterations, "ftol": 1e-12},
        )  # fmt: skip
        iterations += int(res.nit)
        if not res.success:
            raise PlanningError(
                f"time-jerk optimisation (phase 2, with the kinematic bounds) did not converge "
                f"after {res.nit} iteration(s): {res.message} (SLSQP status {res.status})"
            )
        h = res.x * prob.h_ref
        spline = prob.spline(h)
        peaks = np.array([peak_abs(spline, d) for d in (1, 2, 3)])

    h, peaks, scale = _verified(prob, h, peaks, bnd)
    time_term, jerk_term, spline = prob.terms(h)
    satisfied = bool(np.all(peaks <= bnd * (1.0 + _ABS_TOL)))
    return TimeJerkResult(
        intervals_s=h,
        spline=spline,
        objective=time_term + jerk_term,
        time_term=time_term,
        jerk_term=jerk_term,
        peaks=peaks,
        bounds=bnd,
        constraints_satisfied=satisfied,
        phase=phase,
        iterations=iterations,
        message=str(res.message),
        time_scale=scale,
    )


def _verified(
    prob: _Problem, h: np.ndarray, peaks: np.ndarray, bounds: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float]:
    """Exact verification: the intervals slowed down uniformly by the smallest factor that
    restores every bound a peak between constraint samples broke; their peaks; that factor."""
    lam = bound_ratio(peaks, bounds)
    if lam <= 1.0 + _ABS_TOL:
        return h, peaks, 1.0
    scale = lam * (1.0 + 1e-12)
    h = h * scale
    spline = prob.spline(h)
    return h, np.array([peak_abs(spline, d) for d in (1, 2, 3)]), scale


def _redistribute(
    q: np.ndarray, first: TimeJerkResult, k_jerk: float, degree: int,
    vibration: ResidualVibration, k_vibration: float, max_iterations: int, samples_per_span: int,
) -> TimeJerkResult:  # fmt: skip
    """Phase 3: the intervals of ``first`` moved, at its duration, to leave less vibration."""
    prob = _Problem(q, degree, 1.0, k_jerk, first.bounds, samples_per_span)
    duration = first.duration_s
    prob.h_ref = duration / first.intervals_s.size

    def cost(x: np.ndarray) -> float:
        s = prob.spline(x * prob.h_ref)
        return k_jerk * jerk_integral(s) + k_vibration * vibration.measure(s, duration)

    x0 = first.intervals_s / prob.h_ref
    scale = cost(x0)
    res = minimize(
        lambda x: cost(x) / scale, x0, method="SLSQP", bounds=[(1e-6, None)] * x0.size,
        constraints=[
            {"type": "eq", "fun": lambda x: x.sum() * prob.h_ref / duration - 1.0,
             "jac": lambda x: np.full(x.size, prob.h_ref / duration)},
            {"type": "ineq", "fun": prob.constraints, "jac": prob.constraint_jacobian},
        ],
        options={"maxiter": max_iterations, "ftol": 1e-10},
    )  # fmt: skip
    if not res.success:
        raise PlanningError(
            f"residual-vibration redistribution (phase 3) did not converge after {res.nit} "
            f"iteration(s): {res.message} (SLSQP status {res.status})"
        )
    h = res.x * prob.h_ref
    peaks = np.array([peak_abs(prob.spline(h), d) for d in (1, 2, 3)])
    h, peaks, scale = _verified(prob, h, peaks, first.bounds)
    spline = prob.spline(h)
    jerk_term = k_jerk * jerk_integral(spline)
    time_term = first.time_term * float(h.sum()) / duration
    return TimeJerkResult(
        intervals_s=h,
        spline=spline,
        objective=time_term + jerk_term,
        time_term=time_term,
        jerk_term=jerk_term,
        peaks=peaks,
        bounds=first.bounds,
        constraints_satisfied=bool(np.all(peaks <= first.bounds * (1.0 + _ABS_TOL))),
        phase=f"{first.phase}, vibration",
        iterations=first.iterations + int(res.nit),
        message=str(res.message),
        time_scale=first.time_scale * scale,
    )
