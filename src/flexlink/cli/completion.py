"""Shell completion of the commands' arguments: shipped names first, then matching files.

``flexlink --install-completion`` installs it for the current shell (bash, zsh, fish or
PowerShell); ``flexlink run pa<TAB>`` then offers ``paper``, ``paper-fine-plant`` and the other
shipped experiments, and TOML files and folders that start with what was typed.

Completion never fails: a folder that cannot be read (no permission, a name too long, a loop of
links) offers nothing, and so does a malformed request from the shell (:func:`quiet_completion`).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

__all__ = [
    "complete_experiment",
    "complete_mechanism",
    "complete_run_dir",
    "complete_sweep",
    "quiet_completion",
]


def quiet_completion(answer: Callable[[], None]) -> None:
    """Answer a shell's completion request with ``answer()``; on any failure, offer nothing.

    A shell sends malformed requests (``COMP_CWORD`` that is not a number, words that cannot be
    split, a folder that cannot be read): completion then prints nothing and exits with 0, so
    the shell shows no completion and no traceback.

    Parameters
    ----------
    answer
        Prints the completions and exits (the command group's own shell completion).
    """
    try:
        answer()
    except SystemExit:
        raise
    except Exception:  # completion is a convenience: never a traceback in the user's prompt
        sys.exit(0)


def _is_dir(path: Path) -> bool:
    try:
        return path.is_dir()
    except (OSError, ValueError):
        return False


def _paths(incomplete: str, suffix: str | None) -> list[str]:
    """Folders, and files with ``suffix`` (any file when ``None``), that start with the text."""
    try:
        typed = Path(incomplete)
        folder = typed if incomplete.endswith(("/", "\\")) else typed.parent
        stem = "" if incomplete.endswith(("/", "\\")) else typed.name
        entries = sorted(folder.iterdir()) if _is_dir(folder) else []
    except (OSError, ValueError):
        return []
    shown = folder if str(folder) != "." or incomplete.startswith(".") else Path()
    found = []
    for entry in entries:
        if not entry.name.startswith(stem) or entry.name.startswith("."):
            continue
        is_dir = _is_dir(entry)
        if is_dir or suffix is None or entry.name.endswith(suffix):
            found.append(str(shown / entry.name) + ("/" if is_dir else ""))
    return found


def complete_experiment(incomplete: str) -> list[str]:
    """Shipped experiments, then experiment files and folders."""
    from flexlink.experiments import shipped_experiments

    names = [n for n in shipped_experiments() if n.startswith(incomplete)]
    return names + _paths(incomplete, ".toml")


def complete_sweep(incomplete: str) -> list[str]:
    """Shipped sweeps, then sweep files and folders."""
    from flexlink.studies import shipped_sweeps

    return [n for n in shipped_sweeps() if n.startswith(incomplete)] + _paths(incomplete, ".toml")


def complete_mechanism(incomplete: str) -> list[str]:
    """The mechanisms the model commands build."""
    from flexlink.mechanisms import MECHANISMS

    return [n for n in MECHANISMS if n.startswith(incomplete)]


def complete_run_dir(incomplete: str) -> list[str]:
    """Folders (a run directory is one)."""
    return [p for p in _paths(incomplete, None) if p.endswith("/")]
