"""A low-pass filter between the MPC and the motors, which the MPC's model includes.

A controller that acts on a lightly damped structure at every frequency its sample rate allows
meets the plant's higher modes (here ≈ 130-240 Hz over a ±20 % stiffness and mass range) with
whatever phase the model's mismatch gives them: a few per cent of frequency error turns added
damping into removed damping. The filter takes the loop gain away there. Per motor it is a
discrete Butterworth low-pass at the controller's sample time, unit gain at zero frequency;
the MPC predicts with the model augmented by the filter's states, which the controller knows
exactly (it runs the filter), so the filter's lag at low frequency is planned for.

**Smoothing in the drive.** Held for a whole sample, each torque step puts ``|sinc(π f Ts)|`` of
its size into every frequency ``f``, among them the kHz modes of the cranks and motors; sampled
every ``Ts`` these alias into the controlled band (the five-bar's 3042 Hz crank mode shows at
42 Hz). With structural damping they decay before it matters; without it the loop closes
through them, and an undamped rig left standing diverges. The drive can instead pass the
filtered torque through a second-order Butterworth smoothing low-pass run ``substeps`` times per
sample (the torque then changes in ``substeps`` equal steps within the sample), which removes
the steps' content at the kHz modes and costs a few degrees of phase in the controlled band,
which the MPC plans for like the rest.

The augmented model, with the filter ``x_f(k+1) = A_f x_f + B_f v``, ``w = C_f x_f + D_f v``
from the MPC's command ``v`` to the torque ``w``:

.. math::

    \\begin{bmatrix} x \\\\ x_f \\end{bmatrix}(k+1) =
    \\begin{bmatrix} A & B C_f \\\\ 0 & A_f \\end{bmatrix}
    \\begin{bmatrix} x \\\\ x_f \\end{bmatrix}(k) +
    \\begin{bmatrix} B D_f \\\\ B_f \\end{bmatrix} v(k),\\qquad
    z = \\begin{bmatrix} C & 0 \\end{bmatrix} \\begin{bmatrix} x \\\\ x_f \\end{bmatrix}.

With smoothing, the plant and the smoothing filter are first composed the same way over one
sub-interval, ``substeps`` times, driven by the filter's output held over the sample.
"""

from __future__ import annotations

import numpy as np

from flexlink.errors import ConfigurationError

__all__ = ["MAX_ORDER", "MAX_SUBSTEPS", "MIN_CUTOFF_HZ", "InputFilter"]

MAX_ORDER = 4
"""Highest filter order accepted (beyond it the lag at the controlled modes only grows)."""
MAX_SUBSTEPS = 50
"""Most smoothing steps per controller sample (50 kHz at 1 ms: a drive's current-loop rate)."""
MIN_CUTOFF_HZ = 0.1
"""Lowest cut-off of the filter and of the smoothing (Hz): a lower one holds the torque over a
whole run (10 s), and its discretisation at the sample rate loses the precision of its poles
(singular at 1e-300 Hz)."""


def _butterworth(order: int, cutoff_Hz: float, fs: float, n_inputs: int) -> tuple:
    """``(A, B, C, D)`` of a discrete Butterworth low-pass at ``fs``, one per input."""
    import scipy.signal  # here: importing it takes a second, and only filtered loops need it

    z, p, k = scipy.signal.butter(order, cutoff_Hz, fs=fs, output="zpk")
    eye = np.eye(n_inputs)
    return tuple(np.kron(eye, m) for m in scipy.signal.zpk2ss(z, p, k))


def _compose(
    A: np.ndarray, B: np.ndarray, stage: tuple, steps: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """``(A_a, B_a)`` of ``stage = (A_f, B_f, C_f, D_f)`` in front of ``(A, B)``, over ``steps``
    steps of both with the stage's input held; the state is ``[x, x_f]``."""
    A_f, B_f, C_f, D_f = stage
    n, nf = A.shape[0], A_f.shape[0]
    A_s = np.zeros((n + nf, n + nf))
    A_s[:n, :n] = A
    A_s[:n, n:] = B @ C_f
    A_s[n:, n:] = A_f
    B_s = np.vstack([B @ D_f, B_f])
    A_a, B_a = A_s, B_s
    for _ in range(steps - 1):
        A_a, B_a = A_s @ A_a, A_s @ B_a + B_s
    return A_a, B_a


class InputFilter:
    """A Butterworth low-pass per motor, discrete at ``Ts``, optionally smoothed in the drive.

    Parameters
    ----------
    cutoff_Hz
        The −3 dB frequency; below the Nyquist frequency ``1 / (2 Ts)``.
    order
        1 to :data:`MAX_ORDER`.
    Ts
        Sample time of the controller, s.
    n_inputs
        Number of motors.
    smoothing_Hz
        Cut-off of the drive's second-order smoothing low-pass (module docstring), below its
        Nyquist frequency ``substeps / (2 Ts)``; ``None``: the torque is held over the sample.
    substeps
        Smoothing steps per sample, 2 to :data:`MAX_SUBSTEPS` (with ``smoothing_Hz`` only).
    """

    def __init__(
        self,
        cutoff_Hz: float,
        order: int,
        Ts: float,
        n_inputs: int,
        smoothing_Hz: float | None = None,
        substeps: int = 10,
    ) -> None:
        nyquist = 0.5 / Ts
        if not (np.isfinite(cutoff_Hz) and MIN_CUTOFF_HZ <= cutoff_Hz < nyquist):
            raise ConfigurationError(
                f"controller.input_filter_Hz must lie in [{MIN_CUTOFF_HZ:g}, {nyquist:g}) Hz "
                f"(below the Nyquist frequency of Ts), got {cutoff_Hz}"
            )
        if not (isinstance(order, int) and 1 <= order <= MAX_ORDER):
            raise ConfigurationError(
                f"controller.input_filter_order must be an integer from 1 to {MAX_ORDER}, "
                f"got {order!r}"
            )
        self.A, self.B, self.C, self.D = _butterworth(order, cutoff_Hz, 1.0 / Ts, n_inputs)
        self.n_inputs = n_inputs
        self.smoothing: tuple | None = None
        self.substeps = 1
        if smoothing_Hz is not None:
            if not (isinstance(substeps, int) and 2 <= substeps <= MAX_SUBSTEPS):
                raise ConfigurationError(
                    f"controller.input_smoothing_substeps must be an integer from 2 to "
                    f"{MAX_SUBSTEPS}, got {substeps!r}"
                )
            if not (
                np.isfinite(smoothing_Hz) and MIN_CUTOFF_HZ <= smoothing_Hz < substeps * nyquist
            ):
                raise ConfigurationError(
                    f"controller.input_smoothing_Hz must lie in [{MIN_CUTOFF_HZ:g}, "
                    f"{substeps * nyquist:g}) Hz "
                    f"(below the Nyquist frequency of its {substeps} steps per sample), got "
                    f"{smoothing_Hz}"
                )
            self.smoothing = _butterworth(2, smoothing_Hz, substeps / Ts, n_inputs)
            self.substeps = substeps
        n_smooth = 0 if self.smoothing is None else self.smoothing[0].shape[0]
        self.n_states = n_smooth + self.A.shape[0]
        self.state = np.zeros(self.n_states)  # [smoothing states, filter states]

    def steady_state(self, w: np.ndarray) -> np.ndarray:
        """The state that holds the torque at ``w`` for the command ``w``."""
        w = np.asarray(w, dtype=float)
        stages = [self.smoothing] if self.smoothing is not None else []
        parts = [np.linalg.solve(np.eye(s[0].shape[0]) - s[0], s[1] @ w) for s in stages]
        parts.append(np.linalg.solve(np.eye(self.A.shape[0]) - self.A, self.B @ w))
        return np.concatenate(parts)

    def reset(self, w: np.ndarray) -> None:
        """Start at rest at the torque ``w``."""
        self.state = self.steady_state(w)

    def step(self, command: np.ndarray) -> np.ndarray:
        """The torques for the MPC's ``command`` over this sample, one row per sub-interval
        (shape ``(substeps, n_inputs)``); the state advances one sample."""
        nf = self.A.shape[0]
        x_f = self.state[-nf:]
        held = self.C @ x_f + self.D @ command
        self.state[-nf:] = self.A @ x_f + self.B @ command
        if self.smoothing is None:
            return held[None, :]
        A_s, B_s, C_s, D_s = self.smoothing
        x_s = self.state[:-nf]
        w = np.empty((self.substeps, self.n_inputs))
        for j in range(self.substeps):
            w[j] = C_s @ x_s + D_s @ held
            x_s = A_s @ x_s + B_s @ held
        self.state[:-nf] = x_s
        return w

    def augment(
        self, A: np.ndarray, B: np.ndarray, C: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The model with the filter in front of its input, over one sample (module docstring).

        ``(A, B)`` is the model over one sub-interval (``Ts / substeps``; the whole sample
        without smoothing), ``C`` its outputs; the augmented state is ``[x, state]``.
        """
        n = A.shape[0]
        if self.smoothing is not None:
            A, B = _compose(A, B, self.smoothing, self.substeps)
        A_a, B_a = _compose(A, B, (self.A, self.B, self.C, self.D))
        C_a = np.hstack([C, np.zeros((C.shape[0], A_a.shape[0] - n))])
        return A_a, B_a, C_a
