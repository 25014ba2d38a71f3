"""rosbag2 writer (rosbags) with periodic flush + fsync, so a killed recorder leaves a readable bag.

Pure module (no rclpy): the recorder node hands it serialized CDR bytes as received from rclpy,
which are written as they are (no re-encoding). Message definitions and RIHS01 hashes come from
the Jazzy typestore, so the bag opens in ``ros2 bag info`` and Foxglove on a Jazzy install.

Crash behaviour (what ``flush()`` guarantees):
- ``mcap``: the pending chunk is closed and written, then the file is fsync'ed. After SIGKILL the
  file has every chunk up to the last flush but no summary/footer and there is no metadata.yaml;
  :mod:`pcatmd_sim.bags.reader` recovers it by scanning the chunks.
- ``sqlite3``: the open transaction is committed. After SIGKILL the database holds every message
  up to the last commit.
"""

from __future__ import annotations

import os
import re
import struct
import time
import zlib
from pathlib import Path
from typing import Any

from pcatmd_control.errors import PcatmdError
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.errors import WriterError

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}

#: custom_data key under which the run metadata JSON is stored in metadata.yaml.
METADATA_KEY = "pcatmd.run_metadata"
#: metadata.yaml ``ros_distro``: the messages are Jazzy's (definitions and hashes from its typestore).
ROS_DISTRO = "jazzy"

_TYPESTORE = None


def jazzy_typestore():
    """The rosbags typestore of ROS 2 Jazzy (message definitions + RIHS01 hashes), cached."""
    global _TYPESTORE
    if _TYPESTORE is None:
        from rosbags.typesys import Stores, get_typestore

        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


class BagWriter:
    """One rosbag2 bag: ``add_topic`` then ``write(topic, t_ns, cdr_bytes)``; ``close`` finishes it.

    ``flush_interval_s`` (s): at most this long between durable flushes while messages arrive
    (``write`` checks the time; a node should also call ``flush_if_due`` from a timer so an idle
    bag gets flushed too). 0 flushes after every message (slow; tests only).
    """

    def __init__(self, path: str | Path, storage_id: str = "mcap", flush_interval_s: float = 1.0) -> None:
        if storage_id not in STORAGES:
            raise PcatmdError(f"storage_id: must be one of {', '.join(STORAGES)}, got {storage_id!r}")
        if not (flush_interval_s >= 0):  # also refuses NaN
            raise PcatmdError(f"flush_interval_s: must be >= 0 s, got {flush_interval_s!r}")
        self.path = Path(path)
        if self.path.exists():
            if self.path.is_dir() and not any(self.path.iterdir()):
                self.path.rmdir()  # an empty directory made by a launcher is fine
            else:
                raise PcatmdError(f"output: {self.path} exists and is not empty; refusing to overwrite a bag")
        self.storage_id = storage_id
        self.flush_interval_s = float(flush_interval_s)
        self._writer = Writer(self.path, version=9, storage_plugin=STORAGES[storage_id])
        self._connections: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        self._dirty = False
        self._last_flush = time.monotonic()
        self.flushes = 0
        self.last_flushed_ns: int | None = None
        self._last_ns: int | None = None
        self._open = False

    # -- lifecycle -------------------------------------------------------------------------
    def open(self) -> BagWriter:
        try:
            self._writer.open()
        except (WriterError, OSError) as err:
            raise PcatmdError(f"output: cannot create bag {self.path}: {err}") from None
        self._open = True
        if self.storage_id == "mcap":
            _store_chunk_crcs(self._writer.storage)
        return self

    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(self, exc_type, *exc: object) -> None:
        if self._open:
            self.close()

    def set_custom_data(self, key: str, value: str) -> None:
        """Store ``key: value`` in metadata.yaml's custom_data (written at close)."""
        self._writer.set_custom_data(key, value)

    def add_topic(self, topic: str, msgtype: str, offered_qos_profiles: tuple = ()) -> None:
        """Register ``topic`` with its type ``pkg/msg/Type`` (definition from the Jazzy typestore)."""
        if topic in self._connections:
            return
        from pcatmd_sim.bags.jazzy_msgdefs import MSGDEFS

        qos = list(offered_qos_profiles)
        if msgtype in MSGDEFS:  # the contract types: no typestore to build (a recorder's start-up)
            msgdef, rihs01 = MSGDEFS[msgtype]
            conn = self._writer.add_connection(topic, msgtype, msgdef=msgdef, rihs01=rihs01,
                                               offered_qos_profiles=qos)
        else:
            store = jazzy_typestore()
            if msgtype not in store.types:
                raise PcatmdError(f"topic_types: {topic}: type {msgtype!r} is not in the "
                                  "ROS 2 Jazzy typestore")
            conn = self._writer.add_connection(topic, msgtype, typestore=store, offered_qos_profiles=qos)
        self._connections[topic] = conn
        self.counts[topic] = 0

    @property
    def topics(self) -> list[str]:
        return list(self._connections)

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Write one serialized (CDR) message received at ``timestamp_ns`` (ns)."""
        self._writer.write(self._connections[topic], int(timestamp_ns), data)
        self.counts[topic] += 1
        self._dirty = True
        self._last_ns = int(timestamp_ns)
        if time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def flush_if_due(self) -> bool:
        """Flush when ``flush_interval_s`` has passed since the last flush and there is new data."""
        if self._dirty and time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush()
            return True
        return False

    def flush(self) -> None:
        """Make everything written so far durable (see module docstring)."""
        storage = self._writer.storage
        self._last_flush = time.monotonic()
        if storage is None or not self._dirty:
            return
        if self.storage_id == "mcap":
            # rosbags closes a chunk only at 1 MiB; closing it early is what makes the data land
            # in the file. Only chunks holding messages are closed (an index entry of an empty
            # chunk would carry a meaningless time range).
            if storage.chunk.msgs:
                storage.close_chunk()
            storage.bio.flush()
            os.fsync(storage.bio.fileno())
        else:
            storage.conn.commit()
        self._dirty = False
        self.flushes += 1
        self.last_flushed_ns = self._last_ns

    def close(self) -> None:
        """Finish the bag: summary/index and metadata.yaml (rosbag2 metadata version 9)."""
        if not self._open:
            return
        self._open = False
        self._writer.close()
        set_ros_distro(self.path / "metadata.yaml")

    def abort(self) -> None:
        """Stop without writing the index or metadata.yaml (what a crash leaves, minus the loss)."""
        if self._open:
            self._open = False
            self.flush()
            self._writer.abort()


#: Offset of a Chunk record's uncompressed_crc (uint32) from the record's start: opcode (1 byte),
#: record length (8), message_start_time, message_end_time, uncompressed_size (8 each).
_CHUNK_CRC_OFFSET = 1 + 8 + 3 * 8


def _store_chunk_crcs(storage: Any) -> None:
    """Give every chunk rosbags writes its CRC32 (it stores 0, "no CRC"), as rosbag2's own mcap
    writer does: a reader can then tell a chunk whose bytes were damaged from a good one, where
    without it damaged message bytes decode into numbers nobody can tell are wrong."""
    close_chunk = storage.close_chunk

    def close_chunk_with_crc() -> None:
        crc = zlib.crc32(storage.chunk.bio.getbuffer())
        start = storage.bio.tell()
        close_chunk()
        end = storage.bio.tell()
        storage.bio.seek(start + _CHUNK_CRC_OFFSET)
        storage.bio.write(struct.pack("<I", crc))
        storage.bio.seek(end)

    storage.close_chunk = close_chunk_with_crc


def set_ros_distro(metadata_yaml: Path, distro: str = ROS_DISTRO) -> None:
    """Write ``ros_distro: <distro>`` into a closed bag's metadata.yaml (rosbags puts its own name
    there; ``ros2 bag info`` and rosbag2's reader take the field as the recording distro)."""
    if not metadata_yaml.is_file():
        return
    text = metadata_yaml.read_text("utf8")
    fixed = re.sub(r"^(\s*ros_distro:).*$", rf"\1 {distro}", text, count=1, flags=re.M)
    if fixed != text:
        tmp = metadata_yaml.with_suffix(".yaml.tmp")
        tmp.write_text(fixed, "utf8")
        tmp.replace(metadata_yaml)


def bag_qos(history: int, depth: int, reliability: int, durability: int, deadline_ns: int, lifespan_ns: int,
            liveliness: int, lease_ns: int, avoid_ros_namespace_conventions: bool = False):
    """One offered QoS profile for metadata.yaml (rosbag2 Jazzy's format, metadata version 9),
    from the rmw enum values (those of rclpy's policies) and durations in ns (rmw's "infinite",
    2^63 - 1 ns, becomes sec 9223372036, nsec 854775807 as rosbag2 writes it)."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    def t(ns: int) -> QosTime:
        ns = max(0, min(int(ns), 2**63 - 1))
        return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)

    return Qos(QosHistory(history), int(depth), QosReliability(reliability), QosDurability(durability),
               t(deadline_ns), t(lifespan_ns), QosLiveliness(liveliness), t(lease_ns),
               bool(avoid_ros_namespace_conventions))
