"""The README is a front page and the documentation site's pages are their own text: the README
stays short and keeps the commands CI runs, every page is in the index, every relative link and
image resolves, and the site builds with warnings as errors."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
PAGES = sorted(p for p in (*DOCS.glob("*.md"), *DOCS.glob("*.rst")))
TEXTS = [README, *PAGES]

QUICKSTART = (
    "pip install . && flexlink paper --out flexlink-paper",
    'pip install -e ".[test]" && python -m pytest',  # CI runs this line
    'pip install -e ".[docs]" && sphinx-build -W -b html docs docs/_build/html',
)

# [text](target) and ![alt](target), not inside code; targets without spaces
LINK = re.compile(r"!?\[[^\]\n]*\]\(([^)\s]+)\)")
DIRECTIVE_PATH = re.compile(r"^```\{(?:literalinclude|include|image|figure)\}\s+(\S+)", re.M)


def _without_code(text: str) -> str:
    """``text`` with fenced code blocks (but not MyST directives) and inline code removed."""
    text = re.sub(r"^```(?!\{)[^\n]*\n.*?^```", "", text, flags=re.M | re.S)
    return re.sub(r"`[^`\n]*`", "", text)


def _slug(heading: str) -> str:
    """The anchor GitHub and MyST give a heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower().replace("`", ""))
    return text.replace(" ", "-")


def _anchors(page: Path) -> set[str]:
    text = re.sub(r"^```.*?^```", "", page.read_text(encoding="utf-8"), flags=re.M | re.S)
    return {_slug(h) for h in re.findall(r"^#{1,6} (.+)$", text, re.M)}


def _toctree(index: Path) -> list[str]:
    block = re.search(r"```\{toctree\}\n(.*?)```", index.read_text(encoding="utf-8"), re.S)
    assert block, "docs/index.md has no toctree"
    lines = [line.strip() for line in block[1].splitlines()]
    return [line for line in lines if line and not line.startswith(":")]


def test_the_readme_is_a_front_page() -> None:
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 250, f"README.md has {len(lines)} lines; the details belong in docs/"


def test_the_quickstart_block_keeps_its_three_commands() -> None:
    text = README.read_text(encoding="utf-8")
    section = re.search(r"^## Quickstart\n(.*?)(?=^## )", text, re.M | re.S)
    assert section, "README.md has no Quickstart section"
    block = re.search(r"```bash\n(.*?)```", section[1], re.S)
    assert block, "the Quickstart section has no bash block"
    assert block[1].splitlines() == list(QUICKSTART)


def test_the_readme_shows_the_paper_result_with_its_figure() -> None:
    text = README.read_text(encoding="utf-8")
    assert "0.046 / 0.057°" in text and "0.12°" in text
    assert re.search(r"!\[[^\]]*\]\(docs/img/fig3b_joint_angles\.png\)", text)
    assert "```python" in text


def test_the_docs_pages_are_their_own_text() -> None:
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        assert "README" not in text, f"{page.name} includes or cites the README"
        assert "<!-- page:" not in text


def test_every_docs_page_is_in_the_index_and_every_entry_is_a_page() -> None:
    entries = _toctree(DOCS / "index.md")
    pages = {p.stem for p in PAGES} - {"index"}
    assert len(entries) == len(set(entries))
    assert set(entries) == pages
    for name in ("model", "paper", "experiments", "controllers", "robustness", "studies",
                 "performance", "commands", "api", "examples", "recipes"):  # fmt: skip
        assert name in entries, name


def test_the_readme_links_every_docs_page() -> None:
    text = README.read_text(encoding="utf-8")
    linked = {Path(t.split("#")[0]).stem for t in LINK.findall(text) if t.startswith("docs/")}
    assert {p.stem for p in PAGES} - {"index"} <= linked


@pytest.mark.parametrize("source", TEXTS, ids=[p.name for p in TEXTS])
def test_every_relative_link_and_image_resolves(source: Path) -> None:
    text = source.read_text(encoding="utf-8")
    targets = LINK.findall(_without_code(text)) + DIRECTIVE_PATH.findall(text)
    for target in targets:
        if re.match(r"[a-z]+:", target):  # https:, mailto:
            continue
        path, _, anchor = target.partition("#")
        file = (source.parent / path).resolve() if path else source
        assert file.exists(), f"{source.name}: {target} does not exist"
        if anchor and file.suffix == ".md":
            assert anchor in _anchors(file), f"{source.name}: {target}: no such heading"


@pytest.mark.parametrize("source", TEXTS, ids=[p.name for p in TEXTS])
def test_the_text_cites_nothing_outside_the_project(source: Path) -> None:
    text = source.read_text(encoding="utf-8")
    assert not re.search(r"DESIGN|\bissue #?\d+|§", text), source.name
    assert not re.search(r"^(<{7}|={7}|>{7})( |$)", text, re.M), f"{source.name}: merge conflict"


def test_every_table_names_which_joint_error_it_shows() -> None:
    """A table row of joint errors says: against the plan, or against the crank reference."""
    for source in TEXTS:
        for line in source.read_text(encoding="utf-8").splitlines():
            cells = [c.strip().lower() for c in line.strip().strip("|").split("|")]
            if not line.startswith("|") or len(cells) < 2:
                continue
            for cell in cells:
                names_one = re.match(r"(nominal |r: worst )?joint\b", cell)
                if names_one and re.search(r"error|max|rms", cell):
                    assert "plan" in cell or "reference" in cell, f"{source.name}: {line}"


def test_the_docs_build_with_warnings_as_errors(tmp_path: Path) -> None:
    pytest.importorskip("sphinx")
    pytest.importorskip("myst_parser")
    pytest.importorskip("numpydoc")
    proc = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
         "-d", str(tmp_path / "doctrees"), str(DOCS), str(tmp_path / "html")],
        capture_output=True, text=True, timeout=600, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-4000:]
    for page in PAGES:
        assert (tmp_path / "html" / f"{page.stem}.html").is_file(), page.name
