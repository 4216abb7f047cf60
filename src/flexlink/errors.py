"""The project's exceptions: every error raised for bad input derives from FlexlinkError."""

from __future__ import annotations

__all__ = [
    "ConfigurationError",
    "FlexlinkError",
    "KinematicsError",
    "OutputError",
    "ParameterError",
    "PlanningError",
    "SimulationError",
]


class FlexlinkError(ValueError):
    """Base class of all errors flexlink raises for bad input or failed computations."""


class ParameterError(FlexlinkError):
    """A physical parameter or setting is missing, of the wrong type, or out of range."""


class KinematicsError(FlexlinkError):
    """A configuration cannot be assembled, lies outside the workspace, or is singular."""


class ConfigurationError(FlexlinkError):
    """An experiment or command-line configuration is invalid."""


class SimulationError(FlexlinkError):
    """A simulation diverged or could not proceed."""


class PlanningError(FlexlinkError):
    """A trajectory cannot be planned: bad path or settings, or the optimiser did not converge."""


class OutputError(FlexlinkError):
    """An output location cannot be written: missing permission, read-only or full file system."""
