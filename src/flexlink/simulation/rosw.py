"""Error-controlled, L-stable Rosenbrock W-method ROS34PW2 for the stiff ERLS plant.

ROS34PW2 (Rang & Angermann 2005) has four stages, order 3 with an embedded order-2 solution,
is L-stable and stiffly accurate, and keeps its order for *any* approximation ``J`` of the
Jacobian (a W-method). With ``W = I/(hγ) − J`` and the stage variables ``U_i = Σ_j Γ_ij k_j`` a
step is (Hairer & Wanner's transformed form: one right-hand side and one solve with ``W`` per
stage, no product with ``J``)::

    W U_i = f(x + Σ_{j<i} a_ij U_j) + Σ_{j<i} (c_ij / h) U_j
    x_new = x + Σ m_i U_i,      error estimate  e = Σ (m_i − m̂_i) U_i

The exact Jacobian is evaluated only when it is needed: at the start, when the crank angles
have moved by more than ``jac_dq_rad`` since it was taken, and when a step is rejected twice.
Its mass matrix is not kept with it: every step takes the coupled mass matrix ``Mm`` that the
right-hand side of its first stage builds at the step's state (a copy, no second assembly) and
factors ``W`` anew. A stale ``Mm`` costs accuracy that the error estimate does not see: along
the bench torques (a 2 Hz sine held over 1 ms samples) at 8 elements per link, with ``Mm``
frozen with the rest of the Jacobian until the cranks had moved 1e-3 rad, the crank angles were
7.0e-4° and the end-effector 4.7 µm from the converged solution, and the error fell in
proportion to that angle; renewed at every step, 3.5e-5° and 0.23 µm. Renewing the stiffness
and damping blocks as often changed nothing. ``W`` is always formed with the ``h`` of the step:
reusing the factorisation of a step up to 25 % longer or shorter (a W-method with ``J + δI``)
made the error estimate of the retried step 10–40 times larger after a rejection.

Each zero-order-hold interval is cut into equal steps no longer than the proposal. An interval
starts with a torque step, so its first step is not the proposal at the end of the interval
before but the one after that interval's first step (not grown after a rejected first step).
Taking the first step of the interval before itself, as an earlier version did, let the first
step only shrink: along the bench torques it took 6.4 steps per ms at 2 elements per link and
5.8 at 8, against 1.5 and 3.2 now.

The step size follows a PI controller (Gustafsson), ``h_new = 0.9 h err^(−0.7/3)
err_prev^(0.4/3)``, not the elementary ``0.9 h err^(−1/3)``: the error of the crank speeds, which
sets the step in the closed loop, varies from step to step with the phase of the vibration, and
the elementary rule grew the step after each small estimate into a rejection. When this was
chosen, along the torques of the paper's closed loop (1.27 s), the PI controller took 32 steps
per millisecond with 0.06 rejections (the elementary rule with exact ``W``: 22 and 3.9) and the
crank angles stayed 6 times closer to the converged solution (6e-5° against 3.6e-4°; both with
the crank speeds' time scale at 1 ms).

The Jacobian of the ERLS state equations has the form ``[[0, I], [A21, A22]]`` with
``[A21, A22] = Mm⁻¹ [R1, R2]`` (``Mm`` the coupled mass matrix); the solve with ``W`` reduces
to one with the half-size matrix ``c² Mm − c R2 − R1`` (``c = 1/(hγ)``), which keeps the mass
matrix's narrow envelope and is factored within it
(:mod:`flexlink.simulation.integrator`).

Error norm: the largest over the displacements ``u`` of
``|e_i| / (atol + rtol·max(|x_i|, |x_new_i|))``, over the crank angles of ``|e_i| / atol`` (an
angle's size depends on where it is measured from, so ``rtol`` does not apply), and over the
crank speeds as over ``u`` with ``atol / TIME_SCALE_S`` in place of ``atol``
(:data:`TIME_SCALE_S` = 0.3 ms: a speed error acting for 0.3 ms moves the crank by ``atol``).
The elastic velocities are left out: their error shows in the displacements one step later,
weighted by ``1/ω`` as it should be for what a user measures (angles, deflections, the
end-effector), whereas counting it would make kHz axial modes of nanometre amplitude set the
step. The estimate is filtered by ``(I − hγJ)⁻¹``, because the embedded solution is not
L-stable (``R̂(∞) ≈ −0.48``): unfiltered, a damped, unresolved stiff component would count as
an error.

Default tolerances (``rtol = 1e-4``, ``atol = 1e-7``): from rest under constant torques, over
0.12 s, against the same method at ``rtol = 1e-8`` (itself within 2e-6° of fixed ROS2 steps of
1.25 µs), the crank angles were within 3.2e-5°, 4.3e-5° and 8.3e-5° damped (2, 4 and 8 elements
per link) and 8.6e-4°, 1.34e-3° and 6.3e-4° undamped, the end-effector within 0.23 µm. Along the
bench torques they were within 2.1e-4° and 1.4 µm at 2 elements and 3.5e-5° and 0.23 µm at 8;
along the torques of the paper's closed loop (replayed open loop for 1.27 s, the angles free to
drift) within 1.7e-4° and 1.0 µm. ``atol`` is absolute: for links much stiffer than the paper's,
whose deflections are far below 1e-7 m, lower it with them. On the five-bar stiffened 1e4 times
(deflections of tens of nm) the deflections' error went unchecked at the default, and the
elastic forces it carries made the cranks drift 2.2e-4 rad from the converged run in 0.5 s
(1.5e-5 rad at ``atol = 1e-10``, 3e-7 rad at 1e-11).

The crank speeds' time scale (:data:`TIME_SCALE_S`, 0.3 ms) is the cheapest that keeps the
undamped meshes within 0.002° with a margin. The crank speeds set the step in 92 % of the
closed loop's steps with 1 ms: they carry the links' kHz vibration as the motors see it. With
the default tolerances, measured when the scale was chosen, before the mass matrix in ``W`` was
renewed at each step and the first step of an interval allowed to grow (steps per simulated ms
in brackets; the undamped angles' errors lose little to a loose speed tolerance until a
vibration's phase error builds up over the run)::

    time scale    closed loop (2 el.)     undamped from rest: 2 / 4 / 8 elements per link
    1 ms          6.0e-5°  (32.2)         2.6e-4° (108)  5.5e-4° (362)  3.9e-4° (875)
    0.3 ms        8.2e-5°  (23.9)         7.4e-4° (68)   1.21e-3° (167) 5.2e-4° (286)
    0.1 ms        1.6e-4°  (19.9)         1.20e-3° (45)  1.81e-3° (72)  9.5e-4° (101)
    (none)        2.1e-4°  (18.9)         1.49e-3° (38)  2.02e-3° (42)  —

Measuring the crank speeds by the cranks' generalised momentum instead (``M_qq⁻¹`` times the
momentum rows of the mass matrix, which the elastic forces do not drive) behaved as leaving them
out.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from flexlink.dynamics import compiled
from flexlink.simulation.integrator import _factor_mass_form, _solve_mass_form_into

__all__ = [
    "DEFAULT_ATOL",
    "DEFAULT_JAC_DQ_RAD",
    "DEFAULT_RTOL",
    "GAMMA_W",
    "STAT_FIELDS",
    "TABLEAU",
    "TIME_SCALE_S",
    "advance_adaptive",
    "new_scratch",
    "new_workspace",
    "transformed_coefficients",
]

DEFAULT_RTOL = 1e-4
"""Default relative tolerance of the local error (see :mod:`flexlink.simulation.rosw`)."""

DEFAULT_ATOL = 1e-7
"""Default absolute tolerance (m or rad) of the local error of the displacements and angles."""

TIME_SCALE_S = 3e-4
"""Crank speeds' absolute tolerance is ``atol / TIME_SCALE_S`` (rad/s); see the module docstring."""

DEFAULT_JAC_DQ_RAD = 1e-3
"""Crank-angle change (rad) after which the Jacobian of the W-method is re-evaluated.

The order of a W-method holds for any Jacobian, but its error estimate does not see all of the
error a stale one causes (the mass matrix in ``W`` is renewed at every step regardless): along
the torques of the paper's closed loop, replayed open loop for 1.27 s, the crank angles drifted
1.7e-4°, 3.1e-4° and 5.6e-4° from the converged run with refreshes every 0.001, 0.003 and
0.01 rad (0.67, 0.40 and 0.15 Jacobians per ms), with no gain in wall time.
"""

_PI_ALPHA = 0.7 / 3.0
_PI_BETA = 0.4 / 3.0
"""Exponents of the PI step-size controller: ``h_new = 0.9 h err^(−α) err_prev^β`` (Gustafsson's
PI.3.4 for an error estimate of order 3)."""
_GROW_MAX = 2.0
"""Largest growth of the step after an accepted step."""
GAMMA_W = 0.435866521508459
"""Diagonal ``γ`` of ROS34PW2."""

TABLEAU = {
    "gamma": GAMMA_W,
    "alpha": np.array(
        [
            [0.0, 0.0, 0.0, 0.0],
            [0.871733043016918, 0.0, 0.0, 0.0],
            [0.844570600153694, -0.112990642364842, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ]
    ),
    "gamma_offdiag": np.array(
        [
            [0.0, 0.0, 0.0, 0.0],
            [-0.871733043016918, 0.0, 0.0, 0.0],
            [-0.903380570130441, 0.054180672388095, 0.0, 0.0],
            [0.242123807060953, -1.223250583904515, 0.545260255335102, 0.0],
        ]
    ),
    "b": np.array([0.242123807060953, -1.223250583904515, 1.545260255335102, 0.435866521508459]),
    "b_hat": np.array([0.378109031458194, -0.096042292212423, 0.5, 0.217933260754230]),
}
"""ROS34PW2 in the standard Rosenbrock form: ``α``, ``Γ − γI``, weights ``b`` and ``b̂``."""

STAT_FIELDS = ("steps", "rejected", "rhs_calls", "jacobians", "factorizations")
"""Counters returned by :func:`advance_adaptive`, in this order."""


def transformed_coefficients(tableau: dict) -> tuple[np.ndarray, ...]:
    """``(a, c, m, e)`` of the transformed form from a tableau ``(α, Γ, b, b̂)``.

    ``a = α Γ⁻¹``, ``c = diag(1/γ) − Γ⁻¹``, ``m = b Γ⁻¹``, ``e = (b − b̂) Γ⁻¹``.
    """
    s = tableau["b"].size
    gam = tableau["gamma_offdiag"] + tableau["gamma"] * np.eye(s)
    gi = np.linalg.inv(gam)
    a = tableau["alpha"] @ gi
    c = np.diag(1.0 / np.diag(gam)) - gi
    m = tableau["b"] @ gi
    e = (tableau["b"] - tableau["b_hat"]) @ gi
    return a, c, m, e


_A, _C, _M, _E = transformed_coefficients(TABLEAU)


def new_workspace(n_x: int) -> tuple[np.ndarray, ...]:
    """Arrays an integrator carries from one interval to the next (Jacobian, ``W``, control).

    ``(jac, envelope, lu, inv, ctrl, x_jac)``: the Jacobian in mass form (``jac`` holds ``R1``
    and ``R2`` of :func:`flexlink.dynamics.compiled.jacobian_mass_form`, ``envelope`` its
    ``first`` and ``position``; the mass matrix of each step is the one its first right-hand
    side keeps), the factors of the iteration matrix and the reciprocals of their pivots,
    ``ctrl = [h proposal at the end of the last interval, Jacobian valid, proposal after the
    first step of the last interval]`` and the state the Jacobian was taken at.
    """
    nr = n_x // 2
    return (
        np.zeros((2, nr, nr)),
        np.zeros((2, nr), dtype=np.int64),
        np.zeros((2, nr, nr)),
        np.zeros(nr),
        np.zeros(3),
        np.zeros(n_x),
    )


@njit(cache=True, nogil=True)
def new_scratch(data):
    """Arrays :func:`advance_adaptive` overwrites in every call (one set per thread).

    ``(U, states, half, rhs_work)``: the stage variables, six states (a stage's, its
    right-hand side, the current and the new state, the error estimate and its filtered value),
    three half-size vectors and the workspace of :func:`flexlink.dynamics.compiled.rhs_into`.
    """
    n_x = 2 * (data.n_u + data.n_q)
    half = np.empty((3, n_x // 2))
    return np.empty((_M.size, n_x)), np.empty((6, n_x)), half, compiled.rhs_workspace(data)


@njit(cache=True, nogil=True, inline="always")
def _refresh_jacobian(x, tau, data, jac, envelope):
    _, r1, r2, _, first, position = compiled.jacobian_mass_form(x, tau, data)
    jac[0, :, :] = r1
    jac[1, :, :] = r2
    envelope[0, :] = first
    envelope[1, :] = position


@njit(cache=True, nogil=True)
def _stage_state(xi, x, U, i):
    """``xi = x + Σ_{j<i} a_ij U_j`` of stage ``i``, in place."""
    xi[:] = x
    for j in range(i):
        a_ij = _A[i, j]
        if a_ij != 0.0:
            for k in range(xi.size):
                xi[k] += a_ij * U[j, k]


@njit(cache=True, nogil=True)
def _add_stage_terms(g, U, i, h):
    """``g += Σ_{j<i} (c_ij / h) U_j`` of stage ``i``, in place."""
    for j in range(i):
        if _C[i, j] != 0.0:
            c_ij = _C[i, j] / h
            for k in range(g.size):
                g[k] += c_ij * U[j, k]


@njit(cache=True, nogil=True)
def _combine_stages(x_new, err_vec, x, U):
    """``x_new = x + Σ m_i U_i`` and ``err_vec = Σ e_i U_i``, in place."""
    x_new[:] = x
    err_vec[:] = 0.0
    for i in range(_M.size):
        m_i, e_i = _M[i], _E[i]
        for k in range(x.size):
            x_new[k] += m_i * U[i, k]
            err_vec[k] += e_i * U[i, k]


@njit(cache=True, nogil=True)
def advance_adaptive(
    x_in, tau, duration, data, ws, scratch, rtol, atol, jac_dq_rad, h_max, track_energy, stats
):
    """Advance ``x_in`` by ``duration`` s under the held torque ``tau`` with error control.

    ``ws`` is a workspace of :func:`new_workspace`, updated in place (the Jacobian, the
    factorised iteration matrix and the step proposal carry over to the next interval);
    ``scratch`` is one of :func:`new_scratch`; ``stats`` (int64, :data:`STAT_FIELDS`) is
    incremented. Returns ``(x, work, dissipated)`` like the fixed-step integrators (``x`` a new
    array); ``work`` and ``dissipated`` are trapezoidal sums over the accepted steps when
    ``track_energy``.
    """
    jac, envelope, lu, inv, ctrl, x_jac = ws
    r1, r2 = jac[0], jac[1]  # views: a refreshed Jacobian is written into them
    rows_from, position = envelope[0], envelope[1]
    U, states, half, rhs_work = scratch
    mass = compiled.kept_mass(rhs_work)  # kept by each step's first right-hand side
    xi, g, x, x_new, err_vec, err_f = (
        states[0],
        states[1],
        states[2],
        states[3],
        states[4],
        states[5],
    )
    x[:] = x_in  # x and x_new swap: the caller's array is not written
    n_x = x.size
    nr = n_x // 2
    n_u = nr - tau.size
    scale_abs = np.empty(n_x)
    scale_abs[:nr] = atol
    scale_abs[nr:] = atol / TIME_SCALE_S
    work = 0.0
    dissipated = 0.0
    if track_energy:
        p_in, p_d = compiled.power_terms(x, tau, data)
    moved = 0.0
    for a in range(n_u, nr):
        moved = max(moved, abs(x[a] - x_jac[a]))
    if ctrl[1] == 0.0 or moved > jac_dq_rad:
        _refresh_jacobian(x, tau, data, jac, envelope)
        x_jac[:] = x
        ctrl[1] = 1.0
        stats[3] += 1
    # an interval starts with a torque step: begin with what the first step after the last one
    # proposed
    h_prop = min(ctrl[0], ctrl[2]) if ctrl[0] > 0.0 else min(duration, h_max, 1e-4)
    first = True
    t = 0.0
    fresh = False  # the Jacobian was taken at the current x
    rejected_here = 0
    rejected_first = False
    err_prev = 1.0
    n_st = _M.size
    while duration - t > 1e-12 * duration:
        remaining = duration - t
        n_left = np.ceil(remaining / min(h_prop, h_max) * (1.0 - 1e-9))
        h = remaining / max(n_left, 1.0)
        c_w = 1.0 / (h * GAMMA_W)
        for i in range(n_st):
            _stage_state(xi, x, U, i)
            if i == 0:
                compiled.keep_mass(rhs_work)
            compiled.rhs_into(g, xi, tau, data, rhs_work)
            if i == 0:  # W with the mass matrix at x
                if not _factor_mass_form(mass, r1, r2, rows_from, c_w, lu, inv):
                    inv[:] = np.nan  # the step's error is then not finite
                stats[4] += 1
            _add_stage_terms(g, U, i, h)
            _solve_mass_form_into(U[i], mass, r2, lu, inv, rows_from, position, c_w, g, half)
        stats[2] += n_st
        _combine_stages(x_new, err_vec, x, U)
        # (I − hγJ)⁻¹ e: the embedded solution is not L-stable (R̂(∞) ≈ −0.48); filtered, the
        # estimate of a damped, unresolved stiff component vanishes as it should
        _solve_mass_form_into(err_f, mass, r2, lu, inv, rows_from, position, c_w, err_vec, half)
        err = 0.0
        for kk in range(nr + tau.size):  # displacements, angles and crank speeds
            k = kk if kk < nr else kk + n_u
            sc = scale_abs[k]
            if k < n_u or k >= nr:  # not the angles: their size depends on the origin
                sc += rtol * max(abs(x[k]), abs(x_new[k]))
            err = max(err, abs(err_f[k] * c_w) / sc)
        if not np.isfinite(err):
            err = 1e10
        err = max(err, 1e-10)
        if err <= 1.0:
            stats[0] += 1
            t += h
            if track_energy:
                p_in1, p_d1 = compiled.power_terms(x_new, tau, data)
                work += 0.5 * h * (p_in + p_in1)
                dissipated += 0.5 * h * (p_d + p_d1)
                p_in, p_d = p_in1, p_d1
            x, x_new = x_new, x
            fresh = False
            rejected_here = 0
            fac = min(max(0.9 * err ** (-_PI_ALPHA) * err_prev**_PI_BETA, 0.2), _GROW_MAX)
            err_prev = max(err, 1e-4)
            if first:  # the first step after the next torque step: this one's proposal
                ctrl[2] = h * (min(fac, 1.0) if rejected_first else fac)
                first = False
            h_prop = h * fac
        else:
            stats[1] += 1
            h_prop = h * max(0.9 * err ** (-1.0 / 3.0), 0.2)
            rejected_here += 1
            rejected_first = rejected_first or first
            if not fresh and rejected_here >= 2:  # a stale Jacobian may be the cause
                _refresh_jacobian(x, tau, data, jac, envelope)
                x_jac[:] = x
                stats[3] += 1
                fresh = True
            if h_prop < 1e-12:
                x[:] = np.nan
                break
    ctrl[0] = h_prop
    return x.copy(), work, dissipated
