"""The error-controlled ROS34PW2 W-method: its coefficients, and accuracy on 2, 4 and 8 elements.

References are computed in the tests: the same integrator at tight tolerances (checked against
fixed-step ROS2 at 1.25 µs, which is converged on the damped 2-element mesh). Runs from rest
under constant torques; the error is the largest deviation over the run of the crank angles and
of the end-effector (ERLS position plus its elastic displacement).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from flexlink.dynamics import ERLSModel
from flexlink.mechanisms import five_bar
from flexlink.params import load_parameter_set
from flexlink.results.timeseries import erls_end_effector
from flexlink.simulation import kernels_cached, simulate, warm_up
from flexlink.simulation.rosw import TABLEAU, transformed_coefficients

Q0 = np.radians([161.35, 18.65])
TAU = np.array([0.05, -0.03])
TIGHT = {"rtol": 1e-8, "atol": 1e-11}


def _model(elements: int, damped: bool = True) -> ERLSModel:
    params = load_parameter_set("paper-5r")
    return ERLSModel(five_bar(params if damped else params.without_damping(), elements))


def _end_effector(model: ERLSModel, x: np.ndarray) -> np.ndarray:
    u, q, _, _ = model.split(x)
    elastic = [model.output_row(f"end_effector_{a}", q) @ u for a in "xy"]
    return erls_end_effector(model, q) + np.array(elastic)


def _errors(model: ERLSModel, run, ref) -> tuple[float, float]:
    """Largest crank-angle error (deg) and end-effector error (m) over the samples."""
    n = model.n_u
    dq = np.degrees(np.abs(run.x[:, n : n + 2] - ref.x[:, n : n + 2]).max())
    de = max(
        np.linalg.norm(_end_effector(model, a) - _end_effector(model, b))
        for a, b in zip(run.x[::4], ref.x[::4], strict=True)
    )
    return float(dq), float(de)


def _run(model: ERLSModel, duration: float, **kw):
    result = simulate(model, model.state(Q0), TAU, duration, track_energy=False, **kw)
    assert result.completed
    return result


# ------------------------------------------------------------------------ the coefficients
def _step(f, jac, y, h, coeffs):
    """One step in the transformed form, with any Jacobian approximation ``jac``."""
    a, c, m, e = coeffs
    g = TABLEAU["gamma"]
    w = np.eye(y.size) / (h * g) - jac
    stages = []
    for i in range(m.size):
        yi = y + sum(a[i, j] * stages[j] for j in range(i))
        rhs = f(yi) + sum(c[i, j] / h * stages[j] for j in range(i))
        stages.append(np.linalg.solve(w, rhs))
    y_new = y + sum(m[i] * stages[i] for i in range(m.size))
    return y_new, y_new - sum(e[i] * stages[i] for i in range(m.size))


@pytest.mark.parametrize("jacobian", ["exact", "zero", "wrong"])
def test_third_order_with_any_jacobian_and_second_order_embedded(jacobian: str) -> None:
    """A W-method keeps its order whatever the Jacobian: exact, zero (an explicit method) or
    a wrong one; the embedded solution is second order."""
    coeffs = transformed_coefficients(TABLEAU)

    def f(y: np.ndarray) -> np.ndarray:  # a nonlinear oscillator
        return np.array([y[1], -np.sin(y[0]) - 0.1 * y[1] * y[0] ** 2])

    def jac(y: np.ndarray) -> np.ndarray:
        exact = np.array([[0.0, 1.0], [-np.cos(y[0]) - 0.2 * y[1] * y[0], -0.1 * y[0] ** 2]])
        return {"exact": exact, "zero": 0 * exact, "wrong": np.array([[0.3, -1.0], [2.0, 0.5]])}[
            jacobian
        ]

    y0 = np.array([1.0, 0.2])

    def solve(n: int) -> np.ndarray:
        y = y0
        for _ in range(n):
            y, _ = _step(f, jac(y), y, 1.0 / n, coeffs)
        return y

    ref = solve(4096)
    e = [np.abs(solve(n) - ref).max() for n in (8, 16, 32)]
    assert e[0] / e[1] > 6.5 and e[1] / e[2] > 7.0  # order 3: 8× per halving
    # embedded, local error of one step: order 2 + 1 = 3 (ratio 8), main: 4 (ratio 16)
    loc, loc_hat = [], []
    for h in (0.1, 0.05, 0.025):
        y1, y1_hat = _step(f, jac(y0), y0, h, coeffs)
        fine = y0
        for _ in range(64):
            fine, _ = _step(f, jac(fine), fine, h / 64, coeffs)
        loc.append(np.abs(y1 - fine).max())
        loc_hat.append(np.abs(y1_hat - fine).max())
    assert loc_hat[0] / loc_hat[1] > 6.0 and loc_hat[1] / loc_hat[2] > 7.0
    assert loc[1] / loc[2] > 12.0


def test_main_method_is_l_stable_and_embedded_is_not() -> None:
    """``R(∞) = 0`` for the solution (stiff modes are damped); ``R̂(∞) ≈ −0.48`` for the embedded
    one, which is why the integrator filters its error estimate."""
    s = TABLEAU["b"].size
    beta = TABLEAU["alpha"] + TABLEAU["gamma_offdiag"] + TABLEAU["gamma"] * np.eye(s)
    r_inf = 1.0 - TABLEAU["b"] @ np.linalg.solve(beta, np.ones(s))
    r_hat_inf = 1.0 - TABLEAU["b_hat"] @ np.linalg.solve(beta, np.ones(s))
    assert abs(r_inf) < 1e-12
    assert r_hat_inf == pytest.approx(-0.478, abs=1e-3)


# ------------------------------------------------------------------------ accuracy on the mesh
def test_tight_reference_agrees_with_a_converged_fixed_step_run() -> None:
    model = _model(2)
    ref = _run(model, 0.05, **TIGHT)
    fixed = _run(model, 0.05, method="ros2", step_s=1.25e-6)
    dq, de = _errors(model, ref, fixed)
    assert dq < 2e-5 and de < 5e-9


def _check_default_accuracy(elements: int, damped: bool, duration: float) -> None:
    model = _model(elements, damped)
    ref = _run(model, duration, **TIGHT)
    dq, de = _errors(model, _run(model, duration), ref)
    assert dq < 2e-3, f"crank angles off by {dq:.2e} deg"
    assert de < 5e-6, f"end-effector off by {de * 1e6:.2f} µm"


@pytest.mark.parametrize("elements", [2, 4])
def test_default_tolerances_meet_the_accuracy_target_damped(elements: int) -> None:
    _check_default_accuracy(elements, True, 0.12)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("elements", "damped"), [(8, True), (2, False), (4, False), (8, False)]
)  # fmt: skip
def test_default_tolerances_meet_the_accuracy_target(elements: int, damped: bool) -> None:
    _check_default_accuracy(elements, damped, 0.12)


def _sine_torque(t: float) -> np.ndarray:
    s = 0.02 * np.sin(2.0 * np.pi * 2.0 * t)
    return np.array([s, -s])


@pytest.mark.slow
def test_default_tolerances_meet_the_accuracy_target_along_slow_torques() -> None:
    """A 2 Hz sine held over 1 ms samples: long steps, and cranks that move between Jacobians."""
    model = _model(8)
    x0 = model.state(Q0)
    run = simulate(model, x0, _sine_torque, 0.2, track_energy=False)
    ref = simulate(model, x0, _sine_torque, 0.2, track_energy=False, **TIGHT)
    dq, de = _errors(model, run, ref)
    assert dq < 2e-3, f"crank angles off by {dq:.2e} deg"
    assert de < 5e-6, f"end-effector off by {de * 1e6:.2f} µm"


@pytest.mark.parametrize("elements", [2, 4, 8])
def test_error_falls_with_the_tolerance_on_every_mesh(elements: int) -> None:
    model = _model(elements)
    ref = _run(model, 0.04, **TIGHT)
    errs = [_errors(model, _run(model, 0.04, rtol=r, atol=a), ref)[0]
            for r, a in ((1e-3, 1e-6), (1e-4, 1e-7), (1e-5, 1e-8))]  # fmt: skip
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 1e-4


def test_output_period_does_not_change_the_answer() -> None:
    model = _model(2)
    coarse = _run(model, 0.04, sample_s=2e-3)
    fine = _run(model, 0.04, sample_s=2.5e-4)
    n = model.n_u
    assert np.degrees(np.abs(coarse.x[-1, n : n + 2] - fine.x[-1, n : n + 2]).max()) < 2e-4


@pytest.mark.slow
def test_open_loop_angles_converge_monotonically_with_the_mesh() -> None:
    """Crank angles at 2, 4 and 8 elements per link against 16 elements, all integrated at
    tolerances far below the mesh effect."""
    runs = {}
    for elements in (2, 4, 8, 16):
        model = _model(elements)
        runs[elements] = (model, _run(model, 0.1, rtol=1e-6, atol=1e-9))
    m16, r16 = runs[16]
    errs = []
    for elements in (2, 4, 8):
        model, run = runs[elements]
        n = model.n_u
        errs.append(np.abs(run.x[:, n : n + 2] - r16.x[:, m16.n_u : m16.n_u + 2]).max())
    assert errs[0] > errs[1] > errs[2]


def test_warm_up_reports_what_it_did() -> None:
    report = warm_up()
    assert report.seconds >= 0.0 and isinstance(report.compiled, bool)
    again = warm_up()  # everything is loaded now: nothing to compile, no helper process
    assert not again.compiled and again.processes == 1
    assert kernels_cached() and kernels_cached(energy=False)


def test_the_warm_up_helper_does_its_phases_in_step() -> None:
    warm_up()  # its kernels are on disk, so the helper only loads them
    code = "from flexlink.simulation.warmup import helper_main; helper_main()"
    done = subprocess.run(
        [sys.executable, "-c", code], input="go\n", capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["1", "2", "done"]
    alone = subprocess.run(  # stdin closed before the second phase: it stops there
        [sys.executable, "-c", code], input="", capture_output=True, text=True, timeout=600
    )
    assert alone.returncode == 0 and alone.stdout.split() == ["1"], alone.stderr
