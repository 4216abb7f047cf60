"""Sphinx configuration of the flexlink documentation (``sphinx-build -W -b html docs OUT``)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

from flexlink import __version__

# autosummary writes one page per module here at every build; pages of modules that were since
# moved or removed would otherwise stay behind and fail the build (not in any toctree)
shutil.rmtree(Path(__file__).parent / "_generated", ignore_errors=True)

project = "flexlink"
author = "the flexlink developers"
release = version = __version__
extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "myst_parser",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "img/README*"]
autosummary_generate = True
autodoc_typehints = "none"  # numpydoc renders the documented types
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
myst_heading_anchors = 3
html_theme = "alabaster"
html_static_path: list[str] = []
suppress_warnings: list[str] = []
