"""Cartesian paths of the end-effector: circle (arc), straight segment and polyline.

Every path is parametrised by its normalised arc length ``s ∈ [0, 1]``: ``point(s)`` gives the
position (m), ``distance(p)`` the exact distance (m) of points ``p`` from the geometric path.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from flexlink.errors import PlanningError
from flexlink.validation import finite, finite_array, positive

__all__ = [
    "PAPER_CIRCLE_CENTER_M",
    "PAPER_CIRCLE_RADIUS_M",
    "Circle",
    "Path",
    "Polyline",
    "Segment",
    "paper_circle",
]

PAPER_CIRCLE_CENTER_M = (0.150, 0.510)
"""Centre of the paper's circular task (m)."""
PAPER_CIRCLE_RADIUS_M = 0.10
"""Radius of the paper's circular task (m)."""


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = b - a
    u = np.clip(((p - a) @ d) / float(d @ d), 0.0, 1.0)
    return np.hypot(*(p - (a + u[:, None] * d)).T)


class Path(ABC):
    """A planar Cartesian path parametrised by normalised arc length ``s ∈ [0, 1]``."""

    kind: str = "path"

    @property
    @abstractmethod
    def length_m(self) -> float:
        """Arc length of the path (m)."""

    @abstractmethod
    def point(self, s: np.ndarray | float) -> np.ndarray:
        """Positions (m), shape ``(n, 2)`` for ``n`` parameters (``(2,)`` for a scalar)."""

    @abstractmethod
    def distance(self, points: np.ndarray) -> np.ndarray:
        """Exact distance (m) of each point (``(n, 2)``) from the geometric path."""

    def corners(self) -> np.ndarray:
        """Parameters of points the via-points must include (ends and corners), increasing."""
        return np.array([0.0, 1.0])

    def describe(self) -> dict[str, object]:
        """A JSON-ready description of the path."""
        return {"kind": self.kind, "length_m": self.length_m}

    @staticmethod
    def _param(s: np.ndarray | float) -> tuple[np.ndarray, bool]:
        arr = np.asarray(s, dtype=float)
        return np.clip(arr.reshape(-1), 0.0, 1.0), arr.ndim == 0


@dataclass(frozen=True)
class Circle(Path):
    """Circle or arc ``C + r (cos θ, sin θ)``, ``θ = start + direction · sweep · s``.

    Parameters
    ----------
    center_m
        Centre (m).
    radius_m
        Radius (m), > 0.
    start_angle_rad
        Angle of the first point from the +x axis (rad).
    direction
        +1 counter-clockwise, −1 clockwise.
    sweep_rad
        Swept angle (rad), in (0, 2π]; 2π is the full circle.
    """

    center_m: tuple[float, float] = PAPER_CIRCLE_CENTER_M
    radius_m: float = PAPER_CIRCLE_RADIUS_M
    start_angle_rad: float = 0.0
    direction: int = 1
    sweep_rad: float = 2.0 * math.pi
    kind = "circle"

    def __post_init__(self) -> None:
        c = finite_array(self.center_m, "circle center_m", length=2, error=PlanningError)
        object.__setattr__(self, "center_m", (float(c[0]), float(c[1])))
        object.__setattr__(self, "radius_m", positive(self.radius_m, "radius_m", PlanningError))
        object.__setattr__(
            self, "start_angle_rad", finite(self.start_angle_rad, "start_angle_rad", PlanningError)
        )
        if self.direction not in (1, -1):
            raise PlanningError(f"direction must be +1 (CCW) or -1 (CW), got {self.direction!r}")
        sweep = positive(self.sweep_rad, "sweep_rad", PlanningError)
        if sweep > 2.0 * math.pi * (1.0 + 1e-12):
            raise PlanningError(f"sweep_rad must be in (0, 2π], got {sweep:g}")
        object.__setattr__(self, "sweep_rad", min(sweep, 2.0 * math.pi))

    @property
    def length_m(self) -> float:
        """Arc length ``r · sweep`` (m)."""
        return self.radius_m * self.sweep_rad

    @property
    def closed(self) -> bool:
        """Whether the arc is the full circle."""
        return self.sweep_rad >= 2.0 * math.pi

    def angle(self, s: np.ndarray | float) -> np.ndarray:
        """Polar angle θ (rad) at parameter ``s``."""
        u, _ = self._param(s)
        return self.start_angle_rad + self.direction * self.sweep_rad * u

    def point(self, s: np.ndarray | float) -> np.ndarray:
        """Points on the arc (m)."""
        u, scalar = self._param(s)
        th = self.angle(u)
        p = np.array(self.center_m) + self.radius_m * np.column_stack([np.cos(th), np.sin(th)])
        return p[0] if scalar else p

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance from the arc: radial inside its angular range, else to the nearer end."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        rel = p - np.array(self.center_m)
        radial = np.abs(np.hypot(*rel.T) - self.radius_m)
        if self.closed:
            return radial
        phi = self.direction * (np.arctan2(rel[:, 1], rel[:, 0]) - self.start_angle_rad)
        inside = np.mod(phi, 2.0 * math.pi) <= self.sweep_rad
        ends = self.point(np.array([0.0, 1.0]))
        to_ends = np.minimum(np.hypot(*(p - ends[0]).T), np.hypot(*(p - ends[1]).T))
        return np.where(inside, radial, to_ends)

    def describe(self) -> dict[str, object]:
        """A JSON-ready description of the circle."""
        return {
            "kind": self.kind,
            "center_m": list(self.center_m),
            "radius_m": self.radius_m,
            "start_angle_rad": self.start_angle_rad,
            "direction": self.direction,
            "sweep_rad": self.sweep_rad,
            "length_m": self.length_m,
        }


@dataclass(frozen=True)
class Polyline(Path):
    """Straight segments through ``points_m`` (``(n, 2)``, n ≥ 2), traversed in order.

    The via-points always include the corners; the joint splines pass through a corner without
    stopping, so near corners the end-effector path deviates more from the polyline.
    """

    points_m: tuple[tuple[float, float], ...]
    kind = "polyline"

    def __post_init__(self) -> None:
        flat = finite_array(self.points_m, "points_m", error=PlanningError)
        if flat.size % 2 or flat.size < 4:
            raise PlanningError(
                f"points_m needs at least two (x, y) points, got {flat.size} number(s)"
            )
        pts = flat.reshape(-1, 2)
        seg = np.hypot(*np.diff(pts, axis=0).T)
        if np.any(seg <= 0.0):
            i = int(np.flatnonzero(seg <= 0.0)[0])
            raise PlanningError(
                f"points_m: point {i + 1} repeats point {i} ({pts[i].tolist()}); "
                "consecutive points must differ"
            )
        object.__setattr__(self, "points_m", tuple((float(x), float(y)) for x, y in pts))

    @property
    def _pts(self) -> np.ndarray:
        return np.array(self.points_m)

    @property
    def _cum(self) -> np.ndarray:
        seg = np.hypot(*np.diff(self._pts, axis=0).T)
        return np.r_[0.0, np.cumsum(seg)]

    @property
    def length_m(self) -> float:
        """Total length (m)."""
        return float(self._cum[-1])

    def corners(self) -> np.ndarray:
        """Parameters of all the points (ends and corners)."""
        cum = self._cum
        return cum / cum[-1]

    def point(self, s: np.ndarray | float) -> np.ndarray:
        """Points on the polyline (m)."""
        u, scalar = self._param(s)
        cum, pts = self._cum, self._pts
        p = np.column_stack(
            [np.interp(u * cum[-1], cum, pts[:, 0]), np.interp(u * cum[-1], cum, pts[:, 1])]
        )
        return p[0] if scalar else p

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance to the nearest segment (m)."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        pts = self._pts
        return np.min(
            [_segment_distance(p, pts[i], pts[i + 1]) for i in range(len(pts) - 1)], axis=0
        )

    def describe(self) -> dict[str, object]:
        """A JSON-ready description of the polyline."""
        return {
            "kind": self.kind,
            "points_m": [list(p) for p in self.points_m],
            "length_m": self.length_m,
        }


@dataclass(frozen=True)
class Segment(Path):
    """Straight segment from ``start_m`` to ``end_m`` (m)."""

    start_m: tuple[float, float]
    end_m: tuple[float, float]
    kind = "line"

    def __post_init__(self) -> None:
        a = finite_array(self.start_m, "start_m", length=2, error=PlanningError)
        b = finite_array(self.end_m, "end_m", length=2, error=PlanningError)
        if np.array_equal(a, b):
            raise PlanningError(f"a segment needs distinct end points, got {a.tolist()} twice")
        object.__setattr__(self, "start_m", (float(a[0]), float(a[1])))
        object.__setattr__(self, "end_m", (float(b[0]), float(b[1])))

    @property
    def length_m(self) -> float:
        """Length (m)."""
        return float(np.hypot(*(np.array(self.end_m) - np.array(self.start_m))))

    def point(self, s: np.ndarray | float) -> np.ndarray:
        """Points on the segment (m)."""
        u, scalar = self._param(s)
        a, b = np.array(self.start_m), np.array(self.end_m)
        p = a + u[:, None] * (b - a)
        return p[0] if scalar else p

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance to the segment (m)."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        return _segment_distance(p, np.array(self.start_m), np.array(self.end_m))

    def describe(self) -> dict[str, object]:
        """A JSON-ready description of the segment."""
        return {
            "kind": self.kind,
            "start_m": list(self.start_m),
            "end_m": list(self.end_m),
            "length_m": self.length_m,
        }


def paper_circle() -> Circle:
    """The paper's task: centre (0.150, 0.510) m, radius 0.10 m, θ from 0 to 2π (CCW)."""
    return Circle()
