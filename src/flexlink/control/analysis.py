"""Closed-loop poles of the MPC on a linear plant: a tuning aid.

Away from its bounds the velocity-form MPC is the linear law
``Δw(k) = −K_x [x(k) − x(k−1); C x(k)]`` (zero reference, :attr:`MPC.first_move_gains`), so
with a perfect state on the linear plant ``x(k+1) = A x(k) + B w(k)`` the loop is the linear
system ``ξ(k+1) = M ξ(k)`` with ``ξ = [x(k); x(k−1); w(k−1)]``. Its eigenvalues say whether a
tuning damps the structure's modes at all, before any simulation: with the paper's ``Hp = 5`` at
``Ts = 1 ms`` the 15–18 Hz modes of the 5-R have ``|λ|`` slightly above 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexlink.control.mpc import MPC
from flexlink.control.settings import MPCSettings
from flexlink.errors import ParameterError

__all__ = ["ClosedLoopPoles", "closed_loop_matrix", "closed_loop_poles"]


@dataclass(frozen=True)
class ClosedLoopPoles:
    """Discrete closed-loop eigenvalues, largest modulus first, and their continuous reading.

    Attributes
    ----------
    eigenvalues : numpy.ndarray
        Discrete-time eigenvalues ``λ`` (complex), sorted by decreasing ``|λ|``.
    Ts : float
        Sample time, s.
    """

    eigenvalues: np.ndarray
    Ts: float

    @property
    def spectral_radius(self) -> float:
        """``max |λ|``; the loop is asymptotically stable if it is below 1."""
        return float(np.abs(self.eigenvalues[0]))

    def pairs(self, count: int) -> list[dict[str, float]]:
        """The ``count`` least-damped poles, one row per real pole or conjugate pair.

        Each row holds ``modulus`` ``|λ|``, the natural frequency ``frequency_Hz = |s|/2π`` and
        ``damping_ratio = −Re(s)/|s|`` of ``s = ln(λ)/Ts`` (as MATLAB's ``damp``), and
        ``time_constant_s = −1/Re(s)`` (negative: the mode grows; inf: an integrator).
        Poles at the origin (dead-beat) are left out.
        """
        rows = []
        for lam in self.eigenvalues:
            if lam.imag < 0.0 or lam == 0.0:
                continue
            s = np.log(complex(lam)) / self.Ts
            rows.append(
                {
                    "modulus": float(abs(lam)),
                    "frequency_Hz": float(abs(s) / (2 * np.pi)),
                    "damping_ratio": float(-s.real / abs(s)) if s != 0.0 else 0.0,
                    "time_constant_s": float(-1.0 / s.real) if s.real != 0.0 else float("inf"),
                }
            )
            if len(rows) == count:
                break
        return rows


def closed_loop_matrix(mpc: MPC, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Return ``M`` of ``ξ(k+1) = M ξ(k)``, ``ξ = [x(k); x(k−1); w(k−1)]``, zero reference.

    Parameters
    ----------
    mpc : MPC
        Controller with its prediction model set (its unconstrained first move is used).
    A, B : numpy.ndarray
        The plant, of the prediction model's size (it may be another linearisation).

    Returns
    -------
    numpy.ndarray
        Square matrix of size ``2 n_x + n_u``.
    """
    nx, nu = mpc.nx, mpc.nu
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    if A.shape != (nx, nx) or B.shape != (nx, nu):
        raise ParameterError(
            f"the plant must have A of shape {(nx, nx)} and B of shape {(nx, nu)}, got "
            f"{A.shape} and {B.shape}"
        )
    Kx, _ = mpc.first_move_gains
    K_dx, K_z = Kx[:, :nx], Kx[:, nx:]
    gain_x = K_dx + K_z @ mpc.output_matrix  # Δw = −gain_x x(k) + K_dx x(k−1)
    M = np.zeros((2 * nx + nu, 2 * nx + nu))
    M[:nx, :nx] = A - B @ gain_x
    M[:nx, nx : 2 * nx] = B @ K_dx
    M[:nx, 2 * nx :] = B
    M[nx : 2 * nx, :nx] = np.eye(nx)
    M[2 * nx :, :nx] = -gain_x
    M[2 * nx :, nx : 2 * nx] = K_dx
    M[2 * nx :, 2 * nx :] = np.eye(nu)
    return M


def closed_loop_poles(
    settings: MPCSettings,
    A: np.ndarray,
    B: np.ndarray,
    C: np.ndarray,
    plant: tuple[np.ndarray, np.ndarray] | None = None,
) -> ClosedLoopPoles:
    """Closed-loop poles of the unconstrained MPC with a perfect state.

    Parameters
    ----------
    settings : MPCSettings
        Controller settings (the bounds are ignored: the poles are those of the linear law).
    A, B, C : numpy.ndarray
        The prediction model (discrete time) and its controlled outputs.
    plant : tuple of numpy.ndarray, optional
        ``(A, B)`` of the plant if it differs from the prediction model (same size).

    Returns
    -------
    ClosedLoopPoles
    """
    mpc = MPC(settings, A, B, C)
    A_p, B_p = plant if plant is not None else (A, B)
    eigenvalues = np.linalg.eigvals(closed_loop_matrix(mpc, A_p, B_p))
    order = np.argsort(-np.abs(eigenvalues), kind="stable")
    return ClosedLoopPoles(eigenvalues[order], settings.Ts)
