"""MPC (velocity form, dense QP), QP wrappers and ZOH discretisation against independent oracles."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from flexlink.control import (
    MPC,
    DenseQP,
    ModelBasedController,
    MPCSettings,
    PredictiveController,
    zoh_discretize,
)
from flexlink.control.mpc import planned_increment_map
from flexlink.control.riccati import riccati_doubling, riccati_iteration
from flexlink.errors import ConfigurationError, FlexlinkError, ParameterError

# ----------------------------------------------------------------------------- helpers


def random_plant(rng: np.random.Generator, nx: int = 6, nu: int = 2, nz: int = 3):
    """A random, mildly stable discrete plant (spectral radius 0.95)."""
    A = rng.standard_normal((nx, nx))
    A *= 0.95 / max(abs(np.linalg.eigvals(A)))
    B = rng.standard_normal((nx, nu))
    C = rng.standard_normal((nz, nx))
    return A, B, C


def simulated_prediction(A, B, C, x_prev, w_prev, d, Hp, Hc):
    """Oracle: ``Z = Z0 + Φ ΔU`` by literally simulating ``x+ = A x + B w + d`` over the horizon.

    ``x(k) = A x(k-1) + B w(k-1) + d`` with a constant unknown offset ``d``; the velocity-form
    model must predict this affine plant exactly. Returns ``(Z0, Φ)`` and ``x(k)``.
    """
    nu = B.shape[1]
    x_k = A @ x_prev + B @ w_prev + d

    def predict(dU: np.ndarray) -> np.ndarray:
        x, w, out = x_k.copy(), w_prev.copy(), []
        for i in range(Hp):
            if i < Hc:
                w = w + dU[i * nu : (i + 1) * nu]
            x = A @ x + B @ w + d
            out.append(C @ x)
        return np.concatenate(out)

    Z0 = predict(np.zeros(Hc * nu))
    Phi = np.column_stack([predict(e) - Z0 for e in np.eye(Hc * nu)])
    return Z0, Phi, x_k


def closed_form_du(Z0, Phi, q, r, Hp, Hc, ref):
    """ΔU* = (ΦᵀQΦ + R)⁻¹ Φᵀ Q (R_s − Z0), with Z0 = F x_a the free response."""
    Q = np.diag(np.tile(q, Hp))
    R = np.diag(np.tile(r, Hc))
    return np.linalg.solve(Phi.T @ Q @ Phi + R, Phi.T @ Q @ (ref.reshape(-1) - Z0))


@pytest.fixture
def problem():
    rng = np.random.default_rng(1234)
    A, B, C = random_plant(rng)
    Hp, Hc = 7, 4
    q = np.array([10.0, 3.0, 1.0])
    r = np.array([0.5, 0.2])
    x_prev = rng.standard_normal(6)
    w_prev = rng.standard_normal(2) * 0.1
    d = rng.standard_normal(6) * 0.05
    ref = rng.standard_normal((Hp, 3))
    Z0, Phi, x_k = simulated_prediction(A, B, C, x_prev, w_prev, d, Hp, Hc)
    dU = closed_form_du(Z0, Phi, q, r, Hp, Hc, ref)
    return dict(A=A, B=B, C=C, Hp=Hp, Hc=Hc, q=q, r=r, x_prev=x_prev, w_prev=w_prev, x_k=x_k,
                ref=ref, Z0=Z0, Phi=Phi, dU=dU)  # fmt: skip


def make_mpc(p, **kw) -> MPC:
    s = MPCSettings(Ts=0.01, Hp=p["Hp"], Hc=p["Hc"], output_weights=tuple(p["q"]),
                    input_weights=tuple(p["r"]), **kw)  # fmt: skip
    mpc = MPC(s, p["A"], p["B"], p["C"])
    mpc.reset(p["w_prev"], x_prev=p["x_prev"])
    return mpc


# ----------------------------------------------------------------------------- unconstrained


def test_unconstrained_mpc_equals_closed_form(problem):
    p = problem
    mpc = make_mpc(p)
    w, info = mpc.step(p["x_k"], p["ref"])
    assert info.status == "unconstrained" and not info.fallback_used
    np.testing.assert_allclose(w - p["w_prev"], p["dU"][:2], rtol=1e-10, atol=1e-12)
    Q = np.diag(np.tile(p["q"], p["Hp"]))
    H = p["Phi"].T @ Q @ p["Phi"] + np.diag(np.tile(p["r"], p["Hc"]))
    np.testing.assert_allclose(mpc.hessian, H, rtol=1e-10, atol=1e-12)
    # in the closed loop the MPC runs as a PredictiveController: the same first move
    model = SimpleNamespace(Ad=p["A"], Bd=p["B"], C_z=p["C"])
    loop_mpc = PredictiveController(mpc.settings, model)
    assert isinstance(loop_mpc, ModelBasedController) and loop_mpc.horizon == p["Hp"]
    loop_mpc.mpc.reset(p["w_prev"], x_prev=p["x_prev"])
    np.testing.assert_array_equal(loop_mpc.step(p["x_k"], p["ref"])[0], w)


@pytest.mark.parametrize("solver", ["daqp", "quadprog"])
def test_qp_with_inactive_bounds_equals_unconstrained(problem, solver):
    p = problem
    mpc = make_mpc(p, w_min=-1e6, w_max=1e6, w_rate_max=1e8, solver=solver)
    w, info = mpc.step(p["x_k"], p["ref"])
    assert info.status == "optimal" and info.solver == solver
    np.testing.assert_allclose(w - p["w_prev"], p["dU"][:2], rtol=1e-9, atol=1e-10)


@pytest.mark.parametrize("solver", ["daqp", "quadprog"])
def test_dense_qp_full_solution_matches_unconstrained(solver):
    rng = np.random.default_rng(7)
    M = rng.standard_normal((8, 8))
    H = M @ M.T + np.eye(8)
    f = rng.standard_normal(8)
    qp = DenseQP(8, 8, solver)
    qp.set_matrices(H, np.tril(np.ones((8, 8))))
    big = np.full(8, 1e9)
    res = qp.solve(f, -big, big, -big, big)
    assert res.success
    np.testing.assert_allclose(res.x, -np.linalg.solve(H, f), rtol=1e-10, atol=1e-12)


# ----------------------------------------------------------------------------- active bounds


def test_active_torque_bound_respected_and_matches_quadprog(problem):
    p = problem
    w_free = p["w_prev"] + p["dU"][:2]
    # put the upper bound of the input that wants to rise most half-way to its free optimum
    i = int(np.argmax(w_free - p["w_prev"]))
    assert w_free[i] > p["w_prev"][i]
    w_max = np.full(2, 1e3)
    w_max[i] = 0.5 * (p["w_prev"][i] + w_free[i])
    out = {}
    for solver in ("daqp", "quadprog"):
        mpc = make_mpc(p, w_min=-1e3, w_max=tuple(w_max), solver=solver)
        w, info = mpc.step(p["x_k"], p["ref"])
        assert info.status == "optimal"
        out[solver] = w
    w = out["daqp"]
    assert w[i] <= w_max[i] + 1e-12
    assert w[i] == pytest.approx(w_max[i], abs=1e-9)
    np.testing.assert_allclose(out["daqp"], out["quadprog"], rtol=0, atol=1e-9)


def test_active_rate_bound_respected_and_matches_quadprog(problem):
    p = problem
    Ts = 0.01
    step = np.abs(p["dU"][:2])
    rate = 0.01 * float(step.min()) / Ts  # far below the free increments: the bound is active
    out = {}
    for solver in ("daqp", "quadprog"):
        mpc = make_mpc(p, w_rate_max=rate, solver=solver)
        w, info = mpc.step(p["x_k"], p["ref"])
        assert info.status == "optimal"
        out[solver] = w
    dw = out["daqp"] - p["w_prev"]
    assert np.all(np.abs(dw) <= rate * Ts + 1e-12)
    assert np.max(np.abs(dw)) == pytest.approx(rate * Ts, abs=1e-9)
    np.testing.assert_allclose(out["daqp"], out["quadprog"], rtol=0, atol=1e-9)


def test_constrained_qp_kkt_conditions():
    """The daqp solution with bounds active satisfies the KKT conditions (quadprog agrees).

    The multipliers are recovered from the active constraints by non-negative least squares:
    the cost gradient must be a non-negative combination of the active constraints' inward
    normals. For a convex QP that certifies optimality; a feasible point that is not optimal
    leaves a residual.
    """
    import scipy.optimize

    rng = np.random.default_rng(3)
    n = 6
    M = rng.standard_normal((n, n))
    H = M @ M.T + np.eye(n)
    f = 5 * rng.standard_normal(n)
    A = np.tril(np.ones((n, n)))
    lb, ub = -np.full(n, 0.4), np.full(n, 0.4)
    bl, bu = -np.full(n, 0.7), np.full(n, 0.7)
    sols = {}
    for solver in ("daqp", "quadprog"):
        qp = DenseQP(n, n, solver)
        qp.set_matrices(H, A)
        res = qp.solve(f, lb, ub, bl, bu)
        assert res.success
        sols[solver] = res.x
    x = sols["daqp"]
    np.testing.assert_allclose(x, sols["quadprog"], atol=1e-9)
    eye = np.eye(n)
    # every constraint as g(x) = a·x - b <= 0, with its outward normal a
    normals = np.vstack([eye, -eye, A, -A])
    bounds = np.concatenate([ub, -lb, bu, -bl])

    def kkt_residual(point: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        slack = bounds - normals @ point
        assert np.all(slack >= -1e-9), "infeasible"
        active = slack < 1e-7
        gradient = H @ point + f
        # stationarity: gradient + Σ λ_i a_i = 0 with λ >= 0 on the active constraints
        lam, residual = scipy.optimize.nnls(-normals[active].T, gradient)
        return residual, lam, active

    residual, lam, active = kkt_residual(x)
    assert active.sum() >= 2, "the test needs active constraints to check multipliers"
    assert residual < 1e-8
    assert np.all(lam >= 0) and np.count_nonzero(lam > 1e-6) >= 2  # binding, not only touching
    # the check has teeth: the clipped unconstrained minimiser is feasible but not optimal
    y = np.clip(np.linalg.solve(H, -f), lb, ub)
    y *= min(1.0, 0.7 / np.max(np.abs(A @ y)))
    assert kkt_residual(y)[0] > 1e-3


# ----------------------------------------------------------------------------- terminal cost


def test_riccati_terminal_gives_infinite_horizon_lqr_move():
    """With the Riccati terminal cost the first move equals the LQR move of the augmented model."""
    Ts = 0.05
    Ad, Bd = zoh_discretize(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), Ts)
    C = np.array([[1.0, 0.0]])
    q, r = 100.0, 0.1
    s = MPCSettings(Ts=Ts, Hp=5, Hc=5, output_weights=q, input_weights=r, terminal="riccati")
    mpc = MPC(s, Ad, Bd, C)
    Aa = np.block([[Ad, np.zeros((2, 1))], [C @ Ad, np.eye(1)]])
    Ba = np.vstack([Bd, C @ Bd])
    Ca = np.array([[0.0, 0.0, 1.0]])
    P = scipy.linalg.solve_discrete_are(Aa, Ba, q * Ca.T @ Ca, np.array([[r]]))
    K = np.linalg.solve(r + Ba.T @ P @ Ba, Ba.T @ P @ Aa)
    x_prev, x_k, ref = np.array([0.2, -0.1]), np.array([0.19, -0.3]), 0.7
    mpc.reset(np.array([0.0]), x_prev=x_prev)
    w, _ = mpc.step(x_k, np.full((5, 1), ref))
    xa = np.r_[x_k - x_prev, C @ x_k - ref]
    np.testing.assert_allclose(w, -K @ xa, rtol=1e-8, atol=1e-10)


def test_riccati_terminal_tracks_a_ramp_only_with_the_planned_increment():
    """A unit mass following a constant-speed ramp, previewed over the horizon.

    The exact ramp costs nothing once the terminal cost asks for the plan's own increment at the
    end of the horizon, so the loop settles onto it; a terminal cost that asks the state to be
    at rest there (no map) pulls the mass off it.
    """
    Ts, Hp, speed = 0.01, 10, 0.5
    A, B, C = double_integrators(Ts, n=1)
    s = MPCSettings(Ts=Ts, Hp=Hp, Hc=3, output_weights=1e3, input_weights=1e-2,
                    terminal="riccati")  # fmt: skip
    T = planned_increment_map(0, 1, Hp, 1, Ts)
    lag = {}
    for name, reference_map in (("plan", T), ("at rest", None)):
        mpc = MPC(s)
        mpc.set_model(A, B, C, reference_map)
        x = np.array([0.0, speed])  # already moving with the ramp
        mpc.reset(np.zeros(1), x_prev=x - np.array([speed * Ts, 0.0]))
        for k in range(400):
            preview = speed * Ts * (k + 1 + np.arange(Hp))[:, None]
            w, _ = mpc.step(x, preview)
            x = A @ x + B @ w
        lag[name] = speed * Ts * 400 - x[0]
    assert abs(lag["plan"]) < 1e-9
    assert abs(lag["at rest"]) > 5e-4  # 1.2 mm off the ramp


def test_planned_increment_map_reads_the_last_three_reference_rows():
    T = planned_increment_map(n_u=2, n_q=1, Hp=4, n_z=2, Ts=0.1, n_extra=1)
    ref = np.array([[1.0, 9.0], [2.0, 9.0], [4.0, 9.0], [7.0, 9.0]])  # q rows 1, 2, 4, 7
    dx = T @ ref.reshape(-1)
    # x = [u1, u2, q, u1', u2', q', filter]: Δq = 7 − 4, Δq̇ = ((7 − 4) − (4 − 2)) / Ts
    np.testing.assert_allclose(dx, [0, 0, 3.0, 0, 0, 10.0, 0])
    with pytest.raises(ParameterError, match="Hp >= 3"):
        planned_increment_map(2, 1, 2, 2, 0.1)


def test_riccati_doubling_is_the_recursion_and_settles_on_the_riccati_equation():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(4, 4)) * 0.6
    B = rng.normal(size=(4, 2))
    Q, R = np.diag([1.0, 2.0, 0.5, 1.0]), np.diag([0.3, 0.7])
    for k in (0, 1, 3, 5):  # 2^k stages: the recursion run 2^k − 1 times from Q (one stage)
        np.testing.assert_allclose(
            riccati_doubling(A, B, Q, R, k),
            riccati_iteration(A, B, Q, R, Q, 2**k - 1, 0.0),
            rtol=1e-9,
        )
    exact = scipy.linalg.solve_discrete_are(A, B, Q, R)
    np.testing.assert_allclose(riccati_doubling(A, B, Q, R, 30, 1e-14), exact, rtol=1e-9)


def test_output_terminal_factor_scales_last_stage(problem):
    p = problem
    base = make_mpc(p)
    heavy = make_mpc(p, terminal="output", terminal_factor=10.0)
    q_last = np.tile(p["q"], p["Hp"])
    q_last[-3:] *= 10.0
    H = p["Phi"].T @ np.diag(q_last) @ p["Phi"] + np.diag(np.tile(p["r"], p["Hc"]))
    np.testing.assert_allclose(heavy.hessian, H, rtol=1e-10)
    assert not np.allclose(base.hessian, heavy.hessian)


# ----------------------------------------------------------------------------- closed loop


def double_integrators(Ts: float, n: int = 2):
    """``n`` unit masses on a line: state (positions, velocities), inputs forces."""
    Ac = np.block([[np.zeros((n, n)), np.eye(n)], [np.zeros((n, n)), np.zeros((n, n))]])
    Bc = np.vstack([np.zeros((n, n)), np.eye(n)])
    Ad, Bd = zoh_discretize(Ac, Bc, Ts)
    return Ad, Bd, np.hstack([np.eye(n), np.zeros((n, n))])


@pytest.mark.parametrize("terminal", ["none", "riccati"])
def test_closed_loop_tracks_step_with_bounds_and_disturbance(terminal):
    Ts = 0.01
    A, B, C = double_integrators(Ts)
    s = MPCSettings(Ts=Ts, Hp=30, Hc=5, output_weights=(1e3, 1e3), input_weights=1e-2,
                    w_min=-5.0, w_max=5.0, w_rate_max=500.0, terminal=terminal)  # fmt: skip
    mpc = MPC(s, A, B, C)
    mpc.reset()
    target = np.array([1.0, -0.5])
    disturbance = np.array([0.3, -0.2])  # constant force the model does not know
    x = np.zeros(4)
    w_prev = np.zeros(2)
    for _ in range(600):
        w, info = mpc.step(x, np.tile(target, (s.Hp, 1)))
        assert info.status == "optimal"
        assert np.all(np.abs(w) <= 5.0 + 1e-12)
        assert np.all(np.abs(w - w_prev) <= 500.0 * Ts + 1e-9)
        w_prev = w
        x = A @ x + B @ (w + disturbance)
    assert mpc.failures == 0
    np.testing.assert_allclose(C @ x, target, atol=1e-4)  # offset-free (embedded integrator)
    np.testing.assert_allclose(w, -disturbance, atol=1e-3)


def test_closed_loop_mass_spring_paper_horizon_needs_terminal_cost():
    """A lightly damped 20 Hz mass-spring at Ts = 1 ms with the paper's Hp = Hc = 5.

    With this input weight the 5 ms horizon is too short and the loop diverges; the
    Riccati terminal cost makes the same tuning track the step.
    """
    Ts, wn, zeta = 1e-3, 2 * np.pi * 20, 0.01
    Ac = np.array([[0.0, 1.0], [-(wn**2), -2 * zeta * wn]])
    Bc = np.array([[0.0], [1.0]])
    A, B = zoh_discretize(Ac, Bc, Ts)
    C = np.array([[1.0, 0.0]])
    final = {}
    for terminal in ("none", "riccati"):
        s = MPCSettings(Ts=Ts, output_weights=4e4, input_weights=1e-3, w_min=-1e12,
                        w_max=1e12, terminal=terminal)  # fmt: skip
        mpc = MPC(s, A, B, C)
        mpc.reset()
        x = np.zeros(2)
        for _ in range(1000):
            w, _ = mpc.step(x, np.full((5, 1), 0.01))
            x = A @ x + B @ w
        final[terminal] = x
    assert abs(final["none"][0]) > 1.0  # diverged
    assert abs(final["riccati"][0] - 0.01) < 1e-8 and abs(final["riccati"][1]) < 1e-6


# ----------------------------------------------------------------------------- fallback


def test_non_finite_estimate_applies_saturated_previous_input(problem):
    p = problem
    mpc = make_mpc(p, w_min=-1.0, w_max=1.0)
    w1, _ = mpc.step(p["x_k"], p["ref"])
    bad = p["x_k"].copy()
    bad[0] = np.nan
    w2, info = mpc.step(bad, p["ref"])
    assert info.fallback_used and info.status == "invalid_input"
    np.testing.assert_array_equal(w2, w1)
    assert mpc.failures == 1
    w3, info = mpc.step(p["x_k"], p["ref"])
    assert not info.fallback_used and np.all(np.isfinite(w3))
    mpc.reset(np.zeros(2))
    assert mpc.failures == 0


def test_solver_failure_falls_back_or_retries_with_quadprog(problem):
    p = problem
    tight = dict(w_min=-1.0, w_max=1.0, w_rate_max=0.01, max_iterations=1)
    mpc = make_mpc(p, retry_with_quadprog=False, **tight)
    w, info = mpc.step(p["x_k"], p["ref"])
    assert info.status == "failed" and info.fallback_used and mpc.failures == 1
    np.testing.assert_array_equal(w, p["w_prev"])

    mpc = make_mpc(p, retry_with_quadprog=True, **tight)
    w, info = mpc.step(p["x_k"], p["ref"])
    ref_mpc = make_mpc(p, solver="quadprog", **tight)
    w_ref, _ = ref_mpc.step(p["x_k"], p["ref"])
    assert info.solver == "quadprog" and not info.fallback_used and mpc.failures == 0
    np.testing.assert_allclose(w, w_ref, atol=1e-12)


def test_first_step_uses_zero_state_increment(problem):
    p = problem
    mpc = make_mpc(p)
    mpc.reset(p["w_prev"])  # no x_prev: Δx = 0 at the first step
    w, _ = mpc.step(p["x_k"], p["ref"])
    Z0, Phi, _ = simulated_prediction(p["A"], p["B"], p["C"], p["x_k"], p["w_prev"],
                                      p["x_k"] - p["A"] @ p["x_k"] - p["B"] @ p["w_prev"],
                                      p["Hp"], p["Hc"])  # fmt: skip
    dU = closed_form_du(Z0, Phi, p["q"], p["r"], p["Hp"], p["Hc"], p["ref"])
    np.testing.assert_allclose(w - p["w_prev"], dU[:2], rtol=1e-9, atol=1e-12)


def test_set_model_rebuilds_matrices(problem):
    p = problem
    mpc = make_mpc(p, w_min=-1e6, w_max=1e6)
    A2 = 0.9 * p["A"]
    mpc.set_model(A2, p["B"], p["C"])
    mpc.reset(p["w_prev"], x_prev=p["x_prev"])
    Z0, Phi, x_k = simulated_prediction(A2, p["B"], p["C"], p["x_prev"], p["w_prev"],
                                        np.zeros(6), p["Hp"], p["Hc"])  # fmt: skip
    w, info = mpc.step(x_k, p["ref"])
    dU = closed_form_du(Z0, Phi, p["q"], p["r"], p["Hp"], p["Hc"], p["ref"])
    assert info.status == "optimal"
    np.testing.assert_allclose(w - p["w_prev"], dU[:2], rtol=1e-9, atol=1e-10)
    with pytest.raises(ConfigurationError, match="dimensions changed"):
        mpc.set_model(p["A"], p["B"][:, :1], p["C"])


# ----------------------------------------------------------------------------- zoh


def test_zoh_double_integrator_analytic_and_scipy():
    Ts = 0.013
    Ad, Bd = zoh_discretize(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), Ts)
    np.testing.assert_allclose(Ad, [[1.0, Ts], [0.0, 1.0]], atol=1e-15)
    np.testing.assert_allclose(Bd, [[Ts**2 / 2], [Ts]], rtol=1e-13)
    rng = np.random.default_rng(5)
    A, B = rng.standard_normal((5, 5)), rng.standard_normal((5, 2))
    Ad, Bd = zoh_discretize(A, B, 0.1)
    ref = scipy.signal.cont2discrete((A, B, np.eye(5), np.zeros((5, 2))), 0.1, method="zoh")
    np.testing.assert_allclose(Ad, ref[0], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(Bd, ref[1], rtol=1e-12, atol=1e-14)


# ----------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        (dict(Ts=0.0), "Ts"),
        (dict(Ts=-1e-3), "Ts"),
        (dict(Ts=1e-3, Hp=0), "Hp"),
        (dict(Ts=1e-3, Hp=5, Hc=6), "Hc"),
        (dict(Ts=1e-3, Hc=0), "Hc"),
        (dict(Ts=1e-3, output_weights=(1.0, -2.0)), "output_weights"),
        (dict(Ts=1e-3, input_weights=-1.0), "input_weights"),
        (dict(Ts=1e-3, w_min=2.0, w_max=1.0), "w_min"),
        (dict(Ts=1e-3, w_rate_max=0.0), "w_rate_max"),
        (dict(Ts=1e-3, w_min=(-1.0, -1.0), w_max=(1.0, 1.0, 1.0)), "w_min"),
        (dict(Ts=1e-3, solver="osqp"), "solver"),
        (dict(Ts=1e-3, terminal="lqr"), "terminal"),
        (dict(Ts=1e-3, terminal_factor=-1.0), "terminal_factor"),
        (dict(Ts=1e-3, output_weights="big"), "output_weights"),
        (dict(Ts=1e-3, max_iterations=0), "max_iterations"),
    ],
)
def test_bad_settings_raise_configuration_error(kwargs, field):
    with pytest.raises(ConfigurationError, match=field) as exc:
        MPCSettings(**kwargs)
    assert isinstance(exc.value, FlexlinkError)
    assert "\n" not in str(exc.value)


def test_bad_model_and_inputs_raise_project_errors(problem):
    p = problem
    s = MPCSettings(Ts=0.01, output_weights=(1.0, 1.0), input_weights=1.0)
    with pytest.raises(ConfigurationError, match="output_weights"):
        MPC(s, p["A"], p["B"], p["C"])  # 3 outputs, 2 weights
    with pytest.raises(ParameterError, match="B must have"):
        MPC(MPCSettings(Ts=0.01, output_weights=1.0), p["A"], p["B"][:3], p["C"])
    with pytest.raises(ConfigurationError, match="set_model"):
        MPC(s).step(np.zeros(6), np.zeros((5, 3)))
    mpc = make_mpc(p, w_min=-1.0, w_max=1.0)
    with pytest.raises(ParameterError, match="reference"):
        mpc.step(p["x_k"], np.zeros((2, 3)))
    with pytest.raises(ParameterError, match="w0"):
        mpc.reset(np.array([2.0, 0.0]))
    with pytest.raises(ParameterError, match="positive definite"):
        MPC(MPCSettings(Ts=0.01, Hp=1, Hc=1, output_weights=1.0, input_weights=0.0),
            np.eye(2), np.ones((2, 2)), np.array([[1.0, 0.0]]))  # fmt: skip


def test_settings_are_frozen_and_broadcast():
    s = MPCSettings(Ts=1e-3, w_max=3, w_min=(-3, -2))
    assert s.w_max == (3.0,) and s.w_min == (-3.0, -2.0)
    assert s.Hp == s.Hc == 5 and s.output_weights == (4e4, 4e4, 2e3, 2e3)
    with pytest.raises(AttributeError):
        s.Hp = 3  # type: ignore[misc]
    assert math.isinf(s.w_rate_max[0])


def test_constant_reference_vector_is_held_over_the_horizon(problem):
    p = problem
    r = np.array([0.3, -0.2, 0.1])
    w_vec, _ = make_mpc(p).step(p["x_k"], r)
    w_mat, _ = make_mpc(p).step(p["x_k"], np.tile(r, (p["Hp"], 1)))
    np.testing.assert_array_equal(w_vec, w_mat)


# ----------------------------------------------------------------------------- per-step kernels


def test_compiled_step_vectors_equal_the_numpy_formulas() -> None:
    from flexlink.control._kernels import apply_increment, qp_vectors

    rng = np.random.default_rng(11)
    nx, nz, nu, Hp, Hc = 7, 3, 2, 6, 3
    n, m = nu * Hc, nu * Hc
    C = rng.standard_normal((nz, nx))
    Kx, Kr = rng.standard_normal((n, nx + nz)), rng.standard_normal((n, Hp * nz))
    x, x_prev, r = rng.standard_normal(nx), rng.standard_normal(nx), rng.standard_normal(Hp * nz)
    w_prev = rng.standard_normal(nu)
    w_min, w_max = -np.array([1.0, 2.0]), np.array([1.5, np.inf])
    wmin_t, wmax_t = np.tile(w_min, Hc), np.tile(w_max, Hc)
    xa, f, lower, upper = np.empty(nx + nz), np.empty(n), np.full(n + m, 7.0), np.full(n + m, 8.0)
    assert qp_vectors(x, x_prev, True, C, Kx, Kr, r, w_prev, wmin_t, wmax_t, xa, f, lower, upper)
    xa_ref = np.r_[x - x_prev, C @ x]
    np.testing.assert_allclose(xa, xa_ref, rtol=1e-14)
    np.testing.assert_allclose(f, Kx @ xa_ref - Kr @ r, rtol=1e-12, atol=1e-13)
    np.testing.assert_array_equal(lower, np.r_[np.full(n, 7.0), wmin_t - np.tile(w_prev, Hc)])
    np.testing.assert_array_equal(upper, np.r_[np.full(n, 8.0), wmax_t - np.tile(w_prev, Hc)])
    assert qp_vectors(x, x_prev, False, C, Kx, Kr, r, w_prev, wmin_t, wmax_t, xa, f, lower, upper)
    np.testing.assert_array_equal(xa[:nx], 0.0)
    r[3] = np.inf
    f_before = f.copy()
    assert not qp_vectors(x, x_prev, True, C, Kx, Kr, r, w_prev, wmin_t, wmax_t, xa, f, lower,
                          upper)  # fmt: skip
    np.testing.assert_array_equal(f, f_before)

    dw, dw_max, w = np.array([0.9, -5.0]), np.array([0.5, 10.0]), np.empty(nu)
    apply_increment(w_prev, dw, dw_max, w_min, w_max, w)
    ref = np.clip(np.clip(w_prev + dw, w_prev - dw_max, w_prev + dw_max), w_min, w_max)
    np.testing.assert_array_equal(w, ref)


@pytest.mark.parametrize("solver", ["daqp", "quadprog"])
def test_prefactored_matrices_and_stacked_bounds_give_the_same_solution(solver) -> None:
    from flexlink.control.qp import factor_qp

    rng = np.random.default_rng(3)
    M = rng.standard_normal((6, 6))
    H = M @ M.T + np.eye(6)
    A = np.tril(np.ones((6, 6)))
    f = 5.0 * rng.standard_normal(6)
    lb, ub, bl, bu = -np.full(6, 0.3), np.full(6, 0.4), -np.full(6, 1.0), np.full(6, 0.5)
    plain = DenseQP(6, 6, solver)
    plain.set_matrices(H, A)
    expected = plain.solve(f, lb, ub, bl, bu)
    assert expected.success and expected.iterations > 0  # some bounds are active
    mats = factor_qp(H, A, np.linalg.cholesky(H), solver)
    for _ in range(2):  # the daqp workspace is handed out once: the second use sets up anew
        qp = DenseQP(6, 6, solver)
        qp.use(mats)
        res = qp.solve_stacked(f, np.r_[lb, bl], np.r_[ub, bu])
        assert res.success
        np.testing.assert_allclose(res.x, expected.x, rtol=1e-10, atol=1e-12)
    assert math.isnan(res.solver_time_s) == (solver == "quadprog")
    with pytest.raises(ParameterError, match="do not fit"):
        DenseQP(5, 6, solver).use(mats)


def test_reference_lookahead_equals_the_trajectory_preview() -> None:
    from flexlink.mechanisms import Linkage, build_mechanism
    from flexlink.params import load_parameter_set
    from flexlink.planning import Circle, PlannerSettings, plan
    from flexlink.simulation.reference import ReferenceLookahead

    linkage = Linkage(build_mechanism("five-bar", load_parameter_set("paper-5r"), 2))
    traj = plan(Circle(center_m=(0.15, 0.51), radius_m=0.1), PlannerSettings(duration_s=0.2),
                linkage)  # fmt: skip
    Ts, Hp = 1e-3, 7
    look = ReferenceLookahead(traj, Hp, Ts, n_z=4, chunk=16)
    for k in (0, 1, 15, 16, 17, 150, 230, 3):  # across chunks, past the end, and back
        ref = look.at(k)
        assert ref.shape == (Hp, 4)
        np.testing.assert_array_equal(ref[:, :2], traj.preview(k * Ts, Hp, Ts).q)
        np.testing.assert_array_equal(ref[:, 2:], 0.0)


def test_compiled_condensed_model_equals_the_prediction_matrices() -> None:
    from flexlink.control import augment_velocity_form, prediction_matrices
    from flexlink.control._kernels import condensed_model

    rng = np.random.default_rng(8)
    Aa, Ba, Ca = augment_velocity_form(*random_plant(rng))
    Hp, Hc = 9, 4
    qbar, rbar = rng.uniform(1, 5, Hp * Ca.shape[0]), rng.uniform(0.1, 1, Hc * Ba.shape[1])
    F, Phi, Gamma, H, Kx = condensed_model(Aa, Ba, Ca, Hp, Hc, qbar, rbar)
    F_ref, Phi_ref, Gamma_ref = prediction_matrices(Aa, Ba, Ca, Hp, Hc)
    for got, ref in ((F, F_ref), (Phi, Phi_ref), (Gamma, Gamma_ref)):
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(H, Phi_ref.T @ np.diag(qbar) @ Phi_ref + np.diag(rbar), rtol=1e-12)
    np.testing.assert_allclose(Kx, Phi_ref.T @ np.diag(qbar) @ F_ref, rtol=1e-12, atol=1e-13)


def test_closed_loop_records_the_parts_of_the_controller_step(five_bar_model) -> None:
    from flexlink.planning import plan_paper_circle
    from flexlink.simulation.closed_loop import (
        SAMPLE_PARTS,
        STEP_PARTS,
        LoopSettings,
        run_closed_loop,
    )
    from flexlink.simulation.sensors import SensorSettings

    settings = MPCSettings(Ts=1e-3, Hp=10, output_weights=(4e4, 4e4, 2e3, 2e3), w_min=-5,
                           w_max=5, w_rate_max=2000)  # fmt: skip
    from flexlink.estimation import EKFTuning, ModelEKF
    from flexlink.simulation.prediction import PredictionModel
    from flexlink.simulation.sensors import Sensors

    loop, traj, sensors = LoopSettings(relinearize_every=5), plan_paper_circle(), SensorSettings()
    x0 = five_bar_model.state(traj.sample(0.0).q)
    preds = [PredictionModel(five_bar_model, loop.Ts_s, tuple(sensors.gauges),
                             loop.penalised_outputs) for _ in range(2)]  # fmt: skip
    for pred in preds:
        pred.linearize(x0, np.zeros(2))
    ekf = ModelEKF(preds[1], EKFTuning(), Sensors(five_bar_model, sensors).noise_variances(), x0)
    result = run_closed_loop(
        five_bar_model, five_bar_model, traj, PredictiveController(settings, preds[0]), ekf,
        sensors, loop, duration_s=0.02,
    )  # fmt: skip
    parts = result.step_parts_s
    assert tuple(parts) == (*STEP_PARTS, "qp_solver")
    total = sum(parts[name] for name in STEP_PARTS)
    np.testing.assert_allclose(total, result.step_time_s, rtol=1e-9, atol=1e-12)
    assert all(np.all(parts[name] >= 0.0) for name in STEP_PARTS)
    assert np.all(parts["qp_solver"] <= parts["qp_solve"])  # the solver's own time is inside
    # a whole sample: disjoint parts of it, the controller step among them, within the run
    sample = result.sample_parts_s
    assert tuple(sample) == SAMPLE_PARTS
    assert all(v.shape == result.t.shape and np.all(v >= 0.0) for v in sample.values())
    np.testing.assert_array_equal(sample["controller"], result.step_time_s)
    assert sum(float(v.sum()) for v in sample.values()) <= result.wall_time_s
