"""How a loop node takes the stamp of an input sample (pure: no rclpy).

Every loop node answers each sample once, in stamp order. The stamp of an input is one of:

``new``
    later than the last one answered: process it.
``repeat``
    the last one answered again (a lock-step re-send of the handshake): answer from the cache.
``back``
    earlier than the last one answered: the source restarted, a bag was replayed with
    ``--loop``, the clock was set back. The node resets its state (filter registers, pending
    pairs), says WARN and takes the sample as new -- dropping every sample until the stamps pass
    the old ones would leave the loop dead for as long as the source had run.
``late``
    (real time only) older than the node clock by more than the tolerance: answering it would
    miss its deadline anyway; dropped and counted.
"""

from __future__ import annotations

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
