"""Margins before simulating: the linear loop of MPC and Kalman filter around a mismatched plant.

Away from its bounds the MPC is the linear law ``Δw(k) = −G x̂(k) + K_Δ x̂(k−1)`` (zero
reference, :attr:`MPC.first_move_gains`, ``G = K_Δ + K_z C``), and the EKF near an operating
point is a Kalman filter; with its steady-state gain ``L`` on the controller's model ``(A, B)``:

* update: ``x̂(k) = x̂⁻(k) + L (y(k) − C_y x̂⁻(k))``, with ``y(k) = C_yp x_p(k)`` from the plant;
* control: ``w(k) = w(k−1) − G x̂(k) + K_Δ x̂(k−1)``;
* plant: ``x_p(k+1) = A_p x_p(k) + B_p w(k)``; prediction: ``x̂⁻(k+1) = A x̂(k) + B w(k)``.

With ``ξ = [x_p; x̂⁻; x̂(k−1); w(k−1)]`` this is ``ξ(k+1) = M ξ(k)``: the loop the simulator
runs, linearised, with the plant free to differ from the model (same coordinates). Its spectral
radius tells whether a mismatch destabilises the loop. Broken at the plant input (the plant
receives ``u``, the controller and filter keep their own command ``w``), the loop is
``L(z) = −(u → w)``; the **disk margin** ``α = 1 / max_ω σ̄(S − I/2)``, ``S = (I + L)⁻¹``
(balanced, skew 0) guarantees stability for any simultaneous gain change in
``[(2 − α)/(2 + α), (2 + α)/(2 − α)]`` or phase change up to ``± 2 atan(α/2)`` at every input
(the unstructured bound: conservative when the inputs change independently; per input, the
loop-at-a-time margins open one input only).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from flexlink.control.mpc import MPC
from flexlink.errors import ParameterError

__all__ = [
    "DiskMargin",
    "disk_margins",
    "estimator_loop_matrix",
    "input_loop",
]


def _gains(mpc: MPC) -> tuple[np.ndarray, np.ndarray]:
    """``(G, K_Δ)`` of ``Δw = −G x̂(k) + K_Δ x̂(k−1)``."""
    Kx, _ = mpc.first_move_gains
    nx = mpc.nx
    K_delta, K_z = Kx[:, :nx], Kx[:, nx:]
    return K_delta + K_z @ mpc.output_matrix, K_delta


def _check(mpc: MPC, A_p: np.ndarray, B_p: np.ndarray, C_yp: np.ndarray, L: np.ndarray) -> None:
    nx, nu = mpc.nx, mpc.nu
    if A_p.shape != (nx, nx) or B_p.shape != (nx, nu) or C_yp.shape != (L.shape[1], nx):
        raise ParameterError(
            f"the plant must have the model's coordinates: A {(nx, nx)}, B {(nx, nu)}, C_y "
            f"{(L.shape[1], nx)}; got {A_p.shape}, {B_p.shape}, {C_yp.shape}"
        )


def input_loop(
    mpc: MPC,
    A: np.ndarray,
    B: np.ndarray,
    C_y: np.ndarray,
    L: np.ndarray,
    plant: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """State space ``(A_o, B_o, C_o)`` of the loop opened at the plant input: ``u → w``.

    The state is ``[x_p; x̂⁻; x̂(k−1); w(k−1)]``; the plant ``(A_p, B_p, C_yp)`` defaults to the
    model ``(A, B, C_y)``. The loop is strictly proper (``w(k)`` depends on ``u`` only through
    ``x_p(k)``). Closing it with ``u = w`` gives :func:`estimator_loop_matrix`.
    """
    A_p, B_p, C_yp = plant if plant is not None else (A, B, C_y)
    _check(mpc, A_p, B_p, C_yp, L)
    nx, nu = mpc.nx, mpc.nu
    G, K_delta = _gains(mpc)
    F = np.eye(nx) - L @ C_y  # x̂(k) = F x̂⁻ + (L C_yp) x_p
    LC = L @ C_yp
    # rows of x̂(k) and w(k) as maps of the state [x_p, x̂⁻, x̂_prev, w_prev]
    xhat = np.hstack([LC, F, np.zeros((nx, nx)), np.zeros((nx, nu))])
    w = -G @ xhat
    w[:, 2 * nx : 3 * nx] += K_delta
    w[:, 3 * nx :] += np.eye(nu)
    n = 3 * nx + nu
    A_o = np.zeros((n, n))
    A_o[:nx, :nx] = A_p
    A_o[nx : 2 * nx] = A @ xhat + B @ w
    A_o[2 * nx : 3 * nx] = xhat
    A_o[3 * nx :] = w
    B_o = np.zeros((n, nu))
    B_o[:nx] = B_p
    return A_o, B_o, w


def estimator_loop_matrix(
    mpc: MPC,
    A: np.ndarray,
    B: np.ndarray,
    C_y: np.ndarray,
    L: np.ndarray,
    plant: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """``M`` of the closed loop ``ξ(k+1) = M ξ(k)``, ``ξ = [x_p; x̂⁻; x̂(k−1); w(k−1)]``.

    Parameters
    ----------
    mpc
        Controller with its prediction model ``(A, B)`` set (unconstrained first move).
    A, B, C_y
        The controller's and filter's model and measurement matrix.
    L
        The filter's update gain
        (:func:`~flexlink.estimation.stationary.steady_state_kalman_gain`).
    plant
        ``(A_p, B_p, C_yp)`` of a mismatched plant in the same coordinates (default: the model).
    """
    A_o, B_o, C_o = input_loop(mpc, A, B, C_y, L, plant)
    return A_o + B_o @ C_o


@dataclass(frozen=True)
class DiskMargin:
    """A balanced disk margin ``α`` and what it guarantees.

    Attributes
    ----------
    alpha : float
        The disk size (0 when the loop is not stable; ``inf`` for a loop without feedback).
    frequency_Hz : float
        Frequency of the smallest margin.
    """

    alpha: float
    frequency_Hz: float

    @property
    def gain_margin(self) -> tuple[float, float]:
        """The guaranteed range of gain factors ``[(2 − α)/(2 + α), (2 + α)/(2 − α)]``."""
        if self.alpha >= 2.0:
            return 0.0, float("inf")
        return (2.0 - self.alpha) / (2.0 + self.alpha), (2.0 + self.alpha) / (2.0 - self.alpha)

    @property
    def gain_margin_db(self) -> float:
        """The upper gain factor in dB (the range is symmetric in dB)."""
        return float(20.0 * np.log10(self.gain_margin[1]))

    @property
    def phase_margin_deg(self) -> float:
        """The guaranteed phase change ``2 atan(α/2)`` in degrees."""
        return float(np.degrees(2.0 * np.arctan(self.alpha / 2.0)))

    def as_dict(self) -> dict[str, float]:
        """JSON-ready figures."""
        return {
            "alpha": self.alpha,
            "gain_margin_db": self.gain_margin_db,
            "phase_margin_deg": self.phase_margin_deg,
            "frequency_Hz": self.frequency_Hz,
        }


def _frequency_grid(Ts: float, n: int) -> np.ndarray:
    return np.unique(np.r_[np.logspace(-1, np.log10(0.5 / Ts), n), 0.5 / Ts])


def disk_margins(
    A_o: np.ndarray, B_o: np.ndarray, C_o: np.ndarray, Ts: float, n_frequencies: int = 3000
) -> dict[str, object]:
    """Disk margins at the plant input of the opened loop ``u → w`` (see the module doc).

    Parameters
    ----------
    A_o, B_o, C_o
        The opened loop (:func:`input_loop`).
    Ts
        Sample time (s); frequencies run from 0.1 Hz to Nyquist, log-spaced.
    n_frequencies
        Grid points, log-spaced (the resonances of lightly damped modes need many).

    Returns
    -------
    dict
        ``stable`` (the closed loop), ``multiloop`` (:class:`DiskMargin` for simultaneous
        changes at every input) and ``loop_at_a_time`` (one per input).
    """
    nu = B_o.shape[1]
    closed = A_o + B_o @ C_o
    stable = bool(np.max(np.abs(np.linalg.eigvals(closed))) < 1.0)
    if not stable:
        zero = DiskMargin(0.0, 0.0)
        return {"stable": False, "multiloop": zero, "loop_at_a_time": [zero] * nu}
    f = _frequency_grid(Ts, n_frequencies)
    z = np.exp(2j * np.pi * f * Ts)
    response = _FrequencyResponse(A_o, B_o, C_o)
    eye_u = np.eye(nu)
    S = np.linalg.inv(eye_u - response(z)) - 0.5 * eye_u  # L = −(u → w): S = (I + L)⁻¹
    multi = np.linalg.norm(S, ord=2, axis=(1, 2))
    k = int(np.argmax(multi))
    multiloop = DiskMargin(float(1.0 / multi[k]), float(f[k]))
    per_input = []
    for j in range(nu):  # open input j only: the other loops stay closed
        others = [i for i in range(nu) if i != j]
        A_j = A_o + B_o[:, others] @ C_o[others]
        loop_j = -_FrequencyResponse(A_j, B_o[:, [j]], C_o[[j]])(z)[:, 0, 0]
        values = np.abs(1.0 / (1.0 + loop_j) - 0.5)
        k = int(np.argmax(values))
        per_input.append(DiskMargin(float(1.0 / values[k]), float(f[k])))
    return {"stable": True, "multiloop": multiloop, "loop_at_a_time": per_input}


class _FrequencyResponse:
    """``C (zI − A)⁻¹ B`` at many ``z``, in ``O(n²)`` per point.

    ``A = Q H Qᵀ`` with ``H`` upper Hessenberg, so ``zI − H`` is a band matrix with one
    subdiagonal, solved by the banded LU of LAPACK.
    """

    def __init__(self, A: np.ndarray, B: np.ndarray, C: np.ndarray) -> None:
        H, Q = scipy.linalg.hessenberg(A, calc_q=True)
        n = A.shape[0]
        self._upper = n - 1
        rows, cols = np.nonzero(np.triu(np.ones((n, n)), -1))
        self._band = np.zeros((n + 1, n), dtype=complex)  # (l + u + 1) rows, l = 1
        self._band[self._upper + rows - cols, cols] = -H[rows, cols]
        self._QB, self._CQ = (Q.T @ B).astype(complex), C @ Q

    def __call__(self, z: np.ndarray) -> np.ndarray:
        out = np.empty((z.size, self._CQ.shape[0], self._QB.shape[1]), dtype=complex)
        band = self._band.copy()
        diagonal = self._band[self._upper].copy()
        for i, zi in enumerate(z):
            band[self._upper] = diagonal + zi
            x = scipy.linalg.solve_banded((1, self._upper), band, self._QB, check_finite=False)
            out[i] = self._CQ @ x
        return out
