"""``pcatmd benchmark bags``: rosbag2 write, read and decode rates (msgs/s) against rosbags used
directly, in the same invocation.

A 60 s lock-step run's worth of the experiment's topics (200 Hz; 3 Imu + 3 JointState topics,
the mix the recorder sees; ``quick``: 12 s) is built with :mod:`pcatmd_sim.bags.synth`. Each
figure is min / median / max of ``repeats`` rounds, project and baseline interleaved:

* write: :class:`~pcatmd_sim.bags.writer.BagWriter` (flush every 1 s, as the recorder) vs a
  plain rosbags ``Writer`` (``add_connection`` + ``write``), mcap and sqlite3;
* read raw: :func:`~pcatmd_sim.bags.reader.load_bag` and the crash-recovery mcap scanner vs
  iterating rosbags' ``Reader.messages()``;
* decode: numpy over the joined CDR bytes (:func:`~pcatmd_sim.bags.reader.decode_imu` /
  ``decode_joint_state``) vs rosbags ``deserialize_cdr`` one message at a time.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import Reader, StoragePlugin, Writer

from pcatmd_sim.bags.reader import decode_imu, decode_joint_state, deserialize_all, load_bag, recover_mcap
from pcatmd_sim.bags.synth import imu_messages, joint_state_messages
from pcatmd_sim.bags.writer import BagWriter, jazzy_typestore
from pcatmd_sim.bench import stats

PLUGINS = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}


def _messages(n: int) -> dict[str, tuple[str, list[bytes]]]:
    rng = np.random.default_rng(0)
    stamps = np.round(np.arange(n) * 0.005 * 1e9).astype(np.int64)
    x = rng.standard_normal((n, 4))
    return {
        "/pcatmd/ground/acceleration": ("sensor_msgs/msg/Imu", imu_messages(stamps, x[:, 0])),
        "/pcatmd/floor3/acceleration": ("sensor_msgs/msg/Imu", imu_messages(stamps, x[:, 1], "floor3")),
        "/pcatmd/floor3/acceleration/filtered": (
            "sensor_msgs/msg/Imu",
            imu_messages(stamps, x[:, 2], "floor3"),
        ),
        "/pcatmd/structure/response": (
            "sensor_msgs/msg/JointState",
            joint_state_messages(stamps, ["floor1", "floor2", "floor3", "atmd3"], x, x, x),
        ),
        "/pcatmd/atmd/joint_states": (
            "sensor_msgs/msg/JointState",
            joint_state_messages(stamps, ["atmd3"], x[:, :1], x[:, 1:2], x[:, 2:3]),
        ),
        "/pcatmd/atmd/force_command": (
            "sensor_msgs/msg/JointState",
            joint_state_messages(stamps, ["atmd3"], None, None, x[:, 3:4]),
        ),
    }


def _write_ours(path: Path, storage: str, msgs: dict, n: int) -> None:
    with BagWriter(path, storage, flush_interval_s=1.0) as bag:
        for name, (typ, _) in msgs.items():
            bag.add_topic(name, typ)
        items = list(msgs.items())
        for k in range(n):
            t_ns = 10**18 + k * 5_000_000
            for name, (_, data) in items:
                bag.write(name, t_ns, data[k])


def _write_plain(path: Path, storage: str, msgs: dict, n: int) -> None:
    store = jazzy_typestore()
    writer = Writer(path, version=9, storage_plugin=PLUGINS[storage])
    writer.open()
    try:
        conns = [
            (writer.add_connection(name, typ, typestore=store), data) for name, (typ, data) in msgs.items()
        ]
        for k in range(n):
            t_ns = 10**18 + k * 5_000_000
            for conn, data in conns:
                writer.write(conn, t_ns, data[k])
    finally:
        writer.close()


def _read_plain(path: Path) -> int:
    with Reader(path) as reader:
        return sum(1 for _ in reader.messages())


def _decode_numpy(bag) -> int:
    n = 0
    for topic in bag.topics.values():
        (decode_imu if topic.msgtype == "sensor_msgs/msg/Imu" else decode_joint_state)(topic)
        n += len(topic)
    return n


def run_benchmark(print_fn: Callable[..., None] = print, quick: bool = False, repeats: int = 3) -> dict:
    state = stats.machine_state()
    repeats = max(stats.MIN_REPEATS, repeats)
    n = 2400 if quick else 12000  # samples at 200 Hz (12 s / 60 s)
    msgs = _messages(n)
    total = n * len(msgs)
    sub = min(n, 3000)  # one-by-one deserialising is slow: a part of every topic
    print_fn(
        f"bags: {total} messages ({len(msgs)} topics x {n} samples), {repeats} repeats; "
        f"{stats.load_text(state)}"
    )
    rates: dict[str, list[float]] = {}

    def add(key: str, count: int, seconds: float) -> None:
        rates.setdefault(key, []).append(count / seconds)

    tmp = Path(tempfile.mkdtemp(prefix="pcatmd_bench_bags_"))
    try:
        for r in range(repeats):
            for storage in ("mcap", "sqlite3"):
                for side, fn in (("ours", _write_ours), ("plain", _write_plain)):
                    path = tmp / f"{side}_{storage}_{r}"
                    t0 = time.perf_counter()
                    fn(path, storage, msgs, n)
                    add(f"write_{storage}_{side}", total, time.perf_counter() - t0)
                ours = tmp / f"ours_{storage}_{r}"
                t0 = time.perf_counter()
                load_bag(ours)
                add(f"read_{storage}_ours", total, time.perf_counter() - t0)
                t0 = time.perf_counter()
                _read_plain(ours)
                add(f"read_{storage}_plain", total, time.perf_counter() - t0)
            mcap = next((tmp / f"ours_mcap_{r}").glob("*.mcap"))
            t0 = time.perf_counter()
            recover_mcap(mcap.parent, mcap)
            add("read_recovery_scan", total, time.perf_counter() - t0)
            bag = load_bag(tmp / f"ours_mcap_{r}")
            t0 = time.perf_counter()
            decoded = _decode_numpy(bag)
            add("decode_numpy", decoded, time.perf_counter() - t0)
            t0 = time.perf_counter()
            for topic in bag.topics.values():
                deserialize_all(
                    type(topic)(topic.name, topic.msgtype, topic.times_ns[:sub], topic.data[:sub])
                )
            add("decode_deserialize", sub * len(bag.topics), time.perf_counter() - t0)
            for p in tmp.iterdir():
                shutil.rmtree(p, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    unit = "msgs/s"
    pairs = {
        "write_mcap": (
            "write_mcap_ours",
            "write_mcap_plain",
            "write mcap, BagWriter (flush 1 s)",
            "rosbags Writer",
        ),
        "write_sqlite3": (
            "write_sqlite3_ours",
            "write_sqlite3_plain",
            "write sqlite3, BagWriter (flush 1 s)",
            "rosbags Writer",
        ),
        "read_raw_mcap": (
            "read_mcap_ours",
            "read_mcap_plain",
            "read raw mcap, load_bag",
            "rosbags Reader.messages",
        ),
        "read_raw_sqlite3": (
            "read_sqlite3_ours",
            "read_sqlite3_plain",
            "read raw sqlite3, load_bag",
            "rosbags Reader.messages",
        ),
        "read_raw_recovery_scan": (
            "read_recovery_scan",
            "read_mcap_plain",
            "read raw mcap, crash-recovery scanner",
            "rosbags Reader.messages",
        ),
        "decode": (
            "decode_numpy",
            "decode_deserialize",
            "decode, numpy over joined CDR",
            "rosbags deserialize_cdr",
        ),
    }
    out: dict[str, Any] = {
        "about": "message rates (msgs/s); ratio = ours / rosbags used directly (higher is better)",
        "machine_before": state,
        "repeats": repeats,
        "quick": quick,
        "messages": total,
        "topics": len(msgs),
    }
    for key, (ours, plain, what, base) in pairs.items():
        c = stats.compare(rates[ours], rates[plain], unit, True, f"  {what}", base)
        out[key] = c
        print_fn(stats.line(c))
    print_fn("  (a lock-step run at 10x real time produces about 16,000 msgs/s)")
    out["machine_after"] = stats.machine_state()
    print_fn(f"machine after: {stats.load_text(out['machine_after'])}")
    return out
