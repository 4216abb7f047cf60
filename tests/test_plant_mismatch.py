"""Mismatch, disturbance and sensor-error keys of experiment files, checked against physics."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from flexlink.dynamics import ERLSModel, modal_analysis
from flexlink.errors import FlexlinkError
from flexlink.experiments import build_experiment, load_experiment, with_overrides
from flexlink.experiments.config import ModelSection, PlantSection
from flexlink.experiments.models import build_model, model_from_settings
from flexlink.mechanisms import single_link
from flexlink.params import load_parameter_set
from flexlink.simulation.conditions import Disturbance, InitialOffset, PlantConditions
from flexlink.simulation.sensors import Sensors, SensorSettings

PAPER = load_experiment("paper")


def _locked_frequencies(model: ERLSModel, q: np.ndarray) -> np.ndarray:
    return modal_analysis(model, q, "locked").frequencies_hz


@pytest.mark.parametrize(("key", "exponent"), [("stiffness_factor", 0.5), ("mass_factor", -0.5)])
def test_stiffness_and_mass_factors_scale_every_frequency_by_their_square_root(
    key: str, exponent: float
) -> None:
    q = build_experiment(PAPER).trajectory.sample(0.0).q
    nominal = _locked_frequencies(build_model(ModelSection()), q)
    changed = _locked_frequencies(build_model(ModelSection(**{key: 1.21})), q)
    np.testing.assert_allclose(changed, nominal * 1.21**exponent, rtol=1e-9)


def test_a_tip_payload_lowers_the_cantilever_frequency_as_the_tip_mass_equation_says() -> None:
    """Fundamental bending mode of a clamped beam with a tip mass μ·ρAL (no rotary inertia):
    1 + cos λ cosh λ + μ λ (cos λ sinh λ − sin λ cosh λ) = 0, ω = λ² √(EI / ρA L⁴)."""
    params = load_parameter_set("steel-single-link")
    rho_a, length = params.section.mass_per_length_kg_m, params.link_lengths_m[0]
    ei = params.material.youngs_modulus_Pa * params.section.second_moment_m4
    mu = 0.5

    def equation(lam: float) -> float:
        return (1 + np.cos(lam) * np.cosh(lam)
                + mu * lam * (np.cos(lam) * np.sinh(lam) - np.sin(lam) * np.cosh(lam)))  # fmt: skip

    lam = brentq(equation, 0.5, 1.875)
    expected_hz = lam**2 * np.sqrt(ei / (rho_a * length**4)) / (2 * np.pi)
    model = ERLSModel(single_link(params, 16), {"P": mu * rho_a * length})
    first = _locked_frequencies(model, np.zeros(1))[0]
    assert first == pytest.approx(expected_hz, rel=1e-4)
    bare = _locked_frequencies(ERLSModel(single_link(params, 16)), np.zeros(1))[0]
    assert first < 0.8 * bare


def test_payload_key_defaults_to_the_end_effector_and_rejects_ground_joints() -> None:
    with_payload = build_model(ModelSection(payload_kg=0.05))
    assert with_payload.point_masses == {"C": 0.05}
    with pytest.raises(FlexlinkError, match="not a moving node"):
        build_model(ModelSection(payload_kg=0.05, payload_node="A"))
    with pytest.raises(ValueError, match="payload_node has no effect"):
        ModelSection(payload_node="B")


def test_damping_factors_and_length_errors_reach_the_model() -> None:
    section = ModelSection(rayleigh_alpha_factor=0.0, rayleigh_beta_factor=2.0,
                           link_length_errors_m=[0.001, 0.0, -0.002, 0.0])  # fmt: skip
    mech = build_model(section).mechanism
    params = load_parameter_set("paper-5r")
    assert mech.rayleigh_alpha_per_s == 0.0
    assert mech.rayleigh_beta_s == pytest.approx(2 * params.rayleigh_beta_s)
    assert [link.length_m for link in mech.links] == pytest.approx([0.301, 0.6, 0.598, 0.3])
    with pytest.raises(FlexlinkError, match="one per link"):
        build_model(ModelSection(link_length_errors_m=[0.001]))


def test_the_plant_table_changes_the_plant_only() -> None:
    changed = with_overrides(PAPER, {"plant.mass_factor": 1.1, "plant.payload_kg": 0.02})
    exp = build_experiment(changed)
    assert exp.plant.point_masses == {"C": 0.02} and exp.prediction.point_masses == {}
    assert exp.plant.mechanism.links[0].section.mass_per_length_kg_m == pytest.approx(0.3102)
    assert exp.prediction.mechanism.links[0].section.mass_per_length_kg_m == 0.282
    rebuilt = model_from_settings(changed.model_dump(mode="json"))
    q = exp.trajectory.sample(0.0).q
    np.testing.assert_allclose(rebuilt.matrices(q)["mass"], exp.plant.matrices(q)["mass"])


def test_plant_conditions_apply_gain_disturbances_and_offsets() -> None:
    w = np.array([0.1, -0.2])
    gain = PlantConditions(torque_constant_factor=0.9)
    np.testing.assert_allclose(gain.applied_torque(w, 0.3), 0.9 * w)
    step = PlantConditions(disturbance=Disturbance(kind="step", torque_Nm=(0.05, 0.0),
                                                   start_s=0.2))  # fmt: skip
    np.testing.assert_allclose(step.applied_torque(w, 0.1), w)
    np.testing.assert_allclose(step.applied_torque(w, 0.2), w + np.array([0.05, 0.0]))
    sine = PlantConditions(disturbance=Disturbance(kind="sine", torque_Nm=(0.1, 0.1),
                                                   frequency_Hz=5.0))  # fmt: skip
    np.testing.assert_allclose(sine.applied_torque(w, 0.05), w + 0.1)  # a quarter period
    offset = PlantConditions(initial=InitialOffset(q_offset_deg=(1.0, -1.0)))
    np.testing.assert_allclose(
        offset.initial_q(np.array([1.0, 2.0])), [1.0 + np.radians(1.0), 2.0 - np.radians(1.0)]
    )
    with pytest.raises(FlexlinkError, match="one per motor"):
        PlantConditions(disturbance=Disturbance(kind="constant", torque_Nm=(1.0,))).check_motors(2)
    with pytest.raises(FlexlinkError, match=r"^disturbance\.kind must be"):
        Disturbance(kind="ramp")
    with pytest.raises(FlexlinkError, match=r"^disturbance\.kind"):
        PlantConditions(disturbance={"kind": "ramp"})
    with pytest.raises(FlexlinkError, match=r"^plant\.torque_constant_factor must be"):
        PlantConditions(torque_constant_factor=0.0)


def test_sensor_bias_drift_and_dropouts(five_bar_model: ERLSModel) -> None:
    x = five_bar_model.state(build_experiment(PAPER).trajectory.sample(0.0).q)
    clean = Sensors(five_bar_model, SensorSettings(gauge_noise_m=0.0))
    biased = Sensors(five_bar_model, SensorSettings(gauge_noise_m=0.0, gauge_bias_m=2e-6,
                                                    gauge_drift_m_s=1e-5))  # fmt: skip
    np.testing.assert_allclose(biased.measure(x, 0.5)[2:] - clean.measure(x, 0.5)[2:], 7e-6)
    lossy = Sensors(five_bar_model, SensorSettings(dropout_probability=0.3), seed=1)
    readings = np.array([lossy.measure(x, 0.0) for _ in range(2000)])
    held = np.mean(readings[1:, 2:] == readings[:-1, 2:])  # noisy gauges never repeat otherwise
    assert held == pytest.approx(0.3, abs=0.03)
    plain = Sensors(five_bar_model, SensorSettings(), seed=1)
    noise_only = np.array([plain.measure(x, 0.0) for _ in range(5)])
    again = Sensors(five_bar_model, SensorSettings(dropout_probability=0.0), seed=1)
    np.testing.assert_array_equal(noise_only, [again.measure(x, 0.0) for _ in range(5)])
    assert SensorSettings(gauges=["L2_mid_transverse"]).gauges == ("L2_mid_transverse",)
    with pytest.raises(FlexlinkError, match=r"^sensors\.gauge_noise_m must be greater"):
        SensorSettings(gauge_noise_m=-1.0)


def test_perfect_state_and_initial_offset_from_a_file() -> None:
    config = with_overrides(PAPER, {"estimator.perfect_state": True,
                                    "initial.q_offset_deg": [0.2, -0.1]})  # fmt: skip
    exp = build_experiment(config)
    result = exp.simulate(duration_s=0.01)
    q_true = exp.plant.split(result.x_true)[1]
    np.testing.assert_allclose(np.degrees(q_true[0] - exp.trajectory.sample(0.0).q), [0.2, -0.1])
    np.testing.assert_array_equal(result.x_hat, result.x_true)
    fine = {"estimator.perfect_state": True, "plant.elements_per_link": 3}
    with pytest.raises(FlexlinkError, match="same state"):
        with_overrides(PAPER, fine)


def test_disturbance_keys_that_do_not_apply_are_rejected() -> None:
    with pytest.raises(FlexlinkError, match="frequency_Hz has no effect"):
        with_overrides(PAPER, {"disturbance.kind": "step", "disturbance.frequency_Hz": 3.0})
    with pytest.raises(FlexlinkError, match="torque_constant_factor"):
        with_overrides(PAPER, {"prediction_model.torque_constant_factor": 0.9})
    assert PlantSection().torque_constant_factor == 1.0


def test_results_rebuild_the_mismatched_plant_they_were_simulated_with(tmp_path) -> None:
    from typer.testing import CliRunner

    import flexlink.cli.commands  # noqa: F401
    from flexlink.cli import app
    from flexlink.results.compare import load_run, plant_model

    out = tmp_path / "run"
    sets = ["plant.payload_kg=0.02", "plant.link_length_errors_m=[0.001, 0.0, 0.0, -0.001]"]
    args = ["run", "paper", "--duration", "0.01", "--out", str(out), "--no-report"]
    result = CliRunner().invoke(app, [*args, *(f"--set={s}" for s in sets)])
    assert result.exit_code == 0, result.output
    model = plant_model(load_run(out))
    assert model.point_masses == {"C": 0.02}
    assert [link.length_m for link in model.mechanism.links] == pytest.approx([0.301, 0.6, 0.6,
                                                                                0.299])  # fmt: skip
