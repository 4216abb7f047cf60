"""Physical parameter sets: frozen, validated dataclasses loaded from TOML data files with units."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

import numpy as np

from flexlink.errors import ParameterError
from flexlink.validation import finite_array, non_negative, positive, positive_int

__all__ = [
    "BeamSection",
    "Gravity",
    "Material",
    "ParameterSet",
    "available_parameter_sets",
    "load_parameter_set",
]


@dataclass(frozen=True)
class Material:
    """Linear elastic material of the links."""

    youngs_modulus_Pa: float

    def __post_init__(self) -> None:
        positive(self.youngs_modulus_Pa, "material.youngs_modulus_Pa")


@dataclass(frozen=True)
class BeamSection:
    """Cross-section of a link, with its mass per unit length."""

    area_m2: float
    second_moment_m4: float
    mass_per_length_kg_m: float

    def __post_init__(self) -> None:
        positive(self.area_m2, "section.area_m2")
        positive(self.second_moment_m4, "section.second_moment_m4")
        positive(self.mass_per_length_kg_m, "section.mass_per_length_kg_m")


@dataclass(frozen=True)
class Gravity:
    """Uniform gravity in the plane of the mechanism (zero acceleration: horizontal plane)."""

    acceleration_m_s2: float = 0.0
    direction: tuple[float, float] = (0.0, -1.0)

    def __post_init__(self) -> None:
        non_negative(self.acceleration_m_s2, "gravity.acceleration_m_s2")
        d = finite_array(self.direction, "gravity.direction", length=2)
        if np.linalg.norm(d) == 0.0:
            raise ParameterError("gravity.direction must be a non-zero 2-vector, got [0, 0]")

    @property
    def vector(self) -> np.ndarray:
        """Gravity acceleration as a 2-vector in m/s²."""
        d = np.asarray(self.direction, dtype=float)
        return self.acceleration_m_s2 * d / np.linalg.norm(d)


@dataclass(frozen=True)
class ParameterSet:
    """Everything physical about one mechanism: geometry, section, material, damping, actuators."""

    name: str
    citation: str
    link_lengths_m: tuple[float, ...]
    ground_length_m: float
    material: Material
    section: BeamSection
    rayleigh_alpha_per_s: float
    rayleigh_beta_s: float
    rotor_inertia_kg_m2: tuple[float, ...]
    elements_per_link: int = 2
    gravity: Gravity = field(default_factory=Gravity)
    description: str = ""

    def __post_init__(self) -> None:
        for i, length in enumerate(self.link_lengths_m):
            positive(length, f"geometry.link_lengths_m[{i}]")
        non_negative(self.ground_length_m, "geometry.ground_length_m")
        non_negative(self.rayleigh_alpha_per_s, "damping.rayleigh_alpha_per_s")
        non_negative(self.rayleigh_beta_s, "damping.rayleigh_beta_s")
        for i, inertia in enumerate(self.rotor_inertia_kg_m2):
            non_negative(inertia, f"actuators.rotor_inertia_kg_m2[{i}]")
        positive_int(self.elements_per_link, "geometry.elements_per_link")

    def with_changes(self, **changes: object) -> ParameterSet:
        """Return a copy with some fields replaced (validated again)."""
        return replace(self, **changes)

    def without_damping(self) -> ParameterSet:
        """Return a copy with both Rayleigh constants set to zero."""
        return replace(self, rayleigh_alpha_per_s=0.0, rayleigh_beta_s=0.0)

    def stiffened(self, factor: float) -> ParameterSet:
        """Return a copy whose Young's modulus is multiplied by ``factor`` (the rigid limit)."""
        positive(factor, "stiffness factor")
        material = Material(self.material.youngs_modulus_Pa * factor)
        return replace(self, material=material)


def available_parameter_sets() -> list[str]:
    """Names of the parameter sets shipped with flexlink."""
    folder = resources.files("flexlink.params") / "data"
    return sorted(
        p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml")
    )


def _table(data: dict, key: str, source: str) -> dict:
    value = data.get(key)
    if not isinstance(value, dict):
        raise ParameterError(f"{source}: missing table [{key}]")
    return value


def _get(table: dict, key: str, path: str, source: str) -> object:
    if key not in table:
        raise ParameterError(f"{source}: missing key {path}")
    return table[key]


def load_parameter_set(name_or_path: str | Path) -> ParameterSet:
    """Load a shipped parameter set by name (e.g. ``"paper-5r"``) or a TOML file by path.

    Parameters
    ----------
    name_or_path
        A name from :func:`available_parameter_sets` or the path of a TOML file in the same format.

    Returns
    -------
    ParameterSet
        The validated parameter set.
    """
    path = Path(name_or_path)
    if path.suffix == ".toml":
        if not path.is_file():
            raise ParameterError(f"parameter file {path} does not exist")
        text, source = path.read_text(), str(path)
    else:
        names = available_parameter_sets()
        if str(name_or_path) not in names:
            raise ParameterError(
                f"unknown parameter set {name_or_path!r}; valid: {', '.join(names)}"
            )
        resource = resources.files("flexlink.params") / "data" / f"{name_or_path}.toml"
        text, source = resource.read_text(), f"{name_or_path}.toml"
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{source}: not valid TOML ({exc})") from None
    return _parse(data, source)


def _parse(data: dict, source: str) -> ParameterSet:
    material = _table(data, "material", source)
    section = _table(data, "section", source)
    damping = _table(data, "damping", source)
    geometry = _table(data, "geometry", source)
    actuators = _table(data, "actuators", source)
    gravity = data.get("gravity", {})
    width = positive(_get(section, "width_m", "section.width_m", source), "section.width_m")
    thickness = positive(
        _get(section, "thickness_m", "section.thickness_m", source), "section.thickness_m"
    )
    lengths = _get(geometry, "link_lengths_m", "geometry.link_lengths_m", source)
    if not isinstance(lengths, list) or not lengths:
        raise ParameterError(f"{source}: geometry.link_lengths_m must be a non-empty list")
    inertia = _get(actuators, "rotor_inertia_kg_m2", "actuators.rotor_inertia_kg_m2", source)
    if not isinstance(inertia, list):
        raise ParameterError(f"{source}: actuators.rotor_inertia_kg_m2 must be a list")
    return ParameterSet(
        name=str(data.get("name", source)),
        citation=str(data.get("citation", "")),
        description=str(data.get("description", "")),
        link_lengths_m=tuple(float(v) for v in finite_array(lengths, "geometry.link_lengths_m")),
        ground_length_m=_get(geometry, "ground_length_m", "geometry.ground_length_m", source),
        elements_per_link=geometry.get("elements_per_link", 2),
        material=Material(
            _get(material, "youngs_modulus_Pa", "material.youngs_modulus_Pa", source)
        ),
        section=BeamSection(
            area_m2=width * thickness,
            second_moment_m4=_get(section, "second_moment_m4", "section.second_moment_m4", source),
            mass_per_length_kg_m=_get(
                section, "mass_per_length_kg_m", "section.mass_per_length_kg_m", source
            ),
        ),
        rayleigh_alpha_per_s=_get(
            damping, "rayleigh_alpha_per_s", "damping.rayleigh_alpha_per_s", source
        ),
        rayleigh_beta_s=_get(damping, "rayleigh_beta_s", "damping.rayleigh_beta_s", source),
        rotor_inertia_kg_m2=tuple(
            float(v) for v in finite_array(inertia, "actuators.rotor_inertia_kg_m2")
        ),
        gravity=Gravity(
            acceleration_m_s2=gravity.get("acceleration_m_s2", 0.0),
            direction=tuple(gravity.get("direction", (0.0, -1.0))),
        ),
    )
