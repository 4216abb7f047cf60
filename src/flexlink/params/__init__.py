"""Parameter sets: materials, sections, geometry and actuators, loaded from shipped data files."""

from flexlink.params.parameter_set import (
    BeamSection,
    Gravity,
    Material,
    ParameterSet,
    available_parameter_sets,
    load_parameter_set,
)

__all__ = [
    "BeamSection",
    "Gravity",
    "Material",
    "ParameterSet",
    "available_parameter_sets",
    "load_parameter_set",
]
