"""The ``[controller]`` and ``[estimator]`` tables: a kind each, its own keys, its settings."""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Literal

import numpy as np
import pytest
from pydantic import TypeAdapter, ValidationError

from flexlink import Experiment
from flexlink.control import MPCSettings, PredictiveController
from flexlink.errors import ConfigurationError, ParameterError
from flexlink.estimation import EKFTuning, EstimatorSettings
from flexlink.experiments import load_experiment, with_overrides
from flexlink.experiments.config import apply_overrides, experiment_document
from flexlink.experiments.kinds import (
    CONTROLLERS,
    ESTIMATORS,
    ControllerBase,
    ImportedController,
    Kind,
    Kinds,
    MPCController,
)
from flexlink.simulation.closed_loop import LoopSettings


@functools.cache
def _paper():
    """The shipped paper experiment (loaded once)."""
    return load_experiment("paper")


class Hold:
    """Holds zero torque; needs three rows of the preview."""

    horizon = 3

    def __init__(self, experiment, torque: float = 0.0) -> None:
        self.torque = np.full(experiment.prediction.n_q, torque)

    def reset(self, x0, w0) -> None:
        pass

    def step(self, x_hat, reference):
        return self.torque, None


HOLD = f"{__name__}:Hold"


def _file(tmp_path: Path, tables: str) -> Path:
    path = tmp_path / "exp.toml"
    path.write_text(f'name = "exp"\nbase = "paper"\n\n{tables}\n')
    return path


def _error(path: Path) -> str:
    with pytest.raises(ConfigurationError) as info:
        load_experiment(path)
    message = str(info.value)
    assert len(message.splitlines()) == 1 and str(path) in message, message
    return message


# --------------------------------------------------------------------------- one-line errors
_NO_EFFECT = "has no effect unless"


@pytest.mark.parametrize(
    ("tables", "expected"),
    [
        ('[controller]\nkind = "mpc"\nbogus = 1', "controller.bogus: unknown key"),
        ('[estimator]\nkind = "ekf"\nHp = 5', "estimator.Hp: unknown key"),
        (f'[controller]\nkind = "{HOLD}"\nHp = 10', f'controller.Hp: {_NO_EFFECT} kind = "mpc"'),
        (f'[controller]\nkind = "{HOLD}"\ninput_filter_Hz = 40.0',
         f'controller.input_filter_Hz: {_NO_EFFECT} kind = "mpc"'),
        ('[estimator]\nkind = "ekf"\noptions = {}',
         f"estimator.options: {_NO_EFFECT} kind names a class"),
        ('[estimator]\nkind = "pkg.mod:Est"\nsubsteps = 2',
         f'estimator.substeps: {_NO_EFFECT} kind = "ekf"'),
        ("[controller]\nHc = 31", "controller: Hc (31) must be <= Hp (30)"),
        ("[controller]\nmodel_latency_steps = 6",
         "controller: model_latency_steps (6) must be <= relinearize_every (5)"),
    ],
)  # fmt: skip
def test_a_key_the_kind_does_not_have_is_a_one_line_error_naming_it(tmp_path, tables, expected):
    assert expected in _error(_file(tmp_path, tables))


@pytest.mark.parametrize(
    ("table", "kinds"), [("controller", CONTROLLERS), ("estimator", ESTIMATORS)]
)
def test_an_unknown_kind_lists_the_built_in_kinds(tmp_path: Path, table: str, kinds: Kinds) -> None:
    message = _error(_file(tmp_path, f'[{table}]\nkind = "pid"'))
    assert f"{table}.kind: must be a built-in kind (" in message and "got 'pid'" in message
    assert all(f'"{name}"' in message for name in kinds.builtin)
    assert '"package.module:Class"' in message


def test_the_keys_every_controller_kind_has_act_with_an_imported_class() -> None:
    common = {"Ts_s": 2e-3, "torque_min_Nm": -4.0, "torque_max_Nm": 4.0,
              "torque_rate_max_Nm_s": 100.0, "relinearize_every": 4, "model_latency_steps": 1,
              "delay_steps": 1, "penalised_outputs": ["L2_mid_transverse"]}  # fmt: skip
    overrides = {f"controller.{k}": v for k, v in common.items()}
    overrides.update({"controller.kind": HOLD, "controller.options": {"torque": 0.5}})
    exp = Experiment.load(with_overrides(_paper(), overrides))
    loop = exp.loop  # the loop owns the sample time and the motor limits
    limits = (loop.Ts_s, loop.torque_min_Nm, loop.torque_max_Nm, loop.torque_rate_max_Nm_s)
    assert limits == (2e-3, -4.0, 4.0, 100.0)
    loop = exp.loop
    assert (loop.relinearize_every, loop.model_latency_steps, loop.delay_steps) == (4, 1, 1)
    assert loop.penalised_outputs == ("L2_mid_transverse",) and loop.input_filter_Hz is False
    made = exp.make_controller()
    assert isinstance(made, Hold) and made.torque.tolist() == [0.5, 0.5]


# ------------------------------------------------------------------------ inherited keys
def test_switching_kind_drops_the_inherited_keys_of_the_other_kind() -> None:
    imported = apply_overrides(_paper(), {"controller.kind": HOLD, "estimator.kind": "pkg.mod:Est"})
    document = experiment_document(imported)
    assert "Hp" not in document["controller"] and "weight_q" not in document["controller"]
    assert document["controller"]["relinearize_every"] == 5  # the paper's, for every kind
    assert document["estimator"] == {"kind": "pkg.mod:Est", "perfect_state": False, "options": {}}
    back = apply_overrides(imported, {"controller.kind": "mpc"})
    assert isinstance(back.controller, MPCController) and back.controller.Hp == 5  # the default
    assert "options" not in experiment_document(back)["controller"]


# ------------------------------------------------------------------------ settings built
def test_the_estimator_table_builds_the_ekf_tuning_of_the_file() -> None:
    exp = Experiment.load(_paper())
    expected = EstimatorSettings(process_std_u_m=1e-7, process_std_q_rad=1e-7,
                                 process_std_u_dot_m_s=1e-4, process_std_q_dot_rad_s=3e-5,
                                 measurement_noise_factor=2.5)  # fmt: skip
    tuning = exp.config.estimator  # the table is the EKF's tuning
    assert isinstance(tuning, EKFTuning) and tuning.estimator_settings() == expected
    assert tuning.substeps == 4
    n_u, n_q = exp.prediction.n_u, exp.prediction.n_q
    process = tuning.block_vector("process", n_u, n_q)
    np.testing.assert_array_equal(
        process, np.repeat(np.array([1e-7, 1e-7, 1e-4, 3e-5]) ** 2, [n_u, n_q, n_u, n_q])
    )
    initial = EstimatorSettings().block_vector("initial", 1, 1)  # the defaults
    np.testing.assert_array_equal(initial, np.array([1e-6, 1e-4, 1e-4, 1e-3]) ** 2)


def test_estimator_settings_raise_the_projects_error_naming_the_field() -> None:
    with pytest.raises(ParameterError, match=r"estimator\.process_std_u_m: .*-1\.0"):
        EstimatorSettings(process_std_u_m=-1.0)
    with pytest.raises(ParameterError, match=r"estimator\.measurement_noise_factor"):
        EstimatorSettings(measurement_noise_factor=0.0)
    with pytest.raises(ParameterError, match=r"estimator\.substeps: unknown setting"):
        EstimatorSettings(substeps=3)


def test_the_horizon_and_latency_rules_are_the_settings_own(tmp_path: Path) -> None:
    with pytest.raises(ConfigurationError) as settings:
        MPCSettings(Ts=1e-3, Hp=3, Hc=4)
    assert str(settings.value) in _error(_file(tmp_path, "[controller]\nHp = 3\nHc = 4"))
    with pytest.raises(ParameterError, match=r"loop\.model_latency_steps \(4\) must be <= "
                                             r"loop\.relinearize_every \(3\)"):  # fmt: skip
        LoopSettings(relinearize_every=3, model_latency_steps=4)
    LoopSettings(relinearize_every=0, model_latency_steps=4)  # linearised once: any latency


# ------------------------------------------------------------------------------- metrics
def test_the_metrics_record_the_horizons_of_the_controller_that_ran() -> None:
    exp = Experiment.load(_paper())
    mpc = exp.run(duration=0.01).metrics
    assert (mpc["Hp"], mpc["Hc"]) == (30, 5) and "horizon" not in mpc
    given = exp.run(duration=0.01, controller=Hold(exp))
    assert "Hp" not in given.metrics and "Hc" not in given.metrics
    assert given.metrics["horizon"] == 3
    assert given.record.metadata["controller"] == {"kind": HOLD, "horizon": 3}
    from_file = Experiment.load(_paper(), {"controller.kind": HOLD}).run(duration=0.01).metrics
    assert from_file["horizon"] == 3 and "Hp" not in from_file and "Hc" not in from_file


# ------------------------------------------------------------------------- adding a kind
class _Gain(ControllerBase):
    """A kind added to a registry here: its own key ``gain``."""

    kind: Literal["gain"] = "gain"
    gain: float = 1.0


def test_a_kind_is_one_member_and_one_registry_entry() -> None:
    def make(section, experiment):
        made = Hold(experiment)
        made.torque = made.torque + section.gain
        return made

    kinds = Kinds("controller", {"mpc": CONTROLLERS.builtin["mpc"], "gain": Kind(_Gain, make)},
                  ImportedController, CONTROLLERS.protocol, CONTROLLERS.methods)  # fmt: skip
    table = TypeAdapter(kinds.union())
    section = table.validate_python({"kind": "gain", "gain": 2.0, "Ts_s": 2e-3})
    assert isinstance(section, _Gain) and (section.gain, section.Ts_s) == (2.0, 2e-3)
    assert isinstance(table.validate_python({"Hp": 7}), MPCController)  # the first: the default
    assert isinstance(table.validate_python({"kind": "a.b:C"}), ImportedController)
    with pytest.raises(ValidationError) as info:
        table.validate_python({"kind": "gain", "Hp": 7})
    assert [(e["loc"], e["type"]) for e in info.value.errors()] == [
        (("gain", "Hp"), "extra_forbidden")
    ]
    assert (kinds.owners("Hp"), kinds.owners("gain")) == ('kind = "mpc"', 'kind = "gain"')
    assert '"mpc", "gain"' in kinds.rule
    exp = Experiment.load(_paper())
    made = kinds.make(section, exp)
    assert isinstance(made, Hold) and made.torque.tolist() == [2.0, 2.0]
    assert isinstance(kinds.make(MPCController(), exp), PredictiveController)  # built alike
