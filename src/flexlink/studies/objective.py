"""Objective expressions of a tuning: metrics aggregated over the runs of a trial.

An objective is an arithmetic expression (``+ - * /``, ``**``, numbers, parentheses) of scalar
metric names (as in the sweep index: ``cartesian_error_max_mm``, ``joint_error_max_deg_1`` …) and
of aggregates over the trial's runs: ``max``, ``min``, ``mean``, ``median``, ``p95``. A metric
name inside an aggregate is the array of its values over the runs; outside one, the trial must
have a single run. Examples: ``"cartesian_error_max_mm"``, ``"p95(cartesian_error_max_mm)"``,
``"max(joint_error_max_deg_1) + max(joint_error_max_deg_2) + 0.1 * mean(nis_mean)"``. Both joint
errors can be used: ``joint_error_max_deg_<joint>`` / ``joint_error_rms_deg_<joint>`` against the
planned joint trajectory, ``joint_tracking_error_max_deg_<joint>`` /
``joint_tracking_error_rms_deg_<joint>`` against the reference the cranks are given. The
expression is parsed once with :mod:`ast`; nothing else is evaluated.

The arithmetic is IEEE: a division by zero or an overflow gives an infinite value, an undefined
operation (``0 / 0``, a negative number to a fractional power) or a metric without a value
(null, or not a number) gives NaN; :meth:`Objective.evaluate` returns it and the tuning counts
the trial as failed with the reason (:func:`Objective.explain`). Only errors of the expression
itself (a metric the runs do not have, a bare metric over several runs) raise.
"""

from __future__ import annotations

import ast
import operator
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["AGGREGATES", "Objective"]

AGGREGATES: dict[str, Callable[[np.ndarray], np.floating]] = {
    "max": lambda v: np.float64(np.max(v)),
    "min": lambda v: np.float64(np.min(v)),
    "mean": lambda v: np.float64(np.mean(v)),
    "median": lambda v: np.float64(np.median(v)),
    "p95": lambda v: np.float64(np.percentile(v, 95)),
}
"""Aggregates over the runs of a trial."""

_BINARY = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
           ast.Div: operator.truediv, ast.Pow: operator.pow}  # fmt: skip


class Objective:
    """A parsed objective expression.

    Parameters
    ----------
    text
        The expression.

    Raises
    ------
    ValueError
        If it is not an expression of metric names, numbers and the aggregates.
    """

    def __init__(self, text: str) -> None:
        self.text = text
        try:
            self._tree = ast.parse(text, mode="eval").body
        except SyntaxError as exc:
            raise ValueError(f"not a valid expression ({exc.msg})") from None
        self.names = sorted(self._check(self._tree))

    def _check(self, node: ast.AST) -> set[str]:
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) \
                and not isinstance(node.value, bool):  # fmt: skip
            try:
                finite = np.isfinite(float(node.value))
            except OverflowError:
                finite = False
            if not finite:
                raise ValueError(f"the number {ast.unparse(node)[:40]} is not a finite float")
            return set()
        if isinstance(node, ast.Name):
            return {node.id}
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            return self._check(node.operand)
        if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
            return self._check(node.left) | self._check(node.right)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            if node.func.id not in AGGREGATES:
                raise ValueError(f"unknown function {node.func.id}(); use "
                                 f"{', '.join(AGGREGATES)}")  # fmt: skip
            if len(node.args) != 1 or node.keywords:
                raise ValueError(f"{node.func.id}() takes one argument")
            return self._check(node.args[0])
        raise ValueError(f"{ast.unparse(node)!r} is not allowed (metric names, numbers, "
                         f"+ - * / **, {', '.join(AGGREGATES)})")  # fmt: skip

    def evaluate(self, runs: Sequence[Mapping[str, Any]]) -> float:
        """The objective's value over the runs' scalar metrics.

        Raises
        ------
        ValueError
            If a metric is missing, or a bare metric is used over more than one run.
        """
        for name in self.names:
            if any(name not in r for r in runs):
                raise ValueError(f"objective {self.text!r}: no metric {name!r} in the runs")
        with np.errstate(all="ignore"):
            value = self._eval(self._tree, runs)
        array = np.atleast_1d(np.asarray(value, dtype=float))
        if array.size != 1:
            raise ValueError(f"objective {self.text!r} must aggregate over the {len(runs)} runs "
                             f"of a trial: use {', '.join(AGGREGATES)}(...)")  # fmt: skip
        return float(array[0])

    def explain(self, value: float) -> str:
        """Why ``value`` (not finite) is no objective value, in one line."""
        if np.isnan(value):
            cause = (
                "a metric without a value (null or not a number), or an undefined operation "
                "such as 0 / 0 or a negative number to a fractional power"
            )
        else:
            cause = "a division by zero or an overflow"
        return f"objective {self.text!r} is {value} ({cause})"

    def _eval(self, node: ast.AST, runs: Sequence[Mapping[str, Any]]) -> Any:
        if isinstance(node, ast.Constant):
            return np.float64(node.value)
        if isinstance(node, ast.Name):
            return np.array([_number(r[node.id]) for r in runs], dtype=float)
        if isinstance(node, ast.UnaryOp):
            value = self._eval(node.operand, runs)
            return -value if isinstance(node.op, ast.USub) else value
        if isinstance(node, ast.BinOp):
            return _BINARY[type(node.op)](self._eval(node.left, runs),
                                          self._eval(node.right, runs))  # fmt: skip
        assert isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
        return AGGREGATES[node.func.id](np.atleast_1d(self._eval(node.args[0], runs)))


def _number(value: Any) -> float:
    """A metric's value as a float: NaN for null, text or anything else that is no number."""
    if isinstance(value, (bool, int, float, np.number)):
        try:
            return float(value)
        except OverflowError:
            return float("inf") if value > 0 else float("-inf")
    return float("nan")
