"""Plant simulation: energy balance, the rigid limit against a separate rigid model, convergence."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexlink.dynamics import ERLSModel
from flexlink.errors import FlexlinkError
from flexlink.mechanisms import five_bar
from flexlink.params import load_parameter_set
from flexlink.simulation import PiecewiseConstant, simulate

Q0 = np.radians([161.35, 18.65])


def _torque(t: float) -> np.ndarray:
    return np.array([0.05 * np.sin(2 * np.pi * 2 * t), -0.04 * np.cos(2 * np.pi * 3 * t)])


def test_energy_is_conserved_without_damping_and_input() -> None:
    """Released from a static deflection with the cranks held by a heavy rotor (no torque).

    The non-dissipative trapezoidal rule is used: ROS2's L-stability removes the energy of the
    kHz axial content of a point-load deflection. With free, inertia-less cranks the release
    makes the cranks swing with the vibration, and the balance then converges only with the
    step (Jacobian refreshed every step: 2.5 % at 50 µs, 0.5 % at 25 µs over 1 s) — a numerical
    effect of the kHz content, measured in the issue notes, too slow for this suite.
    """
    params = load_parameter_set("paper-5r").without_damping()
    model = ERLSModel(five_bar(params.with_changes(rotor_inertia_kg_m2=(1e3, 1e3))))
    mats = model.matrices(Q0)
    load = np.zeros(model.dofs.n_full)
    load[model.dofs.labels.index("C.y")] = -2.0  # 2 N on the end-effector, motors locked
    u0 = model.static_deflection(Q0, load)
    assert np.abs(u0).max() > 1e-4  # a clearly deflected shape
    x0 = model.state(Q0, u=u0)
    result = simulate(model, x0, np.zeros(2), 1.0, track_energy=True, method="trapezoidal")
    assert result.completed
    e = result.total_energy
    assert e[0] == pytest.approx(0.5 * u0 @ mats["stiffness"] @ u0)
    assert np.max(np.abs(e - e[0])) / e[0] < 1e-3
    assert result.energy_drift < 1e-3


def test_energy_balance_holds_with_damping_and_torque() -> None:
    model = ERLSModel(five_bar())
    result = simulate(model, model.state(Q0), _torque, 0.5, track_energy=True)
    assert result.dissipated[-1] > 0.0
    assert result.energy_drift < 1e-2


def _rigid_five_bar_rhs(params, torque) -> callable:
    """Lagrange equations of the rigid 5-R, written independently of flexlink's kinematics."""
    l1, l2, l3, l4 = params.link_lengths_m
    e = np.array([params.ground_length_m, 0.0])
    mu = params.section.mass_per_length_kg_m

    def bodies(q: np.ndarray) -> list[tuple[np.ndarray, float]]:
        b = l1 * np.array([np.cos(q[0]), np.sin(q[0])])
        d = e + l4 * np.array([np.cos(q[1]), np.sin(q[1])])
        bd = d - b
        dist = np.linalg.norm(bd)
        along = (l2**2 - l3**2 + dist**2) / (2 * dist)
        height = np.sqrt(l2**2 - along**2)
        c = b + along * bd / dist + height * np.array([-bd[1], bd[0]]) / dist  # C above B-D
        ang = [q[0], np.arctan2(*(c - b)[::-1]), np.arctan2(*(c - d)[::-1]), q[1]]
        centres = [b / 2, (b + c) / 2, (d + c) / 2, (e + d) / 2]
        return [np.concatenate((centres[i], [ang[i]])) for i in range(4)]

    lengths = (l1, l2, l3, l4)

    def coords(q: np.ndarray) -> np.ndarray:
        return np.array(bodies(q))  # (4, 3): x, y, angle of each link's centre

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        q, qd = y[:2], y[2:]
        h = 1e-6
        jac = np.stack(
            [(coords(q + h * ei) - coords(q - h * ei)) / (2 * h) for ei in np.eye(2)], axis=-1
        )
        s = 1e-4
        conv = (coords(q + s * qd) - 2 * coords(q) + coords(q - s * qd)) / s**2
        mass = np.zeros((2, 2))
        bias = np.zeros(2)
        for i, length in enumerate(lengths):
            m, inertia = mu * length, mu * length**3 / 12.0
            w = np.diag([m, m, inertia])
            mass += jac[i].T @ w @ jac[i]
            bias += jac[i].T @ w @ conv[i]
        return np.concatenate((qd, np.linalg.solve(mass, torque(t) - bias)))

    return rhs


def test_rigid_limit_matches_a_separate_rigid_body_model() -> None:
    params = load_parameter_set("paper-5r").stiffened(1e4)
    model = ERLSModel(five_bar(params))
    period = 1e-3
    # the stiffened links deflect 1e4 times less (tens of nm): their tolerance, absolute in m, is
    # scaled with them (at the default 1e-7 m the deflections' error goes unchecked, and the
    # elastic forces it carries let the cranks drift 2e-4 rad from the converged run in 0.5 s)
    result = simulate(
        model, model.state(Q0), _torque, 0.5, sample_s=period, track_energy=False, atol=1e-11
    )
    # the plant holds each torque sample over its interval: give the rigid model the same input
    y, q_rigid = np.concatenate((Q0, [0.0, 0.0])), [Q0]
    for t0 in result.t[:-1]:
        held = _torque(t0)
        sol = solve_ivp(
            _rigid_five_bar_rhs(params, lambda t, held=held: held), (t0, t0 + period), y,
            rtol=1e-10, atol=1e-12, method="DOP853",
        )  # fmt: skip
        y = sol.y[:, -1]
        q_rigid.append(y[:2])
    q_fe = result.x[:, model.n_u : model.n_u + 2]
    assert np.degrees(np.ptp(q_fe, axis=0)).max() > 5.0  # a large rigid motion
    assert np.abs(q_fe - np.array(q_rigid)).max() < 1e-4


def test_integrator_converges_at_second_order() -> None:
    model = ERLSModel(five_bar())
    torque = PiecewiseConstant(np.array([[0.1, -0.1], [-0.05, 0.08], [0.0, 0.0]]), 0.03)
    x0 = model.state(Q0)

    def final(step: float) -> np.ndarray:
        return simulate(model, x0, torque, 0.1, step_s=step, track_energy=False, method="ros2").x[
            -1
        ]

    reference = final(3.125e-6)
    steps = (5e-5, 2.5e-5, 1.25e-5)
    errors = [np.abs(final(h) - reference)[model.n_u : model.n_u + 2].max() for h in steps]
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all(ratios > 3.0)  # second order: halving h divides the error by about 4
    assert np.degrees(errors[0]) < 5e-3  # default 50 µs step: 40× below the 0.12° headline


def test_bad_simulation_input_is_rejected() -> None:
    model = ERLSModel(five_bar())
    with pytest.raises(FlexlinkError, match="duration"):
        simulate(model, model.state(Q0), np.zeros(2), -1.0)
    with pytest.raises(FlexlinkError, match="torque"):
        simulate(model, model.state(Q0), np.zeros(3), 0.1)
    with pytest.raises(FlexlinkError, match="finite"):
        simulate(
            model, model.state([np.nan, 0.3]) if False else np.full(52, np.nan), np.zeros(2), 0.1
        )


def test_energy_balance_error_grows_linearly_with_the_rigid_speed() -> None:
    """The ERLS formulation neglects terms of order ω·u̇: the balance error scales with the speed.

    Undamped, torque-driven rigid motions of peak crank speed ≈ 0.14 and 0.58 rad/s: the error is
    ≈ 3·10⁻⁴ per rad/s (a sign or factor error in M_G or Ṡq̇ gives errors of order one).
    """
    model = ERLSModel(five_bar(load_parameter_set("paper-5r").without_damping()))
    drifts, speeds = [], []
    for amplitude in (0.04, 0.16):

        def torque(t: float, a: float = amplitude) -> np.ndarray:
            return np.array([a, -a]) * np.sin(2 * np.pi * 4 * t)

        result = simulate(
            model, model.state(Q0), torque, 0.25, step_s=2.5e-5, sample_s=2.5e-5,
            method="trapezoidal",
        )  # fmt: skip
        drifts.append(result.energy_drift)
        speeds.append(np.abs(result.x[:, 2 * model.n_u + model.n_q :]).max())
    assert speeds[1] / speeds[0] == pytest.approx(4.0, rel=0.1)
    assert 2.5 < drifts[1] / drifts[0] < 8.0  # linear in the speed
    assert drifts[1] < 1e-3
