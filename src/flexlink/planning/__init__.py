"""Trajectory planning: Cartesian paths, via-points by inverse kinematics, time-jerk planner.

Typical use (the paper's circle with the documented defaults)::

    from flexlink.planning import plan_paper_circle
    traj = plan_paper_circle()
    ref = traj.sample(0.3)              # q, qd, qdd, qddd at t = 0.3 s
    horizon = traj.preview(0.3, 5, 1e-3)  # the next 5 samples for the MPC
    ee = traj.cartesian(0.3)            # end-effector position, velocity, acceleration
"""

from flexlink.planning.paths import (
    PAPER_CIRCLE_CENTER_M,
    PAPER_CIRCLE_RADIUS_M,
    Circle,
    Path,
    Polyline,
    Segment,
    paper_circle,
)
from flexlink.planning.planner import (
    DEFAULT_N_VIA,
    PlannerSettings,
    default_linkage,
    plan,
    plan_paper_circle,
)
from flexlink.planning.primitives import (
    PRIMITIVES,
    SEVENTH_ORDER_LAW,
    polynomial_trajectory,
    spline_trajectory,
)
from flexlink.planning.splines import (
    interpolating_spline,
    jerk_integral,
    jerk_integral_gradient,
    peak_abs,
    to_ppoly,
)
from flexlink.planning.time_jerk import (
    DEFAULT_ACCELERATION_RAD_S2,
    DEFAULT_JERK_RAD_S3,
    DEFAULT_K_JERK,
    DEFAULT_K_TIME,
    DEFAULT_VELOCITY_RAD_S,
    KinematicBounds,
    TimeJerkResult,
    bound_ratio,
    optimise_intervals,
)
from flexlink.planning.trajectory import (
    CartesianSample,
    PathDeviation,
    PathTimeLaw,
    PlanInfo,
    SplineLaw,
    Trajectory,
    TrajectorySample,
)
from flexlink.planning.via_points import (
    DEFAULT_END_CLUSTERING,
    ViaPoints,
    via_parameters,
    via_points,
)

__all__ = [
    "DEFAULT_ACCELERATION_RAD_S2",
    "DEFAULT_END_CLUSTERING",
    "DEFAULT_JERK_RAD_S3",
    "DEFAULT_K_JERK",
    "DEFAULT_K_TIME",
    "DEFAULT_N_VIA",
    "DEFAULT_VELOCITY_RAD_S",
    "PAPER_CIRCLE_CENTER_M",
    "PAPER_CIRCLE_RADIUS_M",
    "PRIMITIVES",
    "SEVENTH_ORDER_LAW",
    "CartesianSample",
    "Circle",
    "KinematicBounds",
    "Path",
    "PathDeviation",
    "PathTimeLaw",
    "PlanInfo",
    "PlannerSettings",
    "Polyline",
    "Segment",
    "SplineLaw",
    "TimeJerkResult",
    "Trajectory",
    "TrajectorySample",
    "ViaPoints",
    "bound_ratio",
    "default_linkage",
    "interpolating_spline",
    "jerk_integral",
    "jerk_integral_gradient",
    "optimise_intervals",
    "paper_circle",
    "peak_abs",
    "plan",
    "plan_paper_circle",
    "polynomial_trajectory",
    "spline_trajectory",
    "to_ppoly",
    "via_parameters",
    "via_points",
]
