"""The compiled ERLS model: its data and the numba kernels that compiled code elsewhere calls.

:attr:`ERLSModel.data <flexlink.dynamics.ERLSModel.data>` is a :class:`ModelData`. Pass it, with
the state ``x = [u, q, u̇, q̇]`` and the torques ``τ``, to the kernels of this module, from Python
or from inside another ``@njit`` function (an integrator's loop); they are numba dispatchers
compiled with ``cache=True, nogil=True``, but for :func:`jacobian`, a Python function over
:func:`jacobian_mass_form` and :func:`solve_mass_form`:

.. autosummary::

   rhs
   rhs_into
   rhs_workspace
   keep_mass
   kept_mass
   jacobian
   jacobian_mass_form
   solve_mass_form
   energies
   power_terms

With the full nodal vectors ``u_f = P u``, the ERLS sensitivity ``S = ∂r/∂q`` and convective term
``Ṡq̇``, and the global ``M``, ``K``, ``M_G`` assembled from the element matrices rotated by
``T(φ)``, the right-hand side solves (paper eq. 2)::

    [PᵀMP  PᵀMS ] [ü]   [ Pᵀ(−(2M_G + αM + βK) u̇_f − M Ṡq̇ − K u_f + M g)   ]
    [SᵀMP  SᵀMS ] [q̈] = [ Sᵀ(−(2M_G + αM) u̇_f − M Ṡq̇ + M g) + Sᵀ B_f τ     ]

All ``q`` dependence enters through the link angles and ERLS points, whose derivatives up to
third order are exact, so the Jacobian is exact too.

The comments on the fields in the source give their shapes and units, with ``n_links`` links,
``n_loops`` loop closures, ``n_points`` ERLS points, ``n_full`` full nodal coordinates (``n_u`` of
them free), ``n_el`` beam elements and ``n_q`` actuated joints. Every point and loop closure is
an affine expression ``c + Σ_k w_k e(φ_k)`` in the unit vectors ``e(φ) = (cos φ, sin φ)`` of the
link angles.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

# The kernels live next to their helpers: numba invalidates the on-disk cache of a function
# only when its own source file changes.
from flexlink.dynamics._kernels import (
    energies,
    jacobian_mass_form,
    keep_mass,
    kept_mass,
    power_terms,
    rhs,
    rhs_into,
    rhs_workspace,
    solve_mass_form,
)

__all__ = [
    "FemData",
    "KinematicsData",
    "ModelData",
    "energies",
    "jacobian",
    "jacobian_mass_form",
    "keep_mass",
    "kept_mass",
    "power_terms",
    "rhs",
    "rhs_into",
    "rhs_workspace",
    "solve_mass_form",
]

# numba's on-disk cache knows these classes by name and field types, not field names: after
# swapping fields of the same type, delete the cached kernels (``__pycache__/*.nbi``, ``*.nbc``).


class KinematicsData(NamedTuple):
    """Loop closures and ERLS points of a linkage, as the compiled kinematics reads them."""

    n_links: np.int64  # number of links
    actuated_links: np.ndarray  # (n_q,) int64: the link whose angle is q_j, per actuator
    dependent_links: np.ndarray  # (2 n_loops,) int64: links whose angles the closures fix
    loop_offset: np.ndarray  # (n_loops, 2) m: constant term c of each loop closure
    loop_weights: np.ndarray  # (n_loops, n_links) m: weight w_k of each link in each closure
    loop_dyad_links: np.ndarray  # (n_loops, 2) int64: the two links each loop's dyad solves for
    loop_branch: np.ndarray  # (n_loops,) ±1.0: assembly branch (working mode) of each dyad
    dof_kind: np.ndarray  # (n_full,) int64: 0, 1, 2 for x, y, rotation of each full coordinate
    dof_point: np.ndarray  # (n_full,) int64: ERLS point of each translation (-1 for rotations)
    dof_link: np.ndarray  # (n_full,) int64: link of each rotation (-1 for translations)
    point_offset: np.ndarray  # (n_points, 2) m: constant term c of each ERLS point
    point_weights: np.ndarray  # (n_points, n_links) m: weight w_k of each link in each point


class FemData(NamedTuple):
    """Beam elements, lumped inertias, inputs and gravity in the full nodal coordinates.

    The element matrices are in the link frame, in the element's six coordinates
    ``(x, y, θ)`` of its two nodes (SI: kg, kg m, kg m² for mass; N/m, N, N m for stiffness);
    the assembly rotates them by ``T(φ)`` of their link.
    """

    free_dofs: np.ndarray  # (n_u,) int64: full index of each elastic coordinate (u_f = P u)
    element_link: np.ndarray  # (n_el,) int64: link of each element
    element_dofs: np.ndarray  # (n_el, 6) int64: full coordinates of each element
    element_mass: np.ndarray  # (n_el, 6, 6): consistent mass matrices
    element_mass_source: np.ndarray  # (n_el,) int64: first element of the link with its mass
    element_stiffness: np.ndarray  # (n_el, 6, 6): stiffness matrices
    element_gyroscopic: np.ndarray  # (n_el, 6, 6): G_e with M_G = Σ_e ω_link Tᵀ G_e T
    element_mass_dphi: np.ndarray  # (n_el, 6, 6): Ω6 m − m Ω6, so ∂(TᵀmT)/∂φ = Tᵀ(Ω6 m − m Ω6)T
    element_stiffness_dphi: np.ndarray  # (n_el, 6, 6): the same for the stiffness
    element_gyroscopic_dphi: np.ndarray  # (n_el, 6, 6): the same for the gyroscopic matrix
    lumped_inertia: np.ndarray  # (n_full,) kg or kg m²: rotors and point masses, diagonal of M
    torque_map: np.ndarray  # (n_full, n_q): B_f, nodal load per unit torque (1 at root rotation)
    gravity: np.ndarray  # (n_full,) m/s²: gravitational acceleration of each full coordinate
    # the coupled mass matrix is built and factored with its elastic rows in a narrow-band order
    free_slot: np.ndarray  # (n_full,) int64: row of each full coordinate there, -1 if not free
    coupled_first: np.ndarray  # (n_u,) int64: first column of that matrix's row i


class ModelData(NamedTuple):
    """Everything the compiled kernels need of an :class:`~flexlink.dynamics.ERLSModel`.

    Build it with the model (:attr:`ERLSModel.data <flexlink.dynamics.ERLSModel.data>`); its
    arrays are shared with the model and read, never written, by the kernels.
    """

    kinematics: KinematicsData  # loop closures and ERLS points
    fem: FemData  # element matrices, lumped inertias, inputs, gravity
    n_u: np.int64  # number of elastic coordinates u
    n_q: np.int64  # number of rigid coordinates q (actuated joints)
    rayleigh_alpha: float  # 1/s: mass-proportional Rayleigh damping α
    rayleigh_beta: float  # s: stiffness-proportional Rayleigh damping β


def jacobian(x: np.ndarray, tau: np.ndarray, data: ModelData) -> tuple[np.ndarray, np.ndarray]:
    """Exact ``A = ∂f/∂x`` and ``B = ∂f/∂τ`` of :func:`rhs` (analytic derivatives).

    A Python function over two kernels (compiled code calls :func:`jacobian_mass_form`): the
    mass form, then its solve with the coupled mass matrix in the order of ``x``.

    Parameters
    ----------
    x
        State ``[u, q, u̇, q̇]``, shape ``(2 (n_u + n_q),)``, float64.
    tau
        Actuator torques (N m), shape ``(n_q,)``, float64.
    data
        The model's :class:`ModelData`.

    Returns
    -------
    A : numpy.ndarray
        ``∂f/∂x``, shape ``(n_x, n_x)`` with ``n_x = x.size``; NaN below its first ``n_x / 2``
        rows where the coupled mass matrix is not positive definite.
    B : numpy.ndarray
        ``∂f/∂τ``, shape ``(n_x, n_q)``.
    """
    terms = jacobian_mass_form(np.asarray(x, dtype=float), np.asarray(tau, dtype=float), data)
    return solve_mass_form(*terms)
