"""Compiled per-step vector work of the MPC: the QP's linear term and bounds, the applied input.

The matrices of the condensed QP are built once per prediction model; a step only forms
``x_a``, ``f = K_x x_a − K_r R_s`` and the input-bound vectors, a few thousand flops whose
cost as numpy calls was mostly call overhead. ``nogil`` so that a background thread is not
blocked by them.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["apply_increment", "qp_vectors"]


@njit(cache=True, nogil=True)
def qp_vectors(
    x: np.ndarray,
    x_prev: np.ndarray,
    has_prev: bool,
    C: np.ndarray,
    Kx: np.ndarray,
    Kr: np.ndarray,
    r: np.ndarray,
    w_prev: np.ndarray,
    wmin_t: np.ndarray,
    wmax_t: np.ndarray,
    xa: np.ndarray,
    f: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
) -> bool:
    """Form ``x_a = [x − x_prev; C x]``, ``f = K_x x_a − K_r r`` and the input-bound rows.

    Parameters
    ----------
    x, x_prev : numpy.ndarray
        State estimate and the previous one (n_x,); ``Δx = 0`` when ``has_prev`` is False.
    has_prev : bool
        Whether ``x_prev`` holds a previous estimate.
    C, Kx, Kr : numpy.ndarray
        Output matrix (n_z, n_x) and the gains of ``f``: (n, n_x + n_z) and (n, len(r)).
    r : numpy.ndarray
        Stacked reference over the horizon.
    w_prev : numpy.ndarray
        Previous input (n_u,).
    wmin_t, wmax_t : numpy.ndarray
        Input bounds tiled over the control horizon (m,), ``m`` a multiple of n_u (may be 0).
    xa, f : numpy.ndarray
        Outputs (n_x + n_z,) and (n,).
    lower, upper : numpy.ndarray
        Stacked bounds (n + m,); rows ``n:`` are written with ``w_min/max − w(k−1)``, rows
        ``:n`` (the increment bounds) are left as they are.

    Returns
    -------
    bool
        False, and nothing written, when ``x`` or ``r`` is not finite.
    """
    nx, nz = x.shape[0], C.shape[0]
    for i in range(nx):
        if not np.isfinite(x[i]):
            return False
    for i in range(r.shape[0]):
        if not np.isfinite(r[i]):
            return False
    for i in range(nx):
        xa[i] = x[i] - x_prev[i] if has_prev else 0.0
    for i in range(nz):
        acc = 0.0
        for j in range(nx):
            acc += C[i, j] * x[j]
        xa[nx + i] = acc
    n = f.shape[0]
    for i in range(n):
        acc = 0.0
        for j in range(xa.shape[0]):
            acc += Kx[i, j] * xa[j]
        for j in range(r.shape[0]):
            acc -= Kr[i, j] * r[j]
        f[i] = acc
    nu = w_prev.shape[0]
    for i in range(wmin_t.shape[0]):
        wp = w_prev[i % nu]
        lower[n + i] = wmin_t[i] - wp
        upper[n + i] = wmax_t[i] - wp
    return True


@njit(cache=True, nogil=True)
def apply_increment(
    w_prev: np.ndarray,
    dw: np.ndarray,
    dw_max: np.ndarray,
    w_min: np.ndarray,
    w_max: np.ndarray,
    w: np.ndarray,
) -> None:
    """``w = clip(clip(w_prev + dw, w_prev ± dw_max), w_min, w_max)``, written into ``w``."""
    for i in range(w.shape[0]):
        v = w_prev[i] + dw[i]
        v = min(max(v, w_prev[i] - dw_max[i]), w_prev[i] + dw_max[i])
        w[i] = min(max(v, w_min[i]), w_max[i])
