"""Via-points: points along a Cartesian path mapped to joint space by inverse kinematics.

Spacing. Between the path's ends and corners the via-points are spaced in the path parameter by
``s = (1 − β) u + β (1 − cos π u) / 2`` (``u`` uniform, ``β`` = ``end_clustering``), i.e. denser
near the ends of each piece. Near a start from rest the planned joint motion is slow, and the
quintic's zero end velocity and acceleration leave it too few degrees of freedom to follow the
curvature of the joint-space path over a long first span; clustering shortens those spans. On the
paper's circle with 31 via-points this brings the end-effector's deviation from the circle from
≈ 60 µm (uniform spacing) to ≈ 0.3 µm (β = 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexlink.errors import KinematicsError, PlanningError
from flexlink.mechanisms import (
    DEFAULT_WORKING_MODE,
    SINGULARITY_THRESHOLD,
    Linkage,
    inverse_kinematics,
)
from flexlink.planning.paths import Path
from flexlink.validation import finite, positive

__all__ = ["DEFAULT_END_CLUSTERING", "ViaPoints", "via_parameters", "via_points"]

DEFAULT_END_CLUSTERING = 1.0
"""β of the via-point spacing (0 = uniform in arc length, 1 = cosine-clustered at the ends)."""

_CHECKS_PER_INTERVAL = 3  # extra path points checked for reach/singularity between via-points


@dataclass(frozen=True)
class ViaPoints:
    """Via-points of a path.

    Attributes
    ----------
    s
        Path parameters, shape ``(n,)``, from 0 to 1.
    points_m
        Cartesian points (m), shape ``(n, 2)``.
    q_rad
        Joint values (rad), shape ``(n, n_q)``, continuous (unwrapped) along the path.
    mode
        The working mode of the inverse kinematics.
    """

    s: np.ndarray
    points_m: np.ndarray
    q_rad: np.ndarray
    mode: str

    @property
    def count(self) -> int:
        """Number of via-points."""
        return int(self.s.size)


def via_parameters(
    path: Path, n_via: int, end_clustering: float = DEFAULT_END_CLUSTERING
) -> np.ndarray:
    """Path parameters of ``n_via`` via-points including the path's ends and corners.

    The ``n_via − 1`` intervals are shared among the pieces between corners in proportion to their
    length (at least one each); inside each piece the spacing follows the module docstring.

    Raises
    ------
    PlanningError
        If ``n_via < 2``, too few for the corners, or ``end_clustering`` is not in [0, 1].
    """
    if isinstance(n_via, bool) or not isinstance(n_via, (int, np.integer)) or n_via < 2:
        raise PlanningError(f"n_via must be an integer >= 2 (start and end), got {n_via!r}")
    beta = finite(end_clustering, "end_clustering", PlanningError)
    if not 0.0 <= beta <= 1.0:
        raise PlanningError(f"end_clustering must be in [0, 1], got {beta:g}")
    corners = path.corners()
    pieces = np.diff(corners)
    n_int = int(n_via) - 1
    if n_int < pieces.size:
        raise PlanningError(
            f"n_via = {n_via} is too few for a path with {pieces.size} segment(s): "
            f"need at least {pieces.size + 1}"
        )
    counts = np.maximum(1, np.floor(pieces / pieces.sum() * n_int).astype(int))
    while counts.sum() < n_int:  # hand out the rest to the pieces with the longest intervals
        counts[np.argmax(pieces / counts)] += 1
    while counts.sum() > n_int:
        counts[np.argmax(np.where(counts > 1, counts / pieces, -np.inf))] -= 1
    out = [np.array([0.0])]
    for a, b, m in zip(corners[:-1], corners[1:], counts, strict=True):
        u = np.arange(1, m + 1) / m
        w = (1.0 - beta) * u + beta * 0.5 * (1.0 - np.cos(np.pi * u))
        out.append(a + (b - a) * w)
    s = np.concatenate(out)
    s[-1] = 1.0
    return s


def _ik(linkage: Linkage, point: np.ndarray, mode: str, threshold: float, where: str) -> np.ndarray:
    try:
        return inverse_kinematics(linkage, point, mode=mode, threshold=threshold)
    except KinematicsError as exc:
        raise KinematicsError(f"{where}: {exc}") from None


def via_points(
    path: Path,
    linkage: Linkage,
    n_via: int,
    mode: str = DEFAULT_WORKING_MODE,
    singularity_threshold: float = SINGULARITY_THRESHOLD,
    end_clustering: float = DEFAULT_END_CLUSTERING,
) -> ViaPoints:
    """Via-points of ``path`` and their inverse kinematics in working mode ``mode``.

    Besides the via-points, three path points inside every interval are checked, so that a path
    leaving the workspace or passing near a singularity between via-points is reported too.

    Raises
    ------
    KinematicsError
        Naming the via-point (or the interval) and the path parameter, with the inverse
        kinematics' reason: how far outside the workspace, or the singularity measure and threshold.
    PlanningError
        For bad settings.
    """
    threshold = positive(singularity_threshold, "singularity_threshold", PlanningError)
    s = via_parameters(path, n_via, end_clustering)
    pts = path.point(s)
    n = s.size
    q = np.array(
        [
            _ik(linkage, p, mode, threshold, f"via-point {i + 1} of {n} (s = {s[i]:.4f})")
            for i, p in enumerate(pts)
        ]
    )
    # Check the path between via-points, and unwrap the angles along the dense sequence so that
    # a crank turning by more than π between two via-points stays continuous.
    m = _CHECKS_PER_INTERVAL + 1
    dense = [q[0]]
    for i in range(n - 1):
        for k in range(1, m):
            si = s[i] + k / m * (s[i + 1] - s[i])
            where = f"path point at s = {si:.4f} between via-points {i + 1} and {i + 2}"
            dense.append(_ik(linkage, path.point(si), mode, threshold, where))
        dense.append(q[i + 1])
    q = np.unwrap(np.array(dense), axis=0)[::m]
    return ViaPoints(s=s, points_m=pts, q_rad=q, mode=mode)
