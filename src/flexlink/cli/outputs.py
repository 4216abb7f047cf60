"""The one overwrite rule of the commands that write several files into a directory.

:func:`check_output_files` runs before any work: the directory must be writable and none of the
files may exist unless ``--force`` is given. :func:`staged_outputs` then lets a command write its
files into a hidden staging directory next to them; only when every file is complete are they
moved into place, one :func:`os.replace` each. A failure in the middle (a full disk, an
interrupt, a bug) removes the staging directory, so the output directory holds either all of the
new files or none of them, and never a partial file.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path

from flexlink.atomic import check_writable_directory
from flexlink.errors import OutputError

__all__ = ["STAGING_PREFIX", "check_output_files", "staged_outputs"]

STAGING_PREFIX = ".flexlink-staging."
"""Name prefix of the hidden staging directories (removed when the command ends)."""


def check_output_files(
    directory: str | os.PathLike[str], names: Sequence[str], force: bool, field: str = "--out"
) -> dict[str, Path]:
    """Check that the files ``names`` can be written into ``directory``; return their paths.

    Parameters
    ----------
    directory
        The output directory (created later if missing).
    names
        The file names the command writes there.
    force
        Whether existing files may be replaced.
    field
        The option that named the directory, for the message.

    Returns
    -------
    dict
        The target path of each name.

    Raises
    ------
    OutputError
        If the directory cannot be created or written, one of the targets is a directory, or a
        target exists and ``force`` is false.
    """
    directory = Path(directory)
    check_writable_directory(directory, field)
    targets = {name: directory / name for name in names}
    for path in targets.values():
        if path.is_dir():
            raise OutputError(f"{str(path)!r} is a directory; remove it or choose another {field}")
    existing = [str(p) for p in targets.values() if p.exists()]
    if existing and not force:
        raise OutputError(f"{', '.join(existing)} already exist(s); pass --force to overwrite")
    return targets


@contextmanager
def staged_outputs(
    directory: str | os.PathLike[str], names: Sequence[str]
) -> Iterator[dict[str, Path]]:
    """Yield staging paths for the files ``names``; move them into ``directory`` at the end.

    Parameters
    ----------
    directory
        The output directory (created if missing; the directories this call created are removed
        again when nothing was moved into them).
    names
        The file names to write.

    Yields
    ------
    dict
        A path per name inside a hidden staging directory of ``directory``; write each file
        there (a file the block does not write is skipped).

    Raises
    ------
    OutputError
        If the operating system refuses to create the staging directory or to move a file.
    """
    directory = Path(directory)
    created = []  # the directories this call creates, deepest first
    missing = directory
    while not missing.exists() and missing.parent != missing:
        created.append(missing)
        missing = missing.parent
    try:
        directory.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=directory))
    except OSError as exc:
        raise OutputError(f"cannot write into {str(directory)!r}: {exc.strerror or exc}") from None
    try:
        yield {name: staging / name for name in names}
        for name in names:
            if (staging / name).exists():
                os.replace(staging / name, directory / name)
    except OSError as exc:
        raise OutputError(f"cannot write into {str(directory)!r}: {exc.strerror or exc}") from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        with suppress(OSError):  # rmdir fails, and the loop stops, once a directory holds files
            for path in created:
                path.rmdir()
