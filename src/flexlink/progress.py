"""A progress bar of the simulated time, with an ETA, for commands and :meth:`Experiment.run`."""

from __future__ import annotations

__all__ = ["ProgressBar"]


class ProgressBar:
    """Progress bar of the simulated time with an ETA, drawn with rich on stderr.

    Active only when stderr is a terminal and ``quiet`` is false; otherwise calling it does
    nothing. Use it as a context manager and pass it as the ``progress(t, t_end)`` callback.
    """

    def __init__(self, quiet: bool) -> None:
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            Progress,
            TaskProgressColumn,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        console = Console(stderr=True)
        self._bar = None
        self._task = None
        if not quiet and console.is_terminal:
            self._bar = Progress(
                TextColumn("{task.description}"), BarColumn(), TaskProgressColumn(),
                TextColumn("{task.completed:.3f} / {task.total:.3f} s simulated"),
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

    def __call__(self, t: float, t_end: float) -> None:
        if self._bar is None:
            return
        if self._task is None:
            self._task = self._bar.add_task("simulating", total=float(t_end))
        self._bar.update(self._task, completed=min(float(t), float(t_end)))
