"""Builders of the shipped mechanisms from parameter sets: five-bar (5-R), four-bar, single-link."""

from __future__ import annotations

from collections.abc import Callable

from flexlink.errors import ParameterError
from flexlink.mechanisms.topology import Actuator, Joint, Link, Mechanism
from flexlink.params import ParameterSet, load_parameter_set
from flexlink.validation import positive_int

__all__ = [
    "MECHANISMS",
    "build_mechanism",
    "five_bar",
    "four_bar",
    "single_link",
]


def _links(params: ParameterSet, spans: list[tuple[str, str, str]], n_elements: int | None):
    n = positive_int(
        params.elements_per_link if n_elements is None else n_elements, "elements per link"
    )
    if len(params.link_lengths_m) != len(spans):
        raise ParameterError(
            f"parameter set {params.name}: geometry.link_lengths_m needs {len(spans)} lengths, "
            f"got {len(params.link_lengths_m)}"
        )
    return tuple(
        Link(name, start, end, length, params.section, params.material, n)
        for (name, start, end), length in zip(spans, params.link_lengths_m, strict=True)
    )


def _actuators(params: ParameterSet, links: list[str]) -> tuple[Actuator, ...]:
    if len(params.rotor_inertia_kg_m2) != len(links):
        raise ParameterError(
            f"parameter set {params.name}: actuators.rotor_inertia_kg_m2 needs {len(links)} "
            f"values, got {len(params.rotor_inertia_kg_m2)}"
        )
    return tuple(
        Actuator(link, inertia)
        for link, inertia in zip(links, params.rotor_inertia_kg_m2, strict=True)
    )


def _common(params: ParameterSet) -> dict:
    return {
        "rayleigh_alpha_per_s": params.rayleigh_alpha_per_s,
        "rayleigh_beta_s": params.rayleigh_beta_s,
        "gravity": params.gravity,
    }


def five_bar(params: ParameterSet | None = None, n_elements: int | None = None) -> Mechanism:
    """The paper's 5-R mechanism.

    Ground pivots A = (0, 0) and E = (ground length, 0); crank ``L1`` (A→B), coupler ``L2``
    (B→C), coupler ``L3`` (D→C), crank ``L4`` (E→D); motors on ``L1`` and ``L4``; end-effector C.
    The assembly mode keeps C above the line B–D.
    """
    params = params or load_parameter_set("paper-5r")
    links = _links(
        params, [("L1", "A", "B"), ("L2", "B", "C"), ("L3", "D", "C"), ("L4", "E", "D")], n_elements
    )
    joints = (
        Joint("A", (0.0, 0.0)),
        Joint("B"),
        Joint("C"),
        Joint("D"),
        Joint("E", (params.ground_length_m, 0.0)),
    )
    return Mechanism(
        name="five-bar",
        joints=joints,
        links=links,
        actuators=_actuators(params, ["L1", "L4"]),
        end_effector="C",
        assembly_modes=(1,),
        **_common(params),
    )


def four_bar(params: ParameterSet | None = None, n_elements: int | None = None) -> Mechanism:
    """A crank-rocker four-bar: crank ``L1`` (A→B, motor), coupler ``L2`` (B→C), rocker ``L3``
    (D→C); ground pivots A = (0, 0), D = (ground length, 0); end-effector C, above line B–D."""
    params = params or load_parameter_set("steel-four-bar")
    links = _links(params, [("L1", "A", "B"), ("L2", "B", "C"), ("L3", "D", "C")], n_elements)
    joints = (
        Joint("A", (0.0, 0.0)),
        Joint("B"),
        Joint("C"),
        Joint("D", (params.ground_length_m, 0.0)),
    )
    return Mechanism(
        name="four-bar",
        joints=joints,
        links=links,
        actuators=_actuators(params, ["L1"]),
        end_effector="C",
        assembly_modes=(1,),
        **_common(params),
    )


def single_link(params: ParameterSet | None = None, n_elements: int | None = None) -> Mechanism:
    """One flexible link ``L1`` clamped to a motor hub at O = (0, 0); end-effector its tip P."""
    params = params or load_parameter_set("steel-single-link")
    links = _links(params, [("L1", "O", "P")], n_elements)
    return Mechanism(
        name="single-link",
        joints=(Joint("O", (0.0, 0.0)), Joint("P")),
        links=links,
        actuators=_actuators(params, ["L1"]),
        end_effector="P",
        **_common(params),
    )


MECHANISMS: dict[str, Callable[..., Mechanism]] = {
    "five-bar": five_bar,
    "four-bar": four_bar,
    "single-link": single_link,
}
"""The shipped mechanism builders by name."""


def build_mechanism(
    name: str,
    params: ParameterSet | None = None,
    n_elements: int | None = None,
) -> Mechanism:
    """Build a shipped mechanism by name (``five-bar``, ``four-bar`` or ``single-link``)."""
    if name not in MECHANISMS:
        raise ParameterError(f"unknown mechanism {name!r}; valid: {', '.join(MECHANISMS)}")
    return MECHANISMS[name](params, n_elements)
