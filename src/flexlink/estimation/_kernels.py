"""Compiled numerical core of the EKF: the measurement update and the covariance's two steps.

The update of an ``n``-state filter with ``m ≪ n`` measurements costs ``O(n² m)`` flops, a few
µs; as a chain of numpy and scipy calls most of its time was call overhead. The Joseph form of
the covariance update is ``O(n² m)`` too, taken in that order; only the prediction
``F P Fᵀ`` needs ``n × n`` products (BLAS). Everything here is ``nogil`` so a background thread
is not blocked by it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "UPDATE_NOT_DEFINITE",
    "UPDATE_NOT_FINITE",
    "UPDATE_OK",
    "covariance_prediction",
    "joseph_update",
    "measurement_update",
]

UPDATE_OK = 0
"""Status of :func:`measurement_update`: the update was applied."""
UPDATE_NOT_FINITE = 1
"""Status: the innovation or its covariance is not finite; nothing was updated."""
UPDATE_NOT_DEFINITE = 2
"""Status: the innovation covariance is not positive definite; nothing was updated."""


@njit(cache=True, nogil=True)
def _nonzero_columns(H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(cols, counts)``: row ``j`` of ``H`` is non-zero in the columns ``cols[j, :counts[j]]``.

    ``H`` is sparse here (selected coordinates, gauge rows over a few nodes): the products with
    it skip its zeros.
    """
    m, n = H.shape
    cols = np.empty((m, n), dtype=np.int64)
    counts = np.zeros(m, dtype=np.int64)
    for j in range(m):
        for k in range(n):
            if H[j, k] != 0.0:
                cols[j, counts[j]] = k
                counts[j] += 1
    return cols, counts


@njit(cache=True, nogil=True)
def _times_transposed(
    A: np.ndarray, H: np.ndarray, cols: np.ndarray, counts: np.ndarray
) -> np.ndarray:
    """``A Hᵀ`` over the non-zero columns of :func:`_nonzero_columns`, shape ``(n, m)``."""
    n, m = A.shape[0], H.shape[0]
    out = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for c in range(counts[j]):
                k = cols[j, c]
                acc += A[i, k] * H[j, k]
            out[i, j] = acc
    return out


@njit(cache=True, nogil=True)
def measurement_update(
    x: np.ndarray,
    P: np.ndarray,
    y: np.ndarray,
    y_hat: np.ndarray,
    H: np.ndarray,
    R: np.ndarray,
    x_post: np.ndarray,
    K: np.ndarray,
    nu: np.ndarray,
    S: np.ndarray,
) -> tuple[int, float, float]:
    """Kalman gain and posterior mean of one measurement update, written into the outputs.

    Parameters
    ----------
    x, P : numpy.ndarray
        Prior mean (n,) and covariance (n, n).
    y, y_hat : numpy.ndarray
        Measurement and its prediction ``h(x)``, shape (m,).
    H, R : numpy.ndarray
        Measurement Jacobian (m, n) and noise covariance (m, m).
    x_post, K, nu, S : numpy.ndarray
        Outputs: posterior mean ``x + K ν`` (n,), gain ``P Hᵀ S⁻¹`` (n, m), innovation
        ``ν = y − ŷ`` (m,) and its covariance ``S = H P Hᵀ + R`` (m, m, symmetrised).

    Returns
    -------
    status : int
        :data:`UPDATE_OK`, :data:`UPDATE_NOT_FINITE` or :data:`UPDATE_NOT_DEFINITE` (then only
        ``nu`` and ``S`` are written).
    nis : float
        ``νᵀ S⁻¹ ν`` (NaN unless the update was applied).
    trace_drop : float
        ``tr(K S Kᵀ)``, the decrease of ``tr P`` the covariance update will make.
    """
    n, m = H.shape[1], H.shape[0]
    cols, counts = _nonzero_columns(H)
    PHt = _times_transposed(P, H, cols, counts)
    finite = True
    for j in range(m):
        nu[j] = y[j] - y_hat[j]
        finite = finite and np.isfinite(nu[j])
        for i in range(m):
            acc = 0.0
            for c in range(counts[j]):
                k = cols[j, c]
                acc += H[j, k] * PHt[k, i]
            S[j, i] = acc + R[j, i]
    for j in range(m):
        for i in range(j):
            s = 0.5 * (S[j, i] + S[i, j])
            S[j, i] = s
            S[i, j] = s
        for i in range(m):
            finite = finite and np.isfinite(S[j, i])
    if not finite:
        return UPDATE_NOT_FINITE, np.nan, 0.0
    # Cholesky S = L Lᵀ (lower)
    L = np.zeros((m, m))
    for j in range(m):
        d = S[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return UPDATE_NOT_DEFINITE, np.nan, 0.0
        L[j, j] = np.sqrt(d)
        for i in range(j + 1, m):
            s = S[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    # K = PHt S⁻¹, row by row: solve L Lᵀ k = PHt[i]
    for i in range(n):
        for j in range(m):
            s = PHt[i, j]
            for k in range(j):
                s -= L[j, k] * K[i, k]
            K[i, j] = s / L[j, j]
        for j in range(m - 1, -1, -1):
            s = K[i, j]
            for k in range(j + 1, m):
                s -= L[k, j] * K[i, k]
            K[i, j] = s / L[j, j]
    # NIS = |L⁻¹ ν|²
    z = np.empty(m)
    nis = 0.0
    for j in range(m):
        s = nu[j]
        for k in range(j):
            s -= L[j, k] * z[k]
        z[j] = s / L[j, j]
        nis += z[j] * z[j]
    trace_drop = 0.0
    for i in range(n):
        acc = x[i]
        for j in range(m):
            acc += K[i, j] * nu[j]
            trace_drop += K[i, j] * PHt[i, j]
        x_post[i] = acc
    return UPDATE_OK, nis, trace_drop


@njit(cache=True, nogil=True)
def joseph_update(P: np.ndarray, K: np.ndarray, H: np.ndarray, R: np.ndarray) -> None:
    """Overwrite ``P`` with the Joseph form ``(I − KH) P (I − KH)ᵀ + K R Kᵀ``, symmetrised.

    The products are taken in the order ``A = P − K (H P)``, ``A − (A Hᵀ) Kᵀ``, each ``O(n² m)``
    for ``m`` measurements (the zeros of ``H`` skipped), instead of two ``n × n`` products.
    """
    n, m = H.shape[1], H.shape[0]
    cols, counts = _nonzero_columns(H)
    HP = np.zeros((m, n))  # H P
    for j in range(m):
        for c in range(counts[j]):
            k = cols[j, c]
            h = H[j, k]
            for i in range(n):
                HP[j, i] += h * P[k, i]
    A = P.copy()  # P − K (H P)
    for i in range(n):
        for j in range(m):
            kij = K[i, j]
            if kij != 0.0:
                for c in range(n):
                    A[i, c] -= kij * HP[j, c]
    AHt = _times_transposed(A, H, cols, counts)
    KR = K @ R
    for i in range(n):  # A − (A Hᵀ) Kᵀ + (K R) Kᵀ
        for c in range(n):
            acc = A[i, c]
            for j in range(m):
                acc += (KR[i, j] - AHt[i, j]) * K[c, j]
            P[i, c] = acc
    for i in range(n):
        for c in range(i):
            s = 0.5 * (P[i, c] + P[c, i])
            P[i, c] = s
            P[c, i] = s


@njit(cache=True, nogil=True)
def covariance_prediction(P: np.ndarray, F: np.ndarray, Q: np.ndarray, work: np.ndarray) -> None:
    """Overwrite ``P`` with ``F P Fᵀ + Q``, symmetrised; ``work`` is an ``n × n`` workspace."""
    n = P.shape[0]
    np.dot(F, P, work)
    np.dot(work, F.T, P)
    for i in range(n):
        P[i, i] += Q[i, i]
        for c in range(i):
            s = 0.5 * (P[i, c] + P[c, i]) + 0.5 * (Q[i, c] + Q[c, i])
            P[i, c] = s
            P[c, i] = s
