"""A low-pass filter between the MPC and the motors, which the MPC's model includes.

A controller that acts on a lightly damped structure at every frequency its sample rate allows
meets the plant's higher modes (here ≈ 130-240 Hz over a ±20 % stiffness and mass range) with
whatever phase the model's mismatch gives them: a few per cent of frequency error turns added
damping into removed damping. The filter takes the loop gain away there. Per motor it is a
discrete Butterworth low-pass at the controller's sample time, unit gain at zero frequency;
the MPC predicts with the model augmented by the filter's states, which the controller knows
exactly (it runs the filter), so the filter's lag at low frequency is planned for.

The augmented model, with the filter ``x_f(k+1) = A_f x_f + B_f v``, ``w = C_f x_f + D_f v``
from the MPC's command ``v`` to the torque ``w``:

.. math::

    \\begin{bmatrix} x \\\\ x_f \\end{bmatrix}(k+1) =
    \\begin{bmatrix} A & B C_f \\\\ 0 & A_f \\end{bmatrix}
    \\begin{bmatrix} x \\\\ x_f \\end{bmatrix}(k) +
    \\begin{bmatrix} B D_f \\\\ B_f \\end{bmatrix} v(k),\\qquad
    z = \\begin{bmatrix} C & 0 \\end{bmatrix} \\begin{bmatrix} x \\\\ x_f \\end{bmatrix}.
"""

from __future__ import annotations

import numpy as np
import scipy.signal

from flexlink.errors import ConfigurationError

__all__ = ["MAX_ORDER", "InputFilter"]

MAX_ORDER = 4
"""Highest filter order accepted (beyond it the lag at the controlled modes only grows)."""


class InputFilter:
    """A Butterworth low-pass per motor, discrete at ``Ts``, with its state.

    Parameters
    ----------
    cutoff_Hz
        The −3 dB frequency; below the Nyquist frequency ``1 / (2 Ts)``.
    order
        1 to :data:`MAX_ORDER`.
    Ts
        Sample time, s.
    n_inputs
        Number of motors.
    """

    def __init__(self, cutoff_Hz: float, order: int, Ts: float, n_inputs: int) -> None:
        nyquist = 0.5 / Ts
        if not (np.isfinite(cutoff_Hz) and 0.0 < cutoff_Hz < nyquist):
            raise ConfigurationError(
                f"controller.input_filter_Hz must lie in (0, {nyquist:g}) Hz (below the "
                f"Nyquist frequency of Ts), got {cutoff_Hz}"
            )
        if not (isinstance(order, int) and 1 <= order <= MAX_ORDER):
            raise ConfigurationError(
                f"controller.input_filter_order must be an integer from 1 to {MAX_ORDER}, "
                f"got {order!r}"
            )
        z, p, k = scipy.signal.butter(order, cutoff_Hz, fs=1.0 / Ts, output="zpk")
        a, b, c, d = scipy.signal.zpk2ss(z, p, k)
        eye = np.eye(n_inputs)
        self.A = np.kron(eye, a)
        self.B = np.kron(eye, b)
        self.C = np.kron(eye, c)
        self.D = np.kron(eye, d)
        self.n_inputs = n_inputs
        self.n_states = self.A.shape[0]
        self.state = np.zeros(self.n_states)

    def steady_state(self, w: np.ndarray) -> np.ndarray:
        """The filter's state that holds the output at ``w`` for the command ``w``."""
        return np.linalg.solve(np.eye(self.n_states) - self.A, self.B @ np.asarray(w, float))

    def reset(self, w: np.ndarray) -> None:
        """Start at rest at the torque ``w``."""
        self.state = self.steady_state(w)

    def step(self, command: np.ndarray) -> np.ndarray:
        """The torque for the MPC's ``command`` this sample; the state advances one sample."""
        w = self.C @ self.state + self.D @ command
        self.state = self.A @ self.state + self.B @ command
        return w

    def augment(
        self, A: np.ndarray, B: np.ndarray, C: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The model ``(A, B, C)`` with the filter in front of its input (module docstring)."""
        n, nf = A.shape[0], self.n_states
        A_a = np.zeros((n + nf, n + nf))
        A_a[:n, :n] = A
        A_a[:n, n:] = B @ self.C
        A_a[n:, n:] = self.A
        B_a = np.vstack([B @ self.D, self.B])
        C_a = np.hstack([C, np.zeros((C.shape[0], nf))])
        return A_a, B_a, C_a
