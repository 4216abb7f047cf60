"""Modal analysis of the linearised ERLS model at rest, motors locked or free."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from flexlink.dynamics.model import ERLSModel
from flexlink.errors import ParameterError

__all__ = ["CONDITIONS", "ModalResult", "modal_analysis"]

CONDITIONS = ("locked", "free")
"""``locked``: motors hold q fixed; ``free``: zero torque, cranks free to turn."""


@dataclass(frozen=True)
class ModalResult:
    """Natural frequencies (Hz, ascending) and mass-normalised mode shapes (columns)."""

    condition: str
    q: np.ndarray
    frequencies_hz: np.ndarray
    shapes: np.ndarray
    rigid_eigenvalues: np.ndarray


def modal_analysis(
    model: ERLSModel, q: np.ndarray | list[float], condition: str = "locked"
) -> ModalResult:
    """Undamped natural frequencies of small vibrations about the rest configuration ``q``.

    With the motors ``locked`` the eigenproblem is ``PᵀKP φ = ω² PᵀMP φ`` over the elastic
    coordinates. With the motors ``free`` it is posed over ``[u, q]`` with the coupled mass matrix
    of eq. 2 and stiffness ``blkdiag(PᵀKP, 0)``; its ``n_q`` rigid-body eigenvalues (zero up to
    round-off, returned in ``rigid_eigenvalues``) are dropped from the frequencies.
    """
    if condition not in CONDITIONS:
        raise ParameterError(f"condition must be one of {', '.join(CONDITIONS)}, got {condition!r}")
    q = np.asarray(q, dtype=float)
    mats = model.matrices(q)
    k_rr = mats["stiffness"]
    if condition == "locked":
        mass, stiff = mats["mass"][: model.n_u, : model.n_u], k_rr
        n_rigid = 0
    else:
        mass = mats["mass"]
        stiff = np.zeros_like(mass)
        stiff[: model.n_u, : model.n_u] = k_rr
        n_rigid = model.n_q
    lam, vec = scipy.linalg.eigh(stiff, mass)
    order = np.argsort(lam)
    lam, vec = lam[order], vec[:, order]
    rigid = lam[:n_rigid]
    elastic = np.clip(lam[n_rigid:], 0.0, None)
    return ModalResult(
        condition=condition,
        q=q,
        frequencies_hz=np.sqrt(elastic) / (2.0 * np.pi),
        shapes=vec[:, n_rigid:],
        rigid_eigenvalues=rigid,
    )
