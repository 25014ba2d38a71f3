"""Looking into a bag while its recorder still writes it."""

from __future__ import annotations

from pathlib import Path


def durable_messages(bag: Path, topic: str | None = None) -> int:
    """Messages (of ``topic``, or of every topic) readable from the bag on disk up to the
    recorder's last flush; 0 while nothing can be read yet (no chunk flushed, or one being
    written)."""
    from pcatmd_sim.bags.reader import load_bag

    try:
        topics = load_bag(bag).topics
    except Exception:  # the file is being written: nothing durable yet
        return 0
    return len(topics.get(topic, [])) if topic is not None else sum(len(t) for t in topics.values())
