"""Output files: writability checks before work starts, and atomic writes.

An atomic write goes to a temporary file in the target's directory, then :func:`os.replace`: the
target is either the complete new file or left untouched, and on failure the temporary file is
removed. Every operating-system failure (permission, read-only or full file system) becomes one
:class:`~flexlink.errors.OutputError` naming the file. Only the standard library is imported here.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from flexlink.errors import OutputError

__all__ = [
    "FILE_MODE",
    "atomic_path",
    "check_writable_directory",
    "check_writable_file",
    "write_text_atomic",
]


def _umask() -> int:
    """The process umask (read by setting it and restoring it)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


FILE_MODE = 0o666 & ~_umask()
"""Permissions of written files: those of an ordinary new file (``mkstemp`` would give 0600)."""


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc) or type(exc).__name__


def check_writable_directory(path: str | os.PathLike[str], field: str) -> Path:
    """Check that the directory ``path`` exists or can be created, and that files can be made in it.

    Nothing is left on disk: the check creates and removes one empty file in ``path`` or, when
    ``path`` does not exist yet, in its nearest existing ancestor.

    Parameters
    ----------
    path
        The output directory.
    field
        The option or key that named it, for the error message.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    OutputError
        If ``path`` (or an ancestor) is not a directory, or no file can be created there.
    """
    path = Path(path)
    probe_dir = path
    while not probe_dir.exists():
        if probe_dir.parent == probe_dir:
            break
        probe_dir = probe_dir.parent
    if not probe_dir.is_dir():
        what = (
            "exists and is not a directory"
            if probe_dir == path
            else (f"cannot be created: {str(probe_dir)!r} is not a directory")
        )
        raise OutputError(f"{field} {str(path)!r} {what}")
    try:
        fd, name = tempfile.mkstemp(prefix=".flexlink-write-check.", dir=probe_dir)
        os.close(fd)
        os.unlink(name)
    except OSError as exc:
        raise OutputError(f"{field} {str(path)!r}: cannot write there ({_reason(exc)})") from None
    return path


def check_writable_file(
    path: str | os.PathLike[str],
    field: str,
    force: bool = False,
    suffixes: tuple[str, ...] = (),
) -> Path:
    """Check that the file ``path`` can be written: suffix, not a directory, ``force``, location.

    Parameters
    ----------
    path
        The output file.
    field
        The option or key that named it, for the error message.
    force
        Whether an existing file may be replaced.
    suffixes
        Accepted suffixes (lower case, with the dot); empty accepts any.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    OutputError
        If any of the checks fails.
    """
    path = Path(path)
    if suffixes and path.suffix.lower() not in suffixes:
        raise OutputError(f"{field} {str(path)!r} must end in {' or '.join(suffixes)}")
    if path.is_dir():
        raise OutputError(f"{field} {str(path)!r} is a directory; give a file name")
    if path.exists() and not force:
        raise OutputError(f"{str(path)!r} already exists; pass --force to overwrite")
    check_writable_directory(path.parent, f"the directory of {field}")
    return path


@contextmanager
def atomic_path(
    target: str | os.PathLike[str], suffix: str = ".tmp", mode: int = FILE_MODE
) -> Iterator[Path]:
    """Yield a temporary path next to ``target``; move it onto ``target`` when the block succeeds.

    Parameters
    ----------
    target
        The file to write (missing parent directories are created).
    suffix
        Suffix of the temporary file (some writers choose the format from it).
    mode
        Permissions given to the file before it is moved into place.

    Yields
    ------
    pathlib.Path
        An empty, closed temporary file named ``.<target name>.<random><suffix>`` in the
        directory of ``target``; write the content to it.

    Raises
    ------
    OutputError
        If the operating system refuses a step (the block's own ``OSError`` included).

    Notes
    -----
    If the block raises (any exception, including ``KeyboardInterrupt``), the temporary file is
    removed and ``target`` is untouched.
    """
    target = Path(target)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix, dir=target.parent)
        os.close(fd)
    except OSError as exc:
        raise OutputError(f"cannot write {str(target)!r}: {_reason(exc)}") from None
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.chmod(tmp, mode)
        os.replace(tmp, target)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"cannot write {str(target)!r}: {_reason(exc)}") from None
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
        The file to write (missing parent directories are created).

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
