"""Shell completion, asked the way bash asks it: through the installed ``flexlink`` script."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from flexlink.experiments import shipped_experiments


def _complete(words: str, cwd: Path | None = None) -> list[str]:
    exe = shutil.which("flexlink") or str(Path(sys.executable).parent / "flexlink")
    env = {**os.environ, "_FLEXLINK_COMPLETE": "complete_bash", "COMP_WORDS": words,
           "COMP_CWORD": str(len(words.split()) - (0 if words.endswith(" ") else 1))}  # fmt: skip
    done = subprocess.run([exe], env=env, cwd=cwd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout.split()


def test_commands_and_shipped_names_complete(tmp_path: Path) -> None:
    assert "robustness" in _complete("flexlink rob")
    assert _complete("flexlink run pap") == [n for n in shipped_experiments()
                                             if n.startswith("pap")]  # fmt: skip
    assert "robustness-set" in _complete("flexlink sweep robustness-")
    assert _complete("flexlink modes fi") == ["five-bar"]


def test_files_and_folders_complete_after_the_names(tmp_path: Path) -> None:
    (tmp_path / "rig.toml").write_text('name = "rig"\n')
    (tmp_path / "notes.txt").write_text("")
    (tmp_path / "runs").mkdir()
    assert _complete("flexlink run ", cwd=tmp_path)[-2:] == ["rig.toml", "runs/"]
    assert _complete("flexlink report r", cwd=tmp_path) == ["runs/"]


def test_the_completion_script_installs_for_bash() -> None:
    exe = shutil.which("flexlink")
    if exe is None:
        pytest.skip("the flexlink script is not installed")
    shown = subprocess.run([exe, "--show-completion", "bash"], capture_output=True, text=True,
                           timeout=120)  # fmt: skip
    assert shown.returncode == 0 and "_flexlink_completion" in shown.stdout
