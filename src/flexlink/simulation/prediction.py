"""The controller's prediction model: the ERLS model linearised and discretised with a ZOH.

:class:`PredictionModel` holds the linearised, zero-order-hold discretised model the MPC predicts
with and the EKF propagates its covariance with (``A_d = e^{A Ts}``, ``B_d = ∫₀^Ts e^{Aτ} dτ B``),
and the output rows of the controlled outputs and of the measurements. It may be built on a
different model than the plant (mesh, parameters). :class:`Linearization` is one such model,
computed without changing the object in force (e.g. in a worker thread) and applied later.

When the torque changes within a sample (the drive smoothing an input filter's output in
``input_substeps`` steps per sample, :class:`~flexlink.control.input_filter.InputFilter`), the
linearisation also holds the model over one of those equal sub-intervals, and
:meth:`PredictionModel.transition` takes the torques of the sub-intervals: the nonlinear model
is integrated with their mean, and the linear response to their departures from it is added
(exact for the linearised model).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexlink.dynamics import ERLSModel, compiled
from flexlink.dynamics.discretize import zoh_discretize
from flexlink.errors import ParameterError, SimulationError
from flexlink.simulation.integrator import advance_interval
from flexlink.validation import positive

__all__ = ["Linearization", "PredictionModel"]


@dataclass(frozen=True)
class Linearization:
    """One discretised prediction model: ``A_d``, ``B_d`` and the output rows ``C_z`` (the
    controlled outputs) and ``C_y`` (the measurements).

    With ``N > 1`` input sub-intervals per sample, ``Ad_sub`` and ``Bd_sub`` discretise the model
    over ``Ts / N``, and ``input_gains[j] = Ad_subᴺ⁻¹⁻ʲ Bd_sub`` maps the torque held over
    sub-interval ``j`` to the state at the end of the sample (their sum is ``B_d``).
    """

    Ad: np.ndarray
    Bd: np.ndarray
    C_z: np.ndarray
    C_y: np.ndarray
    Ad_sub: np.ndarray | None = None
    Bd_sub: np.ndarray | None = None
    input_gains: np.ndarray | None = None

    def sub_sample_model(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A, B)`` over one input sub-interval (the whole sample without sub-intervals)."""
        return (self.Ad, self.Bd) if self.Ad_sub is None else (self.Ad_sub, self.Bd_sub)


class PredictionModel:
    """The controller's model: linearised, ZOH-discretised ERLS dynamics and output rows.

    Until :meth:`linearize` or :meth:`apply` gives it a model, :attr:`Ad`, :attr:`Bd`,
    :attr:`C_z` and :attr:`C_y` are ``None``.

    Parameters
    ----------
    model : ERLSModel
        The model linearised (the prediction model; it may differ from the plant).
    Ts : float
        Sample time, s.
    gauges : tuple of str
        The measured outputs after the crank angles: the rows of :attr:`C_y`.
    penalised : tuple of str
        The controlled outputs after the crank angles: the rows of :attr:`C_z`.
    substeps : int
        ROS2 steps of :meth:`transition` over ``Ts``.
    elastic_unit_m : float
        The unit of the ``penalised`` rows of :attr:`C_z`, m.
    end_effector_outputs : bool
        Control, in the first rows of :attr:`C_z`, the crank angles that would put a rigid
        mechanism's end-effector where the bent one's is, instead of the crank angles.
    input_substeps : int
        Equal sub-intervals of a sample over which the torque is held (module docstring).
    """

    def __init__(
        self,
        model: ERLSModel,
        Ts: float,
        gauges: tuple[str, ...],
        penalised: tuple[str, ...],
        substeps: int = 4,
        elastic_unit_m: float = 1.0,
        end_effector_outputs: bool = False,
        input_substeps: int = 1,
    ) -> None:
        self.model = model
        self.Ts = positive(Ts, "Ts")
        self.input_substeps = input_substeps
        self.substeps = substeps
        self.elastic_unit_m = elastic_unit_m
        self.end_effector_outputs = end_effector_outputs
        for name in (*gauges, *penalised):
            model.check_output_name(name)
        self.gauges, self.penalised = gauges, penalised
        self.Ad: np.ndarray | None = None
        self.Bd: np.ndarray | None = None
        self.C_z: np.ndarray | None = None
        self.C_y: np.ndarray | None = None
        self.Ad_sub: np.ndarray | None = None
        self.Bd_sub: np.ndarray | None = None
        self.input_gains: np.ndarray | None = None

    def linearize(self, x: np.ndarray, w: np.ndarray) -> None:
        """Linearise at ``(x, w)`` and discretise; refresh the output matrices at ``q``."""
        self.apply(self.compute(x, w))

    def compute(self, x: np.ndarray, w: np.ndarray) -> Linearization:
        """The discretised model at ``(x, w)``, without changing this object (thread-safe)."""
        m = self.model
        A, B = compiled.jacobian(x, w, m.data)
        Ad, Bd = zoh_discretize(A, B, self.Ts)
        sub: dict[str, np.ndarray] = {}
        if self.input_substeps > 1:
            n = self.input_substeps
            Ad_sub, Bd_sub = zoh_discretize(A, B, self.Ts / n)
            gains = np.empty((n, *Bd_sub.shape))
            gains[n - 1] = Bd_sub
            for j in range(n - 2, -1, -1):
                gains[j] = Ad_sub @ gains[j + 1]
            sub = {"Ad_sub": Ad_sub, "Bd_sub": Bd_sub, "input_gains": gains}
        q = m.split(x)[1]
        names = tuple({*self.penalised, *self.gauges})
        rows = dict(zip(names, m.output_rows(names, q), strict=True))
        return Linearization(
            Ad=Ad,
            Bd=Bd,
            C_z=self._rows(self.penalised, rows, self.elastic_unit_m, q, self.end_effector_outputs),
            C_y=self._rows(self.gauges, rows, 1.0, q, False),
            **sub,
        )

    def apply(self, lin: Linearization) -> None:
        """Make ``lin`` the current model of the EKF and of :attr:`C_z`."""
        self.Ad, self.Bd, self.C_z, self.C_y = lin.Ad, lin.Bd, lin.C_z, lin.C_y
        self.Ad_sub, self.Bd_sub, self.input_gains = lin.Ad_sub, lin.Bd_sub, lin.input_gains

    def _rows(
        self,
        names: tuple[str, ...],
        rows: dict[str, np.ndarray],
        unit_m: float,
        q: np.ndarray,
        ee: bool,
    ) -> np.ndarray:
        """Output rows: the crank angles (or with ``ee`` the crank angles that would put a rigid
        mechanism's end-effector where the bent one's is, ``q + S_C(q)⁻¹ u_C``), then ``names``."""
        m = self.model
        c = np.zeros((m.n_q + len(names), m.n_x))
        c[: m.n_q, m.n_u : m.n_u + m.n_q] = np.eye(m.n_q)
        if ee:
            joint = m.mechanism.end_effector
            cols = [m.dofs.free_index(f"{joint}.{axis}") for axis in "xy"]
            c[: m.n_q, cols] = np.linalg.inv(m.linkage.end_effector_sensitivity(q))
        for i, name in enumerate(names):
            c[m.n_q + i, : m.n_u] = rows[name] / unit_m
        return c

    def transition(self, x: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The nonlinear model integrated over ``Ts`` (ROS2 sub-steps, Jacobian at ``x``), and
        ``F = A_d``; ``w`` is the torque, or one row per input sub-interval (module docstring)."""
        h = self.Ts / self.substeps
        correction = None
        if w.ndim == 2:
            if self.input_gains is None or w.shape[0] != self.input_gains.shape[0]:
                raise ParameterError(
                    f"the torques of a sample must be one row per input sub-interval "
                    f"({self.input_substeps}), got shape {w.shape}"
                )
            mean = w.mean(axis=0)
            correction = np.einsum("jxu,ju->x", self.input_gains, w - mean)
            w = mean
        x_next, _, _ = advance_interval(x, w, h, self.substeps, self.model.data, False, False)
        if not np.all(np.isfinite(x_next)):
            raise SimulationError("EKF prediction is not finite: the process model diverged")
        if correction is not None:
            x_next = x_next + correction
        return x_next, self.Ad

    def measure(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Predicted measurement ``[q, gauges]`` and its Jacobian."""
        return self.C_y @ x, self.C_y
