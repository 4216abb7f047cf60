"""Shell completion of the commands' arguments: shipped names first, then matching files.

``flexlink --install-completion`` installs it for the current shell (bash, zsh, fish or
PowerShell); ``flexlink run pa<TAB>`` then offers ``paper``, ``paper-fine-plant`` and the other
shipped experiments, and TOML files and folders that start with what was typed.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["complete_experiment", "complete_mechanism", "complete_run_dir", "complete_sweep"]


def _paths(incomplete: str, suffix: str | None) -> list[str]:
    """Folders, and files with ``suffix`` (any file when ``None``), that start with the text."""
    typed = Path(incomplete)
    folder = typed if incomplete.endswith(("/", "\\")) else typed.parent
    stem = "" if incomplete.endswith(("/", "\\")) else typed.name
    try:
        entries = sorted(folder.iterdir()) if folder.is_dir() else []
    except OSError:
        return []
    shown = folder if str(folder) != "." or incomplete.startswith(".") else Path()
    return [
        str(shown / entry.name) + ("/" if entry.is_dir() else "")
        for entry in entries
        if entry.name.startswith(stem) and not entry.name.startswith(".")
        and (entry.is_dir() or suffix is None or entry.name.endswith(suffix))
    ]  # fmt: skip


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
