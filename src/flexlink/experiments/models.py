"""The one model factory: an ERLS model from an experiment's ``[plant]`` or ``[prediction_model]``.

Stored settings (the ``settings`` attribute of ``run.nc``) go through the same factory, so a
report, a comparison or an animation rebuilds exactly the model a run was simulated with.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

from flexlink.dynamics import ERLSModel
from flexlink.errors import ConfigurationError, ParameterError
from flexlink.experiments.config import ModelSection, PlantSection, experiment_keys_in_effect
from flexlink.mechanisms import build_mechanism
from flexlink.params import ParameterSet, load_parameter_set

__all__ = ["build_model", "model_from_settings", "parameters_of"]


def parameters_of(section: ModelSection) -> ParameterSet:
    """The parameter set of ``section`` with its factors, errors and rotor inertias applied."""
    params = load_parameter_set(section.parameter_set)
    if section.stiffness_factor != 1.0:
        params = params.stiffened(section.stiffness_factor)
    changes: dict[str, Any] = {
        "rayleigh_alpha_per_s": params.rayleigh_alpha_per_s * section.rayleigh_alpha_factor,
        "rayleigh_beta_s": params.rayleigh_beta_s * section.rayleigh_beta_factor,
    }
    if section.mass_factor != 1.0:
        mass = params.section.mass_per_length_kg_m * section.mass_factor
        changes["section"] = replace(params.section, mass_per_length_kg_m=mass)
    if section.link_length_errors_m:
        errors = section.link_length_errors_m
        if len(errors) != len(params.link_lengths_m):
            raise ParameterError(
                f"link_length_errors_m needs {len(params.link_lengths_m)} values (one per link), "
                f"got {len(errors)}"
            )
        lengths = [length + e for length, e in zip(params.link_lengths_m, errors, strict=True)]
        if any(abs(e) > 0.1 * length for e, length in zip(errors, params.link_lengths_m,
                                                          strict=True)):  # fmt: skip
            raise ParameterError(
                "link_length_errors_m must stay within 10 % of each link's length, got "
                f"{errors} for lengths {list(params.link_lengths_m)}"
            )
        changes["link_lengths_m"] = tuple(lengths)
    if section.rotor_inertia_kg_m2 is not None:
        changes["rotor_inertia_kg_m2"] = tuple(section.rotor_inertia_kg_m2)
    return params.with_changes(**changes)


def build_model(section: ModelSection) -> ERLSModel:
    """The ERLS model an experiment table describes (mesh, parameter changes, payload)."""
    mechanism = build_mechanism(
        section.mechanism, parameters_of(section), section.elements_per_link
    )
    masses = {}
    if section.payload_kg:
        masses[section.payload_node or mechanism.end_effector] = section.payload_kg
    return ERLSModel(mechanism, masses)


def model_from_settings(settings: Mapping[str, Any], table: str = "plant") -> ERLSModel:
    """Rebuild the model of ``table`` from stored experiment settings (plain JSON data).

    Raises
    ------
    ConfigurationError
        If the settings have no such table or it is not a valid model description.
    """
    data = settings.get(table) if isinstance(settings, Mapping) else None
    if not isinstance(data, Mapping):
        raise ConfigurationError(f"the stored settings have no [{table}] table")
    kind = PlantSection if table == "plant" else ModelSection
    data = experiment_keys_in_effect({table: dict(data)})[table]  # a full dump has them all
    try:
        section = kind.model_validate(data, strict=False)
    except ValueError as exc:
        raise ConfigurationError(f"the stored [{table}] settings are not valid: {exc}") from None
    return build_model(section)
