"""Atomic file writing: the target is the complete new file or untouched; nothing is left over."""

from __future__ import annotations

import stat
from pathlib import Path

import pytest

from flexlink.atomic import FILE_MODE, atomic_path, write_text_atomic


def test_write_text_atomic_writes_utf8_with_ordinary_permissions(tmp_path: Path) -> None:
    target = tmp_path / "a.json"
    assert write_text_atomic("τ = 1\n", target) == target
    assert target.read_text(encoding="utf-8") == "τ = 1\n"
    assert stat.S_IMODE(target.stat().st_mode) == FILE_MODE
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]


def test_atomic_path_leaves_target_untouched_and_no_temporary_on_failure(tmp_path: Path) -> None:
    target = tmp_path / "b.gif"
    target.write_text("old", encoding="utf-8")
    with pytest.raises(RuntimeError), atomic_path(target, suffix=".gif", mode=0o644) as tmp:
        assert tmp.parent == tmp_path
        assert tmp.name.startswith(".b.gif.")
        assert tmp.suffix == ".gif"
        tmp.write_text("new", encoding="utf-8")
        raise RuntimeError("writer failed")
    assert target.read_text(encoding="utf-8") == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["b.gif"]


def test_atomic_path_applies_the_given_mode(tmp_path: Path) -> None:
    target = tmp_path / "c.nc"
    with atomic_path(target, mode=0o640) as tmp:
        tmp.write_bytes(b"data")
    assert target.read_bytes() == b"data"
    assert stat.S_IMODE(target.stat().st_mode) == 0o640
