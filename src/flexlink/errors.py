"""The project's exceptions and exit codes: every error raised for bad input derives from
FlexlinkError.

Exit codes of the ``flexlink`` commands, one per kind of outcome:

* ``0`` (:data:`EXIT_OK`): the work was done and is healthy;
* ``1`` (:data:`EXIT_BUG`): an internal error, a bug in flexlink (and nothing else);
* ``2`` (:data:`EXIT_BAD_INPUT`): bad input or an output that cannot be written;
* ``3`` (:data:`EXIT_UNHEALTHY`): a run completed but broke one of its ``[limits]``;
* ``4`` (:data:`EXIT_DIVERGED`): a run stopped early (diverged or could not go on);
* ``5`` (:data:`EXIT_USER_CODE`): a user-supplied controller or estimator failed;
* ``128 + n``: interrupted by signal ``n`` (130 SIGINT, 143 SIGTERM).
"""

from __future__ import annotations

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_BUG",
    "EXIT_DIVERGED",
    "EXIT_OK",
    "EXIT_UNHEALTHY",
    "EXIT_USER_CODE",
    "ConfigurationError",
    "FlexlinkError",
    "KinematicsError",
    "OutputError",
    "ParameterError",
    "PlanningError",
    "SimulationError",
    "UserCodeError",
]

EXIT_OK = 0
"""The work was done and every verdict is healthy."""
EXIT_BUG = 1
"""An internal error: a bug in flexlink."""
EXIT_BAD_INPUT = 2
"""Bad input, or an output that cannot be written."""
EXIT_UNHEALTHY = 3
"""A run completed but broke one of its ``[limits]``."""
EXIT_DIVERGED = 4
"""A run stopped early: it diverged or could not go on."""
EXIT_USER_CODE = 5
"""A user-supplied controller or estimator failed (raised, or returned an invalid value)."""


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


class UserCodeError(FlexlinkError):
    """A user-supplied controller or estimator raised or returned an invalid value.

    The message names the object, the call and the simulated time, for example
    ``controller probe_ctrl:StepRaises raised RuntimeError in step at t = 0.012 s: ...``.
    """
