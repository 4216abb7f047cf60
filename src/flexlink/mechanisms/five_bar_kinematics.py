"""Inverse kinematics and working modes of the 5-R mechanism."""

from __future__ import annotations

import numpy as np

from flexlink.errors import KinematicsError
from flexlink.mechanisms._kernels import dyad
from flexlink.mechanisms.kinematics import SINGULARITY_THRESHOLD, Linkage
from flexlink.validation import finite_array

__all__ = ["DEFAULT_WORKING_MODE", "WORKING_MODES", "inverse_kinematics", "leg_singularity"]

WORKING_MODES: dict[str, tuple[int, int]] = {
    "out-out": (1, -1),
    "out-in": (1, 1),
    "in-out": (-1, -1),
    "in-in": (-1, 1),
}
"""Working modes: for leg 1 (A–B–C) and leg 2 (E–D–C), whether the elbow (B, D) lies on the
outer side of the line from its ground pivot to C. The value holds the dyad branch signs."""

DEFAULT_WORKING_MODE = "out-out"
"""Both elbows out, the mode of the paper's figure: θ1 ≈ 161.35°, θ4 ≈ 18.65° at (0.15, 0.51) m."""


def _legs(linkage: Linkage) -> list[tuple[str, np.ndarray, float, float]]:
    mech = linkage.mechanism
    if mech.name != "five-bar":
        raise KinematicsError(
            f"inverse kinematics is defined for the five-bar only, not for {mech.name}"
        )
    l1, l2, l3, l4 = (k.length_m for k in mech.links)
    return [
        ("leg 1 (A-B-C)", np.array(mech.joint("A").ground), l1, l2),
        ("leg 2 (E-D-C)", np.array(mech.joint("E").ground), l4, l3),
    ]


def inverse_kinematics(
    linkage: Linkage,
    point: np.ndarray | list[float],
    mode: str = DEFAULT_WORKING_MODE,
    threshold: float = SINGULARITY_THRESHOLD,
) -> np.ndarray:
    """Crank angles ``q = (θ1, θ4)`` (rad) that place the end-effector C at ``point`` (m).

    Raises :class:`KinematicsError` if the point is out of reach (naming the leg and by how much),
    if either leg or the coupler dyad is within ``threshold`` of a singularity, or if the point
    needs the other assembly mode.
    """
    if mode not in WORKING_MODES:
        raise KinematicsError(f"unknown working mode {mode!r}; valid: {', '.join(WORKING_MODES)}")
    c = finite_array(point, "end-effector point", length=2, error=KinematicsError)
    q = np.zeros(2)
    for i, ((name, pivot, a, b), sign) in enumerate(
        zip(_legs(linkage), WORKING_MODES[mode], strict=True)
    ):
        p = c - pivot
        theta_a, theta_b, closure = dyad(a, b, p[0], p[1], float(sign))
        if not abs(closure) <= 1.0:
            d = float(np.hypot(*p))
            lo, hi = abs(a - b), a + b
            off = d - hi if d > hi else lo - d
            raise KinematicsError(
                f"point {c.round(6).tolist()} m is outside the workspace: {name} reaches "
                f"distances [{lo:.6g}, {hi:.6g}] m from its pivot, the point is at {d:.6g} m "
                f"(off by {off:.3g} m)"
            )
        measure = abs(np.sin(theta_b - theta_a))
        if measure < threshold:
            raise KinematicsError(
                f"point {c.round(6).tolist()} m is (near) singular for {name}: |sin| of the "
                f"elbow angle is {measure:.3g}, must be >= {threshold}"
            )
        q[i] = theta_a
    q = np.unwrap(q)
    reached = linkage.end_effector(q)
    if np.linalg.norm(reached - c) > 1e-9:
        raise KinematicsError(
            f"point {c.round(6).tolist()} m needs the other assembly mode of the five-bar "
            "(end-effector below the line B-D); the mechanism is built for C above it"
        )
    measure = linkage.singularity_measures(q)
    if measure.min() < threshold:
        raise KinematicsError(
            f"point {c.round(6).tolist()} m is (near) singular: |sin| of the angle between the "
            f"couplers is {measure.min():.3g}, must be >= {threshold}"
        )
    return q


def leg_singularity(linkage: Linkage, q: np.ndarray | list[float]) -> np.ndarray:
    """``|sin|`` of each leg's elbow angle (crank to coupler) at ``q``: 0 for a stretched leg."""
    phi = linkage.angles(q, order=0, check=False).phi
    return np.array([abs(np.sin(phi[1] - phi[0])), abs(np.sin(phi[2] - phi[3]))])
