"""The base of every table of an experiment file: strict, frozen, every key honoured or rejected.

A key that only acts with some value of another key of its table (a circle's ``radius_m``, a
terminal cost's ``terminal_factor``) is listed in the table's :attr:`Table.conditional_keys`.
Given explicitly while that other key says otherwise, it is an error; inherited from a base
file, it is dropped (:meth:`Table.keys_in_effect`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, ClassVar, NamedTuple

from pydantic import BaseModel, ConfigDict, model_validator

__all__ = ["Condition", "Table"]


class Condition(NamedTuple):
    """When a key acts (a plain 3-tuple in that order works as well)."""

    selector: str  # the other key of its table
    applies: Callable[[Any], bool]  # a test of that key's value
    needs: str  # what that key must be, for the error message


class Table(BaseModel):
    """One table of an experiment file (no unknown keys, no NaN, no conversion of types)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)

    conditional_keys: ClassVar[Mapping[str, Condition]] = {}
    """Keys that only act with some value of another key of this table."""

    @model_validator(mode="after")
    def _no_ignored_keys(self) -> Table:
        """Raise if a key given explicitly has no effect with the other values."""
        for key, (selector, applies, needs) in self.conditional_keys.items():
            if key in self.model_fields_set and not applies(getattr(self, selector)):
                raise ValueError(f"{key} has no effect unless {needs}; remove it")
        return self

    @classmethod
    def keys_in_effect(cls, values: Mapping[str, Any], own: Mapping[str, Any]) -> dict[str, Any]:
        """``values`` (a table of a document) without the keys that have no effect in it and
        are not in ``own`` (the keys a file sets itself: those are validated, not dropped)."""
        kept = {}
        for key, value in values.items():
            rule = cls.conditional_keys.get(key)
            if rule is not None and key not in own:
                selector, applies, _ = rule
                try:
                    if not applies(values.get(selector, cls.model_fields[selector].default)):
                        continue
                except TypeError:  # an invalid selector value: validation reports it
                    pass
            kept[key] = value
        return kept
