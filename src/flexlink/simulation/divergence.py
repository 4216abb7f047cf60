"""The divergence check of a simulated run: elastic translations in metres, rotations in radians.

The ERLS model assumes small elastic displacements; a state beyond these bounds (or not finite)
has left the model's validity, and the run stops there, marked incomplete.
"""

from __future__ import annotations

import numpy as np

from flexlink.dynamics import ERLSModel
from flexlink.dynamics.dofs import KIND_ROT
from flexlink.validation import positive

__all__ = ["DEFAULT_MAX_ELASTIC_RAD", "DivergenceCheck"]

DEFAULT_MAX_ELASTIC_RAD = 0.2
"""Default bound on an elastic nodal rotation (rad): small rotations (sin θ ≈ θ within 0.7 %)."""


class DivergenceCheck:
    """Checks a state of ``model`` against bounds on its elastic translations and rotations.

    Parameters
    ----------
    model
        The plant model whose states are checked.
    max_translation_m
        Largest admissible elastic nodal translation (m).
    max_rotation_rad
        Largest admissible elastic nodal rotation (rad).
    translation_key, rotation_key
        How the user sets each bound (named in the message).

    Attributes
    ----------
    bounds
        The largest admissible ``|u_i|`` of each elastic coordinate (m or rad), for compiled
        loops that check states themselves; a state is within them when it is finite and no
        ``|u_i|`` exceeds its bound.
    """

    def __init__(
        self,
        model: ERLSModel,
        max_translation_m: float,
        max_rotation_rad: float = DEFAULT_MAX_ELASTIC_RAD,
        translation_key: str = "max_elastic_m",
        rotation_key: str = "max_elastic_rad",
    ) -> None:
        self._n_u = model.n_u
        self._names, self._labels = model.dofs.free_names, model.dofs.free_labels
        rotation = np.asarray(model.dofs.kind[model.dofs.free]) == KIND_ROT
        self.bounds = np.where(
            rotation, positive(max_rotation_rad, rotation_key),
            positive(max_translation_m, translation_key),
        )  # fmt: skip
        self._kinds = (
            ("translation", np.flatnonzero(~rotation), positive(max_translation_m, translation_key),
             "m", translation_key),
            ("rotation", np.flatnonzero(rotation), positive(max_rotation_rad, rotation_key),
             "rad", rotation_key),
        )  # fmt: skip

    def __call__(self, x: np.ndarray) -> str | None:
        """``None`` if ``x`` is within the bounds, else why not (one line)."""
        if not np.all(np.isfinite(x)):
            return "the state is not finite"
        u = np.abs(x[: self._n_u])
        for kind, idx, bound, unit, key in self._kinds:
            if idx.size and u[idx].max() > bound:
                i = idx[int(np.argmax(u[idx]))]
                return (
                    f"elastic {kind} {self._names[i]} ({self._labels[i]}) = {x[i]:.4g} {unit} "
                    f"exceeds the bound "
                    f"{bound:g} {unit} ({key})"
                )
        return None
