"""The README, which the documentation site is built from: whole, and split into its pages."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"
DOCS = README.parent / "docs"


def test_the_readme_has_no_merge_conflict_left() -> None:
    text = README.read_text(encoding="utf-8")
    assert not re.search(r"^(<{7}|={7}|>{7})( |$)", text, re.MULTILINE)


def test_every_page_taken_from_the_readme_ends_where_the_next_one_starts() -> None:
    text = README.read_text(encoding="utf-8")
    markers = re.findall(r"<!-- page: ([a-z-]+) -->", text)
    assert len(markers) == len(set(markers)) and markers[-1] == "end"
    included = {}
    for source in DOCS.glob("*.md"):
        found = re.search(r"start-after: <!-- page: ([a-z-]+) -->\s*:end-before: <!-- page: "
                          r"([a-z-]+) -->", source.read_text(encoding="utf-8"))  # fmt: skip
        if found:
            included[found[1]] = found[2]
    assert {"quickstart", "paper", "robustness", "model"} <= set(included)
    for page, end in included.items():
        assert end == markers[markers.index(page) + 1], page
