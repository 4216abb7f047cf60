"""Joint-space interpolating splines and exact piecewise-polynomial measures of them.

A joint trajectory through via-points ``q_i`` at times ``t_i`` is an interpolating B-spline with
its knots at the via-point times: degree 5 with zero velocity and acceleration at both ends (the
time-jerk planner of Gasparetto & Zanotto 2007), or degree 3 with zero velocity at both ends (the
cubic-spline primitive). Arrays follow one convention: times ``(n,)``, joint values ``(n, n_q)``.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import BSpline, PPoly, make_interp_spline

from flexlink.errors import PlanningError

__all__ = [
    "SPLINE_DEGREES",
    "interpolating_spline",
    "jerk_integral",
    "jerk_integral_gradient",
    "peak_abs",
    "to_ppoly",
]

SPLINE_DEGREES = (3, 5)
"""Supported degrees: 5 (zero velocity and acceleration at the ends) and 3 (zero velocity)."""


def interpolating_spline(times: np.ndarray, q: np.ndarray, degree: int = 5) -> BSpline:
    """Interpolating spline through ``q`` (``(n, n_q)``) at strictly increasing ``times`` (s).

    Degree 5 imposes zero velocity and acceleration at both ends (4 conditions, the
    ``n + 4`` coefficients of a quintic spline with knots at the via-points); degree 3 imposes zero
    velocity at both ends (a clamped cubic spline).

    Raises
    ------
    PlanningError
        If there are fewer than two via-points, times do not increase, or the degree is not 3 or 5.
    """
    t = np.asarray(times, dtype=float)
    y = np.asarray(q, dtype=float)
    if degree not in SPLINE_DEGREES:
        raise PlanningError(f"spline degree must be one of {SPLINE_DEGREES}, got {degree}")
    if t.ndim != 1 or t.size < 2:
        raise PlanningError(f"need at least two via-points, got {t.size}")
    if y.shape[0] != t.size:
        raise PlanningError(f"{t.size} via-point times but {y.shape[0]} via-point values")
    if not np.all(np.diff(t) > 0.0):
        raise PlanningError("via-point times must be strictly increasing (every h_i > 0)")
    zero = np.zeros(y.shape[1:])
    if degree == 5:
        bc = ([(1, zero), (2, zero)], [(1, zero), (2, zero)])
    else:
        bc = ([(1, zero)], [(1, zero)])
    return make_interp_spline(t, y, k=degree, bc_type=bc)


def to_ppoly(spline: BSpline) -> PPoly:
    """Exact piecewise-polynomial form of a vector-valued B-spline, coefficients ``(k+1, m, n_q)``.

    The same construction as ``PPoly.from_spline`` (the local Taylor coefficients
    ``q⁽ᵐ⁾(x_i⁺) / m!`` at the left end of every span), done for all columns at once.
    """
    x = np.unique(spline.t[spline.k : spline.t.size - spline.k])
    left = x[:-1]
    k = spline.k
    coef = np.empty((k + 1, left.size, int(np.prod(spline.c.shape[1:]))))
    factorial = 1.0
    for m in range(k + 1):
        if m > 0:
            factorial *= m
        coef[k - m] = spline(left, m).reshape(left.size, -1) / factorial
    return PPoly(coef, x, extrapolate=False)


def jerk_integral(spline: BSpline) -> float:
    """``Σ_j ∫ q⃛_j² dt`` over the spline's span, exactly (the integrand is piecewise polynomial).

    On each span the jerk is a polynomial ``Σ_a c_a s^a`` in the local time ``s ∈ [0, h]``; its
    square integrates to ``Σ_{a,b} c_a c_b h^(a+b+1) / (a+b+1)``.
    """
    if spline.k == 3:  # piecewise-constant jerk: Σ h_i q⃛(mid-span)²
        x = np.unique(spline.t)
        jerk = spline(0.5 * (x[:-1] + x[1:]), 3).reshape(x.size - 1, -1)
        return float(np.sum(np.diff(x)[:, None] * jerk**2))
    pp = to_ppoly(spline).derivative(3)
    c = pp.c  # (d+1, m, n_q), highest power first
    d = c.shape[0] - 1
    h = np.diff(pp.x)[:, None]
    total = np.zeros_like(c[0])
    for a in range(d + 1):
        for b in range(d + 1):
            p = (d - a) + (d - b) + 1
            total = total + c[a] * c[b] * h**p / p
    return float(total.sum())


def jerk_integral_gradient(spline: BSpline) -> np.ndarray:
    """Exact gradient of :func:`jerk_integral` of a quintic spline w.r.t. the intervals ``h_i``.

    The quintic spline with zero end velocity and acceleration is the complete spline of order 6:
    among all functions through the via-points with those end conditions it minimises
    ``∫ q⃛² dt`` (variational property, m = 3). By the envelope theorem, moving an interior knot
    ``t_k`` changes the integral by ``2 q̇(t_k) · [q⁽⁵⁾]_k`` (the jump of the fifth derivative,
    right minus left), moving the final time ``t_n`` by ``−|q⃛(t_n)|²``; ``t_0 = 0`` is fixed and
    ``t_k = Σ_{i<k} h_i``, so ``∂J/∂h_i = Σ_{k>i} ∂J/∂t_k``.
    """
    if spline.k != 5:
        raise PlanningError("the exact jerk-integral gradient holds for quintic splines only")
    pp = to_ppoly(spline)
    x = pp.x
    c5 = pp.c[0]  # leading coefficient: q⁽⁵⁾ = 120 c5 on each span, shape (m, n_q)
    jump = 120.0 * (c5[1:] - c5[:-1])
    qd = spline(x[1:-1], 1).reshape(jump.shape)
    dt = np.zeros(x.size)
    dt[1:-1] = 2.0 * np.sum(qd * jump, axis=1)
    end_jerk = spline(x[-1], 3).reshape(-1)
    dt[-1] = -float(end_jerk @ end_jerk)
    return np.cumsum(dt[::-1])[::-1][1:]


def peak_abs(spline: BSpline, order: int) -> np.ndarray:
    """Exact ``max_t |d^order q_j / dt^order|`` of each joint over the spline's span.

    On each span the derivative is a polynomial; its extrema lie at the span ends or at the real
    roots of the next derivative inside the span (found by ``PPoly.roots``).
    """
    pp = to_ppoly(spline).derivative(order)
    c = pp.c  # (d+1, m, n_q), highest power first
    h = np.diff(pp.x)[:, None]
    powers = np.arange(c.shape[0] - 1, -1, -1)[:, None, None]
    at_start = np.abs(c[-1])
    at_end = np.abs(np.sum(c * h[None] ** powers, axis=0))
    out = np.maximum(at_start.max(axis=0), at_end.max(axis=0))
    if c.shape[0] > 1:
        for j in range(c.shape[2]):
            pj = PPoly(c[:, :, j], pp.x, extrapolate=False)
            roots = pj.derivative().roots(discontinuity=False, extrapolate=False)
            roots = roots[np.isfinite(roots)]
            if roots.size:
                out[j] = max(out[j], float(np.nanmax(np.abs(pj(roots)))))
    return out
