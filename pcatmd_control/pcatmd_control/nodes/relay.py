"""The relay rule: how a relay node takes an input sample (pure: no rclpy).

A relay node -- the filter (Eqs. 6-7), the phase controller (Eq. 12), the velocity predictor
(Eqs. 16-18) -- answers each sample once, in stamp order, with what it computes from that
sample's inputs. Every input it receives goes through :meth:`RelayRule.decide` first, which says
one of:

``take``
    a new sample with finite values: the node computes (and, once its inputs of that stamp are
    complete, answers it and tells the rule :meth:`RelayRule.answered`).
``answer_again``
    the stamp the node answered last, again (a lock-step re-send of the handshake), on the input
    that completes a sample: the cached answer is published again, the node's state is not
    touched (an IIR filter's registers advance exactly once per sample). Counted
    ``retransmissions``.
``ignore_repeat``
    that stamp again on an input that does not complete a sample: nothing to do.
``hold``
    a stamp behind the last answered one, held back: the next input tells a stray (dropped,
    counted ``out_of_order_dropped``) from the first of a jump back.
``jump_back``
    the second stamp in a row behind the last answered one (a restarted source, a looped bag, a
    clock set back: :class:`~pcatmd_control.graph.stamps.BackStamps`): the node resets its state,
    says WARN and takes :attr:`RelayRule.series` in order. Counted ``time_jumps_back`` (and
    ``last_time_jump_back_s``, s).
``drop_stale``
    (real time) older than the node clock by more than the tolerance: its answer would miss its
    deadline anyway. Counted ``stale_samples_dropped``.
``reject_non_finite``
    a NaN or inf value: it never enters the node's state (one bad sample would poison every later
    output of an IIR filter). Counted ``rejected_samples`` (and ``last_rejected_t_s``, s), WARN.

A node whose sample comes on several topics (the controller: filtered acceleration and joint
state; the predictor: acceleration, joint state and force command) keeps each taken input by stamp
in :class:`SampleInputs` until every input of that stamp came.

The counters are the node's /diagnostics values (docs/nodes.md); their names are the same for the
three nodes. The ROS side (publishing, logging, the status) is :class:`pcatmd_control.nodes.base.RelayNode`.
"""

from __future__ import annotations

import math
from collections.abc import MutableMapping, Sequence
from typing import Any, Generic, TypeVar

from pcatmd_control.graph.stamps import BACK, LATE, REPEAT, BackStamps, classify_stamp

#: What a node keeps of an input to take it later (its fields: the value, which input it is).
T = TypeVar("T")

TAKE = "take"
ANSWER_AGAIN = "answer_again"
IGNORE_REPEAT = "ignore_repeat"
HOLD = "hold"
JUMP_BACK = "jump_back"
DROP_STALE = "drop_stale"
REJECT_NON_FINITE = "reject_non_finite"

#: The rule's counters on /diagnostics (values[] of the node's status), each from 0.
COUNTERS = ("rejected_samples", "retransmissions", "stale_samples_dropped", "time_jumps_back",
            "out_of_order_dropped")


class Input(Generic[T]):
    """One input sample of a relay node: its stamp ``ns`` (ns), the ``values`` that must be finite
    (m/s², m/s, m, N: whatever the input carries), what the node takes (``item``), and whether a
    repeat of its stamp is answered from the cache (``answers``: the input that completes a sample
    -- the filter's only one, the controller's joint state, the predictor's force command).

    A plain class with slots, not a dataclass: one is built per received message, and a frozen
    dataclass costs several times as much to build on the loop's hot path."""

    __slots__ = ("answers", "item", "ns", "values")

    def __init__(self, ns: int, values: tuple[float, ...], item: T, answers: bool = True) -> None:
        self.ns = ns
        self.values = values
        self.item = item
        self.answers = answers

    def __repr__(self) -> str:
        return f"Input(ns={self.ns}, values={self.values}, item={self.item!r}, answers={self.answers})"


class RelayRule(Generic[T]):
    """The relay rule of one node: the last answered stamp and answer, the strays held back, and
    the counters (kept in ``counts``, the node's /diagnostics values: :data:`COUNTERS`).

    :meth:`decide` returns the verdict (a module constant); with ``answer_again`` the answer to
    send is :attr:`last_out`, with ``jump_back`` the inputs to take after the reset, in order, are
    :attr:`series` and the last answered stamp they jumped back from :attr:`jumped_from_ns` (ns).

    ``late_ns`` (ns): in real time an input older than the node clock by more than this is stale
    (``drop_stale``); in lock-step :meth:`decide` is given no clock and nothing is stale.
    """

    def __init__(self, late_ns: int, counts: MutableMapping[str, Any] | None = None) -> None:
        self.late_ns = int(late_ns)
        self.counts: MutableMapping[str, Any] = {} if counts is None else counts
        for key in COUNTERS:
            self.counts.setdefault(key, 0)
        self.last_ns = -1
        self.last_out: bytes | None = None
        self.series: tuple[Input[T], ...] = ()
        self.jumped_from_ns = -1
        self._back: BackStamps[Input[T]] = BackStamps()

    def decide(self, inp: Input[T], now_ns: int | None = None) -> str:
        """The verdict on ``inp`` (module docstring), counted; ``now_ns`` (ns): the node clock in
        real time, None in lock-step."""
        kind = classify_stamp(inp.ns, self.last_ns, now_ns, self.late_ns)
        if kind == REPEAT:
            if inp.answers and self.last_out is not None:
                self.counts["retransmissions"] += 1
                return ANSWER_AGAIN
            return IGNORE_REPEAT
        if kind == BACK:
            series = self._back.back(inp.ns, inp)
            if series is None:
                return HOLD  # a stray old input, or the first of a jump back: the next one tells
            self.jumped_from_ns = self.last_ns
            self.counts["time_jumps_back"] += 1
            self.counts["last_time_jump_back_s"] = round((self.last_ns - series[0][0]) * 1e-9, 6)
            self.forget()
            self.series = tuple(i for _, i in series)
            return JUMP_BACK
        if self._back.pending:
            self.counts["out_of_order_dropped"] += self._back.new()
        if kind == LATE:
            self.counts["stale_samples_dropped"] += 1
            return DROP_STALE
        for v in inp.values:
            if not math.isfinite(v):
                self.counts["rejected_samples"] += 1
                self.counts["last_rejected_t_s"] = inp.ns * 1e-9
                return REJECT_NON_FINITE
        return TAKE

    def answered(self, ns: int, out: bytes) -> None:
        """The node answered the sample stamped ``ns`` (ns) with ``out`` (the bytes published):
        a repeat of ``ns`` is answered with them, an earlier stamp is behind."""
        self.last_ns, self.last_out = ns, out

    def forget(self) -> None:
        """No sample answered yet (after a jump back: every stamp is new again)."""
        self.last_ns, self.last_out = -1, None


#: Stamps a node keeps per input while it waits for the other inputs of those samples.
MAX_PENDING = 200


class SampleInputs:
    """The inputs of a sample that come on several topics, kept by stamp until each of ``names``
    has that stamp; at most ``max_pending`` stamps per input (the oldest goes first)."""

    def __init__(self, names: Sequence[str], max_pending: int = MAX_PENDING) -> None:
        self.stores: dict[str, dict[int, tuple[float, ...]]] = {name: {} for name in names}
        self.max_pending = max_pending

    def put(self, name: str, ns: int, values: tuple[float, ...]) -> bool:
        """Keep input ``name`` of the sample stamped ``ns`` (ns); whether the sample is complete."""
        store = self.stores[name]
        store[ns] = values
        if all(ns in other for other in self.stores.values()):
            return True
        if len(store) > self.max_pending:
            store.pop(min(store))
        return False

    def take(self, ns: int) -> dict[str, tuple[float, ...]]:
        """The inputs of the complete sample stamped ``ns`` (ns), by name; every input older than it
        goes too (it can never be completed any more)."""
        got = {name: store.pop(ns) for name, store in self.stores.items()}
        for store in self.stores.values():
            for old in [t for t in store if t < ns]:
                del store[old]
        return got

    def waiting(self) -> list[str]:
        """The inputs with a stamp kept (waiting for the others of its sample)."""
        return [name for name, store in self.stores.items() if store]

    def clear(self) -> None:
        for store in self.stores.values():
            store.clear()
