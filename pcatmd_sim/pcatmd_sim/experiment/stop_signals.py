"""The launcher's SIGINT/SIGTERM/SIGHUP: flag-only handlers, checked by its wait loops.

A handler that raises (``KeyboardInterrupt``) can fire anywhere, for example between a fork and the
line that records the new child, which would then be left running. Here the handler only records
the signal; every wait of the launcher polls :attr:`StopSignals.requested` (at most 0.1 s apart)
and stops the node groups itself. The previous handlers come back on exit from the ``with``.
"""

from __future__ import annotations

import signal
import threading
from typing import Any

SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Interrupted(KeyboardInterrupt):
    """The launcher was asked to stop (Ctrl-C, SIGTERM, SIGHUP); the run's processes are stopped.
    ``signum`` is the signal (SIGINT when not known)."""

    def __init__(self, message: str = "", signum: int | None = None) -> None:
        super().__init__(message)
        self.signum = int(signum) if signum is not None else int(signal.SIGINT)


def exit_code(err: BaseException) -> int:
    """The shell's exit code of a process ended by ``err``'s signal: 128 + signal number (Ctrl-C
    130, SIGTERM 143, SIGHUP 129); a plain KeyboardInterrupt is Ctrl-C."""
    return 128 + int(getattr(err, "signum", signal.SIGINT))


class StopSignals:
    """``with StopSignals() as stop: ... if stop.requested: ...``. Outside the main thread Python
    cannot install handlers: then :attr:`requested` stays False (the caller's own handling rules)."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict[int, Any] = {}

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            for s in SIGNALS:
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old.clear()

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum is None:
            self.signum = signum

    @property
    def requested(self) -> bool:
        return self.signum is not None

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name if self.signum is not None else ""

    def check(self, what: str = "run") -> None:
        """Raise :class:`Interrupted` if a stop was requested."""
        if self.signum is not None:
            raise Interrupted(f"{what} interrupted by {self.name}", self.signum)
