"""The base of every declared setting: strict, frozen, every key honoured or rejected.

A role declares its settings once, as a subclass of :class:`Settings` (the sensors', the plant
conditions'); the experiment file's tables are those declarations, or compose them, and the
same object is validated once, shown and used at run time. Built in Python,
a :class:`RuntimeSettings` raises the project's one-line
:class:`~flexlink.errors.ParameterError` naming the key (``sensors.gauge_noise_m``); read from
a file, pydantic's errors are left to the file's reader, which names the file as well.

A key that only acts with some value of another key of its table (a circle's ``radius_m``, a
sine disturbance's ``frequency_Hz``) is listed in the table's :attr:`Settings.conditional_keys`.
Given explicitly while that other key says otherwise, it is an error; inherited from a base
file, it is dropped (:meth:`Settings.keys_in_effect`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, ClassVar, NamedTuple

from pydantic import BaseModel, ConfigDict, ValidationError, model_validator

from flexlink.errors import ParameterError

__all__ = ["Condition", "RuntimeSettings", "Settings", "settings_error"]


class Condition(NamedTuple):
    """When a key acts (a plain 3-tuple in that order works as well)."""

    selector: str  # the other key of its table
    applies: Callable[[Any], bool]  # a test of that key's value
    needs: str  # what that key must be, for the error message


class Settings(BaseModel):
    """Declared settings (no unknown keys, no NaN, no conversion of types), frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)

    conditional_keys: ClassVar[Mapping[str, Condition]] = {}
    """Keys that only act with some value of another key of this table."""

    @model_validator(mode="after")
    def _no_ignored_keys(self) -> Settings:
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


def settings_error(exc: ValidationError, path: Callable[[tuple], str], valid: str) -> str:
    """The first error of ``exc`` on one line: ``"<key> <what is wrong>, got <value>"``.

    Parameters
    ----------
    exc
        What pydantic raised.
    path
        The key's dotted name for an error's location (``("gauge_noise_m",)``).
    valid
        The valid keys, for an unknown one.
    """
    error = exc.errors()[0]
    loc = tuple(p for p in error["loc"] if not (isinstance(p, str) and ("-" in p or "[" in p)))
    message = error["msg"].removeprefix("Value error, ").replace("Input should be", "must be")
    if error["type"] == "extra_forbidden":
        return f"{path(loc)} is an unknown setting (valid: {valid})"
    if error["type"] == "missing":
        return f"{path(loc)} is missing"
    if not loc and message.startswith(f"{path(loc)}."):  # a check across keys naming them
        return message.splitlines()[0]
    got = f", got {error['input']!r}" if loc else ""
    joint = " " if message.startswith("must") else ": "
    return f"{path(loc)}{joint}{message}{got}".splitlines()[0]


class RuntimeSettings(Settings):
    """Settings built in Python raise :class:`~flexlink.errors.ParameterError` on one line,
    naming the key as the experiment file does (``<table>.<key>``: :attr:`table`)."""

    table: ClassVar[str] = ""
    """The experiment file's table these settings are (``"sensors"``)."""

    def __init__(self, **values: Any) -> None:
        try:
            super().__init__(**values)
        except ValidationError as exc:
            valid = ", ".join(type(self).model_fields)
            raise ParameterError(settings_error(exc, type(self).key_path, valid)) from None

    # only a wrapper of pydantic's own: validating a file's table (a nested model) skips it, so
    # that the file's reader reports pydantic's errors with the file's name
    __init__.__pydantic_base_init__ = True  # type: ignore[attr-defined]

    @classmethod
    def key_path(cls, loc: tuple) -> str:
        """The dotted name of the key at ``loc`` (a pydantic error's location)."""
        return ".".join(str(part) for part in (cls.table, *loc) if part != "") or "(settings)"
