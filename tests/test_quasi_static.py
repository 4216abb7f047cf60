"""Inverse dynamics along a prescribed motion, and the reference compensating the bending."""

from __future__ import annotations

import numpy as np
import pytest

from flexlink.dynamics import ERLSModel
from flexlink.dynamics.quasi_static import quasi_static_motion
from flexlink.errors import ConfigurationError
from flexlink.experiments import build_experiment, load_experiment, with_overrides
from flexlink.mechanisms import five_bar
from flexlink.params import Gravity, load_parameter_set
from flexlink.planning.bending_compensation import BendingCompensation
from test_model_simulation import _rigid_five_bar_rhs


def _motion(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Crank rates and accelerations of a fast, arbitrary motion through the configurations."""
    rng = np.random.default_rng(3)
    return rng.uniform(-3.0, 3.0, q.shape), rng.uniform(-60.0, 60.0, q.shape)


def test_the_motion_solves_the_nonlinear_equations(five_bar_model, circle_configurations) -> None:
    """At the solution the links are in equilibrium (ü = 0) and the cranks accelerate as asked."""
    m = five_bar_model
    q = circle_configurations
    qd, qdd = _motion(q)
    motion = quasi_static_motion(m, q, qd, qdd)
    assert np.abs(motion.u).max() > 1e-5  # the links bend clearly under these loads
    for k in range(q.shape[0]):
        f = m.rhs(m.state(q[k], u=motion.u[k], qd=qd[k]), motion.tau[k])
        u_acc, q_acc = f[m.n_u + m.n_q : 2 * m.n_u + m.n_q], f[2 * m.n_u + m.n_q :]
        scale = np.abs(m.rhs(m.state(q[k], qd=qd[k]), motion.tau[k])).max()
        assert np.abs(u_acc).max() < 1e-8 * scale
        np.testing.assert_allclose(q_acc, qdd[k], rtol=1e-7, atol=1e-6)


def test_the_torque_is_the_rigid_computed_torque(circle_configurations) -> None:
    """Against Lagrange's equations of the rigid 5-R, written independently of the ERLS code."""
    params = load_parameter_set("paper-5r")
    model = ERLSModel(five_bar(params))
    q = circle_configurations
    qd, qdd = _motion(q)
    tau = quasi_static_motion(model, q, qd, qdd).tau
    for k in range(q.shape[0]):
        rigid = _rigid_five_bar_rhs(params, lambda t, k=k: tau[k])
        np.testing.assert_allclose(
            rigid(0.0, np.concatenate((q[k], qd[k])))[2:], qdd[k], rtol=1e-5, atol=1e-4
        )


def test_at_rest_under_gravity_it_is_the_static_deflection(circle_configurations) -> None:
    """Held still in a vertical plane: the static sag of K u = M g, and the torque holding the
    rigid links' weight (the gradient of their potential energy, by finite differences)."""
    params = load_parameter_set("paper-5r").with_changes(gravity=Gravity(9.81, (0.0, -1.0)))
    model = ERLSModel(five_bar(params))
    zero = np.zeros(2)
    mu, g = params.section.mass_per_length_kg_m, 9.81
    lengths = dict(zip(("L1", "L2", "L3", "L4"), params.link_lengths_m, strict=True))
    ends = {"L1": ("A", "B"), "L2": ("B", "C"), "L3": ("D", "C"), "L4": ("E", "D")}

    def potential(q: np.ndarray) -> float:
        p = model.linkage.joint_positions(q)
        return sum(mu * lengths[k] * g * 0.5 * (p[a][1] + p[b][1]) for k, (a, b) in ends.items())

    for q in circle_configurations[::6]:
        motion = quasi_static_motion(model, q[None], zero[None], zero[None])
        mats = model.matrices(q)
        acceleration = np.where(model.dofs.kind == 1, -g, 0.0)  # on every nodal y translation
        gravity_load = mats["M_full"] @ acceleration
        np.testing.assert_allclose(
            motion.u[0], model.static_deflection(q, gravity_load), rtol=1e-8, atol=1e-12
        )
        h = 1e-6
        grad = [(potential(q + h * e) - potential(q - h * e)) / (2 * h) for e in np.eye(2)]
        np.testing.assert_allclose(motion.tau[0], grad, rtol=1e-5, atol=1e-7)


def test_bad_motions_are_refused(five_bar_model) -> None:
    with pytest.raises(Exception, match="qdd"):
        quasi_static_motion(five_bar_model, np.ones((2, 2)), np.ones((2, 2)), [[np.nan, 0.0]] * 2)


def test_the_compensated_reference_puts_the_bent_end_effector_on_the_path() -> None:
    """``C(q*) + u_C`` is the planned end-effector, to second order in the bending."""
    exp = build_experiment(load_experiment("paper"))
    model, traj, Ts = exp.prediction, exp.trajectory, exp.loop.Ts_s
    comp = BendingCompensation(model, traj, Ts, ("L2_mid_transverse",))
    t = comp.times[::50]
    s = traj.sample(t)
    motion = quasi_static_motion(model, s.q, s.qd, s.qdd)
    ee = [model.dofs.free_index(f"C.{axis}") for axis in "xy"]
    rows = comp.rows(t)
    bend = np.linalg.norm(motion.u[:, ee], axis=1)
    assert bend.max() > 5e-4  # the paper's circle bends the end-effector by about 1 mm
    for k in range(t.size):
        reached = model.linkage.end_effector(rows[k, :2]) + motion.u[k, ee]
        assert np.linalg.norm(reached - traj.end_effector(t[k])) < 0.01 * max(bend[k], 1e-6)
        row = model.output_row("L2_mid_transverse", s.q[k])
        assert rows[k, 2] == pytest.approx(row @ motion.u[k], rel=1e-9, abs=1e-15)
    after = comp.rows(np.array([traj.duration_s + 1.0]))[0]  # at rest again: no bending
    np.testing.assert_allclose(after[:2], traj.sample(traj.duration_s).q, atol=1e-12)
    assert after[2] == pytest.approx(0.0, abs=1e-15)


def test_a_fraction_of_the_compensation_shifts_the_cranks_part_way() -> None:
    """``crank_fraction`` scales the crank shift linearly; the elastic rows follow their switch."""
    exp = build_experiment(load_experiment("paper"))
    model, traj, Ts = exp.prediction, exp.trajectory, exp.loop.Ts_s
    penalised = ("L2_mid_transverse",)
    full = BendingCompensation(model, traj, Ts, penalised)
    none = BendingCompensation(model, traj, Ts, penalised, crank_fraction=0.0)
    part = BendingCompensation(model, traj, Ts, penalised, crank_fraction=0.3)
    zero = BendingCompensation(model, traj, Ts, penalised, crank_fraction=0.3,
                               planned_elastic=False)  # fmt: skip
    t = full.times[::40]
    np.testing.assert_allclose(none.rows(t)[:, :2], traj.sample(t).q, atol=1e-15)
    shift = full.rows(t)[:, :2] - none.rows(t)[:, :2]
    assert np.abs(shift).max() > 1e-3  # about 0.1°: the bending is not negligible
    np.testing.assert_allclose(part.rows(t)[:, :2], none.rows(t)[:, :2] + 0.3 * shift, atol=1e-15)
    np.testing.assert_array_equal(part.rows(t)[:, 2], full.rows(t)[:, 2])
    np.testing.assert_array_equal(zero.rows(t)[:, :2], part.rows(t)[:, :2])
    assert np.all(zero.rows(t)[:, 2] == 0.0)
    with pytest.raises(ConfigurationError, match="crank_fraction"):
        BendingCompensation(model, traj, Ts, penalised, crank_fraction=1.5)


def test_the_crank_reference_and_its_rate() -> None:
    """``cranks`` gives the crank columns of the rows and their rate: without a shift the plan's
    own angles and velocities, with one a rate whose integral is the change of the shifted
    angles."""
    exp = build_experiment(load_experiment("paper"))
    model, traj, Ts = exp.prediction, exp.trajectory, exp.loop.Ts_s
    penalised = ("L2_mid_transverse",)
    t = np.arange(0.0, traj.duration_s + 0.1, Ts)
    none = BendingCompensation(model, traj, Ts, penalised, crank_fraction=0.0)
    angles, rates = none.cranks(t)
    planned = traj.sample(t)
    np.testing.assert_allclose(angles, planned.q, atol=1e-15)
    np.testing.assert_allclose(rates, planned.qd, atol=1e-15)
    full = BendingCompensation(model, traj, Ts, penalised)
    angles, rates = full.cranks(t)
    np.testing.assert_array_equal(angles, full.rows(t)[:, :2])
    assert np.abs(rates - planned.qd).max() > 1e-3  # the shift moves, about 0.1° in 0.1 s
    moved = np.cumsum(0.5 * (rates[1:] + rates[:-1]) * Ts, axis=0)
    np.testing.assert_allclose(moved, angles[1:] - angles[0], atol=1e-5)


def test_compensation_settings_accept_a_fraction_or_a_switch() -> None:
    """``true``/``false`` mean the whole shift or none; out-of-range values name the key."""
    robust = load_experiment("robust")
    for value, fraction in ((True, 1.0), (False, 0.0), (0.25, 0.25)):
        config = with_overrides(robust, {"controller.bending_compensation": value})
        assert config.controller.bending_compensation == fraction
    with pytest.raises(ConfigurationError, match="bending_compensation"):
        with_overrides(load_experiment("robust"), {"controller.bending_compensation": 1.5})
    with pytest.raises(ConfigurationError, match=r"elastic_reference.*'zero' or 'planned'"):
        with_overrides(load_experiment("robust"), {"controller.elastic_reference": "bent"})
