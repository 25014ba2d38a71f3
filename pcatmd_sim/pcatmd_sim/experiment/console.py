"""Where the console lines of nodes hosted in this process go.

A node process's console (rcutils' ``[INFO] [time] [node]: ...`` lines, which its console handler
writes to the process's standard error, file descriptor 2) goes to that node's log file in the
run directory (:class:`~pcatmd_sim.experiment.launcher.Launcher`); the user sees only what the
launcher itself says. Nodes composed into the CLI's own process share its file descriptor 2, so
:func:`node_console_to` points descriptor 2 at the run's log file for as long as they live, while
this program's own Python lines (``sys.stderr``) still reach the user: the composed launch then
prints what the per-process launch prints. Nothing is lost: the lines are in the log file, and
on ``/rosout`` as before.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from pathlib import Path


def _on_descriptor_2(stream: object) -> bool:
    try:
        return stream.fileno() == 2  # type: ignore[attr-defined]
    except (AttributeError, OSError, ValueError):
        return False


@contextlib.contextmanager
def node_console_to(path: str | Path) -> Iterator[Path]:
    """Inside the block, file descriptor 2 (where rcutils writes the nodes' console lines) is
    ``path``, opened for appending; ``sys.stderr``, when it wrote to descriptor 2, is rebound to a
    copy of the original descriptor, so Python's own ``print(..., file=sys.stderr)`` lines are
    unchanged. Everything is restored on the way out, exception or not."""
    path = Path(path)
    rebind = _on_descriptor_2(sys.stderr)
    with contextlib.suppress(AttributeError, OSError, ValueError):
        sys.stderr.flush()
    log_fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    saved = os.dup(2)
    old_stderr = sys.stderr
    try:
        if rebind:
            encoding = getattr(old_stderr, "encoding", None) or "utf-8"
            sys.stderr = open(os.dup(saved), "w", buffering=1, encoding=encoding,  # noqa: SIM115
                              errors="backslashreplace")
        os.dup2(log_fd, 2)
        yield path
    finally:
        os.dup2(saved, 2)
        if rebind:
            with contextlib.suppress(OSError, ValueError):
                sys.stderr.close()
            sys.stderr = old_stderr
        os.close(saved)
        os.close(log_fd)
