"""The boundary between the closed-loop runner and the controller and estimator it drives.

What the runner records of a step's info record and of an estimator's update
(:class:`StepRecord`, :class:`EstimateRecord`), and :class:`Boundary`: the calls into a
user-supplied controller or estimator (its class defined outside flexlink), where whatever it
raises, and whatever it returns that its step protocol (:mod:`flexlink.control.protocol`,
:mod:`flexlink.estimation.protocol`) does not allow, becomes one
:class:`~flexlink.errors.UserCodeError` naming the object, the call and the simulated time, e.g.
``controller probe_ctrl:StepRaises raised RuntimeError in step at t = 0.012 s: boom``. The
checks are those of user code only: flexlink's own objects are called as they are.
"""

from __future__ import annotations

import reprlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from flexlink.errors import SimulationError, UserCodeError

__all__ = ["MAX_HORIZON", "Boundary", "EstimateRecord", "StepRecord"]

MAX_HORIZON = 2000
"""Most rows of reference preview a controller may ask for (2 s at 1 kHz): the preview is
tabulated 256 samples ahead, 256 × horizon rows at a time."""


@dataclass(frozen=True)
class EstimateRecord:
    """What the runner records of an estimator's update (NaN for what it does not give)."""

    x: np.ndarray
    innovation: np.ndarray
    nis: float = float("nan")
    trace_P: float = float("nan")

    @classmethod
    def of(cls, update: object, n_y: int) -> EstimateRecord | object:
        """The record of a flexlink estimator's ``update`` (the EKF's is taken as it is)."""
        if all(hasattr(update, f) for f in ("x", "innovation", "nis", "trace_P")):
            return update  # the EKF's own record
        x = getattr(update, "x", None)
        if x is None:
            raise SimulationError("the estimator's update returned no estimate x")
        innovation = getattr(update, "innovation", np.full(n_y, np.nan))
        return cls(np.array(x, dtype=float), np.array(innovation, dtype=float),  # copies
                   float(getattr(update, "nis", np.nan)),
                   float(getattr(update, "trace_P", np.nan)))  # fmt: skip


@dataclass(frozen=True)
class StepRecord:
    """What the runner records of a controller's info record (defaults when it has none)."""

    status: str = "n/a"
    iterations: int = 0
    solve_time_s: float = 0.0
    solver_time_s: float = float("nan")

    @classmethod
    def of(cls, info: object) -> StepRecord | object:
        """The record of a flexlink controller's info (the MPC's is taken as it is)."""
        if all(hasattr(info, f) for f in ("status", "iterations", "solve_time_s", "solver_time_s")):
            return info  # the MPC's own record: nothing to copy
        return cls(**{f: getattr(info, f) for f in cls.__dataclass_fields__ if hasattr(info, f)})


_SHORT = reprlib.Repr()
_SHORT.maxstring, _SHORT.maxother = 40, 60


def _short(value: object) -> str:
    """A one-line, shortened repr of what user code returned."""
    try:
        return " ".join(_SHORT.repr(value).split())
    except Exception:  # a repr that raises
        return f"a {type(value).__name__}"


@dataclass(frozen=True)
class Boundary:
    """Where the runner calls a controller or an estimator.

    One supplied by the user (its class defined outside flexlink) that raises, or returns what
    its protocol does not allow, fails the run as a :class:`~flexlink.errors.UserCodeError`
    naming it, the call and the simulated time; flexlink's own keep their errors (theirs are
    flexlink's bugs). Built-in objects pass through without a check beyond the runner's own.
    """

    role: str  # "controller" or "estimator"
    name: str  # "module:Class"
    user: bool

    @classmethod
    def of(cls, role: str, obj: object) -> Boundary:
        """The boundary of ``obj`` in ``role`` (``"controller"`` or ``"estimator"``)."""
        module = type(obj).__module__
        own = module == "flexlink" or module.startswith("flexlink.")
        return cls(role, f"{module}:{type(obj).__qualname__}", not own)

    def _at(self, t: float | None) -> str:
        return "" if t is None else f" at t = {t:.4g} s"

    def failed(self, call: str, exc: BaseException, t: float | None = None) -> UserCodeError:
        """The error of ``exc``, raised by the object's ``call``."""
        text = " ".join(str(exc).split()) or "(no message)"
        return UserCodeError(
            f"{self.role} {self.name} raised {type(exc).__name__} in {call}{self._at(t)}: {text}"
        )

    def invalid(self, call: str, got: str, valid: str, t: float | None = None) -> UserCodeError:
        """The error of a value ``got`` from ``call`` that is not ``valid``."""
        return UserCodeError(
            f"{self.role} {self.name} returned {got} from {call}{self._at(t)}, not {valid}"
        )

    def call(self, call: str, fn: Callable, *args: object, t: float | None = None) -> object:
        """``fn(*args)``; for user code, what it raises as :meth:`failed`."""
        try:
            return fn(*args)
        except (Exception, SystemExit) as exc:
            if not self.user:
                raise
            raise self.failed(call, exc, t) from exc

    def follows(self, protocol: type) -> Callable[[object], bool]:
        """``isinstance(obj, protocol)``, reading the object's attributes as user code."""
        return lambda obj: bool(self.call("an attribute lookup", isinstance, obj, protocol))

    def horizon(self, controller: object) -> int:
        """The controller's preview rows, checked: an integer from 1 to :data:`MAX_HORIZON`."""
        h = self.call("horizon", getattr, controller, "horizon")
        integral = isinstance(h, (int, np.integer)) and not isinstance(h, bool)
        if self.user and not (integral and 1 <= h <= MAX_HORIZON):
            raise UserCodeError(
                f"{self.role} {self.name} has horizon {_short(h)}, not an integer from 1 to "
                f"{MAX_HORIZON} (the rows of the reference preview each step needs)"
            )
        return int(h)

    def torque(self, out: object, t: float, n_q: int, n_sub: int) -> tuple[np.ndarray, object]:
        """A user controller's ``step`` result as its torques, ``(rows, n_q)`` floats (a copy),
        and its info record."""
        valid = f"{n_q} finite torques" + (f" (or {n_sub} rows of them)" if n_sub > 1 else "")
        if not isinstance(out, (tuple, list)) or len(out) != 2:
            raise self.invalid("step", _short(out), "a pair (torque, info)", t)
        w, info = out
        try:
            arr = np.asarray(w)
        except Exception:  # a ragged list, an object whose __array__ fails
            raise self.invalid("step", f"the torque {_short(w)}", valid, t) from None
        rows = arr.shape[0] if arr.ndim == 2 else 1
        if (
            arr.dtype.kind not in "iuf"
            or arr.ndim > 2
            or arr.size != rows * n_q
            or rows not in (1, n_sub)
            or not np.isfinite(arr).all()
        ):
            raise self.invalid("step", f"the torque {_short(w)}", valid, t)
        return np.array(arr, dtype=float).reshape(rows, n_q), self.info(info, t)

    def info(self, info: object, t: float) -> StepRecord:
        """A user controller's info record, its fields converted (defaults where missing)."""
        if info is None:
            return StepRecord()
        try:
            record = StepRecord(
                status=str(getattr(info, "status", "n/a")),
                iterations=int(getattr(info, "iterations", 0)),
                solve_time_s=float(getattr(info, "solve_time_s", 0.0)),
                solver_time_s=float(getattr(info, "solver_time_s", np.nan)),
            )
        except Exception as exc:
            raise self.invalid(
                "step", f"the info record {_short(info)} ({exc})",
                "one with a text status, integer iterations and times in s", t,
            ) from None  # fmt: skip
        if not (np.isfinite(record.solve_time_s) and record.solve_time_s >= 0.0):
            raise self.invalid(
                "step", f"solve_time_s = {record.solve_time_s!r}", "a time >= 0 in s", t
            )
        return record

    def estimate(self, update: object, t: float, n_x: int, n_y: int) -> EstimateRecord:
        """A user estimator's ``update`` record, checked: ``x`` finite, shape ``(n_x,)``; the
        innovation ``(n_y,)`` (NaN allowed), ``nis`` and ``trace_P`` real numbers."""
        x = self.call("update", getattr, update, "x", None, t=t)
        try:
            arr = np.asarray(x) if isinstance(x, (np.ndarray, list, tuple)) else np.asarray([])
        except Exception:  # a ragged list, an object whose __array__ fails
            arr = np.asarray([])
        if arr.dtype.kind not in "iuf" or arr.shape != (n_x,) or not np.isfinite(arr).all():
            what = "a record without an estimate x" if x is None else f"the estimate x {_short(x)}"
            raise self.invalid("update", what, f"a record whose x holds {n_x} finite values", t)
        innovation = self.call("update", getattr, update, "innovation", None, t=t)
        try:
            record = EstimateRecord(
                np.array(arr, dtype=float),
                np.full(n_y, np.nan) if innovation is None else np.array(innovation, float),
                float(self.call("update", getattr, update, "nis", np.nan, t=t)),
                float(self.call("update", getattr, update, "trace_P", np.nan, t=t)),
            )
        except UserCodeError:
            raise
        except Exception as exc:
            raise self.invalid(
                "update", f"a record with {exc}", "real innovation, nis and trace_P", t
            ) from None
        if record.innovation.shape != (n_y,) or np.isinf(record.innovation).any():
            raise self.invalid(
                "update", f"the innovation {_short(innovation)}",
                f"{n_y} values (one per measurement; NaN allowed)", t,
            )  # fmt: skip
        return record

    def count(self, obj: object, attribute: str) -> int:
        """The integer ``obj.attribute`` (0 if it has none), e.g. a controller's failures."""
        value = self.call(attribute, getattr, obj, attribute, 0)
        try:
            return int(value)
        except Exception:
            if not self.user:
                raise
            raise self.invalid(attribute, _short(value), "an integer", None) from None
