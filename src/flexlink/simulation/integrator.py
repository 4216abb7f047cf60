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
    """Exact Jacobian at ``x``, ``W⁻¹``, then ``n_steps`` steps (ROS2, or the trapezoidal rule).

    Returns ``(x, work, dissipated)``: the new state and, when ``track_energy``, the work of the
    inputs and the energy dissipated by damping over the steps (trapezoidal rule per step); one
    compiled call per interval.
    The Jacobian has the form ``[[0, I], [A21, A22]]``, so ``W = γh (cI − J)`` with
    ``c = 1/(γh)`` is solved with the half-size matrix ``c² I − c A22 − A21``, as in
    :mod:`flexlink.simulation.rosw`, which shares the two helpers.
    """
    A, _ = compiled.jacobian(x, tau, data)
    gamma = 0.5 if trapezoidal else GAMMA
    nr = A.shape[0] // 2
    a21 = A[nr:, :nr].copy()
    a22 = A[nr:, nr:].copy()
    c = 1.0 / (gamma * h)
    r_inv = np.empty((nr, nr))
    _factor_reduced(a21, a22, c, r_inv)
    tmp, v = np.empty(nr), np.empty(nr)
    k1, k2, g = np.empty(2 * nr), np.empty(2 * nr), np.empty(2 * nr)
    rhs_work = compiled.rhs_workspace(data)
    x = x.copy()
    work = 0.0
    dissipated = 0.0
    if track_energy:
        p_in, p_d = compiled.power_terms(x, tau, data)
    for _ in range(n_steps):
        compiled.rhs_into(g, x, tau, data, rhs_work)
        _solve_reduced_into(k1, a22, r_inv, c, g, tmp, v)
        k1 *= c
        if trapezoidal:
            x += h * k1
        else:
            compiled.rhs_into(g, x + h * k1, tau, data, rhs_work)
            g -= 2.0 * k1
            _solve_reduced_into(k2, a22, r_inv, c, g, tmp, v)
            k2 *= c
            x += h * (1.5 * k1 + 0.5 * k2)
        if track_energy:
            p_in1, p_d1 = compiled.power_terms(x, tau, data)
            work += 0.5 * h * (p_in + p_in1)
            dissipated += 0.5 * h * (p_d + p_d1)
            p_in, p_d = p_in1, p_d1
    return x, work, dissipated


@njit(cache=True, nogil=True)
def _factor_reduced(a21, a22, c, r_inv):
    """``r_inv = (c² I − c A22 − A21)⁻¹``, the half-size matrix of ``cI − J``."""
    nr = a21.shape[0]
    r = -c * a22 - a21
    for i in range(nr):
        r[i, i] += c * c
    r_inv[:, :] = np.linalg.inv(r)


@njit(cache=True, nogil=True)
def _solve_reduced_into(out, a22, r_inv, c, rhs, tmp, v):
    """``out = (cI − J)⁻¹ rhs`` with ``J = [[0, I], [A21, A22]]`` and ``r_inv`` of
    :func:`_factor_reduced`, without new arrays.

    ``tmp`` and ``v`` (half the size of ``rhs``) are workspace; ``out`` must not be ``rhs``.
    With ``rhs = [r1, r2]`` the lower half ``z`` of the solution is
    ``(c² I − c A22 − A21)⁻¹ (r2 + c r1 − A22 r1)`` and the upper half ``c z − r1``.
    """
    nr = a22.shape[0]
    r1 = rhs[:nr]
    np.dot(a22, r1, tmp)
    for k in range(nr):
        v[k] = (rhs[nr + k] + c * r1[k]) - tmp[k]
    np.dot(r_inv, v, tmp)
    for k in range(nr):
        out[k] = tmp[k]
        out[nr + k] = c * tmp[k] - r1[k]
