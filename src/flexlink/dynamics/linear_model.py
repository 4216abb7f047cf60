"""Labelled linear state-space models of the ERLS dynamics, their ``.npz`` export and interop.

:func:`linearize_model` linearises an :class:`~flexlink.dynamics.model.ERLSModel` at rest at a
configuration ``q`` with the exact Jacobians of :meth:`ERLSModel.linearize` and returns a
:class:`LinearModel`,

* continuous time (``Ts is None``): ``δẋ = A δx + B δτ + offset``, ``y = C δx + D δτ``;
* discrete time (``Ts`` in s, zero-order hold): ``δx(k+1) = A δx(k) + B δτ(k) + offset``,

with ``δx = x − x0``, ``δτ = τ − τ0`` (``x0`` the state at rest at ``q``, ``τ0 = 0``) and
``offset = f(x0, τ0)`` (its ZOH integral in discrete time), which is zero when the operating point
is an equilibrium — always the case without gravity, the default of every shipped parameter set.
The outputs are deviations from the outputs at ``x0``; since the elastic coordinates are zero at
rest, the elastic outputs are the deflections themselves.

States, inputs and outputs carry names and SI units. :meth:`LinearModel.to_npz` writes one
``.npz`` file (plain arrays only, so ``numpy.load`` needs no pickling); :meth:`LinearModel.to_
statespace` returns a ``control.StateSpace`` with labelled signals when python-control is
installed (``pip install "flexlink[control]"``).

Layout of the ``.npz`` file (format ``flexlink-linear-model/1``): ``A``, ``B``, ``C``, ``D``;
``Ts`` (a scalar, NaN for continuous time); ``state_names``, ``state_units``, ``input_names``,
``input_units``, ``output_names``, ``output_units`` (string arrays); ``q`` (rad), ``x0``,
``tau0`` (N m), ``offset``; ``mechanism`` and ``format`` (strings).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flexlink.atomic import atomic_path
from flexlink.dynamics.discretize import zoh_discretize
from flexlink.dynamics.dofs import KIND_ROT
from flexlink.dynamics.model import ERLSModel
from flexlink.errors import ConfigurationError, ParameterError

__all__ = ["NPZ_FORMAT", "LinearModel", "default_outputs", "linearize_model"]

NPZ_FORMAT = "flexlink-linear-model/1"
"""Format tag stored in every exported ``.npz`` file."""

_ARRAYS = ("A", "B", "C", "D", "q", "x0", "tau0", "offset")
_NAMES = (
    "state_names",
    "state_units",
    "input_names",
    "input_units",
    "output_names",
    "output_units",
)


@dataclass(frozen=True, eq=False)
class LinearModel:
    """A linear(ised) state-space model with labelled signals.

    Attributes
    ----------
    A, B, C, D : numpy.ndarray
        State-space matrices, shapes ``(n, n)``, ``(n, m)``, ``(p, n)``, ``(p, m)``.
    Ts : float or None
        Sample time in s of a discrete-time (ZOH) model; ``None`` for continuous time.
    state_names, input_names, output_names : tuple of str
        Signal names: states as :attr:`ERLSModel.state_names` (``u1 …``, ``q1 …``, ``u1_dot …``,
        ``q1_dot …``), inputs ``tau1 …``, outputs such as ``q1``, ``L2_mid_transverse``,
        ``end_effector_x``.
    state_units, input_units, output_units : tuple of str
        SI unit of every signal (``m``, ``rad``, ``m/s``, ``rad/s``, ``N m``).
    q : numpy.ndarray
        Crank angles of the operating point (rad).
    x0 : numpy.ndarray
        State at the operating point (at rest, undeformed, at ``q``).
    tau0 : numpy.ndarray
        Torques at the operating point (N m).
    offset : numpy.ndarray
        Constant term of the state equation (zero at an equilibrium; see the module docstring).
    mechanism : str
        Name of the mechanism linearised (informative).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    Ts: float | None
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    q: np.ndarray
    x0: np.ndarray
    tau0: np.ndarray
    state_units: tuple[str, ...] = ()
    input_units: tuple[str, ...] = ()
    output_units: tuple[str, ...] = ()
    offset: np.ndarray = field(default_factory=lambda: np.zeros(0))
    mechanism: str = ""

    def __post_init__(self) -> None:
        arrays = {k: np.array(getattr(self, k), dtype=float) for k in _ARRAYS}
        n = arrays["A"].shape[0] if arrays["A"].ndim == 2 else -1
        if n < 0 or arrays["A"].shape != (n, n):
            raise ParameterError(f"A must be a square matrix, got shape {arrays['A'].shape}")
        if arrays["B"].ndim != 2 or arrays["B"].shape[0] != n:
            raise ParameterError(f"B must have shape ({n}, m), got {arrays['B'].shape}")
        m = arrays["B"].shape[1]
        if arrays["C"].ndim != 2 or arrays["C"].shape[1] != n:
            raise ParameterError(f"C must have shape (p, {n}), got {arrays['C'].shape}")
        p = arrays["C"].shape[0]
        if arrays["D"].shape != (p, m):
            raise ParameterError(f"D must have shape ({p}, {m}), got {arrays['D'].shape}")
        if arrays["offset"].size == 0:
            arrays["offset"] = np.zeros(n)
        for key, size in (("x0", n), ("tau0", m), ("offset", n)):
            if arrays[key].shape != (size,):
                raise ParameterError(f"{key} must have {size} entries, got {arrays[key].shape}")
        for key, arr in arrays.items():
            if not np.all(np.isfinite(arr)):
                raise ParameterError(f"{key} must be finite")
            arr.setflags(write=False)
            object.__setattr__(self, key, arr)
        if self.Ts is not None:
            ts = float(self.Ts)
            if not (np.isfinite(ts) and ts > 0.0):
                raise ParameterError(f"Ts must be None (continuous) or > 0 s, got {self.Ts!r}")
            object.__setattr__(self, "Ts", ts)
        sizes = {"state": n, "input": m, "output": p}
        for kind, size in sizes.items():
            names = tuple(str(s) for s in getattr(self, f"{kind}_names"))
            units = tuple(str(s) for s in getattr(self, f"{kind}_units")) or ("",) * size
            if len(names) != size or len(units) != size:
                raise ParameterError(
                    f"{kind}_names and {kind}_units need {size} entries, "
                    f"got {len(names)} and {len(units)}"
                )
            if len(set(names)) != size:
                raise ParameterError(f"{kind}_names must be unique")
            object.__setattr__(self, f"{kind}_names", names)
            object.__setattr__(self, f"{kind}_units", units)

    # ------------------------------------------------------------------ properties
    @property
    def is_discrete(self) -> bool:
        """Whether the model is discrete time (``Ts`` set)."""
        return self.Ts is not None

    @property
    def n_states(self) -> int:
        """Number of states."""
        return int(self.A.shape[0])

    @property
    def n_inputs(self) -> int:
        """Number of inputs."""
        return int(self.B.shape[1])

    @property
    def n_outputs(self) -> int:
        """Number of outputs."""
        return int(self.C.shape[0])

    def __repr__(self) -> str:
        time = "continuous" if self.Ts is None else f"discrete, Ts = {self.Ts:g} s"
        return (
            f"LinearModel({self.mechanism or 'model'}: {self.n_states} states, "
            f"{self.n_inputs} inputs, {self.n_outputs} outputs, {time})"
        )

    # ------------------------------------------------------------------ conversions
    def discretize(self, Ts: float) -> LinearModel:
        """The zero-order-hold discretisation of this continuous model with sample time ``Ts`` (s).

        ``A_d, B_d`` are those of :func:`flexlink.dynamics.discretize.zoh_discretize`; the offset is
        integrated over the sample in the same way.
        """
        if self.Ts is not None:
            raise ParameterError(f"the model is already discrete (Ts = {self.Ts:g} s)")
        A_d, B_d = zoh_discretize(self.A, self.B, Ts)
        offset = np.zeros(self.n_states)
        if np.any(self.offset != 0.0):
            offset = zoh_discretize(self.A, self.offset[:, None], Ts)[1][:, 0]
        return LinearModel(
            A=A_d, B=B_d, C=self.C, D=self.D, Ts=float(Ts),
            state_names=self.state_names, input_names=self.input_names,
            output_names=self.output_names, q=self.q, x0=self.x0, tau0=self.tau0,
            state_units=self.state_units, input_units=self.input_units,
            output_units=self.output_units, offset=offset, mechanism=self.mechanism,
        )  # fmt: skip

    def to_statespace(self) -> Any:
        """The model as a ``control.StateSpace`` with named states, inputs and outputs.

        Continuous models get ``dt = 0``, discrete ones ``dt = Ts``. The system is named after
        the mechanism.

        Returns
        -------
        control.StateSpace

        Raises
        ------
        ImportError
            python-control is not installed (``pip install "flexlink[control]"``).
        """
        try:
            import control
        except ImportError as exc:
            raise ImportError(
                "to_statespace needs python-control: pip install 'flexlink[control]'"
            ) from exc
        return control.StateSpace(
            self.A, self.B, self.C, self.D, 0 if self.Ts is None else self.Ts,
            states=list(self.state_names), inputs=list(self.input_names),
            outputs=list(self.output_names), name=self.mechanism or None,
        )  # fmt: skip

    # ------------------------------------------------------------------ files
    def to_npz(self, path: str | os.PathLike[str]) -> Path:
        """Write the model to the ``.npz`` file ``path`` atomically (layout: module docstring).

        The file is written to a temporary file in the same directory and moved into place, so
        ``path`` is either the complete new file or untouched. The name is used as given (NumPy
        would otherwise append ``.npz``).

        Returns
        -------
        pathlib.Path
            The path written.
        """
        target = Path(path)
        payload: dict[str, np.ndarray] = {k: np.asarray(getattr(self, k)) for k in _ARRAYS}
        payload["Ts"] = np.array(np.nan if self.Ts is None else self.Ts)
        for key in _NAMES:
            payload[key] = np.array(getattr(self, key), dtype=str).reshape(-1)
        payload["mechanism"] = np.array(self.mechanism)
        payload["format"] = np.array(NPZ_FORMAT)
        with atomic_path(target) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **payload)
            fh.flush()
            os.fsync(fh.fileno())
        return target

    @classmethod
    def from_npz(cls, path: str | os.PathLike[str]) -> LinearModel:
        """Load a model written by :meth:`to_npz`.

        Raises
        ------
        ConfigurationError
            The file is missing, not an ``.npz`` archive, or not a flexlink linear model.
        """
        path = Path(path)
        if not path.is_file():
            raise ConfigurationError(f"linear model file {path} does not exist")
        try:
            with np.load(path, allow_pickle=False) as data:
                content = {k: data[k] for k in data.files}
        except (OSError, ValueError) as exc:
            raise ConfigurationError(f"{path}: not a readable .npz file ({exc})") from None
        if str(content.get("format", "")) != NPZ_FORMAT:
            raise ConfigurationError(f"{path}: not a flexlink linear model (format {NPZ_FORMAT})")
        missing = [k for k in (*_ARRAYS, *_NAMES, "Ts") if k not in content]
        if missing:
            raise ConfigurationError(f"{path}: missing array(s) {', '.join(missing)}")
        ts = float(content["Ts"])
        kwargs: dict[str, Any] = {k: content[k] for k in _ARRAYS}
        kwargs.update({k: tuple(str(s) for s in content[k]) for k in _NAMES})
        try:
            return cls(
                Ts=None if np.isnan(ts) else ts,
                mechanism=str(content.get("mechanism", "")),
                **kwargs,
            )
        except ParameterError as exc:
            raise ConfigurationError(f"{path}: {exc}") from None


# ---------------------------------------------------------------------------------- factory
def default_outputs(model: ERLSModel) -> tuple[str, ...]:
    """Default outputs: the crank angles, every link's mid-span deflection, the end-effector's."""
    q = tuple(f"q{j + 1}" for j in range(model.n_q))
    mids = tuple(f"{link.name}_mid_transverse" for link in model.mechanism.links)
    return q + mids + ("end_effector_x", "end_effector_y")


def _state_units(model: ERLSModel) -> tuple[str, ...]:
    kinds = model.dofs.kind[model.dofs.free]
    u = tuple("rad" if k == KIND_ROT else "m" for k in kinds)
    q = ("rad",) * model.n_q
    return u + q + tuple(f"{unit}/s" for unit in u + q)


def _output_row(model: ERLSModel, name: str, q: np.ndarray) -> tuple[np.ndarray, str]:
    """Row of ``C`` (over the whole state) and unit of a named output."""
    names = model.state_names
    units = _state_units(model)
    row = np.zeros(model.n_x)
    if name in names:
        i = names.index(name)
        row[i] = 1.0
        return row, units[i]
    try:
        row[: model.n_u] = model.output_row(name, q)
    except ParameterError:
        raise ParameterError(
            f"unknown output {name!r}; valid: a state name ({names[0]}..{names[model.n_u - 1]}, "
            f"q1.., u1_dot.., q1_dot..), a nodal label such as {model.dofs.free_labels[0]}, "
            f"or an observable: {', '.join(model.observables)}"
        ) from None
    if name in model.dofs.free_labels:
        return row, units[model.dofs.free_index(name)]
    return row, "m"


def linearize_model(
    model: ERLSModel,
    q: np.ndarray | Sequence[float],
    outputs: Sequence[str] | None = None,
    Ts: float | None = None,
) -> LinearModel:
    """Linearise ``model`` at rest, undeformed, at the crank angles ``q`` (rad), with zero torque.

    Parameters
    ----------
    model : ERLSModel
        The nonlinear model.
    q : array_like
        Crank angles of the operating point in rad (absolute, from +x, counter-clockwise).
    outputs : sequence of str, optional
        Output names: any state name (``q1``, ``u7``, ``q2_dot`` …), an elastic coordinate's
        label (``C.x``) or an observable of the model (:attr:`ERLSModel.observables`).
        Default: :func:`default_outputs`.
    Ts : float, optional
        Sample time in s for a zero-order-hold discrete model; ``None`` (default) for the exact
        continuous-time Jacobians.

    Returns
    -------
    LinearModel

    Raises
    ------
    ParameterError, KinematicsError
        Unknown output names, a wrong number of angles, ``Ts <= 0``, or a configuration where
        the loop cannot close or that is singular.
    """
    x0 = model.state(q)
    q_arr = model.split(x0)[1].copy()
    tau0 = np.zeros(model.n_q)
    A, B = model.linearize(x0, tau0)
    offset = model.rhs(x0, tau0)
    names = default_outputs(model) if outputs is None else tuple(outputs)
    if not names:
        raise ParameterError("outputs must name at least one output")
    rows, units = zip(*(_output_row(model, name, q_arr) for name in names), strict=True)
    lin = LinearModel(
        A=A, B=B, C=np.vstack(rows), D=np.zeros((len(names), model.n_q)), Ts=None,
        state_names=model.state_names, input_names=tuple(f"tau{j + 1}" for j in range(model.n_q)),
        output_names=names, q=q_arr, x0=x0, tau0=tau0, state_units=_state_units(model),
        input_units=("N m",) * model.n_q, output_units=tuple(units), offset=offset,
        mechanism=model.mechanism.name,
    )  # fmt: skip
    return lin if Ts is None else lin.discretize(Ts)
