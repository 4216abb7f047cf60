"""Sphinx configuration of the flexlink documentation (``sphinx-build -W -b html docs OUT``)."""

from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")

from flexlink import __version__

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
suppress_warnings = ["myst.xref_missing", "myst.header"]
