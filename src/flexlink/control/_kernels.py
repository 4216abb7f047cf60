"""Compiled per-step vector work of the MPC: the QP's linear term and bounds, the applied input.

The matrices of the condensed QP are built once per prediction model; a step only forms
``x_a``, ``f = K_x x_a − K_r R_s`` and the input-bound vectors, a few thousand flops whose
cost as numpy calls was mostly call overhead. ``nogil`` so that a background thread is not
blocked by them.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["apply_increment", "condensed_model", "qp_vectors"]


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


@njit(cache=True, nogil=True)
def condensed_model(
    Aa: np.ndarray,
    Ba: np.ndarray,
    Ca: np.ndarray,
    Hp: int,
    Hc: int,
    qbar: np.ndarray,
    rbar: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Prediction matrices and the QP's Hessian and state gain of an augmented model.

    Parameters
    ----------
    Aa, Ba, Ca : numpy.ndarray
        Augmented (velocity-form) model, C-contiguous.
    Hp, Hc : int
        Prediction and control horizons.
    qbar, rbar : numpy.ndarray
        Stacked output weights (Hp·n_z,) and input-increment weights (Hc·n_u,).

    Returns
    -------
    tuple of numpy.ndarray
        ``F`` (Hp·n_z × n_a), ``Φ`` (Hp·n_z × Hc·n_u), ``Γ`` (n_a × Hc·n_u) with
        ``x_a(k+Hp) = A_a^Hp x_a + Γ ΔU``, ``H = Φᵀ Q̄ Φ + R̄`` and ``K_x = Φᵀ Q̄ F``.
    """
    na, nu = Ba.shape
    nz = Ca.shape[0]
    powers_B = np.empty((Hp, na, nu))  # A_a^l B_a, l = 0..Hp-1
    powers_B[0] = Ba
    for l in range(1, Hp):
        powers_B[l] = np.dot(Aa, powers_B[l - 1])
    F = np.empty((Hp * nz, na))
    Phi = np.zeros((Hp * nz, Hc * nu))
    rows = Ca.copy()
    for i in range(Hp):
        rows = np.dot(rows, Aa)  # C_a A_a^(i+1)
        F[i * nz : (i + 1) * nz] = rows
        for j in range(min(i + 1, Hc)):
            Phi[i * nz : (i + 1) * nz, j * nu : (j + 1) * nu] = np.dot(Ca, powers_B[i - j])
    Gamma = np.empty((na, Hc * nu))
    for j in range(Hc):
        Gamma[:, j * nu : (j + 1) * nu] = powers_B[Hp - 1 - j]
    QPhi = np.empty_like(Phi)
    for i in range(Phi.shape[0]):
        QPhi[i] = qbar[i] * Phi[i]
    QPhi_t = np.ascontiguousarray(QPhi.T)
    H = np.dot(QPhi_t, Phi)
    for i in range(H.shape[0]):
        H[i, i] += rbar[i]
    Kx = np.dot(QPhi_t, F)
    return F, Phi, Gamma, H, Kx
