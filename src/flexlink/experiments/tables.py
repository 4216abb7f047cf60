"""The base of every table of an experiment file: strict, frozen, every key honoured or rejected.

A table is a :class:`~flexlink.settings.Settings`: a role's own declaration (the sensors', the
plant conditions') serves as the table directly, or a table composes such declarations. A key
that only acts with some value of another key of its table is listed in the table's
``conditional_keys`` (:class:`Condition`).
"""

from __future__ import annotations

from flexlink.settings import Condition, Settings

__all__ = ["Condition", "Table"]


class Table(Settings):
    """One table of an experiment file (no unknown keys, no NaN, no conversion of types)."""
