"""Plotting: the only subpackage that imports matplotlib (imported lazily by its modules)."""

__all__: list[str] = []
