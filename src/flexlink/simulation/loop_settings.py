"""The closed loop's settings, declared once.

Each group of keys is declared here, by the loop that uses them, and is a parent of the
experiment file's table that writes them:

* :class:`LoopTiming`: the sample time, the motor limits and the timing of the relinearisation
  (every ``[controller]`` kind's keys);
* :class:`LoopInputs`: what the loop adds between a model-predictive controller and the motors,
  and the reference it is given (the ``mpc`` kind's keys);
* :class:`PlantIntegration`: the plant's integration and the run's length (the ``[simulation]``
  table).

:class:`LoopSettings` composes the three, with the estimator's ``perfect_state`` and the keys
only Python sets: it is what :func:`~flexlink.simulation.closed_loop.run_closed_loop` runs with.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Annotated, Any, ClassVar, Literal

from pydantic import Field, field_validator, model_validator
from pydantic_core import PydanticCustomError

from flexlink.control.input_filter import MIN_CUTOFF_HZ, InputFilter
from flexlink.control.settings import check_model_latency
from flexlink.errors import ConfigurationError, FlexlinkError, ParameterError
from flexlink.settings import Condition, RuntimeSettings, Settings
from flexlink.simulation import rosw
from flexlink.simulation.divergence import DEFAULT_MAX_ELASTIC_RAD
from flexlink.simulation.plant import DEFAULT_METHOD, DEFAULT_STEP_S
from flexlink.simulation.sensors import DEFAULT_GAUGES

__all__ = ["ELASTIC_REFERENCES", "LoopInputs", "LoopSettings", "LoopTiming", "PlantIntegration"]

ELASTIC_REFERENCES: tuple[str, ...] = ("zero", "planned")
"""References of the penalised elastic outputs: zero, or the bending predicted along the plan."""
_TORQUE_NM = 1e4  # 2000 × the rig's 5 N m motors: larger torques are another machine
_Cutoff = Annotated[float, Field(ge=MIN_CUTOFF_HZ)]  # upper bound: Nyquist, checked at the build


class LoopTiming(Settings):
    """The loop's sample time and motor limits, and the timing around the controller.

    ``Ts_s`` is the sample time of the loop (s); ``torque_min_Nm``, ``torque_max_Nm`` and
    ``torque_rate_max_Nm_s`` are the motors' limits. The loop clips into the torque bounds what
    it adds to the controller's torque; a controller is handed these limits when it is built
    (the experiment's ``[controller]`` table declares them for every kind).

    The model linearised at the estimate of sample k is used from sample
    k + ``model_latency_steps`` on, relinearised every ``relinearize_every`` samples (0: once);
    ``delay_steps`` is a one-sample computation delay; the penalised outputs are the elastic
    rows of the reference preview, after the crank angles. A list of outputs is taken as a
    tuple.
    """

    Ts_s: float = Field(1e-3, ge=1e-5, le=0.1)  # 10 µs .. 100 ms: the structure is 15 Hz-kHz
    torque_min_Nm: float = Field(-5.0, ge=-_TORQUE_NM, le=_TORQUE_NM)
    torque_max_Nm: float = Field(5.0, ge=-_TORQUE_NM, le=_TORQUE_NM)
    torque_rate_max_Nm_s: float = Field(2000.0, gt=0.0)
    relinearize_every: int = Field(10, ge=0)
    model_latency_steps: int = Field(2, ge=0)
    delay_steps: Literal[0, 1] = 0
    penalised_outputs: tuple[str, ...] = DEFAULT_GAUGES

    conditional_keys: ClassVar[Mapping[str, Condition]] = {
        "model_latency_steps": (
            "relinearize_every",
            lambda v: v != 0,
            "relinearize_every > 0 (0 linearises once)",
        ),
    }
    key_prefix: ClassVar[str] = ""
    """Put before the key names in the messages of the checks across keys (``"loop."``)."""
    key_error: ClassVar[type[FlexlinkError]] = ConfigurationError
    """What those checks raise."""

    @field_validator("penalised_outputs", mode="before")
    @classmethod
    def _list_of_names(cls, value: Any) -> Any:
        """A list of names (as a file writes them) is taken as a tuple."""
        if not isinstance(value, (list, tuple)):
            raise PydanticCustomError("list_type", "Input should be a valid list")
        return tuple(value)

    @model_validator(mode="after")
    def _consistent(self) -> LoopTiming:
        p = self.key_prefix
        check_model_latency(self.model_latency_steps, self.relinearize_every, p, self.key_error)
        if not self.torque_min_Nm < self.torque_max_Nm:
            raise ValueError(
                f"{p}torque_min_Nm ({self.torque_min_Nm}) must be < {p}torque_max_Nm "
                f"({self.torque_max_Nm})"
            )
        return self

    @property
    def torque_bounds(self) -> tuple[float, float]:
        """``(torque_min_Nm, torque_max_Nm)``."""
        return self.torque_min_Nm, self.torque_max_Nm


class LoopInputs(Settings):
    """What the loop adds between a model-predictive controller and the motors, and the
    reference it gives it.

    ``input_filter_Hz`` puts a Butterworth low-pass of ``input_filter_order`` between the MPC and
    the motors (:class:`~flexlink.control.input_filter.InputFilter`; ``False``: none); the MPC
    predicts through it. ``input_smoothing_Hz`` adds the drive's second-order smoothing
    low-pass, run ``input_smoothing_substeps`` times per sample: the torque is then held over
    that many equal sub-intervals of each sample.

    ``bending_compensation`` (a fraction in [0, 1]; ``true`` is 1, ``false`` 0) shifts the
    controller's crank reference by that fraction of the links' bending predicted along the
    plan (:class:`~flexlink.planning.bending_compensation.BendingCompensation`): at 1 the
    end-effector, not the rigid crank angles, is aimed at the path. The run records that
    shifted reference as the crank reference, so the joint error is the cranks' distance from
    it. ``elastic_reference`` is the penalised elastic outputs' reference: ``"zero"`` (the
    paper's) or ``"planned"``, the bending predicted along the plan, so that their weight acts
    on the vibration about it. ``outputs`` is what the crank-angle rows measure: the
    ``"joints"`` or the ``"end_effector"``.

    ``inertia_adaptation_s`` (s; ``False``: off) estimates the rig's inertia error from the
    motor torques with that memory and adds the torque it needs beyond the model's at the
    motors (:class:`~flexlink.control.inertia_adaptation.InertiaAdaptation`).
    """

    input_filter_Hz: _Cutoff | Literal[False] = False  # low-pass between MPC and motors
    input_filter_order: int = Field(2, ge=1, le=4)  # of the Butterworth filter
    input_smoothing_Hz: _Cutoff | Literal[False] = False  # the drive's 2nd-order smoothing
    input_smoothing_substeps: int = Field(10, ge=2, le=50)  # its steps per sample
    # the fraction of the crank shift that aims the bent end-effector at the path (true: 1)
    bending_compensation: float = Field(0.0, ge=0.0, le=1.0)
    elastic_reference: Literal["zero", "planned"] = "zero"  # or the bending predicted on the plan
    outputs: Literal["joints", "end_effector"] = "joints"  # what the crank-angle rows measure
    # the memory (s) of the rig's inertia error estimated from the motor torques (false: off):
    # from a sample at 1 kHz to 1000 s, longer than any run
    inertia_adaptation_s: Annotated[float, Field(ge=1e-3, le=1e3)] | Literal[False] = False

    conditional_keys: ClassVar[Mapping[str, Condition]] = {
        "input_filter_order": (
            "input_filter_Hz",
            lambda v: v is not False,
            "input_filter_Hz is a frequency",
        ),
        "input_smoothing_Hz": (
            "input_filter_Hz",
            lambda v: v is not False,
            "input_filter_Hz is a frequency",
        ),
        "input_smoothing_substeps": (
            "input_smoothing_Hz",
            lambda v: v is not False,
            "input_smoothing_Hz is a frequency",
        ),
    }

    @field_validator("bending_compensation", mode="before")
    @classmethod
    def _all_or_nothing(cls, value: Any) -> Any:
        """``true`` is the whole shift, ``false`` none."""
        return float(value) if isinstance(value, bool) else value


class PlantIntegration(Settings):
    """Plant integration and run length: the ``[simulation]`` table.

    The plant is integrated by ``method`` (fixed steps of ``integrator_step_s``, or
    error-controlled to ``rtol`` / ``atol``); the run goes on ``settle_s`` after the motion, and
    stops if an elastic translation (rotation) exceeds ``max_elastic_m`` (``max_elastic_rad``).
    """

    # fixed-step methods only; at most the longest sample time (a step spans one sample)
    integrator_step_s: float = Field(DEFAULT_STEP_S, gt=0.0, le=0.1)
    method: Literal["ros34pw2", "ros2", "trapezoidal"] = DEFAULT_METHOD
    # tolerances above double precision's resolution (atol = 1e-300 made the state NaN)
    rtol: float = Field(rosw.DEFAULT_RTOL, ge=1e-12, lt=1.0)
    atol: float = Field(rosw.DEFAULT_ATOL, ge=1e-15, le=1.0)
    settle_s: float = Field(0.3, ge=0.0, le=600.0)  # as long as the longest motion at most
    # a larger elastic translation (rotation) stops the run; a link's length (a radian) at most
    max_elastic_m: float = Field(0.02, gt=0.0, le=1.0)
    max_elastic_rad: float = Field(DEFAULT_MAX_ELASTIC_RAD, gt=0.0, le=1.0)


class LoopSettings(LoopTiming, LoopInputs, PlantIntegration, RuntimeSettings):
    """Everything the closed loop runs with: :class:`LoopTiming`, :class:`LoopInputs`,
    :class:`PlantIntegration`, and

    ``perfect_state`` feeds the controller the true plant state instead of the EKF's estimate (a
    study of control without estimation; the EKF still runs and is recorded). It needs the plant
    and the prediction model to have the same coordinates.

    ``background`` computes each relinearisation (Jacobian, ZOH, QP matrices) in a worker
    thread while the plant runs, as a controller with a second core would; either way the model
    linearised at the estimate of sample k is used from sample k + ``model_latency_steps`` on,
    so both settings give identical runs and only the controller's critical path differs. With
    ``model_latency_steps = 0`` the model is linearised at the start of the sample it is used in,
    on the critical path (no worker thread).

    ``elastic_output_unit_m`` is the unit in which the MPC sees the penalised elastic outputs
    (default: metres, the unit of the experiment files' ``weight_elastic``, per m²). A unit ``d``
    multiplies the elastic weights by ``1/d²``.

    Every key may be given whatever the others are (the experiment file's tables reject a key
    that has no effect); a change is ``loop.model_copy(update={"background": False})``.
    """

    table: ClassVar[str] = "loop"
    conditional_keys: ClassVar[Mapping[str, Condition]] = {}
    key_prefix: ClassVar[str] = "loop."
    key_error: ClassVar[type[FlexlinkError]] = ParameterError

    perfect_state: bool = False
    background: bool = True
    elastic_output_unit_m: float = Field(1.0, gt=0.0)

    def input_filter(self, n_inputs: int) -> InputFilter | None:
        """A new filter of :attr:`input_filter_Hz` at the loop's sample time, or ``None``."""
        if not self.input_filter_Hz:
            return None
        return InputFilter(
            self.input_filter_Hz, self.input_filter_order, self.Ts_s, n_inputs,
            self.input_smoothing_Hz or None, self.input_smoothing_substeps,
        )  # fmt: skip

    @property
    def input_substeps(self) -> int:
        """Equal sub-intervals of a sample over which the plant's torque is held."""
        smoothed = self.input_filter_Hz and self.input_smoothing_Hz
        return self.input_smoothing_substeps if smoothed else 1
