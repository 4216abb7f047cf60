"""Frame element matrices against their definitions and rigid-body properties."""

from __future__ import annotations

import numpy as np
import pytest

from flexlink.fem import (
    OMEGA6,
    element_gyroscopic,
    element_mass,
    element_stiffness,
    rotation_transform,
    shape_functions,
)

RHO_A, EA, EJ, L = 0.282, 200e9 * 3.6e-5, 200e9 * 1.08e-10, 0.15


def _gauss(fun, n=6):
    """∫_0^L fun(x) dx by Gauss–Legendre quadrature (exact for the polynomials here)."""
    xg, wg = np.polynomial.legendre.leggauss(n)
    x = 0.5 * L * (xg + 1.0)
    return sum(0.5 * L * w * fun(xi) for xi, w in zip(x, wg, strict=True))


def _rigid_modes(l: float) -> np.ndarray:
    """Local nodal displacements of rigid translations and a small rigid rotation."""
    return np.array(
        [
            [1.0, 0.0, 0.0, 1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0, 0.0, l, 1.0],
        ]
    ).T


def test_mass_and_stiffness_are_symmetric_and_definite() -> None:
    m = element_mass(RHO_A, L)
    k = element_stiffness(EA, EJ, L)
    np.testing.assert_allclose(m, m.T, atol=0.0)
    np.testing.assert_allclose(k, k.T, atol=0.0)
    assert np.linalg.eigvalsh(m).min() > 0.0
    ev = np.linalg.eigvalsh(k)
    assert ev.min() > -1e-9 * ev.max()
    assert np.sum(ev < 1e-9 * ev.max()) == 3  # exactly the three rigid-body modes


def test_stiffness_has_the_rigid_body_modes_in_its_null_space() -> None:
    k = element_stiffness(EA, EJ, L)
    np.testing.assert_allclose(k @ _rigid_modes(L), 0.0, atol=1e-9 * np.abs(k).max())


def test_mass_matrix_equals_quadrature_of_its_definition() -> None:
    def integrand(x: float) -> np.ndarray:
        n = shape_functions(x / L, L)
        return RHO_A * n.T @ n

    np.testing.assert_allclose(element_mass(RHO_A, L), _gauss(integrand), rtol=1e-12, atol=1e-15)


def test_rigid_kinetic_energy_of_a_rotating_element_is_exact() -> None:
    # a rigid rotation at ω about node 1: ½ ω² ρA L³/3
    omega = 2.0
    v = omega * _rigid_modes(L)[:, 2]
    kinetic = 0.5 * v @ element_mass(RHO_A, L) @ v
    assert kinetic == pytest.approx(0.5 * omega**2 * RHO_A * L**3 / 3.0, rel=1e-12)


@pytest.mark.parametrize("phi", [0.0, 0.7, 2.5])
def test_gyroscopic_closed_form_equals_quadrature_of_its_definition(phi: float) -> None:
    """M_G = ∫ ρ (R N T)ᵀ d/dt(R N T) dx, the time derivative taken by central differences."""
    omega, dt = 1.7, 1e-6

    def rnt(angle: float, x: float) -> np.ndarray:
        r = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        return r @ shape_functions(x / L, L) @ rotation_transform(angle)

    def integrand(x: float) -> np.ndarray:
        ddt = (rnt(phi + omega * dt, x) - rnt(phi - omega * dt, x)) / (2.0 * dt)
        return RHO_A * rnt(phi, x).T @ ddt

    t = rotation_transform(phi)
    closed = omega * t.T @ (element_gyroscopic(RHO_A, L) - element_mass(RHO_A, L) @ OMEGA6) @ t
    np.testing.assert_allclose(closed, _gauss(integrand), atol=1e-8 * np.abs(closed).max())


def test_shape_functions_reproduce_rigid_motion_fields() -> None:
    xi = np.linspace(0.0, 1.0, 7)
    n = shape_functions(xi, L)
    rot = n @ _rigid_modes(L)[:, 2]  # small rotation: axial 0, transverse x
    np.testing.assert_allclose(rot[:, 0], 0.0, atol=1e-15)
    np.testing.assert_allclose(rot[:, 1], xi * L, atol=1e-15)
