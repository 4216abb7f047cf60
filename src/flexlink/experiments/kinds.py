"""The ``[controller]`` and ``[estimator]`` tables: one kind each, selected by ``kind``.

Each table is a pydantic discriminated union on ``kind``. The keys every kind has live in a
shared base (:class:`ControllerBase`, :class:`EstimatorBase`), each kind's own keys in its
member of the union. A file keeps writing the keys flat, beside ``kind``:

* a built-in kind (``"mpc"``, ``"ekf"``) is the member of that name in the table's registry
  (:data:`CONTROLLERS`, :data:`ESTIMATORS`);
* any import path ``"package.module:Class"`` is the imported-class member
  (:class:`ImportedController`, :class:`ImportedEstimator`): ``Class(experiment, **options)``
  builds the object, which must follow the step protocol of :mod:`flexlink.control.protocol`
  (:mod:`flexlink.estimation.protocol`).

A key of another kind is an error naming it and the kind it belongs to; inherited from a base
file (``base = "paper"`` and another ``kind``), it is dropped.

Adding a built-in kind (say a controller ``"lqg"`` with its own keys) takes two things:

1. its member class, deriving from the table's base, with ``kind: Literal["lqg"] = "lqg"`` and
   its keys (and overriding ``loop_keys`` only if it sets what the loop reads);
2. one entry in the registry, ``"lqg": Kind(LQGController, make_lqg)``, where
   ``make_lqg(section, experiment)`` returns a new controller for one run (``experiment``: a
   :class:`BuiltExperiment`).

Every kind is built so, the defaults (``"mpc"``, ``"ekf"``) included.

The union, its discriminator, the messages listing the built-in kinds and the dropping of
inherited keys follow from the registry.
"""

from __future__ import annotations

import importlib
import inspect
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Literal, Union

import numpy as np
from pydantic import Discriminator, Field, Tag

from flexlink.control.baselines import LinearQuadratic, PDFeedforward
from flexlink.control.predictive import PredictiveController
from flexlink.control.protocol import Controller
from flexlink.control.settings import MAX_WEIGHT, MPCKeys
from flexlink.dynamics import modal_analysis
from flexlink.errors import ConfigurationError, UserCodeError
from flexlink.estimation import EKFTuning, Estimator, ModelEKF
from flexlink.experiments.protocol import BuiltExperiment
from flexlink.experiments.tables import Condition, Table
from flexlink.planning.input_shaping import Shaper
from flexlink.simulation.loop_settings import LoopInputs, LoopTiming
from flexlink.simulation.prediction import PredictionModel
from flexlink.simulation.sensors import Sensors

__all__ = [
    "CONTROLLERS",
    "ESTIMATORS",
    "IMPORTED",
    "BuiltExperiment",
    "ControllerBase",
    "ControllerTable",
    "EKFEstimator",
    "EstimatorBase",
    "EstimatorTable",
    "ImportedController",
    "ImportedEstimator",
    "Kind",
    "Kinds",
    "LQGController",
    "MPCController",
    "Make",
    "PDController",
    "ShapingController",
    "import_class",
]

IMPORTED = "package.module:Class"
"""The union tag of the imported-class member (what an import path ``kind`` selects)."""
_IMPORT_PATH = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_]\w*")
_Positive = Annotated[float, Field(gt=0.0)]
_Weight = Annotated[float, Field(ge=0.0, le=MAX_WEIGHT)]


# ------------------------------------------------------------------------------- controllers
class _Kind(Table):
    """A table selected by ``kind``, its first key."""

    kind: str


class ControllerBase(LoopTiming, _Kind):
    """The keys of ``[controller]`` that every kind has: the loop's
    (:class:`~flexlink.simulation.loop_settings.LoopTiming`).

    ``Ts_s`` is the loop's sample time; the torque bounds and rate bound are the motors' limits
    (the loop's: ``experiment.loop``, handed to every kind when it is built); the
    relinearisation period and latency time the refresh of the linearised prediction model of a
    model-based controller; ``delay_steps`` is a one-sample computation delay; the penalised
    outputs are the elastic rows of the reference preview, after the crank angles.
    """

    kind: str

    def loop_keys(self) -> dict[str, Any]:
        """The keyword arguments of :class:`~flexlink.simulation.closed_loop.LoopSettings`
        this table sets."""
        return {key: getattr(self, key) for key in LoopTiming.model_fields}


class _PredictiveKeys(MPCKeys, ControllerBase):
    """The MPC's own keys (:class:`~flexlink.control.settings.MPCKeys`: horizons, cost,
    solver) after every kind's, before the loop's input keys it sets."""


class MPCController(LoopInputs, _PredictiveKeys):
    """The paper's MPC (eq. 1; :class:`~flexlink.control.predictive.PredictiveController`), the
    default kind, with what the loop adds around it
    (:class:`~flexlink.simulation.loop_settings.LoopInputs`: an optional Butterworth low-pass
    to the motors it predicts through, the bending compensation, the references)."""

    kind: Literal["mpc"] = "mpc"

    conditional_keys: ClassVar[Mapping[str, Condition]] = {
        **ControllerBase.conditional_keys,
        **MPCKeys.conditional_keys,
        **LoopInputs.conditional_keys,
    }

    def loop_keys(self) -> dict[str, Any]:
        """As :meth:`ControllerBase.loop_keys`, and the loop's input keys."""
        return {
            **super().loop_keys(),
            **{key: getattr(self, key) for key in LoopInputs.model_fields},
        }


class PDController(ControllerBase):
    """Decentralised PD on the crank angles with the rigid-body computed torque of the plan
    as feedforward (:class:`~flexlink.control.baselines.PDFeedforward`)."""

    kind: Literal["pd-feedforward"] = "pd-feedforward"
    # gains, each motor: 1e6 is 10⁴ × what the cranks' ≈ 0.01 kg m² hold stable at 1 kHz
    kp_Nm_rad: float = Field(40.0, ge=0.0, le=1e6)  # proportional gain
    kd_Nms_rad: float = Field(0.5, ge=0.0, le=1e6)  # derivative gain
    feedforward: bool = True  # add the computed torque (off: PD alone)


class ShapingController(PDController):
    """PD with computed-torque feedforward on the plan shaped by a ZV or ZVD shaper on the
    prediction model's first modes, motors locked, at the start of the plan
    (:class:`~flexlink.planning.input_shaping.Shaper`; advanced by its centroid)."""

    kind: Literal["input-shaping"] = "input-shaping"  # type: ignore[assignment]
    shaper: Literal["zv", "zvd"] = "zv"
    shaper_modes: int = Field(1, ge=1, le=4)  # the lowest modes shaped
    shaper_advance: bool = True  # advance the shaped plan by the shaper's centroid (no lag)


class LQGController(ControllerBase):
    """LQR from the discrete Riccati equation on the runner's linearised model, around the
    planned state, with the computed torque as feedforward; with the EKF, LQG
    (:class:`~flexlink.control.baselines.LinearQuadratic`)."""

    kind: Literal["lqg"] = "lqg"
    weight_q: _Weight = 4e4  # per rad², each crank angle
    weight_elastic: _Weight = 2e3  # per m², each penalised output
    input_weight: float = Field(0.1, gt=0.0, le=MAX_WEIGHT)  # per (N m)² off the feedforward
    state_weight: _Weight = 1e-9  # on every state: keeps the Riccati equation posed


class ImportedController(ControllerBase):
    """A controller class named by import path, built as ``Class(experiment, **options)``."""

    kind: str
    options: dict[str, Any] = Field(default_factory=dict)  # keyword arguments of the class


# -------------------------------------------------------------------------------- estimators
class EstimatorBase(Table):
    """The keys of ``[estimator]`` that every kind has: ``perfect_state`` feeds the controller
    the true plant state instead of the estimate (the estimator still runs and is recorded)."""

    kind: str
    perfect_state: bool = False

    def loop_keys(self) -> dict[str, Any]:
        """The keyword arguments of :class:`~flexlink.simulation.closed_loop.LoopSettings`
        this table sets."""
        return {"perfect_state": self.perfect_state}


class EKFEstimator(EKFTuning, EstimatorBase):
    """The extended Kalman filter (:class:`~flexlink.estimation.model_ekf.ModelEKF`), the
    default kind: its tuning
    (:class:`~flexlink.estimation.settings.EKFTuning`: standard deviations per sample) and the
    ROS2 sub-steps of its nonlinear prediction over ``Ts``."""

    kind: Literal["ekf"] = "ekf"
    substeps: int = Field(4, ge=1, le=1000)


class ImportedEstimator(EstimatorBase):
    """An estimator class named by import path, built as ``Class(experiment, **options)``."""

    kind: str
    options: dict[str, Any] = Field(default_factory=dict)  # keyword arguments of the class


# ---------------------------------------------------------------------------------- registry
Make = Callable[[Any, BuiltExperiment], Any]
"""``make(section, experiment)``: a new controller (estimator) of the kind for one run."""


@dataclass(frozen=True)
class Kind:
    """A built-in kind: its table (a member of the union) and what makes its object.

    Attributes
    ----------
    section : type
        The member class: the shared base's keys and the kind's own.
    make : callable
        ``make(section, experiment)``, a new object following the step protocol for one run.
    """

    section: type[Table]
    make: Make


@dataclass(frozen=True)
class Kinds:
    """The kinds of one table: the built-in ones by name (the first is the default) and the
    imported-class member every import path selects."""

    table: str
    builtin: Mapping[str, Kind]
    imported: type[Table]
    protocol: type
    methods: str  # the protocol's members, for the error of an object that lacks them

    @property
    def default(self) -> str:
        """The kind of a table that names none."""
        return next(iter(self.builtin))

    @property
    def tags(self) -> tuple[str, ...]:
        """The union's tags: the built-in kinds and :data:`IMPORTED`."""
        return (*self.builtin, IMPORTED)

    @property
    def rule(self) -> str:
        """What ``kind`` must be: the built-in kinds or an import path."""
        builtin = ", ".join(f'"{name}"' for name in self.builtin)
        return f'must be a built-in kind ({builtin}) or the import path of a class, "{IMPORTED}"'

    def tag(self, value: Any) -> str | None:
        """The member for a table's value (a mapping, or a member's instance); ``None`` for a
        ``kind`` that is neither built in nor an import path."""
        if isinstance(value, Mapping):
            kind = value.get("kind", self.default)
        else:
            kind = getattr(value, "kind", self.default)
        if not isinstance(kind, str):
            return None
        if kind in self.builtin:
            return kind
        return IMPORTED if _IMPORT_PATH.fullmatch(kind) else None

    def member(self, value: Any) -> type[Table] | None:
        """The member class for a table's value (``None`` for an invalid ``kind``)."""
        tag = self.tag(value)
        if tag is None:
            return None
        return self.imported if tag == IMPORTED else self.builtin[tag].section

    def union(self) -> Any:
        """The table's type: the discriminated union of the members on ``kind``.

        A ``kind`` that selects no member is an error of type ``"kind"`` (message: :attr:`rule`)
        at the table.
        """
        members = [Annotated[k.section, Tag(name)] for name, k in self.builtin.items()]
        members.append(Annotated[self.imported, Tag(IMPORTED)])
        discriminator = Discriminator(
            self.tag, custom_error_type="kind", custom_error_message=self.rule
        )
        return Annotated[Union[tuple(members)], discriminator]  # noqa: UP007

    def owners(self, key: str) -> str | None:
        """What ``kind`` must be for ``key`` to act, or ``None`` if no kind has it."""
        names = [f'"{n}"' for n, k in self.builtin.items() if key in k.section.model_fields]
        if names:
            return f"kind = {' or '.join(names)}"
        if key in self.imported.model_fields:
            return f'kind names a class ("{IMPORTED}")'
        return None

    def check(self, section: Table) -> None:
        """Raise now what :meth:`make` would (an import path that does not import)."""
        if isinstance(section, self.imported):
            import_class(section.kind, f"{self.table}.kind")

    def make(self, section: Any, experiment: BuiltExperiment) -> Any:
        """A new object of ``section``'s kind for one run.

        Raises
        ------
        ConfigurationError
            If the class cannot be imported, does not take the options, or builds an object
            that does not follow the step protocol.
        """
        if isinstance(section, self.imported):
            cls = import_class(section.kind, f"{self.table}.kind")
            try:
                inspect.signature(cls).bind(experiment, **section.options)
            except TypeError as exc:
                raise ConfigurationError(
                    _line(f"{self.table}.options: {section.kind} does not take them ({exc})")
                ) from None
            except ValueError:  # no signature to check: the call says
                pass
            made = _user_call(f"{self.table} {section.kind}", "__init__", cls, experiment,
                              **section.options)  # fmt: skip
            follows = _user_call(f"{self.table} {section.kind}", "an attribute lookup",
                                 isinstance, made, self.protocol)  # fmt: skip
        else:
            made = self.builtin[section.kind].make(section, experiment)
            follows = isinstance(made, self.protocol)
        if not follows:
            raise ConfigurationError(
                f"{self.table}.kind: {section.kind} does not follow the {self.table} step "
                f"protocol ({self.methods})"
            )
        return made


def _line(text: str) -> str:
    """``text`` on one line."""
    return " ".join(text.split())


def _user_call(what: str, call: str, fn: Callable, /, *args: Any, **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)`` for user code ``what``: anything it raises, ``SystemExit``
    included, is a :class:`~flexlink.errors.UserCodeError`."""
    try:
        return fn(*args, **kwargs)
    except (Exception, SystemExit) as exc:
        text = _line(str(exc)) or "(no message)"
        raise UserCodeError(f"{what} raised {type(exc).__name__} in {call}: {text}") from exc


def import_class(path: str, key: str) -> type:
    """The class named ``"package.module:Class"`` (one-line errors naming ``key``).

    Raises
    ------
    ConfigurationError
        If the module does not exist or has no such class.
    UserCodeError
        If importing the module raises (``SystemExit`` included): the user's code failed.
    """
    module_name, _, name = path.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        missing = exc.name or ""
        if missing and (module_name == missing or module_name.startswith(f"{missing}.")):
            raise ConfigurationError(
                _line(f"{key}: cannot import {module_name!r} ({exc})")
            ) from None
        raise UserCodeError(  # the module exists; something it imports does not
            _line(f"{key}: importing module {module_name} raised ModuleNotFoundError: {exc}")
        ) from exc
    except (Exception, SystemExit) as exc:  # any error the module raises on import
        text = _line(str(exc)) or "(no message)"
        raise UserCodeError(
            f"{key}: importing module {module_name} raised {type(exc).__name__}: {text}"
        ) from exc
    cls = _user_call(f"{key}: module {module_name}", f"getattr({name!r})", getattr, module, name,
                     None)  # fmt: skip
    if not callable(cls):
        raise ConfigurationError(f"{key}: {module_name} has no class {name!r}")
    return cls


def _linearized(experiment: BuiltExperiment) -> PredictionModel:
    """The experiment's prediction model, linearised where a run starts (as the runner does)."""
    pred = experiment.prediction_model()
    pred.linearize(experiment.initial_estimate(), np.zeros(experiment.prediction.n_q))
    return pred


def _make_mpc(section: MPCController, experiment: BuiltExperiment) -> PredictiveController:
    """The MPC: weights ``weight_q`` on the crank angles and ``weight_elastic`` on each
    penalised output; the loop's sample time and motor limits; the loop's input filter."""
    loop = experiment.loop
    n_q = experiment.prediction.n_q
    settings = section.mpc_settings(
        loop.Ts_s, loop.torque_bounds, loop.torque_rate_max_Nm_s, n_q, len(loop.penalised_outputs)
    )
    return PredictiveController(settings, _linearized(experiment), loop.input_filter(n_q))


def _make_ekf(section: EKFEstimator, experiment: BuiltExperiment) -> ModelEKF:
    """The EKF on the prediction model integrated by ``substeps`` steps per sample, its
    measurement noise the sensors' own."""
    pred = experiment.prediction_model(substeps=section.substeps)
    x0 = experiment.initial_estimate()
    pred.linearize(x0, np.zeros(experiment.prediction.n_q))
    variances = Sensors(experiment.plant, experiment.sensors).noise_variances()
    return ModelEKF(pred, section, variances, x0)


def _make_pd(section: PDController, experiment: BuiltExperiment) -> PDFeedforward:
    shaper = None
    if isinstance(section, ShapingController):
        model = experiment.prediction
        q0 = experiment.trajectory.sample(0.0).q
        f = modal_analysis(model, q0, "locked").frequencies_hz[: section.shaper_modes]
        alpha, beta = model.mechanism.rayleigh_alpha_per_s, model.mechanism.rayleigh_beta_s
        w = 2 * np.pi * np.asarray(f)
        shaper = Shaper.design(section.shaper, f, alpha / (2 * w) + beta * w / 2)
    return PDFeedforward(
        experiment.prediction, experiment.trajectory, experiment.loop.Ts_s, section.kp_Nm_rad,
        section.kd_Nms_rad, experiment.loop.torque_bounds, section.feedforward, shaper,
        section.shaper_advance if shaper is not None else True,
    )  # fmt: skip


def _make_lqg(section: LQGController, experiment: BuiltExperiment) -> LinearQuadratic:
    model = experiment.prediction
    weights = [section.weight_q] * model.n_q + [section.weight_elastic] * len(
        experiment.loop.penalised_outputs
    )
    return LinearQuadratic(
        model, experiment.trajectory, experiment.loop.Ts_s, weights,
        experiment.prediction_model().compute, section.input_weight, experiment.loop.torque_bounds,
        section.state_weight,
    )  # fmt: skip


CONTROLLERS = Kinds(
    "controller",
    {
        "mpc": Kind(MPCController, _make_mpc),
        "pd-feedforward": Kind(PDController, _make_pd),
        "input-shaping": Kind(ShapingController, _make_pd),
        "lqg": Kind(LQGController, _make_lqg),
    },
    ImportedController,
    Controller,
    "horizon, reset(x0, w0), step(x_hat, reference)",
)
"""The controller kinds: the MPC (the default), the baselines, or a class by import path."""

ESTIMATORS = Kinds(
    "estimator",
    {"ekf": Kind(EKFEstimator, _make_ekf)},
    ImportedEstimator,
    Estimator,
    "reset(x0), update(y), predict(w)",
)
"""The estimator kinds: the EKF (the default), or a class by import path."""

ControllerTable = CONTROLLERS.union()
"""The type of ``[controller]``."""
EstimatorTable = ESTIMATORS.union()
"""The type of ``[estimator]``."""
