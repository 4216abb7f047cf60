"""Compiled kinematics of planar linkages whose loops close with dyads.

Every point of the ERLS is an affine expression ``p = c + Σ_k w_k e(φ_k)`` in the unit vectors
``e(φ) = (cos φ, sin φ)`` of the link angles; every loop closure is such an expression equal to
zero. The link angles ``φ(q)`` and their derivatives with respect to ``q`` up to third order follow
from differentiating the closures (all with the same matrix ``G``), and so do the points'.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "angle_derivatives",
    "angle_derivatives_cs",
    "angle_rates_into",
    "dyad",
    "point_derivatives",
    "rates_workspace",
]


@njit(cache=True, nogil=True)
def dyad(a: float, b: float, px: float, py: float, sign: float) -> tuple[float, float, float]:
    """Solve ``a e(θa) + b e(θb) = p``; returns ``(θa, θb, closure)``.

    ``closure`` is ``cos`` of the dyad's half-opening angle before clipping: the loop closes when
    it lies in [-1, 1]. ``sign`` chooses the branch (``θa`` turned counter-clockwise from ``p``
    for +1).
    """
    d = np.hypot(px, py)
    if d == 0.0:
        return np.nan, np.nan, np.inf
    cos_alpha = (a * a + d * d - b * b) / (2.0 * a * d)
    c = min(1.0, max(-1.0, cos_alpha))
    theta_a = np.arctan2(py, px) + sign * np.arccos(c)
    theta_b = np.arctan2(py - a * np.sin(theta_a), px - a * np.cos(theta_a))
    return theta_a, theta_b, cos_alpha


@njit(cache=True, nogil=True)
def _solve_angles(q, n_links, ind, loop_c, loop_w, loop_dep, loop_sign, worst):
    phi = np.empty(n_links)
    _solve_angles_into(phi, q, ind, loop_c, loop_w, loop_dep, loop_sign, worst)
    return phi


@njit(cache=True, nogil=True)
def _solve_angles_into(phi, q, ind, loop_c, loop_w, loop_dep, loop_sign, worst):
    """The link angles at ``q`` into ``phi``, each loop's dyad closure value into ``worst``."""
    n_links = phi.size
    phi[:] = 0.0
    for a in range(ind.size):
        phi[ind[a]] = q[a]
    for i in range(loop_c.shape[0]):
        ka, kb = loop_dep[i, 0], loop_dep[i, 1]
        px, py = -loop_c[i, 0], -loop_c[i, 1]
        for k in range(n_links):
            if k != ka and k != kb:
                px -= loop_w[i, k] * np.cos(phi[k])
                py -= loop_w[i, k] * np.sin(phi[k])
        wa, wb = loop_w[i, ka], loop_w[i, kb]
        ta, tb, closure = dyad(abs(wa), abs(wb), px, py, loop_sign[i])
        worst[i] = closure
        phi[ka] = ta - (np.pi if wa < 0.0 else 0.0)
        phi[kb] = tb - (np.pi if wb < 0.0 else 0.0)


@njit(cache=True, nogil=True)
def _solve_square_into(G, B):
    """Overwrite ``B`` with ``G⁻¹ B`` (Gaussian elimination, partial pivoting); ``G`` is destroyed.

    Returns False, with ``B`` part overwritten, when ``G`` is singular.
    """
    n = G.shape[0]
    for c in range(n):
        p = c
        for r in range(c + 1, n):
            if abs(G[r, c]) > abs(G[p, c]):
                p = r
        if G[p, c] == 0.0:
            return False
        if p != c:
            for j in range(n):
                G[c, j], G[p, j] = G[p, j], G[c, j]
            for j in range(B.shape[1]):
                B[c, j], B[p, j] = B[p, j], B[c, j]
        for r in range(c + 1, n):
            f = G[r, c] / G[c, c]
            if f != 0.0:
                for j in range(c, n):
                    G[r, j] -= f * G[c, j]
                for j in range(B.shape[1]):
                    B[r, j] -= f * B[c, j]
    for c in range(n - 1, -1, -1):
        for j in range(B.shape[1]):
            v = B[c, j]
            for k in range(c + 1, n):
                v -= G[c, k] * B[k, j]
            B[c, j] = v / G[c, c]
    return True


@njit(cache=True, nogil=True)
def _closure_matrix_into(G, cs, sn, dep, loop_w):
    """``G``: the derivative of the loop closures with respect to the dependent link angles."""
    for i in range(loop_w.shape[0]):
        for j in range(dep.size):
            w = loop_w[i, dep[j]]
            G[2 * i, j] = -w * sn[dep[j]]
            G[2 * i + 1, j] = w * cs[dep[j]]


@njit(cache=True, nogil=True)
def rates_workspace(n_links, n_q, n_loops):
    """Arrays for :func:`angle_rates_into`: ``(φ, cos φ, sin φ, J, ω, η)`` and its scratch."""
    n_c = 2 * n_loops
    return (
        np.empty(n_links), np.empty(n_links), np.empty(n_links), np.empty((n_links, n_q)),
        np.empty(n_links), np.empty(n_links),
        np.empty((n_c, n_c)), np.empty((n_c, n_q)), np.empty((n_c, 1)), np.empty(n_loops),
    )  # fmt: skip


@njit(cache=True, nogil=True)
def angle_rates_into(q, qd, ind, dep, loop_c, loop_w, loop_dep, loop_sign, work):
    """Link angles, ``J = ∂φ/∂q``, ``ω = J q̇`` and ``η = q̇ᵀ (∂²φ/∂q²) q̇``, into ``work``.

    ``work`` is :func:`rates_workspace`; its first six arrays are ``(φ, cos φ, sin φ, J, ω, η)``
    on return: what the state derivative of a dynamic model needs of the link angles
    (``φ̈ = J q̈ + η``), without the full second derivatives of :func:`angle_derivatives`.
    Returns False where the closure's matrix is singular.
    """
    phi, cs, sn, J, omega, eta, G, B, b, closure = work
    m = ind.size
    n_links = phi.size
    _solve_angles_into(phi, q, ind, loop_c, loop_w, loop_dep, loop_sign, closure)
    for k in range(n_links):
        cs[k] = np.cos(phi[k])
        sn[k] = np.sin(phi[k])
    J[:, :] = 0.0
    for a in range(m):
        J[ind[a], a] = 1.0
    eta[:] = 0.0
    regular = True
    if dep.size > 0:
        # first order: G J_dep = -Σ_ind w e⊥ J
        _closure_matrix_into(G, cs, sn, dep, loop_w)
        for i in range(loop_c.shape[0]):
            for a in range(m):
                k = ind[a]
                B[2 * i, a] = loop_w[i, k] * sn[k]
                B[2 * i + 1, a] = -loop_w[i, k] * cs[k]
        regular = _solve_square_into(G, B)
        for j in range(dep.size):
            for a in range(m):
                J[dep[j], a] = B[j, a]
    for k in range(n_links):
        omega[k] = 0.0
        for a in range(m):
            omega[k] += J[k, a] * qd[a]
    if dep.size > 0:
        # second order along q̇: G η_dep = Σ_k w_k e(φ_k) ω_k²
        _closure_matrix_into(G, cs, sn, dep, loop_w)
        for i in range(loop_c.shape[0]):
            bx, by = 0.0, 0.0
            for k in range(n_links):
                w2 = loop_w[i, k] * omega[k] * omega[k]
                bx += w2 * cs[k]
                by += w2 * sn[k]
            b[2 * i, 0] = bx
            b[2 * i + 1, 0] = by
        regular = _solve_square_into(G, b) and regular
        for j in range(dep.size):
            eta[dep[j]] = b[j, 0]
    return regular


@njit(cache=True, nogil=True)
def _inverse(a):
    """Inverse of a small square matrix (:func:`_solve_square_into`); NaN where it is singular."""
    inv = np.eye(a.shape[0])
    if not _solve_square_into(a.copy(), inv):
        inv[:, :] = np.nan
    return inv


@njit(cache=True, nogil=True)
def _matmul(a, b):
    out = np.zeros((a.shape[0], b.shape[1]))
    for i in range(a.shape[0]):
        for k in range(a.shape[1]):
            aik = a[i, k]
            for j in range(b.shape[1]):
                out[i, j] += aik * b[k, j]
    return out


@njit(cache=True, nogil=True)
def angle_derivatives(q, n_links, ind, dep, loop_c, loop_w, loop_dep, loop_sign, order):
    """Link angles ``φ`` and their derivatives ``J = ∂φ/∂q``, ``H = ∂²φ/∂q²``, ``T = ∂³φ/∂q³``.

    Returns ``(phi, J, H, T, closure)``; derivatives above ``order`` are left zero. ``closure``
    holds each loop's dyad closure value (see :func:`dyad`).
    """
    phi, _, _, J, H, T, closure = angle_derivatives_cs(
        q, n_links, ind, dep, loop_c, loop_w, loop_dep, loop_sign, order
    )
    return phi, J, H, T, closure


@njit(cache=True, nogil=True)
def angle_derivatives_cs(q, n_links, ind, dep, loop_c, loop_w, loop_dep, loop_sign, order):
    """:func:`angle_derivatives` with ``cos φ`` and ``sin φ``: ``(phi, cs, sn, J, H, T, closure)``.

    For callers that need the cosines and sines of the link angles too (computed once here).
    """
    m = ind.size
    closure = np.zeros(loop_c.shape[0])
    phi = _solve_angles(q, n_links, ind, loop_c, loop_w, loop_dep, loop_sign, closure)
    J = np.zeros((n_links, m))
    H = np.zeros((n_links, m, m))
    T = np.zeros((n_links, m, m, m))
    for a in range(m):
        J[ind[a], a] = 1.0
    cs = np.cos(phi)
    sn = np.sin(phi)
    nd = dep.size
    if nd == 0:
        return phi, cs, sn, J, H, T, closure
    nl = loop_c.shape[0]
    G = np.empty((2 * nl, nd))
    _closure_matrix_into(G, cs, sn, dep, loop_w)
    # first order: G J_dep = -Σ_ind w e⊥ J
    rhs = np.zeros((2 * nl, m))
    for i in range(nl):
        for a in range(m):
            k = ind[a]
            rhs[2 * i, a] = loop_w[i, k] * sn[k]
            rhs[2 * i + 1, a] = -loop_w[i, k] * cs[k]
    Ginv = _inverse(G)
    sol = _matmul(Ginv, rhs)
    for j in range(nd):
        for a in range(m):
            J[dep[j], a] = sol[j, a]
    if order < 2:
        return phi, cs, sn, J, H, T, closure
    rhs2 = np.zeros((2 * nl, m * m))
    for i in range(nl):
        for k in range(n_links):
            w = loop_w[i, k]
            if w == 0.0:
                continue
            for a in range(m):
                for b in range(m):
                    jj = J[k, a] * J[k, b]
                    rhs2[2 * i, a * m + b] += w * cs[k] * jj
                    rhs2[2 * i + 1, a * m + b] += w * sn[k] * jj
    sol2 = _matmul(Ginv, rhs2)
    for j in range(nd):
        for a in range(m):
            for b in range(m):
                H[dep[j], a, b] = sol2[j, a * m + b]
    if order < 3:
        return phi, cs, sn, J, H, T, closure
    rhs3 = np.zeros((2 * nl, m * m * m))
    for i in range(nl):
        for k in range(n_links):
            w = loop_w[i, k]
            if w == 0.0:
                continue
            for a in range(m):
                for b in range(m):
                    for c in range(m):
                        s = H[k, a, b] * J[k, c] + H[k, a, c] * J[k, b] + H[k, b, c] * J[k, a]
                        p = J[k, a] * J[k, b] * J[k, c]
                        col = (a * m + b) * m + c
                        rhs3[2 * i, col] += w * (cs[k] * s - sn[k] * p)
                        rhs3[2 * i + 1, col] += w * (sn[k] * s + cs[k] * p)
    sol3 = _matmul(Ginv, rhs3)
    for j in range(nd):
        for a in range(m):
            for b in range(m):
                for c in range(m):
                    T[dep[j], a, b, c] = sol3[j, (a * m + b) * m + c]
    return phi, cs, sn, J, H, T, closure


@njit(cache=True, nogil=True)
def point_derivatives(pc, pw, phi, J, H, T, order):
    """Positions of affine points ``p = c + Σ_k w_k e(φ_k)`` and their derivatives in ``q``.

    ``pc`` is ``(n, 2)`` and ``pw`` is ``(n, n_links)``. Returns ``(p, dp, ddp, dddp)`` with shapes
    ``(n, 2)``, ``(n, 2, m)``, ``(n, 2, m, m)``, ``(n, 2, m, m, m)``; orders above ``order`` are
    left zero.
    """
    n = pc.shape[0]
    n_links, m = J.shape
    p = pc.copy()
    dp = np.zeros((n, 2, m))
    ddp = np.zeros((n, 2, m, m))
    dddp = np.zeros((n, 2, m, m, m))
    cs = np.cos(phi)
    sn = np.sin(phi)
    for i in range(n):
        for k in range(n_links):
            w = pw[i, k]
            if w == 0.0:
                continue
            ex, ey = w * cs[k], w * sn[k]
            px, py = -ey, ex  # w e⊥
            p[i, 0] += ex
            p[i, 1] += ey
            for a in range(m):
                dp[i, 0, a] += px * J[k, a]
                dp[i, 1, a] += py * J[k, a]
                if order < 2:
                    continue
                for b in range(m):
                    jj = J[k, a] * J[k, b]
                    ddp[i, 0, a, b] += px * H[k, a, b] - ex * jj
                    ddp[i, 1, a, b] += py * H[k, a, b] - ey * jj
                    if order < 3:
                        continue
                    for c in range(m):
                        s = H[k, a, b] * J[k, c] + H[k, a, c] * J[k, b] + H[k, b, c] * J[k, a]
                        t3 = T[k, a, b, c] - J[k, a] * J[k, b] * J[k, c]
                        dddp[i, 0, a, b, c] += px * t3 - ex * s
                        dddp[i, 1, a, b, c] += py * t3 - ey * s
    return p, dp, ddp, dddp
