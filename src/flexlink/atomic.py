"""Output files: writability checks before work starts, and atomic writes.

An atomic write goes to a temporary file in the target's directory, then :func:`os.replace`: the
target is either the complete new file or left untouched, and on failure the temporary file is
removed. Every operating-system failure (permission, read-only or full file system) becomes one
:class:`~flexlink.errors.OutputError` naming the file. Only the standard library is imported here.
"""

from __future__ import annotations

import errno
import os
import stat
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from flexlink.errors import OutputError

__all__ = [
    "FILE_MODE",
    "NAME_MAX",
    "PATH_MAX",
    "atomic_path",
    "check_path",
    "check_writable_directory",
    "check_writable_file",
    "exists",
    "is_directory",
    "is_file",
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


NAME_MAX = 255
"""Longest file or folder name (one path component), in bytes, that the file systems accept."""
PATH_MAX = 4096
"""Longest path, in bytes, that the operating system accepts."""


def _shown(text: str, limit: int = 60) -> str:
    """``text`` quoted, cut to ``limit`` characters (a path of 4 000 characters is no message)."""
    return repr(text if len(text) <= limit else f"{text[:limit]}...")


def check_path(path: str | os.PathLike[str], field: str) -> Path:
    """Check that ``path`` is a path the operating system can be asked about.

    A path with a NUL character, a name (component) longer than :data:`NAME_MAX` bytes or a
    length beyond :data:`PATH_MAX` bytes cannot be opened, created or even tested for existence;
    it is refused here with one line naming ``field``.

    Parameters
    ----------
    path
        The path, as given.
    field
        The option or key that named it, for the error message (``--out``, ``experiment file``).

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    OutputError
        If the path cannot be used.
    """
    text = os.fspath(path)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    if "\x00" in text:
        raise OutputError(f"{field} {_shown(text)}: a path cannot contain a NUL character")
    try:
        size = len(os.fsencode(text))
    except UnicodeError:
        raise OutputError(f"{field} {_shown(text)}: not a valid file name") from None
    if size > PATH_MAX:
        raise OutputError(f"{field} {_shown(text)}: the path has {size} bytes; at most "
                          f"{PATH_MAX} are valid")  # fmt: skip
    for part in Path(text).parts:
        length = len(os.fsencode(part))
        if length > NAME_MAX:
            raise OutputError(
                f"{field} {_shown(text)}: the name {_shown(part, 40)} has {length} bytes; a "
                f"file or folder name may have at most {NAME_MAX}"
            )
    return Path(text)


def _stat_test(path: Path, field: str, test: str) -> bool:
    check_path(path, field)
    try:
        mode = path.stat().st_mode
    except OSError as exc:
        if exc.errno in (errno.ENOENT, errno.ENOTDIR, errno.ELOOP, errno.EBADF):
            return False
        raise OutputError(f"{field} {_shown(str(path))}: cannot be read ({_reason(exc)})") from None
    if test == "any":
        return True
    return stat.S_ISDIR(mode) if test == "dir" else stat.S_ISREG(mode)


def is_file(path: str | os.PathLike[str], field: str) -> bool:
    """Whether ``path`` is a file, with the path checked first (:func:`check_path`).

    Parameters
    ----------
    path
        The path to test.
    field
        The option or key that named it, for the error message.

    Returns
    -------
    bool
        ``True`` for a regular file (or a link to one); ``False`` when nothing is there.

    Raises
    ------
    OutputError
        If the path cannot be used, or the operating system refuses to look (no permission).
    """
    return _stat_test(Path(path), field, "file")


def exists(path: str | os.PathLike[str], field: str) -> bool:
    """Whether anything is at ``path`` (checked and raising as :func:`is_file`)."""
    return _stat_test(Path(path), field, "any")


def is_directory(path: str | os.PathLike[str], field: str) -> bool:
    """Whether ``path`` is a directory (checked and raising as :func:`is_file`)."""
    return _stat_test(Path(path), field, "dir")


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
        If the path cannot be used (:func:`check_path`), ``path`` (or an ancestor) is not a
        directory, or no file can be created there.
    """
    path = check_path(path, field)
    probe_dir = path
    try:
        while not probe_dir.exists():
            if probe_dir.parent == probe_dir:
                break
            probe_dir = probe_dir.parent
        probe_is_dir = probe_dir.is_dir()
    except OSError as exc:
        raise OutputError(f"{field} {_shown(str(path))}: cannot be used ({_reason(exc)})") from None
    if not probe_is_dir:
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
    force_name: str = "--force",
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
    force_name
        What the errors call the overwrite switch (``force=True`` from Python).

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    OutputError
        If any of the checks fails.
    """
    path = check_path(path, field)
    if suffixes and path.suffix.lower() not in suffixes:
        raise OutputError(f"{field} {str(path)!r} must end in {' or '.join(suffixes)}")
    if is_directory(path, field):
        raise OutputError(f"{field} {str(path)!r} is a directory; give a file name")
    if exists(path, field) and not force:
        raise OutputError(f"{str(path)!r} already exists; pass {force_name} to overwrite")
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
