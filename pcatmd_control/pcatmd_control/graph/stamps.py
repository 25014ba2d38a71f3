"""How a loop node takes the stamp of an input sample (pure: no rclpy).

Every loop node answers each sample once, in stamp order. The stamp of an input is one of:

``new``
    later than the last one answered: process it.
``repeat``
    the last one answered again (a lock-step re-send of the handshake): answer from the cache.
``back``
    earlier than the last one answered. One such sample followed by a later one is a stray (sent
    late, reordered): dropped and counted. Two in a row (:class:`BackStamps`) mean the source
    restarted, a bag was replayed with ``--loop``, the clock was set back: the node resets its
    state (filter registers, pending pairs), says WARN and takes them as new -- dropping every
    sample until the stamps pass the old ones would leave the loop dead for as long as the source
    had run.
``late``
    (real time only) older than the node clock by more than the tolerance: answering it would
    miss its deadline anyway; dropped and counted.
"""

from __future__ import annotations

from typing import Generic, TypeVar

#: What a node keeps of an input to take it later (its fields, its sample).
T = TypeVar("T")

NEW, REPEAT, BACK, LATE = "new", "repeat", "back", "late"


def classify_stamp(ns: int, last_ns: int, now_ns: int | None = None, tolerance_ns: int = 0) -> str:
    """The kind of an input stamped ``ns`` (ns) after the last answered ``last_ns`` (ns; < 0: none
    yet). ``now_ns`` (ns; None in lock-step) with ``tolerance_ns`` (ns): a sample older than the
    node clock by more than that is ``late``."""
    if last_ns >= 0:
        if ns == last_ns:
            return REPEAT
        if ns < last_ns:
            return BACK
    if now_ns is not None and now_ns - ns > tolerance_ns:
        return LATE
    return NEW


def within(ns: int, reference_ns: int, tolerance_ns: int) -> bool:
    """Whether stamp ``ns`` (ns) lies within ``tolerance_ns`` (ns) of ``reference_ns`` (ns)."""
    return abs(ns - reference_ns) <= tolerance_ns


class BackStamps(Generic[T]):
    """Tells a stray old sample from a jump back in time.

    One sample stamped before the last answered one, followed by a newer one (a duplicate sent
    late, a reordered delivery), is dropped and counted: it must not reset anything. A series of
    :attr:`CONFIRM` inputs behind the last answered stamp, none earlier than the one before it, is
    a jump back (the source's time restarted): the node resets and takes the series, in order.
    """

    CONFIRM = 2

    def __init__(self) -> None:
        self.pending: list[tuple[int, T]] = []
        self.dropped = 0

    def back(self, ns: int, item: T) -> list[tuple[int, T]] | None:
        """An input stamped ``ns`` (ns) behind the last answered one, with what the node needs to
        take it later (``item``): the series to take after a reset once it is a jump, else None."""
        if self.pending and ns < self.pending[-1][0]:
            self.dropped += len(self.pending)  # not one series: the earlier ones were strays
            self.pending = []
        self.pending.append((ns, item))
        if len(self.pending) < self.CONFIRM:
            return None
        series, self.pending = self.pending, []
        return series

    def new(self) -> int:
        """A new (later) input arrived: strays waiting for confirmation are dropped; how many."""
        n = len(self.pending)
        self.dropped += n
        self.pending = []
        return n


def periods_without_a_sample(gap_ns: int, dt_s: float) -> int:
    """Sample periods Δt = ``dt_s`` (s) with no sample in the gap ``gap_ns`` (ns) between two
    consecutive sample stamps: ``max(0, round(gap / Δt) - 1)``. A real-time plant stamps each
    sample with its clock when its Δt tick fires, so a tick that comes late leaves such periods
    (the sample is played late, not lost); in lock-step (stamps k·Δt) a gap in a bag's stamps is a
    sample missing from the bag. The plant counts its own gaps with this function and the bag
    analysis counts the bag's, so the two figures are the same count where nothing was lost."""
    return max(0, round(gap_ns * 1e-9 / dt_s) - 1)
