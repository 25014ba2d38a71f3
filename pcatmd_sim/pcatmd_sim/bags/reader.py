"""Read rosbag2 bags fast: raw CDR bytes per topic, fixed-layout messages decoded with numpy.

``load_bag(path)`` returns a :class:`Bag`: the raw messages of every topic, whether the bag was
closed cleanly, and its custom_data. A finished bag (metadata.yaml present) is read with
rosbags' ``Reader``; a bag left by a killed recorder (no metadata.yaml) is recovered directly:
mcap by scanning its chunks up to the first truncated record, sqlite3 by querying its committed
rows.

A damaged file is named, never read as a shorter run: a finished bag whose storage file yields
fewer messages than its metadata.yaml counts (bytes overwritten, the file truncated) gets
``Bag.damage``, one line with the file, the byte where the scan of the file broke and what is
missing; the analysis adds from which time on (:mod:`pcatmd_sim.bags.analysis`). Chunks are checked
against their CRC32 when the writer stored one (rosbag2's mcap writer and
:class:`pcatmd_sim.bags.writer.BagWriter` do). ``decode_imu`` / ``decode_joint_state`` turn the
CDR bytes of many messages into arrays in one go (``np.ndarray`` views with a row stride over the
joined bytes) after checking that every message has the same layout (same length, same frame_id/name
strings, same array lengths); messages that differ fall back to rosbags ``deserialize_cdr`` one by
one.

CDR (XCDR1, little endian): a 4-byte encapsulation header (``00 01 00 00``), then fields aligned
to their size counted from byte 4; strings are a uint32 length (including the NUL) + bytes.
"""

from __future__ import annotations

import sqlite3
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pcatmd_control.config.input_files import (
    BINARY_CAP_BYTES,
    check_regular_file,
    read_capped_bytes,
    read_yaml,
)
from pcatmd_control.errors import PcatmdError
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.errors import ReaderError

from pcatmd_sim.bags.writer import METADATA_KEY, jazzy_typestore

MCAP_MAGIC = b"\x89MCAP0\r\n"


class BagError(PcatmdError):
    """A path that is not a readable bag, or a bag that cannot be analysed; one line."""


@dataclass
class Topic:
    """The raw messages of one topic: receive times (ns) and CDR bytes, in bag order."""

    name: str
    msgtype: str
    times_ns: list[int] = field(default_factory=list)
    data: list[bytes] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.data)


@dataclass
class Bag:
    path: Path
    storage: str
    complete: bool
    topics: dict[str, Topic]
    custom_data: dict[str, str]
    problem: str | None = None  # why a recovered bag stopped (truncated record, ...)
    damage: str | None = None  # the storage file is damaged: which file, where, what is missing
    expected_counts: dict[str, int] | None = None  # messages per topic metadata.yaml promises

    @property
    def message_count(self) -> int:
        return sum(len(t) for t in self.topics.values())

    def topic(self, name: str) -> Topic | None:
        return self.topics.get(name)


def find_bags(paths: list[str | Path]) -> list[Path]:
    """Bag directories in ``paths`` (each a bag or a folder searched recursively), sorted, unique.

    A bag directory holds metadata.yaml or a ``*.mcap`` / ``*.db3`` file.
    """
    found: list[Path] = []
    for raw in paths:
        path = Path(raw)
        if not path.exists():
            raise BagError(f"{path}: no such file or directory")
        if path.is_file():
            if path.suffix in (".mcap", ".db3") or path.name == "metadata.yaml":
                found.append(path.parent)
                continue
            raise BagError(f"{path}: not a rosbag2 bag (expected a bag directory, .mcap or .db3)")
        if _is_bag_dir(path):
            found.append(path)
            continue
        subs = sorted({p.parent for pat in ("metadata.yaml", "*.mcap", "*.db3") for p in path.rglob(pat)})
        # A bag moved aside by a campaign resume (``*.incomplete-*``) is not analysed.
        subs = [p for p in subs if ".incomplete" not in p.name]
        if not subs:
            raise BagError(f"{path}: no rosbag2 bags found (no metadata.yaml, .mcap or .db3 below it)")
        found.extend(subs)
    return sorted(dict.fromkeys(p.resolve() for p in found))


def _is_bag_dir(path: Path) -> bool:
    return (path / "metadata.yaml").is_file() or any(path.glob("*.mcap")) or any(path.glob("*.db3"))


def load_bag(path: str | Path) -> Bag:
    """Every message of the bag at ``path`` (directory), finished or recovered."""
    path = Path(path)
    if not path.is_dir():
        raise BagError(f"{path}: not a bag directory")
    mcaps, dbs = sorted(path.glob("*.mcap")), sorted(path.glob("*.db3"))
    for storage_file in (*mcaps, *dbs):  # a FIFO or device here would block or fill memory
        try:
            check_regular_file(storage_file, "bag storage file", BINARY_CAP_BYTES)
        except PcatmdError as err:
            raise BagError(str(err)) from None
    meta = path / "metadata.yaml"
    if (meta.exists() or meta.is_symlink()) and not meta.is_file():
        # a FIFO or device there (or a dangling link) is not "no metadata.yaml": say what it is
        try:
            check_regular_file(meta, "bag metadata file")
        except PcatmdError as err:
            raise BagError(str(err)) from None
    if meta.is_file():
        expected = _expected_counts(path)
        try:
            bag = _load_finished(path)
        except BagError as err:
            # metadata.yaml or the index is damaged: read what the storage file itself holds.
            try:
                bag = (recover_mcap(path, mcaps[0]) if mcaps else
                       _recover_sqlite(path, dbs[0]) if dbs else None)
            except BagError as rerr:
                if expected and mcaps:  # metadata.yaml promises messages: the file is damaged
                    raise BagError(f"{mcaps[0]} is damaged ({_why(rerr)}) and holds no complete "
                                   f"message; metadata.yaml counts {sum(expected.values())}") from None
                bag = None
            if bag is None or bag.message_count == 0:
                if bag is not None and expected and mcaps:
                    where = f" ({bag.problem})" if bag.problem else ""
                    raise BagError(f"{mcaps[0]} is damaged{where}: no complete message left of "
                                   f"the {sum(expected.values())} that metadata.yaml counts") from None
                raise err from None
            bag.complete = False
            why = _why(err)
            bag.problem = f"finished bag unreadable ({why}); recovered from the storage file"
        bag.expected_counts = expected
        _check_counts(bag, mcaps, dbs)
        return bag
    if mcaps:
        return recover_mcap(path, mcaps[0])
    if dbs:
        return _recover_sqlite(path, dbs[0])
    raise BagError(f"{path}: not a rosbag2 bag (no metadata.yaml, .mcap or .db3)")


def _why(err: Exception) -> str:
    return str(err).split(": ", 1)[-1]


def _expected_counts(path: Path) -> dict[str, int] | None:
    """Messages per topic as metadata.yaml records them (None if it cannot be read)."""
    try:
        info = read_yaml(path / "metadata.yaml", "bag metadata file")
        topics = info["rosbag2_bagfile_information"]["topics_with_message_count"]
        return {t["topic_metadata"]["name"]: int(t["message_count"]) for t in topics}
    except Exception:  # a damaged metadata.yaml is reported by the reader itself
        return None


def message_counts(path: str | Path) -> dict[str, int] | None:
    """Messages per topic of a finished bag, from its metadata.yaml alone (cheap: no message is
    read); None when there is no readable metadata.yaml (an unfinished bag)."""
    return _expected_counts(Path(path))


def _check_counts(bag: Bag, mcaps: list[Path], dbs: list[Path]) -> None:
    """Fewer messages than metadata.yaml counts = a damaged storage file: say which and where."""
    if not bag.expected_counts:
        return
    short = {name: (len(bag.topics[name]) if name in bag.topics else 0, n)
             for name, n in bag.expected_counts.items()
             if (len(bag.topics[name]) if name in bag.topics else 0) < n}
    if not short:
        return
    file = mcaps[0] if mcaps else dbs[0] if dbs else None
    where = ""
    if file is not None and file.suffix == ".mcap":
        try:
            scan = recover_mcap(bag.path, file)
            where = f" ({scan.problem})" if scan.problem else ""
        except BagError as err:
            where = f" ({_why(err)})"
    lost = sum(n - got for got, n in short.values())
    worst = max(short, key=lambda k: short[k][1] - short[k][0])
    got, n = short[worst]
    bag.damage = (f"{file if file else bag.path} is damaged{where}: {lost} of "
                  f"{sum(bag.expected_counts.values())} messages that metadata.yaml counts are unreadable "
                  f"({worst}: {got} of {n})")


def _load_finished(path: Path) -> Bag:
    # rosbags reading damaged bytes can raise nearly anything (OverflowError from a garbage length,
    # IndexError, UnicodeDecodeError, ...): every one of them means the same, an unreadable bag.
    # metadata.yaml is read first by the shared reader (regular file, size cap, a key given twice
    # refused), which rosbags' own YAML reading does not check.
    try:
        read_yaml(path / "metadata.yaml", "bag metadata file")
    except PcatmdError as err:
        raise BagError(f"{path}: unreadable bag ({_why(err)})") from None
    try:
        reader = Reader(path)
        reader.open()
    except Exception as err:
        raise BagError(f"{path}: unreadable bag ({type(err).__name__}: {err})".replace("\n", " ")) from None
    try:
        topics = {c.topic: Topic(c.topic, c.msgtype) for c in reader.connections}
        for conn, t_ns, raw in reader.messages():
            topic = topics[conn.topic]
            topic.times_ns.append(t_ns)
            topic.data.append(raw)
        custom = dict(getattr(reader.storage.metadata, "custom", None) or {})
    except Exception as err:
        raise BagError(f"{path}: corrupt bag ({type(err).__name__}: {err})".replace("\n", " ")) from None
    finally:
        reader.close()
    storage = "mcap" if any(path.glob("*.mcap")) else "sqlite3"
    return Bag(path, storage, True, topics, custom)


# -- recovery of unfinished bags -------------------------------------------------------------

def _u16(b: bytes | memoryview, o: int) -> int:
    return int.from_bytes(b[o:o + 2], "little")


def _u32(b: bytes | memoryview, o: int) -> int:
    return int.from_bytes(b[o:o + 4], "little")


def _u64(b: bytes | memoryview, o: int) -> int:
    return int.from_bytes(b[o:o + 8], "little")


def _str(b: memoryview, o: int) -> tuple[str, int]:
    n = _u32(b, o)
    return bytes(b[o + 4:o + 4 + n]).decode("utf-8", errors="replace"), o + 4 + n


def recover_mcap(path: Path, file: Path) -> Bag:
    """Scan an mcap file record by record (no summary needed) up to the first truncated one."""
    try:
        return _scan_mcap(path, file)
    except BagError:
        raise
    except Exception as err:  # garbage bytes where a record should be
        raise BagError(f"{path}: {file} is damaged ({type(err).__name__}: {err})"
                       .replace("\n", " ")) from None


def _scan_mcap(path: Path, file: Path) -> Bag:
    try:
        data = memoryview(read_capped_bytes(file, "bag storage file", BINARY_CAP_BYTES))
    except PcatmdError as err:
        raise BagError(str(err)) from None
    if len(data) < 8 or bytes(data[:8]) != MCAP_MAGIC:
        raise BagError(f"{path}: {file.name} is not an mcap file (bad magic)" if len(data) else
                       f"{path}: bag is empty ({file.name} has no data)")
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, int]] = {}
    per_channel: dict[int, tuple[list[int], list[bytes]]] = {}
    problem = None
    complete = False

    def records(buf: memoryview, start: int):
        nonlocal problem
        pos = start
        end = len(buf)
        while pos < end:
            if pos + 9 > end:
                problem = f"truncated record at byte {pos}"
                return
            op, ln = buf[pos], _u64(buf, pos + 1)
            if pos + 9 + ln > end:
                problem = f"truncated record at byte {pos}"
                return
            yield op, buf[pos + 9:pos + 9 + ln]
            pos += 9 + ln

    def handle(op: int, rec: memoryview) -> None:
        if op == 0x03:  # schema
            sid = _u16(rec, 0)
            name, _ = _str(rec, 2)
            schemas[sid] = name
        elif op == 0x04:  # channel
            cid, sid = _u16(rec, 0), _u16(rec, 2)
            topic, _ = _str(rec, 4)
            channels[cid] = (topic, sid)
        elif op == 0x05:  # message: channel u16, sequence u32, log_time u64, publish_time u64, data
            times, datas = per_channel.setdefault(_u16(rec, 0), ([], []))
            times.append(_u64(rec, 6))
            datas.append(bytes(rec[22:]))

    # A chunk whose bytes are damaged (bad header, CRC, compression, inner records) is skipped and
    # the scan goes on: the file's record lengths still say where the next chunk starts. The
    # first damaged chunk is named, with how many more there were.
    bad_chunks: list[str] = []
    pos_of_chunk = 8
    for op, rec in records(data, 8):
        chunk_at = pos_of_chunk
        pos_of_chunk += 9 + len(rec)
        if op == 0x06:  # chunk
            size = _u64(rec, 16)
            crc = _u32(rec, 24)
            try:
                compression, o = _str(rec, 28)
                n = _u64(rec, o)
            except (IndexError, ValueError):
                bad_chunks.append(f"byte {chunk_at}: bad chunk header")
                continue
            body = rec[o + 8:o + 8 + n]
            if compression:
                from rosbags.rosbag2.storage_mcap import decompress
                try:
                    body = memoryview(decompress(bytes(body), compression, size, crc))
                except (ReaderError, ValueError, OSError) as err:
                    bad_chunks.append(f"byte {chunk_at}: bad chunk ({err})")
                    continue
            elif crc and zlib.crc32(body) != crc:
                bad_chunks.append(f"byte {chunk_at}: chunk fails its CRC check")
                continue
            saved = problem
            for iop, irec in records(body, 0):
                handle(iop, irec)
            if problem != saved:
                problem = saved
                bad_chunks.append(f"byte {chunk_at}: truncated chunk")
        elif op == 0x02:  # footer: the file was finished after all (metadata.yaml lost)
            complete = True
            break
        else:
            handle(op, rec)
    if bad_chunks:
        more = f" (and {len(bad_chunks) - 1} more damaged chunks)" if len(bad_chunks) > 1 else ""
        problem = bad_chunks[0] + more + (f"; {problem}" if problem else "")
    topics: dict[str, Topic] = {}
    for cid, (times, datas) in per_channel.items():
        if cid not in channels:
            continue
        topic, sid = channels[cid]
        t = topics.setdefault(topic, Topic(topic, schemas.get(sid, "")))
        t.times_ns.extend(times)
        t.data.extend(datas)
    for topic, sid in channels.values():
        topics.setdefault(topic, Topic(topic, schemas.get(sid, "")))
    for t in topics.values():  # chunks are written in time order, messages within a chunk too
        order = np.argsort(np.asarray(t.times_ns, dtype=np.int64), kind="stable")
        if len(order) and np.any(np.diff(order) != 1):
            t.times_ns = [t.times_ns[i] for i in order]
            t.data = [t.data[i] for i in order]
    return Bag(path, "mcap", complete, topics, {}, problem)


def _recover_sqlite(path: Path, file: Path) -> Bag:
    """Read the committed rows of a rosbag2 sqlite3 database (no metadata.yaml needed)."""
    try:
        return _read_sqlite(path, file)
    except BagError:
        raise
    except Exception as err:
        raise BagError(f"{path}: {file} is damaged ({type(err).__name__}: {err})"
                       .replace("\n", " ")) from None


def _read_sqlite(path: Path, file: Path) -> Bag:
    if file.stat().st_size == 0:
        raise BagError(f"{path}: bag is empty ({file.name} has no data)")
    try:
        # Opened read-write so that SQLite can roll back a hot journal left by a killed writer.
        conn = sqlite3.connect(f"file:{file}", uri=True)
        try:
            rows = conn.execute("SELECT id, name, type FROM topics").fetchall()
            topics = {tid: Topic(name, typ) for tid, name, typ in rows}
            for tid, t_ns, blob in conn.execute(
                    "SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id"):
                if tid in topics:
                    topics[tid].times_ns.append(t_ns)
                    topics[tid].data.append(bytes(blob))
        finally:
            conn.close()
    except sqlite3.DatabaseError as err:
        raise BagError(f"{path}: corrupt sqlite3 bag ({err})") from None
    return Bag(path, "sqlite3", False, {t.name: t for t in topics.values()}, {})


def run_metadata_text(bag: Bag) -> str | None:
    """The run-metadata JSON stored in the bag: custom_data, else the first matching event."""
    if METADATA_KEY in bag.custom_data:
        return bag.custom_data[METADATA_KEY]
    for topic in bag.topics.values():
        if topic.msgtype == "std_msgs/msg/String":
            for text in decode_strings(topic):
                if '"pcatmd/run_metadata"' in text:
                    return text
    return None


# -- numpy decoding -------------------------------------------------------------------------

def pad_to(pos: int, align: int) -> int:
    """Position ``pos`` (from the start of the buffer) aligned to ``align`` counted from byte 4."""
    return pos + (-(pos - 4)) % align


def header_end(buf: bytes) -> int:
    """End of std_msgs/Header (stamp + frame_id) in a CDR buffer."""
    return 16 + _u32(buf, 12)


def _strided(joined: bytes, n: int, stride: int, offset: int, width: int) -> np.ndarray:
    """(n, width) float64 view of column ``offset`` in ``n`` rows of ``stride`` bytes."""
    return np.ndarray((n, width), dtype="<f8", buffer=joined, offset=offset, strides=(stride, 8))


def _stamps(joined: bytes, n: int, stride: int) -> np.ndarray:
    """Header stamps (ns, int64) of n rows."""
    sec = np.ndarray((n,), dtype="<i4", buffer=joined, offset=4, strides=(stride,))
    nsec = np.ndarray((n,), dtype="<u4", buffer=joined, offset=8, strides=(stride,))
    return sec.astype(np.int64) * 1_000_000_000 + nsec.astype(np.int64)


def _groups(datas: list[bytes]) -> dict[int, list[int]]:
    groups: dict[int, list[int]] = {}
    for i, d in enumerate(datas):
        groups.setdefault(len(d), []).append(i)
    return groups


def _same_prefix(joined: bytes, n: int, stride: int, start: int, stop: int) -> np.ndarray:
    rows = np.frombuffer(joined, dtype=np.uint8).reshape(n, stride)
    block = rows[:, start:stop]
    return np.all(block == block[0], axis=1) & (rows[:, 1] == 1)  # little-endian CDR only


def decode_imu(topic: Topic) -> dict[str, np.ndarray]:
    """sensor_msgs/Imu -> ``t`` (s, header stamp), ``stamp_ns`` (int), ``linear_acceleration`` (n, 3) m/s²,
    ``angular_velocity`` (n, 3) rad/s; sorted by stamp."""
    n = len(topic)
    t = np.empty(n, dtype=np.int64)
    lin = np.empty((n, 3))
    ang = np.empty((n, 3))
    for length, idx in _groups(topic.data).items():
        joined = b"".join(topic.data[i] for i in idx)
        m = len(idx)
        first = topic.data[idx[0]]
        start = pad_to(header_end(first), 8) if length >= 16 else 0
        sel = np.asarray(idx)
        if length == start + 37 * 8:
            ok = _same_prefix(joined, m, length, 12, header_end(first))
            t[sel] = _stamps(joined, m, length)
            ang[sel] = _strided(joined, m, length, start + 8 * 13, 3)
            lin[sel] = _strided(joined, m, length, start + 8 * 25, 3)
        else:
            ok = np.zeros(m, dtype=bool)
        for k in np.flatnonzero(~ok):
            msg = jazzy_typestore().deserialize_cdr(topic.data[idx[k]], "sensor_msgs/msg/Imu")
            i = idx[k]
            t[i] = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            la, av = msg.linear_acceleration, msg.angular_velocity
            lin[i] = (la.x, la.y, la.z)
            ang[i] = (av.x, av.y, av.z)
    order = np.argsort(t, kind="stable")
    return {"t": t[order] * 1e-9, "stamp_ns": t[order], "linear_acceleration": lin[order],
            "angular_velocity": ang[order]}


def joint_state_layout(buf: bytes) -> tuple[list[str], int, list[tuple[int, int]]]:
    """Names, end of the names block and (offset, count) of position/velocity/effort."""
    pos = pad_to(header_end(buf), 4)
    count = _u32(buf, pos)
    pos += 4
    names = []
    for _ in range(count):
        pos = pad_to(pos, 4)
        ln = _u32(buf, pos)
        names.append(buf[pos + 4:pos + 3 + ln].decode("utf-8", errors="replace"))
        pos += 4 + ln
    names_end = pos
    arrays = []
    for _ in range(3):
        pos = pad_to(pos, 4)
        cnt = _u32(buf, pos)
        pos += 4
        if cnt:
            pos = pad_to(pos, 8)
        arrays.append((pos, cnt))
        pos += 8 * cnt
    if pos != len(buf):
        raise ValueError("layout does not cover the message")
    return names, names_end, arrays


def decode_joint_state(topic: Topic) -> dict:
    """sensor_msgs/JointState -> ``names`` (list), ``t`` (s), ``stamp_ns``,
    ``position``/``velocity``/``effort`` (n, len(names)) with NaN where a message carried no value;
    sorted by stamp.

    The names of the first message define the columns; a message with other names is an error
    (this recorder's topics have fixed names).
    """
    n = len(topic)
    if n == 0:
        return {"names": [], "t": np.empty(0), "stamp_ns": np.empty(0, dtype=np.int64),
                "position": np.empty((0, 0)), "velocity": np.empty((0, 0)), "effort": np.empty((0, 0))}
    names = None
    t = np.empty(n, dtype=np.int64)
    out = None
    for length, idx in _groups(topic.data).items():
        first = topic.data[idx[0]]
        try:
            g_names, names_end, arrays = joint_state_layout(first) if length >= 16 else (None, 0, [])
        except (ValueError, IndexError, UnicodeDecodeError):
            g_names, names_end, arrays = None, 0, []
        if names is None and g_names is not None:
            names = g_names
            out = {k: np.full((n, len(names)), np.nan) for k in ("position", "velocity", "effort")}
        m = len(idx)
        sel = np.asarray(idx)
        if g_names == names and g_names is not None:
            joined = b"".join(topic.data[i] for i in idx)
            ok = _same_prefix(joined, m, length, 12, names_end)
            t[sel] = _stamps(joined, m, length)
            for key, (off, cnt) in zip(("position", "velocity", "effort"), arrays, strict=True):
                if cnt == len(names):
                    out[key][sel] = _strided(joined, m, length, off, cnt)
                elif cnt:
                    ok[:] = False
        else:
            ok = np.zeros(m, dtype=bool)
        for k in np.flatnonzero(~ok):
            i = idx[k]
            msg = jazzy_typestore().deserialize_cdr(topic.data[i], "sensor_msgs/msg/JointState")
            if names is None:
                names = list(msg.name)
                out = {k2: np.full((n, len(names)), np.nan) for k2 in ("position", "velocity", "effort")}
            if list(msg.name) != names:
                raise BagError(f"{topic.name}: joint names changed from {names} to {list(msg.name)}")
            t[i] = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            for key in ("position", "velocity", "effort"):
                vals = np.asarray(getattr(msg, key), dtype=float)
                out[key][i] = vals if len(vals) == len(names) else np.nan
    order = np.argsort(t, kind="stable")
    res = {"names": names, "t": t[order] * 1e-9, "stamp_ns": t[order]}
    res.update({k: v[order] for k, v in out.items()})
    return res


def decode_strings(topic: Topic) -> list[str]:
    """std_msgs/String payloads (uint32 length incl. NUL, then UTF-8 bytes)."""
    out = []
    for d in topic.data:
        ln = _u32(d, 4)
        out.append(d[8:8 + max(ln - 1, 0)].decode("utf-8", errors="replace"))
    return out


def deserialize_all(topic: Topic) -> list[object]:
    """The slow reference path: rosbags ``deserialize_cdr`` one message at a time."""
    store = jazzy_typestore()
    return [store.deserialize_cdr(d, topic.msgtype) for d in topic.data]
