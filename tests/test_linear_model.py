"""The labelled linear model: export round-trips, ZOH, physics at rest, python-control, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import flexlink.cli.commands  # noqa: F401  (registers the commands)
from flexlink.cli import app
from flexlink.control import zoh_discretize
from flexlink.dynamics import ERLSModel, LinearModel, linearize_model, modal_analysis
from flexlink.errors import ConfigurationError, FlexlinkError, ParameterError
from flexlink.mechanisms import build_mechanism, inverse_kinematics
from flexlink.params import load_parameter_set

runner = CliRunner()
CENTRE = (0.15, 0.51)


@pytest.fixture(scope="module")
def q0(five_bar_model: ERLSModel) -> np.ndarray:
    """Crank angles with the end-effector at the centre of the paper's circle."""
    return inverse_kinematics(five_bar_model.linkage, CENTRE)


@pytest.fixture(scope="module")
def continuous(five_bar_model: ERLSModel, q0: np.ndarray) -> LinearModel:
    """The five-bar linearised at rest at ``q0``, default outputs."""
    return linearize_model(five_bar_model, q0)


def assert_same(a: LinearModel, b: LinearModel) -> None:
    """Two models have identical matrices, names, units and operating point."""
    for key in ("A", "B", "C", "D", "q", "x0", "tau0", "offset"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    for key in ("state", "input", "output"):
        assert getattr(a, f"{key}_names") == getattr(b, f"{key}_names")
        assert getattr(a, f"{key}_units") == getattr(b, f"{key}_units")
    assert a.Ts == b.Ts
    assert a.mechanism == b.mechanism


def test_shapes_names_and_default_outputs(
    five_bar_model: ERLSModel, continuous: LinearModel
) -> None:
    lin = continuous
    assert (lin.n_states, lin.n_inputs, lin.n_outputs) == (52, 2, 8)
    assert lin.state_names == five_bar_model.state_names
    assert lin.input_names == ("tau1", "tau2") and lin.input_units == ("N m", "N m")
    assert lin.output_names == (
        "q1", "q2", "L1_mid_transverse", "L2_mid_transverse", "L3_mid_transverse",
        "L4_mid_transverse", "end_effector_x", "end_effector_y",
    )  # fmt: skip
    assert lin.output_units[:2] == ("rad", "rad") and set(lin.output_units[2:]) == {"m"}
    assert lin.Ts is None and not lin.is_discrete
    np.testing.assert_array_equal(lin.D, 0.0)
    # the crank-angle outputs pick the q entries of the state
    n_u = five_bar_model.n_u
    np.testing.assert_array_equal(lin.C[0], np.eye(52)[n_u])
    np.testing.assert_array_equal(lin.C[1], np.eye(52)[n_u + 1])
    # the deflection outputs are the model's output rows over u
    row = five_bar_model.output_row("L2_mid_transverse", lin.q)
    np.testing.assert_array_equal(lin.C[3, :n_u], row)
    np.testing.assert_array_equal(lin.C[3, n_u:], 0.0)
    # no gravity: the operating point is an equilibrium
    np.testing.assert_array_equal(lin.offset, 0.0)


def test_matrices_are_the_exact_jacobians(
    five_bar_model: ERLSModel, continuous: LinearModel, q0: np.ndarray
) -> None:
    A, B = five_bar_model.linearize(five_bar_model.state(q0), np.zeros(2))
    np.testing.assert_array_equal(continuous.A, A)
    np.testing.assert_array_equal(continuous.B, B)


def test_npz_round_trip_continuous_and_discrete(
    five_bar_model: ERLSModel, continuous: LinearModel, q0: np.ndarray, tmp_path: Path
) -> None:
    path = continuous.to_npz(tmp_path / "cont.npz")
    assert path == tmp_path / "cont.npz" and path.is_file()
    assert_same(continuous, LinearModel.from_npz(path))
    discrete = linearize_model(five_bar_model, q0, outputs=("q1", "u3", "C.y"), Ts=2e-3)
    loaded = LinearModel.from_npz(discrete.to_npz(tmp_path / "disc.npz"))
    assert_same(discrete, loaded)
    assert loaded.Ts == 2e-3 and loaded.output_names == ("q1", "u3", "C.y")
    # plain arrays: readable by numpy without pickling
    with np.load(tmp_path / "disc.npz", allow_pickle=False) as raw:
        assert list(raw["state_names"][:2]) == ["u1", "u2"]
        assert float(raw["Ts"]) == 2e-3
    # a name without .npz is kept as given; nothing temporary is left behind
    continuous.to_npz(tmp_path / "plain")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cont.npz", "disc.npz", "plain"]


def test_discrete_export_equals_zoh_discretize(
    five_bar_model: ERLSModel, continuous: LinearModel, q0: np.ndarray
) -> None:
    Ts = 1e-3
    A_d, B_d = zoh_discretize(continuous.A, continuous.B, Ts)
    lin = linearize_model(five_bar_model, q0, Ts=Ts)
    np.testing.assert_array_equal(lin.A, A_d)
    np.testing.assert_array_equal(lin.B, B_d)
    np.testing.assert_array_equal(lin.C, continuous.C)
    assert lin.Ts == Ts


def test_eigenvalues_at_rest_are_the_free_natural_frequencies(
    five_bar_model: ERLSModel, continuous: LinearModel, q0: np.ndarray
) -> None:
    """|λ| of A equals the undamped ω of the free modes (Rayleigh damping keeps |λ| = ω_n)."""
    expected = modal_analysis(five_bar_model, q0, "free").frequencies_hz
    lam = np.linalg.eigvals(continuous.A)
    oscillatory = lam[lam.imag > 1e-6]
    found = np.sort(np.abs(oscillatory)) / (2.0 * np.pi)
    assert found.size == expected.size == 24
    np.testing.assert_allclose(found, expected, rtol=1e-2)
    # 2 * n_q rigid-body eigenvalues at zero (the cranks are free under zero torque)
    assert np.sum(np.abs(lam) < 1e-6 * np.abs(lam).max()) == 2 * five_bar_model.n_q
    # without damping the eigenvalues are purely imaginary: ±iω of the same modes
    undamped = ERLSModel(
        build_mechanism("five-bar", load_parameter_set("paper-5r").without_damping(), 2)
    )
    lam0 = np.linalg.eigvals(linearize_model(undamped, q0).A)
    assert np.max(np.abs(lam0.real)) < 1e-6 * np.abs(lam0).max()
    freq0 = np.sort(lam0.imag[lam0.imag > 1e-6]) / (2.0 * np.pi)
    np.testing.assert_allclose(freq0, expected, rtol=1e-2)


def test_to_statespace_has_labelled_signals(
    five_bar_model: ERLSModel, continuous: LinearModel, q0: np.ndarray
) -> None:
    import control  # python-control: in the test extras, so this runs wherever the suite does

    sys_c = continuous.to_statespace()
    assert isinstance(sys_c, control.StateSpace)
    assert sys_c.dt == 0 and sys_c.isctime()
    assert sys_c.input_labels == ["tau1", "tau2"]
    assert sys_c.output_labels == list(continuous.output_names)
    assert sys_c.state_labels == list(five_bar_model.state_names)
    np.testing.assert_array_equal(sys_c.A, continuous.A)
    sys_d = linearize_model(five_bar_model, q0, Ts=1e-3).to_statespace()
    assert sys_d.dt == 1e-3 and sys_d.isdtime()
    # python-control's own ZOH agrees with ours
    np.testing.assert_allclose(control.c2d(sys_c, 1e-3, "zoh").A, sys_d.A, rtol=1e-6, atol=1e-9)


def test_bad_inputs_are_project_errors(
    five_bar_model: ERLSModel, continuous: LinearModel, q0: np.ndarray, tmp_path: Path
) -> None:
    with pytest.raises(ParameterError, match="unknown output 'nope'"):
        linearize_model(five_bar_model, q0, outputs=("nope",))
    with pytest.raises(ParameterError, match="Ts"):
        linearize_model(five_bar_model, q0, Ts=0.0)
    with pytest.raises(ParameterError, match="already discrete"):
        continuous.discretize(1e-3).discretize(1e-3)
    with pytest.raises(FlexlinkError):
        linearize_model(five_bar_model, [0.0])
    with pytest.raises(ConfigurationError, match="does not exist"):
        LinearModel.from_npz(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(ConfigurationError, match="not a readable"):
        LinearModel.from_npz(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", A=np.eye(2))
    with pytest.raises(ConfigurationError, match="not a flexlink linear model"):
        LinearModel.from_npz(tmp_path / "other.npz")


# ---------------------------------------------------------------------------------- CLI
def test_cli_linearize_writes_a_loadable_model(tmp_path: Path, continuous: LinearModel) -> None:
    out = tmp_path / "sub" / "five_bar.npz"
    result = runner.invoke(app, ["linearize", "five-bar", "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    payload = json.loads(result.stdout)
    assert payload["time"] == "continuous" and payload["Ts_s"] is None
    assert payload["n_states"] == 52 and payload["file"] == str(out)
    assert payload["q_deg"] == pytest.approx([161.35, 18.65], abs=0.01)
    assert_same(LinearModel.from_npz(out), continuous)

    disc = tmp_path / "four_bar_d.npz"
    args = ["linearize", "four-bar", "--q", "30", "--elements", "3", "--ts", "0.001"]
    result = runner.invoke(app, [*args, "--outputs", "q1,L2_mid_transverse", "--out", str(disc)])
    assert result.exit_code == 0, result.output
    lin = LinearModel.from_npz(disc)
    assert lin.Ts == 0.001 and lin.output_names == ("q1", "L2_mid_transverse")
    assert lin.q == pytest.approx([np.radians(30.0)])


def one_line_error(result) -> str:
    """The command exited with code 2 and printed exactly one ``error:`` line."""
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: ") and "Traceback" not in result.output
    return lines[0]


def test_cli_linearize_does_not_overwrite_without_force(tmp_path: Path) -> None:
    out = tmp_path / "model.npz"
    out.write_bytes(b"precious")
    args = ["linearize", "single-link", "--out", str(out)]
    message = one_line_error(runner.invoke(app, args))
    assert "--force" in message and str(out) in message
    assert out.read_bytes() == b"precious"
    result = runner.invoke(app, [*args, "--force", "--json"])
    assert result.exit_code == 0, result.output
    assert LinearModel.from_npz(out).mechanism == "single-link"


@pytest.mark.parametrize(
    ("extra", "fragment"),
    [
        (["--ts", "0"], "--ts must be between 1e-07 s and 10 s"),
        (["--ts", "abc"], "--ts"),
        (["--outputs", "bogus"], "unknown output 'bogus'"),
        (["--q", "10"], "--q"),
        (["--q", "170,10", "--at", "0.1,0.5"], "either --q or --at"),
        (["--elements", "0"], "--elements"),
    ],
)
def test_cli_linearize_bad_input_is_one_line(
    tmp_path: Path, extra: list[str], fragment: str
) -> None:
    out = tmp_path / "m.npz"
    message = one_line_error(
        runner.invoke(app, ["linearize", "five-bar", "--out", str(out), *extra])
    )
    assert fragment in message
    assert not out.exists()


def test_cli_linearize_rejects_a_directory_and_a_wrong_suffix(tmp_path: Path) -> None:
    (tmp_path / "d.npz").mkdir()
    args = ["linearize", "five-bar", "--out", str(tmp_path / "d.npz")]
    assert "is a directory" in one_line_error(runner.invoke(app, args))
    assert ".npz" in one_line_error(
        runner.invoke(app, ["linearize", "five-bar", "--out", str(tmp_path / "m.mat")])
    )
    result = runner.invoke(app, ["linearize", "--help"])
    assert result.exit_code == 0
    for unit in ("seconds", "degrees", "metres"):
        assert unit in result.stdout


# ---------------------------------------------------------------------------------- CLI hygiene
def _command_paths() -> list[tuple[str, ...]]:
    """Every registered (sub)command of the ``flexlink`` app, as argument paths."""
    import typer.main

    paths: list[tuple[str, ...]] = []

    def walk(group, prefix: tuple[str, ...]) -> None:
        for name, command in group.commands.items():
            if hasattr(command, "commands"):  # a group (typer's own click classes)
                walk(command, (*prefix, name))
            else:
                paths.append((*prefix, name))

    walk(typer.main.get_command(app), ())
    return sorted(paths)


def test_every_command_has_help_and_every_option_a_description() -> None:
    import typer.main

    paths = _command_paths()
    assert ("linearize",) in paths and ("modes",) in paths
    root = typer.main.get_command(app)
    checked = 0
    for path in paths:
        result = runner.invoke(app, [*path, "--help"])
        assert result.exit_code == 0, (path, result.output)
        command = root
        for part in path:
            command = command.commands[part]
        assert (command.help or "").strip(), f"{' '.join(path)} has no help text"
        for param in command.params:
            if param.param_type_name == "option":
                checked += 1
                assert (param.help or "").strip(), f"{' '.join(path)} {param.opts} has no help"
    assert checked > 3 * len(paths)  # the options were found, not skipped


def test_version_and_unknown_command() -> None:
    from flexlink import __version__

    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and result.stdout.strip() == f"flexlink {__version__}"
    assert runner.invoke(app, ["no-such-command"]).exit_code == 2
