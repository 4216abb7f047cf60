"""The zero-order-hold discretisation, for the controllers: it lives with the model, in
:mod:`flexlink.dynamics.discretize` (one discretisation in the whole package)."""

from flexlink.dynamics.discretize import zoh_discretize

__all__ = ["zoh_discretize"]
