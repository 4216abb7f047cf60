"""Frozen, validated settings of the model predictive controller."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Annotated, ClassVar, Literal

import numpy as np
from pydantic import Field, model_validator

from flexlink.errors import ConfigurationError, FlexlinkError
from flexlink.settings import Condition, Settings
from flexlink.validation import non_negative, positive, positive_int

__all__ = [
    "MAX_TERMINAL_FACTOR",
    "MAX_WEIGHT",
    "PAPER_OUTPUT_WEIGHTS",
    "TERMINAL_OPTIONS",
    "MPCKeys",
    "MPCSettings",
    "check_horizons",
    "check_model_latency",
]

PAPER_OUTPUT_WEIGHTS: tuple[float, ...] = (4.0e4, 4.0e4, 2.0e3, 2.0e3)
"""The paper's output weights for ``z = (q1, q2, u1, u18)``: 4·10⁴ on the crank angles, 2·10³ on
the two penalised elastic displacements."""

TERMINAL_OPTIONS: tuple[str, ...] = ("none", "output", "riccati")
"""Terminal-cost options: none; the last prediction step's output weight scaled by
``terminal_factor``; the augmented model's long-horizon Riccati cost-to-go."""

MAX_TERMINAL_FACTOR = 1e6
"""Largest ``terminal_factor``: beyond a million times the stage cost the QP's Hessian, in
double precision, no longer sees the other stages (at 1e300 it is not positive definite)."""

MAX_WEIGHT = 1e12
"""Largest weight of a cost (per rad², per m², per (N m)²): the QP and the Riccati equation are
solved in double precision, whose 16 digits a larger weight against the others' leaves without
(a state weight of 1e300 made the LQR torque NaN)."""

_SOLVERS = ("daqp", "quadprog")
_ERR = ConfigurationError


def check_horizons(Hp: int, Hc: int, prefix: str = "") -> None:
    """Raise unless the control horizon is no longer than the prediction horizon.

    The one statement of this rule, for :class:`MPCSettings` and an experiment file's
    ``[controller]`` table.

    Parameters
    ----------
    Hp, Hc
        Prediction and control horizons (steps).
    prefix
        Put before the field names in the message (``"controller."``).

    Raises
    ------
    ConfigurationError
        If ``Hc > Hp``.
    """
    if Hc > Hp:
        raise ConfigurationError(f"{prefix}Hc ({Hc}) must be <= {prefix}Hp ({Hp})")


def check_model_latency(
    model_latency_steps: int,
    relinearize_every: int,
    prefix: str = "",
    error: type[FlexlinkError] = ConfigurationError,
) -> None:
    """Raise unless a relinearised prediction model is in force before the next one is due.

    The one statement of this rule, for :class:`~flexlink.simulation.closed_loop.LoopSettings`
    and an experiment file's ``[controller]`` table: the model linearised at sample ``k`` is
    used from ``k + model_latency_steps`` on, at most ``relinearize_every`` samples later
    (``relinearize_every = 0`` linearises once, and any latency is allowed).

    Parameters
    ----------
    model_latency_steps, relinearize_every
        Samples (non-negative integers).
    prefix
        Put before the field names in the message (``"loop."``).
    error
        The exception class to raise.

    Raises
    ------
    FlexlinkError
        ``error``, if ``model_latency_steps > relinearize_every > 0``.
    """
    if relinearize_every and model_latency_steps > relinearize_every:
        raise error(
            f"{prefix}model_latency_steps ({model_latency_steps}) must be <= "
            f"{prefix}relinearize_every ({relinearize_every})"
        )


def _vector(value: object, field: str, *, allow_inf: bool) -> tuple[float, ...]:
    """Return ``value`` (a number or a sequence of numbers) as a non-empty tuple of floats."""
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        items: Sequence[object] = (value,)
    elif isinstance(value, (Sequence, np.ndarray)) and not isinstance(value, str):
        items = list(np.asarray(value, dtype=object).reshape(-1))
    else:
        raise _ERR(f"{field} must be a number or a list of numbers, got {value!r}")
    if len(items) == 0:
        raise _ERR(f"{field} must have at least one entry")
    out = []
    for v in items:
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise _ERR(f"{field} must contain real numbers, got {v!r}")
        fv = float(v)
        if math.isnan(fv) or (not allow_inf and math.isinf(fv)):
            kind = "real numbers or ±inf" if allow_inf else "finite real numbers"
            raise _ERR(f"{field} must contain {kind}, got {fv}")
        out.append(fv)
    return tuple(out)


@dataclass(frozen=True)
class MPCSettings:
    """Settings of :class:`flexlink.control.MPC` (paper eq. 1, velocity-form model).

    Vectors given as one number are broadcast to every output or input.

    Parameters
    ----------
    Ts : float
        Controller sample time [s], > 0.
    Hp : int
        Prediction horizon (steps), ≥ 1. Paper: 5.
    Hc : int
        Control horizon (steps), 1 ≤ Hc ≤ Hp; increments beyond ``Hc`` are zero. Paper: 5.
    output_weights : float or sequence of float
        Diagonal of ``Q``, one non-negative weight per controlled output ``z``. Default: the
        paper's ``(4e4, 4e4, 2e3, 2e3)`` for ``z = (q1, q2, u1, u18)``.
    input_weights : float or sequence of float
        Diagonal of ``R`` on the input increments ``Δw``, non-negative (the QP Hessian must still
        be positive definite, checked when the model is set). Not given in the paper; default 1.
    w_min, w_max : float or sequence of float
        Input (torque) bounds [N·m], ``w_min ≤ w_max``; ``±inf`` for none (default).
    w_rate_max : float or sequence of float
        Symmetric input-rate bound [N·m/s], > 0; the increment per sample is bounded by
        ``w_rate_max * Ts``. ``inf`` for none (default).
    terminal : {"none", "output", "riccati"}
        Terminal cost (default ``"none"``, the paper's eq. 1). ``"output"`` multiplies the output
        weight of the last prediction step by ``terminal_factor``. ``"riccati"`` replaces the
        last step's cost by ``e_aᵀ P e_a`` with ``P`` the cost-to-go of the unconstrained problem
        of the augmented model (state weight ``C_aᵀ Q C_a``, input weight ``R``) over 2¹²
        samples, the stabilising solution of the discrete algebraic Riccati equation where one
        exists, and ``e_a`` the augmented state's error from the plan at ``k+Hp``: the
        infinite-horizon cost-to-go, a remedy for the short horizon.
    terminal_factor : float
        Scale of the last step's output weight for ``terminal="output"``, or of ``P`` for
        ``terminal="riccati"``, from 0 to :data:`MAX_TERMINAL_FACTOR`. Default 1.
    solver : {"daqp", "quadprog"}
        QP solver. Default daqp.
    retry_with_quadprog : bool
        On a daqp failure, retry the same QP with quadprog before the safe fallback. Default True.
    max_iterations : int
        daqp iteration limit per solve, ≥ 1. Default 1000.
    """

    Ts: float
    Hp: int = 5
    Hc: int = 5
    output_weights: float | tuple[float, ...] = PAPER_OUTPUT_WEIGHTS
    input_weights: float | tuple[float, ...] = 1.0
    w_min: float | tuple[float, ...] = -math.inf
    w_max: float | tuple[float, ...] = math.inf
    w_rate_max: float | tuple[float, ...] = math.inf
    terminal: Literal["none", "output", "riccati"] = "none"
    terminal_factor: float = 1.0
    solver: Literal["daqp", "quadprog"] = "daqp"
    retry_with_quadprog: bool = True
    max_iterations: int = 1000

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "Ts", positive(self.Ts, "Ts", _ERR))
        set_(self, "Hp", positive_int(self.Hp, "Hp", _ERR))
        set_(self, "Hc", positive_int(self.Hc, "Hc", _ERR))
        check_horizons(self.Hp, self.Hc)
        qw = _vector(self.output_weights, "output_weights", allow_inf=False)
        if min(qw) < 0.0:
            raise _ERR(f"output_weights must all be >= 0, got {list(qw)}")
        set_(self, "output_weights", qw)
        rw = _vector(self.input_weights, "input_weights", allow_inf=False)
        if min(rw) < 0.0:
            raise _ERR(f"input_weights must all be >= 0, got {list(rw)}")
        set_(self, "input_weights", rw)
        lo = _vector(self.w_min, "w_min", allow_inf=True)
        hi = _vector(self.w_max, "w_max", allow_inf=True)
        rate = _vector(self.w_rate_max, "w_rate_max", allow_inf=True)
        if min(rate) <= 0.0:
            raise _ERR(f"w_rate_max must all be > 0 (inf for no bound), got {list(rate)}")
        lengths = {len(v) for v in (rw, lo, hi, rate)} - {1}
        if len(lengths) > 1:
            raise _ERR(
                "input_weights, w_min, w_max and w_rate_max must each have 1 entry or the same "
                f"number of entries (one per input), got lengths {sorted(lengths)}"
            )
        n = max(lengths) if lengths else 1
        lo_b, hi_b = np.broadcast_to(lo, n), np.broadcast_to(hi, n)
        if np.any(lo_b > hi_b) or np.any(lo_b == math.inf) or np.any(hi_b == -math.inf):
            raise _ERR(f"w_min must be <= w_max for every input, got {list(lo)} and {list(hi)}")
        set_(self, "w_min", lo)
        set_(self, "w_max", hi)
        set_(self, "w_rate_max", rate)
        if self.terminal not in TERMINAL_OPTIONS:
            raise _ERR(f"terminal must be one of {list(TERMINAL_OPTIONS)}, got {self.terminal!r}")
        set_(self, "terminal_factor", non_negative(self.terminal_factor, "terminal_factor", _ERR))
        if self.terminal_factor > MAX_TERMINAL_FACTOR:  # a scale, not a weight: see its doc
            raise _ERR(
                f"terminal_factor must be <= {MAX_TERMINAL_FACTOR:g}, got {self.terminal_factor:g}"
            )
        if self.solver not in _SOLVERS:
            raise _ERR(f"solver must be one of {list(_SOLVERS)}, got {self.solver!r}")
        if not isinstance(self.retry_with_quadprog, bool):
            raise _ERR(
                f"retry_with_quadprog must be true or false, got {self.retry_with_quadprog!r}"
            )
        set_(self, "max_iterations", positive_int(self.max_iterations, "max_iterations", _ERR))

    def input_vectors(self, n_u: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(R, w_min, w_max, dw_max)`` broadcast to ``n_u`` inputs (``dw_max`` per sample).

        Raises
        ------
        ConfigurationError
            If a vector has neither 1 nor ``n_u`` entries.
        """
        out = []
        for name in ("input_weights", "w_min", "w_max", "w_rate_max"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.size not in (1, n_u):
                raise _ERR(f"{name} must have 1 or {n_u} entries (one per input), got {v.size}")
            out.append(np.broadcast_to(v, (n_u,)).astype(float))
        out[3] = out[3] * self.Ts
        return out[0], out[1], out[2], out[3]

    def output_vector(self, n_z: int) -> np.ndarray:
        """Return the output weights broadcast to ``n_z`` outputs.

        Raises
        ------
        ConfigurationError
            If ``output_weights`` has neither 1 nor ``n_z`` entries.
        """
        v = np.asarray(self.output_weights, dtype=float)
        if v.size not in (1, n_z):
            raise _ERR(
                f"output_weights must have 1 or {n_z} entries (one per controlled output), "
                f"got {v.size}"
            )
        return np.broadcast_to(v, (n_z,)).astype(float)


_Weight = Annotated[float, Field(ge=0.0, le=MAX_WEIGHT)]


class MPCKeys(Settings):
    """The MPC's own keys, declared once: the ``mpc`` kind of an experiment file's
    ``[controller]`` table inherits them, and :meth:`mpc_settings` builds from them the
    :class:`MPCSettings` the MPC runs with.

    ``Hp`` and ``Hc`` are the prediction and control horizons (steps, ``Hc <= Hp``);
    ``weight_q`` weighs each crank angle (per rad²), ``weight_elastic`` each penalised elastic
    output (per m²), ``input_weight`` each torque increment (per (N m)²); ``solver`` solves the
    QP; ``terminal`` is the terminal cost (:class:`MPCSettings`), scaled by
    ``terminal_factor``.
    """

    Hp: int = Field(5, ge=1, le=500)  # prediction matrices grow as Hp²; 500 samples ~ 0.5 s
    Hc: int = Field(5, ge=1, le=100)  # QP variables: Hc per motor
    weight_q: _Weight = 4e4
    weight_elastic: _Weight = 2e3
    input_weight: float = Field(1.0, gt=0.0, le=MAX_WEIGHT)
    solver: Literal["daqp", "quadprog"] = "daqp"
    terminal: Literal["none", "output", "riccati"] = "none"
    # a scale of the last stage's cost: past 1e6 the other stages vanish in double precision
    terminal_factor: float = Field(1.0, ge=1e-6, le=MAX_TERMINAL_FACTOR)

    conditional_keys: ClassVar[Mapping[str, Condition]] = {
        "terminal_factor": ("terminal", lambda v: v != "none", 'terminal = "output" or "riccati"'),
    }

    @model_validator(mode="after")
    def _horizons(self) -> MPCKeys:
        check_horizons(self.Hp, self.Hc)
        return self

    def output_weights(self, n_q: int, n_elastic: int) -> tuple[float, ...]:
        """The per-output weights: ``weight_q`` on each of the ``n_q`` crank angles, then
        ``weight_elastic`` on each of the ``n_elastic`` penalised outputs."""
        return (self.weight_q,) * n_q + (self.weight_elastic,) * n_elastic

    def mpc_settings(
        self,
        Ts: float,
        bounds: tuple[float, float],
        rate_max: float,
        n_q: int,
        n_elastic: int,
    ) -> MPCSettings:
        """The :class:`MPCSettings` of these keys at sample time ``Ts`` (s), with the motors'
        torque ``bounds`` (N m) and rate bound ``rate_max`` (N m/s), for ``n_q`` crank angles
        and ``n_elastic`` penalised outputs."""
        return MPCSettings(
            Ts=Ts,
            Hp=self.Hp,
            Hc=self.Hc,
            output_weights=self.output_weights(n_q, n_elastic),
            input_weights=self.input_weight,
            w_min=bounds[0],
            w_max=bounds[1],
            w_rate_max=rate_max,
            terminal=self.terminal,
            terminal_factor=self.terminal_factor,
            solver=self.solver,
        )
