"""Fixed-step, L-stable two-stage Rosenbrock W-method (ROS2) for the stiff ERLS plant.

ROS2 (Verwer, Spee, Blom & Hundsdorfer 1999), with ``γ = 1 + 1/√2`` and ``W = I − γ h J``::

    W k1 = f(x_n)
    W k2 = f(x_n + h k1) − 2 k1
    x_{n+1} = x_n + h (3/2 k1 + 1/2 k2)

It is second order for any Jacobian approximation ``J`` (a W-method), so ``J`` is frozen over an
interval of steps, and L-stable with the exact Jacobian: the kHz axial modes that a torque step
excites are damped instead of resolved. The price is numerical dissipation: a mode of angular
frequency ``ω`` loses a fraction ≈ 8.5 (ωh)⁴ of its energy per step
(``|R(iy)|² = (1 + 5.83y²) / (1 + 2.91y²)²``), about 1 %/s at 40 Hz and 100 %/s at 160 Hz with
h = 50 µs — below the paper's Rayleigh damping up to ≈ 600 Hz.

``W`` is factored in the mass form of the Jacobian (the lower blocks ``Mm⁻¹ [R1, R2]`` of
:func:`flexlink.dynamics.compiled.jacobian_mass_form`): the half-size matrix ``c² Mm − c R2 −
R1`` keeps the mass matrix's narrow envelope, where ``c² I − c A22 − A21`` is dense.

The linearly implicit trapezoidal rule ``(I − h/2 J)(x_{n+1} − x_n) = h f(x_n)`` is offered for
energy studies: A-stable and non-dissipative (``|R(iy)| = 1``), second order with the exact
Jacobian, but it does not damp unresolved stiff modes.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from flexlink.dynamics import compiled

__all__ = ["GAMMA", "METHODS", "advance_interval"]

GAMMA = 1.0 + 1.0 / np.sqrt(2.0)
METHODS = {"ros2": GAMMA, "trapezoidal": 0.5}
"""Integration methods and the ``γ`` of their iteration matrix ``W = I − γ h J``."""


@njit(cache=True, nogil=True)
def advance_interval(x, tau, h, n_steps, data, track_energy, trapezoidal):
    """Exact Jacobian at ``x``, ``W`` factored, ``n_steps`` steps of ROS2 or the trapezoidal rule.

    Returns ``(x, work, dissipated)``: the new state (NaN where ``W`` could not be factored)
    and, when ``track_energy``, the work of the inputs and the energy dissipated by damping over
    the steps (trapezoidal rule per step); one compiled call per interval. ``W`` is solved in
    the mass form of :func:`_solve_mass_form_into`, as in :mod:`flexlink.simulation.rosw`,
    which shares the two helpers.
    """
    mass, r1, r2, _, first, position = compiled.jacobian_mass_form(x, tau, data)
    gamma = 0.5 if trapezoidal else GAMMA
    nr = first.size
    c = 1.0 / (gamma * h)
    lu, inv = np.empty((2, nr, nr)), np.empty(nr)
    if not _factor_mass_form(mass, r1, r2, first, c, lu, inv):
        return np.full(x.size, np.nan), 0.0, 0.0
    vecs = np.empty((3, nr))
    k1, k2, g = np.empty(2 * nr), np.empty(2 * nr), np.empty(2 * nr)
    rhs_work = compiled.rhs_workspace(data)
    x = x.copy()
    work = 0.0
    dissipated = 0.0
    if track_energy:
        p_in, p_d = compiled.power_terms(x, tau, data)
    for _ in range(n_steps):
        compiled.rhs_into(g, x, tau, data, rhs_work)
        _solve_mass_form_into(k1, mass, r2, lu, inv, first, position, c, g, vecs)
        k1 *= c
        if trapezoidal:
            x += h * k1
        else:
            compiled.rhs_into(g, x + h * k1, tau, data, rhs_work)
            g -= 2.0 * k1
            _solve_mass_form_into(k2, mass, r2, lu, inv, first, position, c, g, vecs)
            k2 *= c
            x += h * (1.5 * k1 + 0.5 * k2)
        if track_energy:
            p_in1, p_d1 = compiled.power_terms(x, tau, data)
            work += 0.5 * h * (p_in + p_in1)
            dissipated += 0.5 * h * (p_d + p_d1)
            p_in, p_d = p_in1, p_d1
    return x, work, dissipated


@njit(cache=True, nogil=True)
def _factor_mass_form(mass, r1, r2, first, c, lu, inv):
    """Factor ``B = c² Mm − c R2 − R1`` within its envelope, for :func:`_solve_mass_form_into`.

    ``mass``, ``r1``, ``r2``, ``first`` are those of
    :func:`flexlink.dynamics.compiled.jacobian_mass_form`. ``B = LU`` without pivoting (the
    elastic block ``c²M + cD + K`` has a positive definite symmetric part): ``lu[0]`` receives
    ``L`` (unit diagonal, not stored), ``lu[1]`` receives ``Uᵀ`` and ``inv`` the reciprocals of
    ``U``'s diagonal. Returns False when a pivot is zero or not finite.
    """
    lo, up = lu[0], lu[1]
    c2 = c * c
    for i in range(first.size):
        fi = first[i]
        for j in range(fi, i):
            m_ij = c2 * mass[i, j]  # Mm is symmetric: its lower triangle serves both halves
            s_low = m_ij - c * r2[i, j] - r1[i, j]
            s_up = m_ij - c * r2[j, i] - r1[j, i]
            for k in range(max(fi, first[j]), j):
                s_low -= lo[i, k] * up[j, k]
                s_up -= lo[j, k] * up[i, k]
            up[i, j] = s_up
            lo[i, j] = s_low * inv[j]
        d = c2 * mass[i, i] - c * r2[i, i] - r1[i, i]
        for k in range(fi, i):
            d -= lo[i, k] * up[i, k]
        if not (d != 0.0 and np.isfinite(d)):
            return False
        up[i, i] = d
        inv[i] = 1.0 / d
    return True


@njit(cache=True, nogil=True)
def _solve_mass_form_into(out, mass, r2, lu, inv, first, position, c, rhs, vecs):
    """``out = (cI − J)⁻¹ rhs`` with ``J = [[0, I], [Mm⁻¹R1, Mm⁻¹R2]]``, without new arrays.

    ``lu`` and ``inv`` are of :func:`_factor_mass_form`; ``vecs`` (3, n_u + n_q) is workspace
    and ``out`` must not be ``rhs``. With ``rhs = [r_1, r_2]`` the first half ``y`` of the
    solution solves ``(c² Mm − c R2 − R1) y = Mm (r_2 + c r_1) − R2 r_1`` and the second half
    is ``c y − r_1``: every product stays within the matrices' envelope.
    """
    nr = first.size
    lo, up = lu[0], lu[1]
    v, w, z = vecs[0], vecs[1], vecs[2]
    for i in range(nr):
        p = position[i]
        w[p] = rhs[i]
        v[p] = rhs[nr + i] + c * rhs[i]
        z[i] = 0.0
    for i in range(nr):  # z = Mm v − R2 w
        vi, wi = v[i], w[i]
        acc = mass[i, i] * vi - r2[i, i] * wi
        for j in range(first[i], i):
            m_ij = mass[i, j]
            acc += m_ij * v[j] - r2[i, j] * w[j]
            z[j] += m_ij * vi - r2[j, i] * wi
        z[i] += acc
    for i in range(nr):  # L z' = z
        acc = z[i]
        for k in range(first[i], i):
            acc -= lo[i, k] * z[k]
        z[i] = acc
    for i in range(nr - 1, -1, -1):  # U y = z'
        y = z[i] * inv[i]
        z[i] = y
        for k in range(first[i], i):
            z[k] -= up[i, k] * y
    for i in range(nr):
        y = z[position[i]]
        out[i] = y
        out[nr + i] = c * y - rhs[i]
