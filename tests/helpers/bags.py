"""Looking into a bag while its recorder still writes it, and what a bag says of an offline run."""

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


def as_a_bag_gives_it(responses: dict, atmds, actuator: str = "force") -> dict:
    """Offline responses with the motor force their bags give (N, per ATMD): the plant reports the
    force of step k at stamp k+1, so the last sample has none; plus each ATMD's virtual spring and
    damper in force mode (pcatmd_sim.plant.metrics.motor_force). Uncontrolled: zeros."""
    from dataclasses import replace

    import numpy as np
    from pcatmd_sim.plant.metrics import motor_force

    out = {}
    for case, r in responses.items():
        if case == "uncontrolled":
            out[case] = replace(r, motor_force=np.zeros_like(r.force))
            continue
        out[case] = replace(r, motor_force=np.column_stack([
            motor_force(r.stroke[:, i], r.rel_velocity[:, i], np.append(r.force[:-1, i], np.nan), a, actuator)
            for i, a in enumerate(atmds)]))
    return out
