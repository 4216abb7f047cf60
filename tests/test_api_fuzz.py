"""Property-based tests of the Python API and of the user-code boundary: hostile arguments to
:func:`flexlink.run` and :meth:`Experiment.load`, and controllers and estimators returning
random values, fail only with the project's errors (:class:`UserCodeError` for user code).

``FLEXLINK_FUZZ_SCALE=20 pytest tests/test_api_fuzz.py`` runs 20 times more examples.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import flexlink
from flexlink import Experiment
from flexlink.errors import FlexlinkError, UserCodeError

_SCALE = float(os.environ.get("FLEXLINK_FUZZ_SCALE", "1"))
FEW = settings(
    max_examples=int(20 * _SCALE), deadline=None, suppress_health_check=list(HealthCheck)
)
DURATION_S = 0.004  # four samples at 1 kHz

_scalars = st.one_of(
    st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=8),
    st.binary(max_size=8), st.complex_numbers(),
)  # fmt: skip
_values = st.recursive(
    _scalars,
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner),
    max_leaves=8,
)
_keys = st.one_of(
    st.sampled_from(["seed", "plant.mass_factor", "sensors.gauge_noise_m", "controller.Hp",
                     "estimator.initial_std_q_rad", "controller.terminal_factor",
                     "controller.input_filter_Hz", "trajectory.k_jerk", "plant", "a..b", ""]),
    st.text(max_size=12),
    st.integers(),
)  # fmt: skip


def _one_line(exc: FlexlinkError) -> None:
    message = str(exc)
    assert message.strip() and len(message.splitlines()) == 1, repr(message)


@pytest.fixture(scope="module")
def paper() -> Experiment:
    return Experiment.load("paper")


@FEW
@given(source=st.one_of(_scalars, st.lists(_scalars, max_size=2), st.text(min_size=200)))
def test_run_with_any_source_raises_the_projects_error(source: Any) -> None:
    with pytest.raises(FlexlinkError) as info:
        flexlink.run(source, duration=DURATION_S)
    _one_line(info.value)


@FEW
@given(
    overrides=st.one_of(
        st.dictionaries(_keys, _values, max_size=3),
        st.lists(st.tuples(_keys, _values), max_size=2),
        _scalars,
    )
)
def test_load_with_hostile_overrides_raises_the_projects_error(overrides: Any) -> None:
    try:
        Experiment.load("paper", overrides)
    except FlexlinkError as exc:
        _one_line(exc)


@FEW
@given(duration=st.one_of(_scalars, st.floats(-1.0, 1e-3)), progress=_scalars)
def test_run_arguments_are_checked(paper: Experiment, duration: Any, progress: Any) -> None:
    try:
        paper.run(duration=duration, progress=progress)
    except FlexlinkError as exc:
        _one_line(exc)


# ---------------------------------------------------------------------------- user code
class _Returns:
    """A controller returning ``value`` from its third step on, zero torques before."""

    def __init__(self, value: Any, horizon: Any = 1) -> None:
        self.value, self.horizon, self.k = value, horizon, 0

    def reset(self, x0: np.ndarray, w0: np.ndarray) -> None:
        self.k = 0

    def step(self, x_hat: np.ndarray, reference: np.ndarray) -> Any:
        self.k += 1
        return self.value if self.k > 2 else (np.zeros(2), None)


_arrays = hnp.arrays(
    dtype=st.sampled_from([np.float64, np.float32, np.int64, np.bool_, np.complex128, "U3",
                           object]),
    shape=hnp.array_shapes(min_dims=0, max_dims=3, max_side=3),
    elements=None,
)  # fmt: skip
_torques = st.one_of(
    _arrays, _values, st.lists(st.floats(), min_size=2, max_size=2),
    hnp.arrays(np.float64, 2, elements=st.floats(allow_nan=True, allow_infinity=True)),
)  # fmt: skip
_info = st.one_of(st.none(), _scalars, st.builds(lambda v: type("Info", (), {"status": v,
                  "iterations": v, "solve_time_s": v})(), _scalars))  # fmt: skip


def _valid_torque(w: Any) -> bool:
    arr = np.asarray(w) if isinstance(w, (np.ndarray, list)) else None
    return (
        arr is not None
        and arr.dtype.kind in "iuf"
        and arr.size == 2
        and arr.ndim in (1, 2)
        and bool(np.isfinite(arr).all())
    )


@FEW
@given(value=st.one_of(st.tuples(_torques, _info), _torques, _scalars))
def test_a_controllers_bad_return_values_are_user_code_errors(paper: Experiment, value) -> None:
    try:
        run = paper.run(duration=DURATION_S, controller=_Returns(value))
    except UserCodeError as exc:
        _one_line(exc)
        assert str(exc).startswith(f"controller {__name__}:_Returns ")
        return
    assert isinstance(value, tuple) and _valid_torque(value[0]), value  # only a good torque runs
    assert run.metrics["status"] in ("complete", "incomplete")  # a large one may diverge


@FEW
@given(
    horizon=st.one_of(_scalars, st.integers(-3, 0), st.integers(2001, 10**9)).filter(
        lambda h: isinstance(h, bool) or not isinstance(h, int) or not 1 <= h <= 2000
    )
)
def test_a_bad_horizon_is_a_user_code_error(paper: Experiment, horizon: Any) -> None:
    with pytest.raises(UserCodeError, match="has horizon"):
        paper.run(duration=DURATION_S, controller=_Returns((np.zeros(2), None), horizon))


class _Estimates:
    """An estimator whose update returns a record with ``x`` (and more) from its third call."""

    def __init__(self, record: dict[str, Any]) -> None:
        self.record, self.k = record, 0

    def reset(self, x0: np.ndarray) -> None:
        self.x0 = np.array(x0, dtype=float)

    def update(self, y: np.ndarray) -> Any:
        self.k += 1
        fields = {"x": self.x0} if self.k <= 2 else self.record
        return type("Update", (), fields)()

    def predict(self, w: np.ndarray) -> None:
        pass


@FEW
@given(
    record=st.fixed_dictionaries(
        {"x": st.one_of(_arrays, _values, hnp.arrays(np.float64, 52))},
        optional={"innovation": st.one_of(_arrays, _values), "nis": _scalars,
                  "trace_P": _scalars},
    )
)  # fmt: skip
def test_an_estimators_bad_records_are_user_code_errors(paper: Experiment, record) -> None:
    try:
        run = paper.run(duration=DURATION_S, estimator=_Estimates(record))
    except UserCodeError as exc:
        _one_line(exc)
        assert str(exc).startswith(f"estimator {__name__}:_Estimates ")
        return
    assert run.metrics["status"] in ("complete", "incomplete")
