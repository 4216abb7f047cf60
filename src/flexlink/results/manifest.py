"""The manifest of a run directory: written first (``running``) and replaced last.

``manifest.json`` tells what a directory holds. A command writes it with status ``running``
before any other file and replaces it, atomically, once every file is in place; a directory
whose manifest still says ``running`` was killed (or is being written) and holds a partial run.

Statuses: ``running``; ``complete`` (the run finished and every file was written); ``incomplete``
(the run stopped early, diverged, and what it recorded was written); ``interrupted`` (a signal
stopped the run or the writing); ``failed`` (a file could not be written). ``health`` is the
verdict of the run's limits (``healthy``, ``unhealthy``, or ``None`` when not assessed).
"""

from __future__ import annotations

import json
import os
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from flexlink import __version__
from flexlink.atomic import write_text_atomic
from flexlink.errors import ConfigurationError

__all__ = ["MANIFEST_FILE", "STATUSES", "check_finished", "read_manifest", "write_manifest"]

MANIFEST_FILE = "manifest.json"
"""Name of the manifest in a run directory."""

STATUSES = ("running", "complete", "incomplete", "interrupted", "failed")
"""Valid values of the manifest's ``status``."""


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def write_manifest(
    run_dir: str | os.PathLike[str],
    status: str,
    reason: str = "",
    files: list[str] | None = None,
    **fields: Any,
) -> Path:
    """Write ``run_dir/manifest.json`` atomically.

    Parameters
    ----------
    run_dir
        The run directory.
    status
        One of :data:`STATUSES`.
    reason
        Why the run is not complete (empty when it is).
    files
        The files of the directory that belong to this run (names relative to it).
    **fields
        Further JSON-ready entries (experiment name, health, exit code, …).

    Returns
    -------
    pathlib.Path
        The manifest written.
    """
    if status not in STATUSES:
        raise ValueError(f"status must be one of {', '.join(STATUSES)}, got {status!r}")
    payload = {
        "status": status,
        "reason": reason,
        "files": sorted(files or []),
        "updated_utc": _now(),
        "pid": os.getpid(),
        "flexlink_version": __version__,
        **fields,
    }
    return write_text_atomic(json.dumps(payload, indent=2) + "\n", Path(run_dir) / MANIFEST_FILE)


def read_manifest(run_dir: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The manifest of ``run_dir``, or ``None`` if it has none (written before manifests).

    Raises
    ------
    ConfigurationError
        If the manifest exists but is not a JSON object with a valid ``status``.
    """
    path = Path(run_dir) / MANIFEST_FILE
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigurationError(f"{path}: not a valid manifest ({exc})") from None
    if not isinstance(data, dict) or data.get("status") not in STATUSES:
        raise ConfigurationError(f"{path}: not a valid manifest (no valid status)")
    return data


def check_finished(run_dir: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The manifest of ``run_dir``; raise if it says the directory is still ``running``.

    A run directory written before manifests existed has none (``None``).

    Raises
    ------
    ConfigurationError
        If the run was killed while it ran or wrote its files (or is still being written).
    """
    manifest = read_manifest(run_dir)
    if manifest is not None and manifest["status"] == "running":
        raise ConfigurationError(
            f'{str(run_dir)!r} holds a partial run: its manifest still says "running" (the '
            "run was killed, or is still being written); run it again, replacing it (--force)"
        )
    return manifest
