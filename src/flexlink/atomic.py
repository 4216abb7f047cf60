"""Atomic file writing: a temporary file in the target's directory, then :func:`os.replace`.

The target is either the complete new file or left untouched; on failure the temporary file is
removed. Only the standard library is imported here.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["FILE_MODE", "atomic_path", "write_text_atomic"]


def _umask() -> int:
    """The process umask (read by setting it and restoring it)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


FILE_MODE = 0o666 & ~_umask()
"""Permissions of written files: those of an ordinary new file (``mkstemp`` would give 0600)."""


@contextmanager
def atomic_path(
    target: str | os.PathLike[str], suffix: str = ".tmp", mode: int = FILE_MODE
) -> Iterator[Path]:
    """Yield a temporary path next to ``target``; move it onto ``target`` when the block succeeds.

    Parameters
    ----------
    target
        The file to write (its directory must exist).
    suffix
        Suffix of the temporary file (some writers choose the format from it).
    mode
        Permissions given to the file before it is moved into place.

    Yields
    ------
    pathlib.Path
        An empty, closed temporary file named ``.<target name>.<random><suffix>`` in the
        directory of ``target``; write the content to it.

    Notes
    -----
    If the block raises (any exception, including ``KeyboardInterrupt``), the temporary file is
    removed and ``target`` is untouched.
    """
    target = Path(target)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix, dir=target.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.chmod(tmp, mode)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text_atomic(text: str, target: str | os.PathLike[str]) -> Path:
    """Write ``text`` (UTF-8) to ``target`` atomically, synced to disk before the move.

    Parameters
    ----------
    text
        The content.
    target
        The file to write (its directory must exist).

    Returns
    -------
    pathlib.Path
        The path written.
    """
    target = Path(target)
    with atomic_path(target) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    return target
