"""Exact zero-order-hold discretisation of a continuous-time linear model."""

from __future__ import annotations

import numpy as np
import scipy.linalg

from flexlink.errors import ParameterError
from flexlink.validation import positive

__all__ = ["zoh_discretize"]


def zoh_discretize(A: np.ndarray, B: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Discretise ``ẋ = A x + B w`` with the input held constant over each sample (ZOH).

    Uses the matrix exponential of the block matrix
    ``expm([[A, B], [0, 0]] Ts) = [[A_d, B_d], [0, I]]``, so ``A_d = e^{A Ts}`` and
    ``B_d = ∫₀^Ts e^{A s} ds B`` exactly, also for singular ``A`` (rigid-body modes).

    Parameters
    ----------
    A : numpy.ndarray
        Continuous-time state matrix, shape (n_x, n_x).
    B : numpy.ndarray
        Continuous-time input matrix, shape (n_x, n_u).
    Ts : float
        Sample time [s], > 0.

    Returns
    -------
    A_d, B_d : numpy.ndarray
        Discrete-time matrices of ``x(k+1) = A_d x(k) + B_d w(k)``.

    Raises
    ------
    ParameterError
        Wrong shapes, non-finite entries or ``Ts <= 0``.
    """
    Ts = positive(Ts, "Ts")
    A = np.array(A, dtype=float, ndmin=2)
    B = np.array(B, dtype=float, ndmin=2)
    n = A.shape[0]
    if A.shape != (n, n):
        raise ParameterError(f"A must be square, got shape {A.shape}")
    if B.ndim != 2 or B.shape[0] != n:
        raise ParameterError(f"B must have shape ({n}, n_u), got {B.shape}")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise ParameterError("A and B must be finite")
    m = B.shape[1]
    blk = np.zeros((n + m, n + m))
    blk[:n, :n] = A * Ts
    blk[:n, n:] = B * Ts
    E = scipy.linalg.expm(blk)
    return E[:n, :n].copy(), E[:n, n:].copy()
