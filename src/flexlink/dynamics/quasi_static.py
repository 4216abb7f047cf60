"""Inverse dynamics of the flexible model along a prescribed rigid motion.

Given the crank motion ``q(t)``, ``q̇(t)``, ``q̈(t)``, find the elastic coordinates ``u(t)`` and the
motor torques ``τ(t)`` with which the ERLS equations (paper eq. 2) produce exactly that crank
acceleration while the links are in quasi-static equilibrium under the motion's inertial loads
(``u̇ = ü = 0``: the bending a motion much slower than the lowest elastic mode causes, without
free vibration). For fixed ``(q, q̇)`` the state derivative is affine in ``u`` and ``τ``, so at
each instant

.. math::

    \\begin{bmatrix} A_{üu} & B_ü \\\\ A_{q̈u} & B_{q̈} \\end{bmatrix}
    \\begin{bmatrix} u \\\\ τ \\end{bmatrix}
    = \\begin{bmatrix} −f_ü(0, q, 0, q̇; 0) \\\\ q̈ − f_{q̈}(0, q, 0, q̇; 0) \\end{bmatrix}

is solved exactly (``A``, ``B`` the exact Jacobian, ``f`` the right-hand side). The torque is the
rigid-body computed torque, since the crank rows carry no stiffness term (``K S = 0``).

Adding the elastic rates and accelerations by a fixed-point iteration over the time grid does
not work: it diverges for every frequency content above the lowest mode, which differentiating
along the grid always brings.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexlink.dynamics.model import ERLSModel
from flexlink.validation import finite_array

__all__ = ["QuasiStaticMotion", "quasi_static_motion"]


@dataclass(frozen=True)
class QuasiStaticMotion:
    """Elastic coordinates and torques along a prescribed motion, one row per sample.

    Attributes
    ----------
    u : numpy.ndarray
        Elastic coordinates (m, rad), shape (N, n_u).
    tau : numpy.ndarray
        Motor torques (N m), shape (N, n_q): the rigid-body computed torque.
    """

    u: np.ndarray
    tau: np.ndarray


def quasi_static_motion(
    model: ERLSModel, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray
) -> QuasiStaticMotion:
    """The quasi-static bending and the torques of ``model`` following ``q`` (module docstring).

    Parameters
    ----------
    model
        The flexible model.
    q, qd, qdd
        Crank angles (rad), rates and accelerations, shape (N, n_q).

    Returns
    -------
    QuasiStaticMotion
        ``u`` and ``tau`` at every sample.
    """
    n_u, n_q = model.n_u, model.n_q
    n = np.asarray(q).reshape(-1, n_q).shape[0]
    q, qd, qdd = (
        finite_array(a, name, n * n_q).reshape(n, n_q)
        for a, name in ((q, "q"), (qd, "qd"), (qdd, "qdd"))
    )
    i_udd = slice(n_u + n_q, 2 * n_u + n_q)
    i_qdd = slice(2 * n_u + n_q, 2 * n_u + 2 * n_q)
    sol = np.empty((n, n_u + n_q))
    zero = np.zeros(n_q)
    for k in range(n):
        x = model.state(q[k], qd=qd[k])
        A, B = model.linearize(x, zero)
        f = model.rhs(x, zero)
        system = np.block([[A[i_udd, :n_u], B[i_udd]], [A[i_qdd, :n_u], B[i_qdd]]])
        sol[k] = np.linalg.solve(system, np.concatenate((-f[i_udd], qdd[k] - f[i_qdd])))
    return QuasiStaticMotion(u=sol[:, :n_u], tau=sol[:, n_u:])
