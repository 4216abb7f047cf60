"""SIGINT and SIGTERM as clean stop requests instead of tracebacks from inside compiled code.

A signal arriving inside :meth:`InterruptGuard.deferred` only records a stop request, which the
long-running loop polls (:attr:`InterruptGuard.requested`) between its compiled calls: raising
there would surface as a ``SystemError`` from the numba dispatcher, or be lost. Anywhere else in
the guarded block, a signal raises :class:`Interrupted` at once, so that planning, compilation or
writing stop within a fraction of a second and atomic writes clean up after themselves. Only the
standard library is imported here.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType
from typing import ClassVar

__all__ = ["InterruptGuard", "Interrupted"]

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(BaseException):
    """A run was stopped by a signal; ``exit_code`` is the shell's ``128 + signal number``.

    Like :class:`KeyboardInterrupt` it is no :class:`Exception`, so no ``except Exception``
    swallows it; unlike it, the command-line framework lets it through to the entry point,
    which prints one line and exits with the code of the signal.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)

    @property
    def exit_code(self) -> int:
        """130 for SIGINT, 143 for SIGTERM."""
        return 128 + self.signum

    @property
    def signal_name(self) -> str:
        """``"SIGINT"`` or ``"SIGTERM"``."""
        return signal.Signals(self.signum).name


class InterruptGuard:
    """Context manager that handles SIGINT and SIGTERM while a command works.

    Handlers are installed only in the main thread (elsewhere the guard is inert) and the
    previous ones are restored on exit. Guards nest; :meth:`active` is the innermost one.
    """

    _stack: ClassVar[list[InterruptGuard]] = []

    @classmethod
    def active(cls) -> InterruptGuard | None:
        """The innermost guard in force, or ``None``."""
        return cls._stack[-1] if cls._stack else None

    def __init__(self) -> None:
        self.signum: int | None = None
        self._deferring = 0
        self._previous: dict[int, object] = {}

    @property
    def requested(self) -> bool:
        """Whether a stop was requested by a signal."""
        return self.signum is not None

    def interrupted(self) -> Interrupted:
        """The :class:`Interrupted` exception of the first signal received (one must have been)."""
        assert self.signum is not None
        return Interrupted(self.signum)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        first = self.signum is None
        if first:
            self.signum = signum
        if not self._deferring:
            raise Interrupted(self.signum if first else signum)

    def __enter__(self) -> InterruptGuard:
        if threading.current_thread() is threading.main_thread():
            for sig in _SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
            InterruptGuard._stack.append(self)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        if self._previous:
            InterruptGuard._stack.remove(self)
        self._previous.clear()

    @contextmanager
    def deferred(self) -> Iterator[None]:
        """Inside this block a signal only sets :attr:`requested`; the code must poll it."""
        self._deferring += 1
        try:
            yield
        finally:
            self._deferring -= 1
