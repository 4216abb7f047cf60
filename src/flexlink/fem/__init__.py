"""Finite elements: the planar frame element and its matrices."""

from flexlink.fem.beam import (
    OMEGA6,
    element_gyroscopic,
    element_mass,
    element_stiffness,
    rotation_transform,
    shape_functions,
)

__all__ = [
    "OMEGA6",
    "element_gyroscopic",
    "element_mass",
    "element_stiffness",
    "rotation_transform",
    "shape_functions",
]
