"""The discrete Riccati recursion of the unconstrained linear-quadratic problem, two ways.

For ``x(k+1) = A x + B w`` with stage cost ``xᵀQx + wᵀRw`` the optimal cost of ``N`` stages is
``xᵀ P_N x`` with ``P_1 = Q`` and

.. math::

    P_{N+1} = Q + A^T P_N A - A^T P_N B (R + B^T P_N B)^{-1} B^T P_N A.

:func:`riccati_iteration` runs the recursion one sample at a time (cheap to warm-start from a
neighbouring model's solution); :func:`riccati_doubling` reaches horizon ``2^k`` in ``k`` steps
(the structure-preserving doubling of E. K.-W. Chu et al., 2004). Where the discrete algebraic
Riccati equation has a stabilising solution, both converge to it.
"""

from __future__ import annotations

import numpy as np

from flexlink.errors import ParameterError

__all__ = ["RICCATI_TOLERANCE", "riccati_doubling", "riccati_iteration"]

RICCATI_TOLERANCE = 1e-10
"""Relative change of the Riccati solution at which an iteration stops."""


def riccati_iteration(
    Ad: np.ndarray,
    Bd: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    P: np.ndarray,
    iterations: int,
    tolerance: float = RICCATI_TOLERANCE,
    *,
    require_settled: bool = False,
) -> np.ndarray:
    """The discrete Riccati recursion from ``P`` until it settles or ``iterations`` are done.

    ``P ← Q + AᵀPA − AᵀPB (R + BᵀPB)⁻¹ BᵀPA``; it stops when the relative change of ``P``
    falls below ``tolerance``. Its fixed point solves the discrete algebraic Riccati equation.
    With ``(Aᵀ, Cᵀ)`` for ``(A_d, B_d)`` it is the prior covariance of a Kalman filter.

    Raises
    ------
    ParameterError
        With ``require_settled``, if ``P`` has not settled after ``iterations``.
    """
    settled = False
    for _ in range(iterations):
        BtP = Bd.T @ P
        gain = np.linalg.solve(R + BtP @ Bd, BtP @ Ad)
        P_next = _symmetric(Q + Ad.T @ P @ Ad - (Ad.T @ BtP.T) @ gain)
        P, settled = P_next, _settled(P_next, P, tolerance)
        if settled:
            break
    if require_settled and not settled:
        raise ParameterError(f"the Riccati recursion has not settled after {iterations} steps")
    return P


def riccati_doubling(
    Ad: np.ndarray,
    Bd: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    doublings: int,
    tolerance: float = 0.0,
) -> np.ndarray:
    """The cost ``P_N`` of ``N = 2^doublings`` stages (fewer when it settles earlier).

    Doubling: with ``G = B R⁻¹ Bᵀ`` and ``W = I + G H``, each step maps
    ``A ← A W⁻¹ A``, ``G ← G + A W⁻¹ G Aᵀ``, ``H ← H + Aᵀ H W⁻¹ A``; ``H`` starts at ``Q``
    (one stage) and after step ``j`` is the cost of ``2^j`` stages. It stops early when the relative
    change of ``H`` falls below ``tolerance`` (0: never).

    Where the augmented model of an MPC is not stabilisable (more integrated outputs than
    inputs), the cost grows with the horizon along the directions no input can hold, while the
    gain it implies on the others settles: ``doublings`` then sets the horizon.
    """
    if doublings < 0:
        raise ParameterError(f"doublings must be >= 0, got {doublings}")
    eye = np.eye(Ad.shape[0])
    A = np.array(Ad, dtype=float)
    G = Bd @ np.linalg.solve(R, Bd.T)
    H = np.array(Q, dtype=float)
    for _ in range(doublings):
        W = eye + G @ H
        WA = np.linalg.solve(W, A)
        WG = np.linalg.solve(W, G)
        H_next = _symmetric(H + A.T @ H @ WA)
        G = _symmetric(G + A @ WG @ A.T)
        A = A @ WA
        H, settled = H_next, _settled(H_next, H, tolerance)
        if settled:
            break
    return H


def _symmetric(P: np.ndarray) -> np.ndarray:
    return 0.5 * (P + P.T)


def _settled(new: np.ndarray, old: np.ndarray, tolerance: float) -> bool:
    """The relative change from ``old`` to ``new`` is at most ``tolerance``."""
    return bool(np.linalg.norm(new - old) <= tolerance * np.linalg.norm(new))
