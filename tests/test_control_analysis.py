"""Closed-loop poles: the matrix against the controller itself, and the 5-R tunings."""

from __future__ import annotations

import numpy as np
import pytest

from flexlink.control import MPC, MPCSettings, closed_loop_matrix, closed_loop_poles
from flexlink.dynamics import ERLSModel
from flexlink.errors import ParameterError
from flexlink.simulation.prediction import PredictionModel


def test_closed_loop_matrix_reproduces_the_controller_on_its_plant() -> None:
    """Stepping the real MPC on the linear plant follows ``ξ(k+1) = M ξ(k)`` exactly."""
    rng = np.random.default_rng(3)
    nx, nu, nz = 6, 2, 3
    A = np.eye(nx) + 0.05 * rng.standard_normal((nx, nx))
    B = rng.standard_normal((nx, nu))
    C = rng.standard_normal((nz, nx))
    settings = MPCSettings(Ts=0.01, Hp=6, Hc=3, output_weights=(3.0, 2.0, 1.0),
                           input_weights=0.5)  # fmt: skip
    mpc = MPC(settings, A, B, C)
    M = closed_loop_matrix(mpc, A, B)
    x_prev, x, w = rng.standard_normal(nx), rng.standard_normal(nx), rng.standard_normal(nu)
    mpc.reset(w, x_prev)
    xi = np.concatenate([x, x_prev, w])
    for _ in range(25):
        w, _ = mpc.step(x, np.zeros(nz))
        x = A @ x + B @ w
        xi = M @ xi
        np.testing.assert_allclose(xi[:nx], x, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(xi[2 * nx :], w, rtol=1e-9, atol=1e-9)


def test_poles_with_another_plant_are_those_of_its_closed_loop_matrix() -> None:
    rng = np.random.default_rng(5)
    A, B, C = np.eye(4) + 0.05 * rng.standard_normal((4, 4)), rng.standard_normal((4, 2)), np.eye(4)
    settings = MPCSettings(Ts=0.01, Hp=4, Hc=2, output_weights=1.0, input_weights=0.1)
    A_p = A + 0.02 * rng.standard_normal((4, 4))
    poles = closed_loop_poles(settings, A, B, C, plant=(A_p, B))
    expected = np.linalg.eigvals(closed_loop_matrix(MPC(settings, A, B, C), A_p, B))
    np.testing.assert_allclose(np.sort_complex(poles.eigenvalues), np.sort_complex(expected))
    nominal = closed_loop_poles(settings, A, B, C)
    assert not np.allclose(np.sort_complex(nominal.eigenvalues), np.sort_complex(expected))


def test_pole_readings_are_those_of_a_known_continuous_pole() -> None:
    """A plant pole left alone (zero output weight) reads back as its frequency and damping."""
    Ts, f, zeta = 1e-3, 15.0, 0.02
    wn = 2 * np.pi * f
    s = -zeta * wn + 1j * wn * np.sqrt(1 - zeta**2)
    lam = np.exp(s * Ts)
    A = np.array([[lam.real, -lam.imag], [lam.imag, lam.real]])
    settings = MPCSettings(Ts=Ts, Hp=3, Hc=1, output_weights=0.0, input_weights=1.0)
    poles = closed_loop_poles(settings, A, np.array([[1.0], [0.0]]), np.array([[1.0, 0.0]]))
    row = next(r for r in poles.pairs(5) if abs(r["frequency_Hz"] - f) < 1e-6)
    assert row["damping_ratio"] == pytest.approx(zeta, rel=1e-9)
    assert row["time_constant_s"] == pytest.approx(1 / (zeta * wn), rel=1e-9)


def test_a_plant_of_the_wrong_size_is_rejected() -> None:
    A, B, C = np.eye(2), np.ones((2, 1)), np.ones((1, 2))
    mpc = MPC(MPCSettings(Ts=0.1, Hp=2, Hc=1, output_weights=1.0), A, B, C)
    with pytest.raises(ParameterError, match="plant must have A of shape"):
        closed_loop_matrix(mpc, np.eye(3), B)


def test_the_paper_horizon_leaves_the_lowest_modes_undamped(five_bar_model: ERLSModel) -> None:
    """At rest in the circle's centre: Hp = 5 at Ts = 1 ms puts the 15-17 Hz modes on (just
    outside) the unit circle; a 30-sample horizon damps every mode."""
    gauges = ("L2_mid_transverse", "L3_mid_transverse")
    pred = PredictionModel(five_bar_model, 1e-3, gauges, gauges)
    lin = pred.compute(five_bar_model.state(np.radians([161.35, 18.65])), np.zeros(2))
    radius = {}
    for hp in (5, 30):
        settings = MPCSettings(Ts=1e-3, Hp=hp, Hc=5, output_weights=(4e4, 4e4, 2e3, 2e3))
        poles = closed_loop_poles(settings, lin.Ad, lin.Bd, lin.C_z)
        radius[hp] = poles.spectral_radius
        if hp == 5:
            assert 10.0 < poles.pairs(1)[0]["frequency_Hz"] < 20.0
    assert radius[5] > 1.0 > radius[30]


def test_poles_command_reports_the_paper_tuning() -> None:
    import json

    from typer.testing import CliRunner

    import flexlink.cli.commands  # noqa: F401
    from conftest import assert_one_line_error
    from flexlink.cli import app

    runner = CliRunner()
    result = runner.invoke(app, ["poles", "paper-hp5", "--count", "2", "--json"])
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    assert payload["Hp"] == 5 and len(payload["poles"]) == 2
    assert payload["stable"] is False and payload["poles"][0]["damping_ratio"] < 0.0
    shipped = json.loads(runner.invoke(app, ["poles", "paper", "--json"]).stdout)
    assert shipped["Hp"] == 30 and shipped["stable"] is True
    message = assert_one_line_error(runner.invoke(app, ["poles", "paper", "--at", "-1"]))
    assert "--at must lie within the trajectory" in message
