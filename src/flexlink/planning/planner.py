"""One entry point: plan a Cartesian path into a joint :class:`Trajectory` with given settings.

Defaults (for the paper's circle: centre (0.150, 0.510) m, r = 0.10 m, θ 0 → 2π) and why:

* ``primitive = "quintic"``: the paper plans "as in [12]", Gasparetto & Zanotto's time-jerk method.
* ``n_via = 31`` cosine-clustered via-points (see :mod:`flexlink.planning.via_points`): the
  end-effector path then stays within ≈ 0.3 µm of the circle (the target is < 10 µm; 25 points
  give ≈ 2.4 µm, 20 give ≈ 15 µm) and the plan takes a few tens of milliseconds.
* ``k_time = 1``, ``k_jerk = 5·10⁻⁶``: the optimum duration scales as ``(k_J/k_T)^(1/6)``;
  this ratio gives ≈ 0.97 s for the circle, the "fast, extensive motion" of the paper (peaks
  ≈ 3.4 rad/s, 33 rad/s², 540 rad/s³ on the cranks). Faster circles excite the links much more
  (the design notes measured ≈ 1.8 mm elastic end-effector displacement at 1 s, ≈ 5 mm at 0.6 s).
* bounds 6 rad/s, 80 rad/s², 2000 rad/s³ per crank: safety limits of a direct-drive crank that the
  default circle stays well inside (they bind when ``k_T/k_J`` is raised about 1000-fold).
* ``mode = "out-out"``: the working mode of the paper's figure (both elbows outward).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

from flexlink.errors import PlanningError
from flexlink.mechanisms import (
    DEFAULT_WORKING_MODE,
    SINGULARITY_THRESHOLD,
    WORKING_MODES,
    Linkage,
    five_bar,
)
from flexlink.planning.paths import Path, paper_circle
from flexlink.planning.primitives import PRIMITIVES, polynomial_trajectory, spline_trajectory
from flexlink.planning.residual_vibration import ResidualVibration
from flexlink.planning.time_jerk import DEFAULT_K_JERK, DEFAULT_K_TIME, KinematicBounds
from flexlink.planning.trajectory import Trajectory
from flexlink.planning.via_points import DEFAULT_END_CLUSTERING, via_parameters, via_points
from flexlink.validation import finite, positive, positive_int

__all__ = ["DEFAULT_N_VIA", "PlannerSettings", "default_linkage", "plan", "plan_paper_circle"]

DEFAULT_N_VIA = 31
"""Default number of via-points (see the module docstring)."""


@dataclass(frozen=True)
class PlannerSettings:
    """Settings of :func:`plan`, validated at creation.

    Parameters
    ----------
    primitive
        ``"quintic"`` (time-jerk planner), ``"cubic"`` or ``"polynomial"`` (7th-order time law).
    n_via
        Number of via-points (≥ 2, including start and end).
    k_time, k_jerk
        Weights of ``k_T N Σh + k_J Σ∫q⃛²`` (> 0).
    bounds
        Per-joint bounds on |q̇|, |q̈|, |q⃛|.
    duration_s
        Duration of the ``polynomial`` primitive (s).
    mode
        Working mode of the inverse kinematics.
    singularity_threshold
        Smallest admissible singularity measure (|sin| of the dyad angles) along the path.
    end_clustering
        Via-point clustering towards the ends, in [0, 1].
    max_iterations
        SLSQP iteration limit per phase.
    samples_per_span
        Points per span where the optimiser imposes the bounds (the result is checked exactly).
    vibration, k_vibration
        Modes whose residual vibration the quintic and cubic planners minimise, at the duration
        the time-jerk objective chose, with weight ``k_vibration`` per rad² (``None`` or 0: off;
        :class:`~flexlink.planning.residual_vibration.ResidualVibration`).
    """

    primitive: str = "quintic"
    n_via: int = DEFAULT_N_VIA
    k_time: float = DEFAULT_K_TIME
    k_jerk: float = DEFAULT_K_JERK
    bounds: KinematicBounds = field(default_factory=KinematicBounds)
    duration_s: float = 1.0
    mode: str = DEFAULT_WORKING_MODE
    singularity_threshold: float = SINGULARITY_THRESHOLD
    end_clustering: float = DEFAULT_END_CLUSTERING
    max_iterations: int = 500
    samples_per_span: int = 8
    vibration: ResidualVibration | None = None
    k_vibration: float = 0.0

    def __post_init__(self) -> None:
        if self.primitive not in PRIMITIVES:
            raise PlanningError(
                f"primitive must be one of {', '.join(PRIMITIVES)}, got {self.primitive!r}"
            )
        if isinstance(self.n_via, bool) or not isinstance(self.n_via, int) or self.n_via < 2:
            raise PlanningError(
                f"n_via must be an integer >= 2 (start and end), got {self.n_via!r}"
            )
        if self.primitive == "polynomial" and self.n_via < 6:
            raise PlanningError(
                f"n_via must be >= 6 with the polynomial primitive (its joint path is a quintic "
                f"interpolant of the via-points), got {self.n_via}"
            )
        for name in ("k_time", "k_jerk", "duration_s", "singularity_threshold"):
            object.__setattr__(self, name, positive(getattr(self, name), name, PlanningError))
        if not isinstance(self.bounds, KinematicBounds):
            raise PlanningError(f"bounds must be KinematicBounds, got {type(self.bounds).__name__}")
        if self.mode not in WORKING_MODES:
            raise PlanningError(
                f"unknown working mode {self.mode!r}; valid: {', '.join(WORKING_MODES)}"
            )
        beta = finite(self.end_clustering, "end_clustering", PlanningError)
        if not 0.0 <= beta <= 1.0:
            raise PlanningError(f"end_clustering must be in [0, 1], got {beta:g}")
        for name in ("max_iterations", "samples_per_span"):
            positive_int(getattr(self, name), name, PlanningError)
        if self.vibration is not None and not isinstance(self.vibration, ResidualVibration):
            raise PlanningError(
                f"vibration must be ResidualVibration or None, got {type(self.vibration).__name__}"
            )
        if not (np.isfinite(self.k_vibration) and self.k_vibration >= 0.0):
            raise PlanningError(f"k_vibration must be >= 0, got {self.k_vibration!r}")

    def with_(self, **changes: object) -> PlannerSettings:
        """A copy with some settings changed (validated again)."""
        return replace(self, **changes)


@lru_cache(maxsize=1)
def default_linkage() -> Linkage:
    """The ERLS kinematics of the paper's 5-R mechanism (built once; it is not modified)."""
    return Linkage(five_bar())


def plan(
    path: Path | None = None,
    settings: PlannerSettings | None = None,
    linkage: Linkage | None = None,
) -> Trajectory:
    """Plan ``path`` (default: the paper's circle) for ``linkage`` (default: the paper's 5-R).

    Raises
    ------
    KinematicsError
        If the path leaves the workspace or comes too near a singularity (which point, by how much).
    PlanningError
        For bad settings or an optimisation that does not converge.
    """
    start = time.perf_counter()
    path = paper_circle() if path is None else path
    if not isinstance(path, Path):
        raise PlanningError(f"path must be a flexlink Path, got {type(path).__name__}")
    cfg = settings or PlannerSettings()
    link = linkage or default_linkage()
    via_parameters(path, cfg.n_via, cfg.end_clustering)  # cheap validation before any IK
    via = via_points(path, link, cfg.n_via, cfg.mode, cfg.singularity_threshold, cfg.end_clustering)
    if cfg.primitive == "polynomial":
        traj = polynomial_trajectory(
            via, path, link, cfg.duration_s, cfg.k_time, cfg.k_jerk, cfg.bounds
        )
    else:
        traj = spline_trajectory(
            via, path, link, degree=5 if cfg.primitive == "quintic" else 3,
            k_time=cfg.k_time, k_jerk=cfg.k_jerk, bounds=cfg.bounds,
            max_iterations=cfg.max_iterations, samples_per_span=cfg.samples_per_span,
            vibration=cfg.vibration, k_vibration=cfg.k_vibration,
        )  # fmt: skip
    traj.info = replace(traj.info, planning_time_s=time.perf_counter() - start)
    return traj


def plan_paper_circle(settings: PlannerSettings | None = None) -> Trajectory:
    """The paper's circle planned with ``settings`` (default: the documented defaults)."""
    return plan(paper_circle(), settings)
