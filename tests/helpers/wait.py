"""The one way a test waits: on a condition it can count (a line logged, a message received, a
process gone), with a deadline that only bounds a hang. Never a sleep standing for "long enough"."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from typing import Any, TypeVar

T = TypeVar("T")

#: How often (s) a condition is looked at again. A poll period, not a synchronisation: the
#: condition decides, whatever the load.
POLL_S = 0.05


def wait_until(cond: Callable[[], T], timeout_s: float, what: str, *, alive: Iterable[Any] = (),
               poll_s: float = POLL_S, tick: Callable[[], None] | None = None) -> T:
    """Return ``cond()``'s first truthy value; fail (AssertionError naming ``what``) after
    ``timeout_s`` (s) or as soon as a process of ``alive`` (``Popen``-like, ``poll()``) has exited.
    ``tick``: called between looks instead of sleeping ``poll_s`` (an executor's spin_once)."""
    alive = tuple(alive)
    end = time.monotonic() + timeout_s
    while True:
        value = cond()
        if value:
            return value
        for p in alive:
            code = p.poll()
            assert code is None, f"{what}: a process exited first (code {code})"
        assert time.monotonic() < end, f"{what}: not within {timeout_s:g} s"
        if tick is not None:
            tick()
        else:
            time.sleep(poll_s)


def stall(seconds: float, why: str) -> None:
    """Keep a fault in place for ``seconds`` (s): the length of a stall a test imposes (a node
    SIGSTOPped past a deadline it must outlast), stated with ``why``. Not a way to wait for
    anything: what follows must not depend on work done meanwhile."""
    assert why, "say what the stall stands for"
    time.sleep(seconds)
