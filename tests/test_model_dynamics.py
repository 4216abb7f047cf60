"""ERLS dynamics against physics: beam theory, rigid-body invariants, finite differences."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

import flexlink
from flexlink.dynamics import ERLSModel, compiled, modal_analysis
from flexlink.fem import element_mass, element_stiffness
from flexlink.mechanisms import build_mechanism, single_link
from flexlink.params import load_parameter_set
from flexlink.simulation import simulate

E, I, RHO_A, AREA = 200e9, 1.08e-10, 0.282, 3.6e-5
CANTILEVER_BETA_L = np.array([1.8751, 4.6941, 7.8548])


def _bending_frequencies(beta_l: np.ndarray, length: float) -> np.ndarray:
    return beta_l**2 * np.sqrt(E * I / (RHO_A * length**4)) / (2 * np.pi)


def _bending_modes(model: ERLSModel, q: np.ndarray, count: int) -> np.ndarray:
    """Lowest ``count`` modes whose shape is mostly transverse (the link lies along φ = q)."""
    res = modal_analysis(model, q, "locked")
    labels = model.dofs.free_labels
    axial = np.array([lbl.endswith(".x") for lbl in labels])  # link along +x at q = 0
    share = np.sum(res.shapes[axial] ** 2, axis=0) / np.sum(res.shapes**2, axis=0)
    return res.frequencies_hz[share < 0.5][:count]


@pytest.mark.parametrize("n_elements", [2, 4, 8])
def test_cantilever_frequencies_converge_to_euler_bernoulli(n_elements: int) -> None:
    model = ERLSModel(single_link(n_elements=n_elements))
    length = model.mechanism.links[0].length_m
    exact = _bending_frequencies(CANTILEVER_BETA_L, length)
    rel = np.abs(_bending_modes(model, np.zeros(1), 3) / exact - 1.0)
    assert rel[0] < {2: 1e-2, 4: 1e-3, 8: 1e-3}[n_elements]
    if n_elements == 8:
        assert rel.max() < 1e-2


def test_cantilever_error_decreases_with_refinement() -> None:
    errors = []
    for n in (2, 4, 8):
        model = ERLSModel(single_link(n_elements=n))
        exact = _bending_frequencies(CANTILEVER_BETA_L, model.mechanism.links[0].length_m)
        errors.append(np.abs(_bending_modes(model, np.zeros(1), 3) / exact - 1.0))
    errors = np.array(errors)
    assert np.all(np.diff(errors, axis=0) < 0.0)


def test_pinned_pinned_beam_frequencies() -> None:
    """A straight beam on two pins, assembled from the same elements, against (nπ)² √(EJ/ρA L⁴)."""
    length, n_el = 0.6, 8
    le = length / n_el
    ndof = 3 * (n_el + 1)
    m = np.zeros((ndof, ndof))
    k = np.zeros((ndof, ndof))
    for e in range(n_el):
        idx = slice(3 * e, 3 * e + 6)
        m[idx, idx] += element_mass(RHO_A, le)
        k[idx, idx] += element_stiffness(E * AREA, E * I, le)
    keep = [i for i in range(ndof) if i not in (0, 1, ndof - 3, ndof - 2)]
    lam = scipy.linalg.eigh(k[np.ix_(keep, keep)], m[np.ix_(keep, keep)], eigvals_only=True)
    freqs = np.sqrt(lam) / (2 * np.pi)
    exact = _bending_frequencies(np.pi * np.arange(1, 4), length)
    np.testing.assert_allclose(freqs[:3], exact, rtol=5e-3)


def test_rigid_erls_motion_strains_nothing(five_bar_model, circle_configurations) -> None:
    for q in circle_configurations:
        mats = five_bar_model.matrices(q)
        ks = mats["K_full"] @ mats["S"]
        assert np.abs(ks).max() < 1e-12 * np.abs(mats["K_full"]).max()


def test_mass_matrix_is_symmetric_positive_definite_along_the_circle(
    five_bar_model, circle_configurations
) -> None:
    for q in circle_configurations:
        mass = five_bar_model.matrices(q)["mass"]
        np.testing.assert_allclose(mass, mass.T, rtol=0.0, atol=1e-14 * np.abs(mass).max())
        ev = np.linalg.eigvalsh(mass)
        assert ev.min() > 0.0
        assert ev.max() / ev.min() < 1e7  # well posed (the S-rows pitfall gives ~1e17)


def test_five_bar_has_the_papers_24_elastic_coordinates(five_bar_model) -> None:
    assert five_bar_model.n_u == 24
    assert five_bar_model.n_x == 52


def test_model_data_names_the_arrays_of_the_model(five_bar_model) -> None:
    model = five_bar_model
    data = model.data
    assert isinstance(data, compiled.ModelData)
    assert isinstance(data.kinematics, compiled.KinematicsData)
    assert isinstance(data.fem, compiled.FemData)
    assert (data.n_u, data.n_q) == (model.n_u, model.n_q)
    assert data.fem.free_dofs is model.dofs.free
    assert data.kinematics.actuated_links is model.linkage.q_links
    assert data.fem.torque_map.shape == (model.dofs.n_full, model.n_q)
    x = model.state(np.radians([150.0, 30.0]), qd=[0.5, -0.3])
    tau = np.array([0.1, -0.2])
    assert np.array_equal(compiled.rhs(x, tau, data), model.rhs(x, tau))
    assert compiled.energies(x, data) == model.energies(x)


def _deformed_five_bar(n_elements: int, qd: list[float]) -> tuple[ERLSModel, np.ndarray]:
    """The paper's five-bar with ``n_elements`` per link, and a state with random elastic terms."""
    model = ERLSModel(build_mechanism("five-bar", load_parameter_set("paper-5r"), n_elements))
    rng = np.random.default_rng(n_elements)
    x = model.state(
        np.radians([150.0, 30.0]),
        u=1e-4 * rng.standard_normal(model.n_u),
        qd=qd,
        ud=1e-2 * rng.standard_normal(model.n_u),
    )
    return model, x


@pytest.mark.parametrize("n_elements", [2, 8])
def test_state_derivative_solves_equation_2_with_the_dense_matrices(n_elements: int) -> None:
    # at q̇ = 0 (no gyroscopic or convective terms) the second half of f(x, τ) is the dense
    # coupled mass matrix's solve of eq. 2's right-hand side, with M and K assembled in full
    model, x = _deformed_five_bar(n_elements, [0.0, 0.0])
    tau = np.array([0.1, -0.2])
    mats = model.matrices(x[model.n_u : model.n_u + model.n_q])
    M, K, S, P = mats["M_full"], mats["K_full"], mats["S"], mats["P"]
    alpha, beta = model.mechanism.rayleigh_alpha_per_s, model.mechanism.rayleigh_beta_s
    nr = model.n_u + model.n_q
    uf, udf = P @ x[: model.n_u], P @ x[nr : nr + model.n_u]
    torque = np.zeros(model.dofs.n_full)
    torque[model.dofs.root_rotation] = tau
    h = np.concatenate(
        [-P.T @ (alpha * M @ udf + beta * K @ udf + K @ uf), S.T @ (torque - alpha * M @ udf)]
    )
    expected = np.linalg.solve(mats["mass"], h)
    got = compiled.rhs(x, tau, model.data)[nr:]
    np.testing.assert_allclose(got, expected, rtol=0.0, atol=1e-9 * np.abs(expected).max())


@pytest.mark.parametrize("n_elements", [2, 8])
def test_mass_form_of_the_jacobian_gives_its_lower_blocks(n_elements: int) -> None:
    model, x = _deformed_five_bar(n_elements, [1.0, -2.0])
    tau = np.array([0.1, -0.2])
    A, _ = compiled.jacobian(x, tau, model.data)
    mass, r1, r2, _, first, position = compiled.jacobian_mass_form(x, tau, model.data)
    nr = model.n_u + model.n_q
    lower = np.tril(mass)
    for i in range(nr):  # only the envelope is set
        lower[i, : first[i]] = 0.0
    full = lower + np.tril(lower, -1).T
    beyond = np.arange(nr)[None, :] < np.maximum(first[:, None], first[None, :])
    assert np.all(r1[beyond] == 0.0) and np.all(r2[beyond] == 0.0)
    blocks = np.linalg.solve(full, np.hstack([r1, r2]))
    back = np.empty_like(blocks)  # rows and columns back in the order of x
    back[:, :] = blocks[position][:, np.concatenate([position, nr + position])]
    np.testing.assert_allclose(back, A[nr:], rtol=0.0, atol=1e-9 * np.abs(A[nr:]).max())


def test_open_loop_energies_are_those_of_the_compiled_kernel(five_bar_model) -> None:
    model = five_bar_model
    run = simulate(model, model.state(np.radians([150.0, 30.0])), [0.05, -0.03], 0.02)
    each = np.array([compiled.energies(x, model.data) for x in run.x])
    assert np.array_equal(each, np.column_stack([run.kinetic, run.elastic]))


def test_only_dynamics_imports_its_private_kernels() -> None:
    src = Path(flexlink.__file__).parent
    private = re.compile(r"dynamics\._kernels|from flexlink\.dynamics import [^\n]*\b_kernels\b")
    users = [
        str(path.relative_to(src))
        for path in src.rglob("*.py")
        if path.parent.name != "dynamics" and private.search(path.read_text(encoding="utf-8"))
    ]
    assert users == []


def test_free_condition_has_rigid_modes_and_higher_frequencies(five_bar_model) -> None:
    q = np.radians([161.35, 18.65])
    locked = modal_analysis(five_bar_model, q, "locked")
    free = modal_analysis(five_bar_model, q, "free")
    assert np.abs(free.rigid_eigenvalues).max() < 1e-3
    # releasing the motors removes constraints: frequencies interlace, the lowest cannot drop
    assert free.frequencies_hz.size == locked.frequencies_hz.size
    assert free.frequencies_hz[0] >= locked.frequencies_hz[0]


def test_linearisation_equals_central_finite_differences(five_bar_model) -> None:
    model = five_bar_model
    rng = np.random.default_rng(3)
    q = np.radians([150.0, 30.0])
    x = model.state(q, u=1e-5 * rng.standard_normal(24), qd=[1.0, -2.0])
    x[26:50] = 1e-3 * rng.standard_normal(24)
    tau = np.array([0.3, -0.2])
    A, B = model.linearize(x, tau)

    def f(z: np.ndarray, t: np.ndarray = tau) -> np.ndarray:
        return compiled.rhs(z, t, model.data)

    def fd4(fun, z: np.ndarray, i: int, h: float) -> np.ndarray:
        dz = np.zeros(z.size)
        dz[i] = h
        return (8 * (fun(z + dz) - fun(z - dz)) - (fun(z + 2 * dz) - fun(z - 2 * dz))) / (12 * h)

    n_u, n_q = model.n_u, model.n_q
    nonlinear = set(range(n_u, n_u + n_q)) | set(range(2 * n_u + n_q, model.n_x))
    for i in range(model.n_x):
        scale = 1e-5 if i < n_u else 1e-3 if n_u + n_q <= i < 2 * n_u + n_q else 1.0
        col = fd4(f, x, i, scale * (1e-2 if i in nonlinear else 1.0))
        assert np.linalg.norm(A[:, i] - col) <= 1e-5 * np.linalg.norm(col), i
    for j in range(n_q):
        col = fd4(lambda t: f(x, t), tau, j, 0.1)
        assert np.linalg.norm(B[:, j] - col) <= 1e-5 * np.linalg.norm(col)


def test_rotor_inertia_adds_to_the_crank_inertia_only() -> None:
    base = load_parameter_set("steel-single-link")
    bare = ERLSModel(single_link(base))
    hub = ERLSModel(single_link(base.with_changes(rotor_inertia_kg_m2=(0.01,))))
    mb, mh = bare.matrices([0.0])["mass"], hub.matrices([0.0])["mass"]
    diff = mh - mb
    assert diff[-1, -1] == pytest.approx(0.01)
    diff[-1, -1] = 0.0
    assert np.abs(diff).max() == 0.0
