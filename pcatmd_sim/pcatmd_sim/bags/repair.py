"""Repair a bag left by a recorder that did not close it (SIGKILL, power loss): ``repair_bag``.

What such a bag is: with mcap, every chunk flushed before the kill and then a truncated record,
no summary, no footer and no metadata.yaml -- rosbags' ``AnyReader`` fails with
FileNotFoundError (metadata.yaml) and the ``mcap`` reader with RecordLengthLimitExceeded (the cut
record); with sqlite3, every committed row and no metadata.yaml. :func:`pcatmd_sim.bags.reader.load_bag`
already recovers the messages for ``pcatmd analyze``; this module writes them back as a finished
rosbag2 bag (same storage, rosbags writer: summary, index, metadata.yaml), which every reader opens.

Nothing is thrown away: in place, the original storage file stays in the bag directory renamed
``<file>.damaged`` (no reader takes that suffix for a storage file); with ``out`` the original bag
is left as it is. The run metadata found in the bag (the recorder's first event) goes to
metadata.yaml custom_data ``pcatmd.run_metadata`` as in a cleanly closed bag, and
``pcatmd.repaired`` says what was repaired, so ``pcatmd analyze`` still warns that data after the
last recovered message may be missing.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from pcatmd_sim.bags.reader import BagError, load_bag, run_metadata_text
from pcatmd_sim.bags.writer import METADATA_KEY, BagWriter, jazzy_typestore

#: metadata.yaml custom_data key of a repaired bag (JSON: when, from what, what was found).
REPAIRED_KEY = "pcatmd.repaired"
DAMAGED_SUFFIX = ".damaged"


@dataclass(frozen=True)
class RepairResult:
    """What :func:`repair_bag` did: the finished bag, the original kept, the counts."""

    bag: Path
    original: Path
    messages: int
    topics: int
    last_time_ns: int | None
    problem: str | None

    def line(self) -> str:
        last = "" if self.last_time_ns is None else f", last message at receive time {self.last_time_ns} ns"
        why = f" ({self.problem})" if self.problem else ""
        return (f"{self.bag}: repaired, {self.messages} messages on {self.topics} topics{last}{why}; "
                f"original kept as {self.original}")


def _storage_files(path: Path) -> list[Path]:
    return sorted([*path.glob("*.mcap"), *path.glob("*.db3")])


def repair_bag(path: str | Path, out: str | Path | None = None) -> RepairResult:
    """Write the messages recovered from the unfinished bag at ``path`` as a finished bag.

    ``out``: a new bag directory (must not exist); None = repair in place (the original storage
    file is kept beside the new one as ``<file>.damaged``). A bag that was closed cleanly is
    refused (nothing to repair), as is one with no message to save.
    """
    path = Path(path)
    if not path.is_dir():
        raise BagError(f"{path}: not a bag directory")
    files = _storage_files(path)
    if not files:
        raise BagError(f"{path}: no .mcap or .db3 storage file to repair")
    bag = load_bag(path)
    meta = path / "metadata.yaml"
    if meta.is_file():
        # Closed by its recorder; repaired only if what it holds does not read whole (a truncated
        # or overwritten storage file under an intact metadata.yaml).
        if bag.complete and not bag.damage:
            raise BagError(f"{path}: closed cleanly and reads whole; nothing to repair")
        files = [*files, meta]  # replaced by the new bag's (kept as metadata.yaml.damaged)
    if bag.message_count == 0:
        raise BagError(f"{path}: no complete message to recover"
                       + (f" ({bag.problem})" if bag.problem else ""))
    store = jazzy_typestore()
    unknown = sorted({t.msgtype for t in bag.topics.values() if t.msgtype not in store.types})
    if unknown:
        raise BagError(f"{path}: message types not in the ROS 2 Jazzy typestore: {', '.join(unknown)}")
    in_place = out is None
    if in_place:
        scratch = path.parent / f".{path.name}.repair-{os.getpid()}"
        shutil.rmtree(scratch, ignore_errors=True)
        scratch.mkdir()
        target = scratch / path.name  # the new storage file gets the bag's name, like the recorder's
    else:
        target = Path(out)  # type: ignore[arg-type]
        if target.exists():
            raise BagError(f"--out: {target} exists; refusing to overwrite")
    try:
        count, last = _write(bag, target)
        if in_place:
            kept = []
            for f in files:
                f.rename(f.with_name(f.name + DAMAGED_SUFFIX))
                kept.append(f.with_name(f.name + DAMAGED_SUFFIX))
            for f in target.iterdir():
                f.rename(path / f.name)
            result_bag, original = path, kept[0]
        else:
            result_bag, original = target, path
    finally:
        if in_place:
            shutil.rmtree(path.parent / f".{path.name}.repair-{os.getpid()}", ignore_errors=True)
    return RepairResult(result_bag, original, count, sum(1 for t in bag.topics.values()), last, bag.problem)


def _write(bag, target: Path) -> tuple[int, int | None]:
    """The recovered messages, merged in receive-time order, into a new bag at ``target``."""
    merged = sorted(((t_ns, i, name, data) for name, topic in bag.topics.items()
                     for i, (t_ns, data) in enumerate(zip(topic.times_ns, topic.data, strict=True))),
                    key=lambda m: (m[0], m[1]))
    writer = BagWriter(target, bag.storage, flush_interval_s=3600.0).open()
    try:
        for name, topic in bag.topics.items():
            writer.add_topic(name, topic.msgtype)
        md = run_metadata_text(bag)
        if md:
            writer.set_custom_data(METADATA_KEY, md)
        last = merged[-1][0] if merged else None
        writer.set_custom_data(REPAIRED_KEY, json.dumps({
            "repaired_at": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "from": [f.name for f in _storage_files(bag.path)], "problem": bag.problem,
            "messages": len(merged), "last_time_ns": last}))
        for t_ns, _i, name, data in merged:
            writer.write(name, t_ns, data)
    except BaseException:
        writer.abort()
        shutil.rmtree(target, ignore_errors=True)
        raise
    writer.close()
    return len(merged), last
