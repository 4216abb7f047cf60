"""The models of an experiment's ``[plant]`` and ``[prediction_model]`` tables.

They are built by the package's one model factory, :mod:`flexlink.dynamics.factory`; this module
names it where the experiments look for it.
"""

from __future__ import annotations

from flexlink.dynamics.factory import build_model, model_from_settings, parameters_of

__all__ = ["build_model", "model_from_settings", "parameters_of"]
