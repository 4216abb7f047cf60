"""Writing a matplotlib figure as a PNG atomically (shared by the plotting modules).

matplotlib itself is not imported at module level: :mod:`flexlink.plotting.planning` renders
without pyplot, and pyplot is imported only when the figure is to be closed through it.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

from flexlink.atomic import FILE_MODE, atomic_path

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["save_png"]


def save_png(
    fig: Figure,
    target: str | os.PathLike[str],
    dpi: int,
    *,
    mode: int = FILE_MODE,
    close: bool = False,
) -> Path:
    """Write ``fig`` as a PNG to ``target`` atomically (temporary file, then :func:`os.replace`).

    Parameters
    ----------
    fig
        The figure.
    target
        The PNG file (its directory must exist).
    dpi
        Resolution.
    mode
        Permissions of the written file.
    close
        Close ``fig`` with :func:`matplotlib.pyplot.close` afterwards, also on failure.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    target = Path(target)
    try:
        with atomic_path(target, mode=mode) as tmp:
            fig.savefig(tmp, format="png", dpi=dpi)
    finally:
        if close:
            import matplotlib.pyplot as plt

            plt.close(fig)
    return target
