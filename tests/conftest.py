"""Shared fixtures: models are built once per session (building is cheap, compiling is not)."""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

from hypothesis import settings

# The default run is reproducible (the same examples every time, so CI cannot fail by chance);
# HYPOTHESIS_PROFILE=explore searches with fresh random examples.
settings.register_profile("reproducible", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "reproducible"))

from flexlink.dynamics import ERLSModel  # noqa: E402
from flexlink.mechanisms import five_bar, inverse_kinematics  # noqa: E402

PAPER_CENTRE = np.array([0.150, 0.510])
PAPER_RADIUS = 0.10


def assert_one_line_error(result: Any, code: int = 2) -> str:
    """The command failed with ``code`` and printed exactly one ``error:`` line, no traceback."""
    assert result.exit_code == code, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: ")
    assert "Traceback" not in result.output
    return lines[0]


@pytest.fixture(scope="session")
def five_bar_model() -> ERLSModel:
    """The paper's 5-R with two elements per link."""
    return ERLSModel(five_bar())


@pytest.fixture(scope="session")
def circle_configurations(five_bar_model: ERLSModel) -> np.ndarray:
    """Crank angles at 24 points of the paper's circle (default working mode)."""
    theta = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    points = PAPER_CENTRE + PAPER_RADIUS * np.column_stack((np.cos(theta), np.sin(theta)))
    return np.array([inverse_kinematics(five_bar_model.linkage, p) for p in points])
