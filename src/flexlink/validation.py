"""Small checks that turn bad input into one-line FlexlinkError messages naming the field."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from flexlink.errors import FlexlinkError, ParameterError

__all__ = ["finite", "finite_array", "non_negative", "positive", "positive_int"]


def finite(value: object, field: str, error: type[FlexlinkError] = ParameterError) -> float:
    """Return ``value`` as a float, or raise naming ``field`` if it is not a finite real number."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise error(f"{field} must be a real number, got {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise error(f"{field} must be finite, got {out}")
    return out


def positive(value: object, field: str, error: type[FlexlinkError] = ParameterError) -> float:
    """Return ``value`` as a float, or raise naming ``field`` unless it is finite and > 0."""
    out = finite(value, field, error)
    if out <= 0.0:
        raise error(f"{field} must be > 0, got {out:g}")
    return out


def non_negative(value: object, field: str, error: type[FlexlinkError] = ParameterError) -> float:
    """Return ``value`` as a float, or raise naming ``field`` unless it is finite and >= 0."""
    out = finite(value, field, error)
    if out < 0.0:
        raise error(f"{field} must be >= 0, got {out:g}")
    return out


def positive_int(value: object, field: str, error: type[FlexlinkError] = ParameterError) -> int:
    """Return ``value`` as an int, or raise naming ``field`` unless it is an integer >= 1."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise error(f"{field} must be an integer >= 1, got {value!r}")
    if value < 1:
        raise error(f"{field} must be an integer >= 1, got {value}")
    return int(value)


def finite_array(
    values: Sequence[float] | np.ndarray,
    field: str,
    length: int | None = None,
    error: type[FlexlinkError] = ParameterError,
) -> np.ndarray:
    """Return ``values`` as a 1-D float array; check its length and that every entry is finite."""
    try:
        out = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise error(f"{field} must be a list of real numbers, got {values!r}") from None
    if length is not None and out.size != length:
        raise error(f"{field} must have {length} entries, got {out.size}")
    if not np.all(np.isfinite(out)):
        raise error(f"{field} must be finite, got {out.tolist()}")
    return out
