"""Mechanisms: topology, ERLS kinematics, and the shipped five-bar, four-bar and single-link."""

from flexlink.mechanisms.builders import (
    MECHANISMS,
    build_mechanism,
    five_bar,
    four_bar,
    single_link,
)
from flexlink.mechanisms.five_bar_kinematics import (
    DEFAULT_WORKING_MODE,
    WORKING_MODES,
    inverse_kinematics,
    leg_singularity,
)
from flexlink.mechanisms.kinematics import SINGULARITY_THRESHOLD, Linkage, LinkAngles
from flexlink.mechanisms.topology import Actuator, Joint, Link, Mechanism

__all__ = [
    "DEFAULT_WORKING_MODE",
    "MECHANISMS",
    "SINGULARITY_THRESHOLD",
    "WORKING_MODES",
    "Actuator",
    "Joint",
    "Link",
    "LinkAngles",
    "Linkage",
    "Mechanism",
    "build_mechanism",
    "five_bar",
    "four_bar",
    "inverse_kinematics",
    "leg_singularity",
    "single_link",
]
