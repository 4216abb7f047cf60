"""The one model factory: an ERLS model from a model description or a mechanism's defaults.

Every model of the package is built here: the plant and the prediction model of an experiment
(its ``[plant]`` and ``[prediction_model]`` tables, :func:`build_model`), the same tables read
back from a run's stored settings (:func:`model_from_settings`, so a report, a comparison or an
animation rebuilds exactly the model a run was simulated with), and a mechanism built from its
default parameter set (:func:`default_model`: the model commands and the kernels' warm-up).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

from flexlink.dynamics.model import ERLSModel
from flexlink.errors import ConfigurationError, ParameterError
from flexlink.mechanisms import MECHANISMS, build_mechanism
from flexlink.params import ParameterSet, load_parameter_set

__all__ = [
    "DEFAULT_PARAMETER_SETS",
    "ModelDescription",
    "StoredModel",
    "build_model",
    "default_model",
    "model_from_settings",
    "parameters_of",
]

DEFAULT_PARAMETER_SETS: dict[str, str] = {
    "five-bar": "paper-5r",
    "four-bar": "steel-four-bar",
    "single-link": "steel-single-link",
}
"""Parameter set each mechanism is built from when nothing else is named."""


class ModelDescription(Protocol):
    """What :func:`build_model` reads: an experiment's ``[plant]`` or ``[prediction_model]``
    table (:class:`flexlink.experiments.config.ModelSection`) or a :class:`StoredModel`.

    Attributes
    ----------
    mechanism, parameter_set
        The builder's name (:data:`flexlink.mechanisms.MECHANISMS`) and the parameter set (a
        shipped name or a file).
    elements_per_link
        Beam elements per link.
    stiffness_factor, mass_factor, rayleigh_alpha_factor, rayleigh_beta_factor
        Factors on Young's modulus, the links' mass per length and the Rayleigh coefficients.
    link_length_errors_m
        Added to each link's length (m); empty for none.
    rotor_inertia_kg_m2
        Per motor, replacing the parameter set's (kg m²); ``None`` to keep those.
    payload_kg, payload_node
        A point mass and the node that carries it (``""``: the end-effector).
    """

    @property
    def mechanism(self) -> str: ...
    @property
    def parameter_set(self) -> str: ...
    @property
    def elements_per_link(self) -> int: ...
    @property
    def stiffness_factor(self) -> float: ...
    @property
    def mass_factor(self) -> float: ...
    @property
    def rayleigh_alpha_factor(self) -> float: ...
    @property
    def rayleigh_beta_factor(self) -> float: ...
    @property
    def link_length_errors_m(self) -> Sequence[float]: ...
    @property
    def rotor_inertia_kg_m2(self) -> Sequence[float] | None: ...
    @property
    def payload_kg(self) -> float: ...
    @property
    def payload_node(self) -> str: ...


def parameters_of(description: ModelDescription) -> ParameterSet:
    """The parameter set of ``description`` with its factors, errors and rotor inertias applied.

    Raises
    ------
    ParameterError
        If the link length errors are not one per link, or exceed 10 % of a link's length.
    """
    params = load_parameter_set(description.parameter_set)
    if description.stiffness_factor != 1.0:
        params = params.stiffened(description.stiffness_factor)
    changes: dict[str, Any] = {
        "rayleigh_alpha_per_s": params.rayleigh_alpha_per_s * description.rayleigh_alpha_factor,
        "rayleigh_beta_s": params.rayleigh_beta_s * description.rayleigh_beta_factor,
    }
    if description.mass_factor != 1.0:
        mass = params.section.mass_per_length_kg_m * description.mass_factor
        changes["section"] = replace(params.section, mass_per_length_kg_m=mass)
    errors = list(description.link_length_errors_m)
    if errors:
        if len(errors) != len(params.link_lengths_m):
            raise ParameterError(
                f"link_length_errors_m needs {len(params.link_lengths_m)} values (one per link), "
                f"got {len(errors)}"
            )
        pairs = list(zip(params.link_lengths_m, errors, strict=True))
        if any(abs(e) > 0.1 * length for length, e in pairs):
            raise ParameterError(
                "link_length_errors_m must stay within 10 % of each link's length, got "
                f"{errors} for lengths {list(params.link_lengths_m)}"
            )
        changes["link_lengths_m"] = tuple(length + e for length, e in pairs)
    if description.rotor_inertia_kg_m2 is not None:
        changes["rotor_inertia_kg_m2"] = tuple(description.rotor_inertia_kg_m2)
    return params.with_changes(**changes)


def build_model(description: ModelDescription) -> ERLSModel:
    """The ERLS model ``description`` names (mesh, parameter changes, payload).

    Raises
    ------
    ParameterError
        If the mechanism, the parameter changes or the payload node are not valid.
    """
    mechanism = build_mechanism(
        description.mechanism, parameters_of(description), description.elements_per_link
    )
    masses = {}
    if description.payload_kg:
        masses[description.payload_node or mechanism.end_effector] = description.payload_kg
    return ERLSModel(mechanism, masses)


def default_model(
    mechanism: str = "five-bar", elements_per_link: int | None = None, damped: bool = True
) -> ERLSModel:
    """A mechanism built from its default parameter set (:data:`DEFAULT_PARAMETER_SETS`).

    Parameters
    ----------
    mechanism
        A builder's name (:data:`flexlink.mechanisms.MECHANISMS`).
    elements_per_link
        Beam elements per link; ``None`` for the parameter set's.
    damped
        Keep the parameter set's Rayleigh damping (``False``: none).

    Raises
    ------
    ParameterError
        If ``mechanism`` is not a builder's name.
    """
    if mechanism not in MECHANISMS:
        raise ParameterError(f"unknown mechanism {mechanism!r}; valid: {', '.join(MECHANISMS)}")
    params = load_parameter_set(DEFAULT_PARAMETER_SETS[mechanism])
    if not damped:
        params = params.without_damping()
    return ERLSModel(build_mechanism(mechanism, params, elements_per_link))


@dataclass(frozen=True)
class StoredModel:
    """A model description read back from stored settings (plain JSON data), checked key by key.

    A run stores every key of its experiment (the validated settings, dumped), so every key of
    the description is required here; keys of the table that describe no model (the plant's
    ``torque_constant_factor``) are ignored.
    """

    mechanism: str
    parameter_set: str
    elements_per_link: int
    stiffness_factor: float
    mass_factor: float
    rayleigh_alpha_factor: float
    rayleigh_beta_factor: float
    link_length_errors_m: tuple[float, ...] = field(default_factory=tuple)
    rotor_inertia_kg_m2: tuple[float, ...] | None = None
    payload_kg: float = 0.0
    payload_node: str = ""

    @classmethod
    def from_table(cls, data: Mapping[str, Any], table: str) -> StoredModel:
        """The description of the stored table ``data`` (named ``table`` in the errors).

        Raises
        ------
        ConfigurationError
            If a key is missing or its value is not of the kind the description needs.
        """

        def value(key: str) -> Any:
            if key not in data:
                raise ConfigurationError(f"the stored [{table}] settings have no {key!r}")
            return data[key]

        def text(key: str) -> str:
            v = value(key)
            if not isinstance(v, str):
                raise ConfigurationError(f"stored {table}.{key} must be text, got {v!r}")
            return v

        def number(key: str, v: Any = None) -> float:
            v = value(key) if v is None else v
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigurationError(f"stored {table}.{key} must be a finite number, got {v!r}")
            return float(v)

        def numbers(key: str) -> tuple[float, ...]:
            v = value(key)
            if not isinstance(v, (list, tuple)):
                raise ConfigurationError(f"stored {table}.{key} must be a list, got {v!r}")
            return tuple(number(key, item) for item in v)

        elements = value("elements_per_link")
        if isinstance(elements, bool) or not isinstance(elements, int) or elements < 1:
            raise ConfigurationError(
                f"stored {table}.elements_per_link must be a whole number >= 1, got {elements!r}"
            )
        return cls(
            mechanism=text("mechanism"),
            parameter_set=text("parameter_set"),
            elements_per_link=elements,
            stiffness_factor=number("stiffness_factor"),
            mass_factor=number("mass_factor"),
            rayleigh_alpha_factor=number("rayleigh_alpha_factor"),
            rayleigh_beta_factor=number("rayleigh_beta_factor"),
            link_length_errors_m=numbers("link_length_errors_m"),
            rotor_inertia_kg_m2=None if value("rotor_inertia_kg_m2") is None
            else numbers("rotor_inertia_kg_m2"),
            payload_kg=number("payload_kg"),
            payload_node=text("payload_node") if "payload_node" in data else "",
        )  # fmt: skip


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
    description = StoredModel.from_table(data, table)
    try:
        return build_model(description)
    except ParameterError as exc:
        raise ConfigurationError(f"the stored [{table}] settings are not valid: {exc}") from None
