"""Planar two-node Euler–Bernoulli frame element with an axial degree of freedom.

Local nodal coordinates, in this order: ``(u1, v1, θ1, u2, v2, θ2)`` — axial and transverse
translation and rotation at node 1, then at node 2. Shape functions are linear for the axial
displacement and cubic Hermite for the transverse one.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "OMEGA6",
    "element_gyroscopic",
    "element_mass",
    "element_stiffness",
    "rotation_transform",
    "shape_functions",
]

_OMEGA = np.array([[0.0, -1.0], [1.0, 0.0]])
OMEGA6 = np.zeros((6, 6))
"""``blkdiag(Ω, 0, Ω, 0)`` with ``Ω = [[0, -1], [1, 0]]``: the planar cross-product on each node."""
OMEGA6[0:2, 0:2] = _OMEGA
OMEGA6[3:5, 3:5] = _OMEGA


def shape_functions(xi: float | np.ndarray, length: float) -> np.ndarray:
    """Shape-function matrix ``N`` (2 × 6) at the normalised abscissa ``xi = x / length``.

    Row 0 interpolates the axial displacement, row 1 the transverse one. With an array ``xi`` of
    shape ``(n,)`` the result has shape ``(n, 2, 6)``.
    """
    xi = np.asarray(xi, dtype=float)
    n = np.zeros((*xi.shape, 2, 6))
    n[..., 0, 0] = 1.0 - xi
    n[..., 0, 3] = xi
    n[..., 1, 1] = 1.0 - 3.0 * xi**2 + 2.0 * xi**3
    n[..., 1, 2] = length * (xi - 2.0 * xi**2 + xi**3)
    n[..., 1, 4] = 3.0 * xi**2 - 2.0 * xi**3
    n[..., 1, 5] = length * (-(xi**2) + xi**3)
    return n


def element_mass(mass_per_length: float, length: float) -> np.ndarray:
    """Consistent mass matrix ``∫ ρA Nᵀ N dx`` (6 × 6) of the frame element in local coordinates."""
    l = length
    m = np.array(
        [
            [140.0, 0.0, 0.0, 70.0, 0.0, 0.0],
            [0.0, 156.0, 22.0 * l, 0.0, 54.0, -13.0 * l],
            [0.0, 22.0 * l, 4.0 * l**2, 0.0, 13.0 * l, -3.0 * l**2],
            [70.0, 0.0, 0.0, 140.0, 0.0, 0.0],
            [0.0, 54.0, 13.0 * l, 0.0, 156.0, -22.0 * l],
            [0.0, -13.0 * l, -3.0 * l**2, 0.0, -22.0 * l, 4.0 * l**2],
        ]
    )
    return mass_per_length * l / 420.0 * m


def element_stiffness(
    axial_stiffness: float, bending_stiffness: float, length: float
) -> np.ndarray:
    """Stiffness matrix (6 × 6) from ``EA`` (axial) and ``EJ`` (bending) in local coordinates."""
    l = length
    k = np.zeros((6, 6))
    a = axial_stiffness / l
    k[np.ix_([0, 3], [0, 3])] = a * np.array([[1.0, -1.0], [-1.0, 1.0]])
    b = bending_stiffness / l**3
    k[np.ix_([1, 2, 4, 5], [1, 2, 4, 5])] = b * np.array(
        [
            [12.0, 6.0 * l, -12.0, 6.0 * l],
            [6.0 * l, 4.0 * l**2, -6.0 * l, 2.0 * l**2],
            [-12.0, -6.0 * l, 12.0, -6.0 * l],
            [6.0 * l, 2.0 * l**2, -6.0 * l, 4.0 * l**2],
        ]
    )
    return k


def element_gyroscopic(mass_per_length: float, length: float) -> np.ndarray:
    """Skew matrix ``G_e = ∫ ρA (n_tᵀ n_a − n_aᵀ n_t) dx`` (6 × 6), in closed form.

    With it, the gyroscopic-like matrix of an element whose ERLS link turns at ``ω`` is
    ``M_G = ω Tᵀ (G_e − m_e Ω6) T`` (see :func:`rotation_transform`).
    """
    l = length
    c = np.zeros((6, 6))  # c[i, j] = ∫ n_t,i n_a,j dξ
    c[1, 0], c[1, 3] = 7.0 / 20.0, 3.0 / 20.0
    c[4, 0], c[4, 3] = 3.0 / 20.0, 7.0 / 20.0
    c[2, 0], c[2, 3] = l / 20.0, l / 30.0
    c[5, 0], c[5, 3] = -l / 30.0, -l / 20.0
    return mass_per_length * l * (c - c.T)


def rotation_transform(angle: float) -> np.ndarray:
    """``T = blkdiag(Rᵀ, 1, Rᵀ, 1)``: maps global nodal coordinates of an element to local ones."""
    c, s = np.cos(angle), np.sin(angle)
    rt = np.array([[c, s], [-s, c]])
    t = np.eye(6)
    t[0:2, 0:2] = rt
    t[3:5, 3:5] = rt
    return t
