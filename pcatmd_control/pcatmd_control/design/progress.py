"""Progress lines of a long design on stderr: stage, iteration or model count, J so far.

The optimisers (:mod:`pcatmd_control.design.output_feedback`) call :func:`report` at every iteration;
it prints nothing unless a command opened :func:`reporting`, and then only once the work has
run :data:`FIRST_AFTER_S` and at most every :data:`EVERY_S` (a design of a second stays silent,
one of a minute says where it is). Pure (no rclpy, no scipy).
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from collections.abc import Iterator
from typing import TextIO

#: Seconds of silence before the first line (short designs print nothing).
FIRST_AFTER_S = 2.0
#: Seconds between lines.
EVERY_S = 1.0


class DesignProgress:
    """One command's progress printer (see :func:`reporting`)."""

    def __init__(self, title: str, stream: TextIO | None = None, first_after_s: float = FIRST_AFTER_S,
                 every_s: float = EVERY_S) -> None:
        self.title = title
        self.stream = stream if stream is not None else sys.stderr
        self.start = time.monotonic()
        self.first_after_s = first_after_s
        self.every_s = every_s
        self.last = -math.inf
        self.lines = 0

    def update(self, stage: str, count: int, J: float | None = None, unit: str = "iteration") -> None:
        now = time.monotonic()
        elapsed = now - self.start
        if elapsed < self.first_after_s or now - self.last < self.every_s:
            return
        self.last = now
        j_text = "" if J is None or not math.isfinite(J) else f", J = {J:.8g}"
        self.stream.write(f"{self.title}: {stage}: {unit} {count}{j_text} ({elapsed:.1f} s)\n")
        self.stream.flush()
        self.lines += 1


_ACTIVE: list[DesignProgress] = []


@contextlib.contextmanager
def reporting(title: str, stream: TextIO | None = None, first_after_s: float = FIRST_AFTER_S,
              every_s: float = EVERY_S) -> Iterator[DesignProgress]:
    """Inside the block, :func:`report` prints to ``stream`` (stderr) as ``title: stage: ...``."""
    p = DesignProgress(title, stream, first_after_s, every_s)
    _ACTIVE.append(p)
    try:
        yield p
    finally:
        _ACTIVE.remove(p)


_STAGES: list[str] = []


@contextlib.contextmanager
def stage(text: str) -> Iterator[None]:
    """Inside the block, steps reported without a stage of their own (each evaluation of J,
    :meth:`pcatmd_control.design.output_feedback.OutputFeedbackProblem.evaluate`) are shown as ``text``."""
    _STAGES.append(text)
    try:
        yield
    finally:
        _STAGES.pop()


@contextlib.contextmanager
def reporting_unless_active(title: str) -> Iterator[None]:
    """:func:`reporting` to stderr, unless a command has opened one already (a design run by
    ``simulate`` or ``experiment`` then reports as ``title``)."""
    if _ACTIVE:
        yield
        return
    with reporting(title):
        yield


def report(stage: str | None, count: int, J: float | None = None, unit: str = "iteration") -> None:
    """One step of ``stage`` (None: the innermost :func:`stage`, else "design"; ``count`` so
    far, ``J`` the cost so far); printed when due."""
    if _ACTIVE:
        _ACTIVE[-1].update(stage or (_STAGES[-1] if _STAGES else "design"), count, J, unit)
