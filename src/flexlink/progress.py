"""Feedback on stderr while flexlink works.

:class:`ProgressBar` draws a bar with an ETA: the simulated time of a run, or the finished runs
of a study, and then the phase that follows (writing the files). :class:`Working` says that a
step without a measure of progress (compiling) is under way, with its elapsed time.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from functools import cache
from typing import TextIO

__all__ = ["ProgressBar", "Working"]


def _console(stream: TextIO | None = None):
    from rich.console import Console

    return Console(stderr=True) if stream is None else Console(file=stream)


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
    then
        The phase that follows the counted work (``"writing run.nc, figures, report ..."``):
        shown, with the bar filled, from the last report of the counted work on (see
        :meth:`__call__`), or when :meth:`phase` is called.
    """

    def __init__(self, quiet: bool, what: str = "simulating", then: str | None = None) -> None:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            TaskProgressColumn,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        console = _console()
        self._bar = None
        self._task = None
        self._what = what
        self._then = then
        self._last: float | None = None
        self._step = 0.0
        self.finished = False
        """Whether the bar has been filled and shows the phase that follows."""
        if not quiet and console.is_terminal:
            count = (
                (TaskProgressColumn(), TextColumn("{task.completed:.3f} / {task.total:.3f} s"))
                if what == "simulating"
                else (MofNCompleteColumn(),)
            )
            self._bar = _bar_class()(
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
        """Report ``done`` of ``total``.

        Reports come at a regular interval of ``done`` (a run reports every 50 samples). The
        report that reaches ``total``, or that leaves less than one interval to it, is the
        last: with ``then``, the bar is filled and shows that phase.
        """
        if self._bar is None or self.finished:
            return
        if self._task is None:
            self._task = self._bar.add_task(self._what, total=total, completed=min(done, total))
        self._bar.update(self._task, completed=min(done, total), total=total)
        if self._last is not None and done > self._last:
            self._step = done - self._last
        self._last = done
        last = done >= total or (self._step > 0 and done + self._step >= total * (1 - 1e-9))
        if last and self._then is not None:
            self.phase(self._then)

    def phase(self, text: str) -> None:
        """Fill the bar and show ``text`` below it with its elapsed time: the counted work is
        done and ``text`` follows."""
        self.finished = True
        if self._bar is None:
            return
        if self._task is not None:
            total = self._bar.tasks[0].total or 1.0
            self._bar.update(self._task, completed=total, total=total)
        self._bar.phase = _PhaseLine(text, self._bar.get_time)
        self._bar.refresh()


class _PhaseLine:
    """A spinner, ``text`` and the seconds since it began: rendered anew at each refresh."""

    def __init__(self, text: str, clock: Callable[[], float]) -> None:
        from rich.spinner import Spinner

        self._text, self._clock, self._start = text, clock, clock()
        self._spinner = Spinner("dots")

    def __rich__(self):
        self._spinner.update(text=f"{self._text} {self._clock() - self._start:.0f} s")
        return self._spinner


@cache
def _bar_class() -> type:
    """rich's ``Progress`` with an optional line below its tasks (:class:`_PhaseLine`)."""
    from rich.progress import Progress

    class _Bar(Progress):
        phase: _PhaseLine | None = None

        def get_renderables(self):
            yield self.make_tasks_table(self.tasks)
            if self.phase is not None:
                yield self.phase

    return _Bar


class Working:
    """Say on stderr that a step is under way, with its elapsed time, until the block ends.

    On a terminal one line shows ``message`` with the elapsed time, updated every second and
    erased at the end. Elsewhere (a pipe, a log file) ``message ...`` is printed when the block
    starts and ``message ... N s`` every ``interval_s`` after. Nothing is printed at the end:
    the caller states the outcome (``compiled in 34.1 s``).

    Parameters
    ----------
    message
        What is under way (``"compiling the model kernels, first run only"``).
    interval_s
        Seconds between two plain lines when stderr is not a terminal.
    stream
        Where to write instead of stderr (a terminal or not, as it says).
    """

    def __init__(self, message: str, interval_s: float = 15.0, stream: TextIO | None = None):
        self._message = message
        self._interval = interval_s
        self._stream = stream
        self._console = _console(stream)
        self._live = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._start = 0.0

    @property
    def on_terminal(self) -> bool:
        """Whether the elapsed time is drawn on a terminal (else plain lines are printed)."""
        return bool(self._console.is_terminal)

    @property
    def elapsed_s(self) -> float:
        """Seconds since the block started."""
        return time.perf_counter() - self._start

    def _line(self, text: str) -> None:
        stream = self._stream if self._stream is not None else sys.stderr
        print(text, file=stream, flush=True)

    def _periodic(self) -> None:
        while not self._stop.wait(self._interval):
            self._line(f"{self._message} ... {self.elapsed_s:.0f} s")

    def __enter__(self) -> Working:
        self._start = time.perf_counter()
        if self.on_terminal:
            from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

            self._live = Progress(
                SpinnerColumn(), TextColumn(f"{self._message} ..."), TimeElapsedColumn(),
                console=self._console, transient=True, refresh_per_second=4,
            )  # fmt: skip
            self._live.add_task(self._message, total=None)
            self._live.start()
        else:
            self._line(f"{self._message} ...")
            self._thread = threading.Thread(target=self._periodic, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        if self._live is not None:
            self._live.stop()
