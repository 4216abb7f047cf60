"""Trajectory primitives: time-jerk splines (quintic, cubic) and a polynomial time law on the path.

* ``quintic``: the minimum time-jerk planner (Gasparetto & Zanotto 2007), see
  :mod:`flexlink.planning.time_jerk`.
* ``cubic``: the same objective and bounds with a clamped cubic spline (zero velocity at the ends;
  its acceleration jumps at start and end and its jerk is piecewise constant: why the quintic).
* ``polynomial``: a plain time law along the path with a given duration: the joints follow the
  geometric joint path ``q(σ)`` (quintic interpolant of the via-points in the path parameter σ)
  with the 7th-order polynomial ``σ(τ) = 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷``, ``τ = t/T``, whose velocity,
  acceleration and jerk vanish at both ends. Its bounds are checked (densely), not enforced.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import make_interp_spline

from flexlink.errors import PlanningError
from flexlink.mechanisms import Linkage
from flexlink.planning.paths import Path
from flexlink.planning.residual_vibration import ResidualVibration
from flexlink.planning.time_jerk import KinematicBounds, optimise_intervals
from flexlink.planning.trajectory import PathTimeLaw, PlanInfo, SplineLaw, Trajectory
from flexlink.planning.via_points import ViaPoints
from flexlink.validation import positive

__all__ = [
    "PRIMITIVES",
    "SEVENTH_ORDER_LAW",
    "polynomial_trajectory",
    "spline_trajectory",
]

PRIMITIVES = ("quintic", "cubic", "polynomial")
"""Names of the trajectory primitives."""

SEVENTH_ORDER_LAW = np.array([0.0, 0.0, 0.0, 0.0, 35.0, -84.0, 70.0, -20.0])
"""Coefficients (lowest power first) of σ(τ): σ(0)=0, σ(1)=1, σ', σ'', σ''' zero at both ends."""

_SAMPLES_PER_INTERVAL = 64  # dense bound check of the polynomial primitive
_GAUSS_NODES = 10  # Gauss–Legendre nodes per interval for its jerk integral


def spline_trajectory(
    via: ViaPoints,
    path: Path,
    linkage: Linkage,
    degree: int = 5,
    k_time: float = 1.0,
    k_jerk: float = 5e-6,
    bounds: KinematicBounds | None = None,
    max_iterations: int = 500,
    samples_per_span: int = 8,
    vibration: ResidualVibration | None = None,
    k_vibration: float = 0.0,
) -> Trajectory:
    """Time-jerk optimal spline through the via-points (degree 5: the planner; 3: cubic),
    optionally redistributed to leave less residual vibration in the modes of ``vibration``."""
    res = optimise_intervals(
        via.q_rad, k_time=k_time, k_jerk=k_jerk, bounds=bounds, degree=degree,
        max_iterations=max_iterations, samples_per_span=samples_per_span,
        vibration=vibration, k_vibration=k_vibration,
    )  # fmt: skip
    info = PlanInfo(
        primitive="quintic" if degree == 5 else "cubic",
        objective=res.objective,
        time_term=res.time_term,
        jerk_term=res.jerk_term,
        k_time=k_time,
        k_jerk=k_jerk,
        bounds=res.bounds,
        peaks=res.peaks,
        constraints_satisfied=res.constraints_satisfied,
        peaks_exact=True,
        iterations=res.iterations,
        message=res.message,
        phase=res.phase,
        time_scale=res.time_scale,
    )
    times = np.r_[0.0, np.cumsum(res.intervals_s)]
    return Trajectory(SplineLaw(res.spline), via, times, path, linkage, info)


def polynomial_trajectory(
    via: ViaPoints,
    path: Path,
    linkage: Linkage,
    duration_s: float = 1.0,
    k_time: float = 1.0,
    k_jerk: float = 5e-6,
    bounds: KinematicBounds | None = None,
) -> Trajectory:
    """The geometric joint path through the via-points with the 7th-order time law.

    The objective ``k_T N T + k_J Σ∫q⃛²`` is reported for comparison (the jerk integral by
    Gauss–Legendre quadrature on every interval between via-points); bounds are checked at
    64 points per interval.
    """
    duration_s = positive(duration_s, "duration_s", PlanningError)
    q_of_sigma = make_interp_spline(via.s, via.q_rad, k=5)
    law = PathTimeLaw(q_of_sigma, duration_s, SEVENTH_ORDER_LAW)
    times = np.array([law.time_of(s) for s in via.s])
    times[0], times[-1] = 0.0, duration_s
    h = np.diff(times)
    frac = np.arange(_SAMPLES_PER_INTERVAL) / _SAMPLES_PER_INTERVAL
    t_dense = np.r_[(times[:-1, None] + frac[None, :] * h[:, None]).ravel(), duration_s]
    d = law.derivatives(t_dense)
    peaks = np.abs(d[1:]).max(axis=1)
    x, w = np.polynomial.legendre.leggauss(_GAUSS_NODES)
    t_gauss = (times[:-1, None] + 0.5 * (x[None, :] + 1.0) * h[:, None]).ravel()
    w_gauss = (0.5 * w[None, :] * h[:, None]).ravel()
    jerk_int = float(np.sum(w_gauss[:, None] * law.derivatives(t_gauss)[3] ** 2))
    bnd = (bounds or KinematicBounds()).as_array(via.q_rad.shape[1])
    n_q = via.q_rad.shape[1]
    info = PlanInfo(
        primitive="polynomial",
        objective=k_time * n_q * duration_s + k_jerk * jerk_int,
        time_term=k_time * n_q * duration_s,
        jerk_term=k_jerk * jerk_int,
        k_time=k_time,
        k_jerk=k_jerk,
        bounds=bnd,
        peaks=peaks,
        constraints_satisfied=bool(np.all(peaks <= bnd)),
        peaks_exact=False,
        message="given duration (no optimisation)",
        phase="time law",
    )
    return Trajectory(law, via, times, path, linkage, info)
