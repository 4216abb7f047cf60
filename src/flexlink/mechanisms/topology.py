"""Topology of a planar linkage: joints, flexible links, actuators, and their validation."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from flexlink.errors import KinematicsError, ParameterError
from flexlink.params import BeamSection, Gravity, Material
from flexlink.validation import finite, non_negative, positive, positive_int

__all__ = ["Actuator", "Joint", "Link", "Mechanism"]


@dataclass(frozen=True)
class Joint:
    """A revolute joint; ``ground`` holds its fixed position in metres for a ground pin."""

    name: str
    ground: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.ground is not None:
            if len(self.ground) != 2:
                raise ParameterError(f"joint {self.name}: ground position must be (x, y)")
            for v, axis in zip(self.ground, "xy", strict=True):
                finite(v, f"joint {self.name}: ground {axis}")


@dataclass(frozen=True)
class Link:
    """A flexible link from joint ``start`` to joint ``end``, meshed with ``n_elements`` beams."""

    name: str
    start: str
    end: str
    length_m: float
    section: BeamSection
    material: Material
    n_elements: int = 2

    def __post_init__(self) -> None:
        positive(self.length_m, f"link {self.name}: length_m")
        positive_int(self.n_elements, f"link {self.name}: n_elements")
        if self.start == self.end:
            raise ParameterError(f"link {self.name}: start and end joint must differ")


@dataclass(frozen=True)
class Actuator:
    """A motor at the ground joint where ``link`` starts; the link is clamped to the motor shaft."""

    link: str
    rotor_inertia_kg_m2: float = 0.0

    def __post_init__(self) -> None:
        non_negative(self.rotor_inertia_kg_m2, f"actuator on {self.link}: rotor_inertia_kg_m2")


@dataclass(frozen=True)
class Mechanism:
    """A planar flexible-link mechanism.

    Parameters
    ----------
    name
        Identifier, e.g. ``"five-bar"``.
    joints, links
        The revolute joints and the flexible links between them.
    actuators
        One per independent coordinate; their link angles are the free coordinates ``q``, in order.
    end_effector
        Name of the joint whose position is the end-effector.
    assembly_modes
        One sign (+1 or -1) per kinematic loop, selecting the branch of the loop closure.
    rayleigh_alpha_per_s, rayleigh_beta_s
        Rayleigh damping constants, ``D = αM + βK``.
    gravity
        Uniform gravity in the plane (off by default).
    """

    name: str
    joints: tuple[Joint, ...]
    links: tuple[Link, ...]
    actuators: tuple[Actuator, ...]
    end_effector: str
    assembly_modes: tuple[int, ...] = ()
    rayleigh_alpha_per_s: float = 0.0
    rayleigh_beta_s: float = 0.0
    gravity: Gravity = field(default_factory=Gravity)

    def __post_init__(self) -> None:
        joint_names = [j.name for j in self.joints]
        link_names = [k.name for k in self.links]
        for kind, names in (("joint", joint_names), ("link", link_names)):
            if len(set(names)) != len(names):
                raise ParameterError(f"{self.name}: {kind} names must be unique, got {names}")
        if not any(j.ground is not None for j in self.joints):
            raise ParameterError(f"{self.name}: at least one joint must be a ground pin")
        for link in self.links:
            for end in (link.start, link.end):
                if end not in joint_names:
                    raise ParameterError(
                        f"{self.name}: link {link.name} names unknown joint {end!r}; "
                        f"valid: {', '.join(joint_names)}"
                    )
        if not self.actuators:
            raise ParameterError(f"{self.name}: at least one actuator is needed")
        for act in self.actuators:
            if act.link not in link_names:
                raise ParameterError(
                    f"{self.name}: actuator names unknown link {act.link!r}; "
                    f"valid: {', '.join(link_names)}"
                )
            if self.joint(self.link(act.link).start).ground is None:
                raise ParameterError(
                    f"{self.name}: actuated link {act.link} must start at a ground joint"
                )
        if len({a.link for a in self.actuators}) != len(self.actuators):
            raise ParameterError(f"{self.name}: each link can carry one actuator at most")
        if self.end_effector not in joint_names:
            raise ParameterError(
                f"{self.name}: end_effector {self.end_effector!r} is not a joint; "
                f"valid: {', '.join(joint_names)}"
            )
        for sign in self.assembly_modes:
            if sign not in (1, -1):
                raise ParameterError(f"{self.name}: assembly_modes must be +1 or -1, got {sign}")
        non_negative(self.rayleigh_alpha_per_s, f"{self.name}: rayleigh_alpha_per_s")
        non_negative(self.rayleigh_beta_s, f"{self.name}: rayleigh_beta_s")
        self._check_ground_distances()

    def _check_ground_distances(self) -> None:
        grounds = [j for j in self.joints if j.ground is not None]
        for i, a in enumerate(grounds):
            for b in grounds[i + 1 :]:
                if math.dist(a.ground, b.ground) == 0.0:
                    raise KinematicsError(
                        f"{self.name}: ground joints {a.name} and {b.name} coincide"
                    )

    def joint(self, name: str) -> Joint:
        """The joint called ``name``."""
        for j in self.joints:
            if j.name == name:
                return j
        raise ParameterError(f"{self.name}: no joint {name!r}")

    def link(self, name: str) -> Link:
        """The link called ``name``."""
        for k in self.links:
            if k.name == name:
                return k
        raise ParameterError(f"{self.name}: no link {name!r}")

    @property
    def n_q(self) -> int:
        """Number of free (actuated) coordinates."""
        return len(self.actuators)
