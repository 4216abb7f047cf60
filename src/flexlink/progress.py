"""A progress bar with an ETA on stderr: simulated time of a run, or finished runs of a study."""

from __future__ import annotations

__all__ = ["ProgressBar"]


class ProgressBar:
    """Progress bar with an ETA, drawn with rich on stderr.

    Active only when stderr is a terminal and ``quiet`` is false; otherwise calling it does
    nothing. Use it as a context manager and pass it as the ``progress(done, total)`` callback.

    Parameters
    ----------
    quiet
        Draw nothing.
    what
        The description: ``"simulating"`` (the default) counts simulated seconds; anything else
        (``"runs"``, ``"trials"``) counts items, and the ETA covers those of this call only
        (the first call's ``done`` are items found finished).
    """

    def __init__(self, quiet: bool, what: str = "simulating") -> None:
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TaskProgressColumn,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        console = Console(stderr=True)
        self._bar = None
        self._task = None
        self._what = what
        if not quiet and console.is_terminal:
            count = (
                (TaskProgressColumn(), TextColumn("{task.completed:.3f} / {task.total:.3f} s"))
                if what == "simulating"
                else (MofNCompleteColumn(),)
            )
            self._bar = Progress(
                TextColumn("{task.description}"), BarColumn(), *count,
                TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                console=console, transient=True,
            )  # fmt: skip

    def __enter__(self) -> ProgressBar:
        if self._bar is not None:
            self._bar.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.stop()

    def __call__(self, done: float, total: float) -> None:
        if self._bar is None:
            return
        if self._task is None:
            self._task = self._bar.add_task(self._what, total=total, completed=min(done, total))
        self._bar.update(self._task, completed=min(done, total), total=total)
