"""The "did you mean …?" hint of every unknown-key message (configs, parameter files, ROS
parameters), so that all of them suggest the same way."""

from __future__ import annotations

import difflib
from collections.abc import Iterable

#: How close a known key must be to be suggested (difflib ratio): close enough that a one- or
#: two-letter typo of a long dotted key is found, far enough that an unrelated key is not offered.
CLOSE_CUTOFF = 0.75


def closest(key: str, known: Iterable[str], *, cutoff: float = CLOSE_CUTOFF) -> str | None:
    """The known key closest to ``key`` (difflib ratio at least ``cutoff``), or None."""
    close = difflib.get_close_matches(key, sorted(set(known)), n=1, cutoff=cutoff)
    return close[0] if close else None


def did_you_mean(key: str, known: Iterable[str], *, quote: str = "", cutoff: float = CLOSE_CUTOFF,
                 otherwise: str = "") -> str:
    """``" (did you mean <closest>?)"`` for the known key closest to ``key``, or ``otherwise`` when
    none is within ``cutoff``; ``quote`` wraps the suggestion (``"'"`` for ROS parameter names)."""
    close = closest(key, known, cutoff=cutoff)
    return f" (did you mean {quote}{close}{quote}?)" if close else otherwise
