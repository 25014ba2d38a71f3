"""Bag writer/reader: real rosbag2 bags (read back with rosbags AnyReader), numpy decoding equal to
rosbags deserialize, recovery of a bag whose writer was SIGKILLed, one-line errors for bad bags."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
from helpers.paths import SOURCE_DIRS
from pcatmd_control.errors import PcatmdError
from pcatmd_sim.bags.reader import decode_imu, decode_joint_state, decode_strings, deserialize_all, load_bag
from pcatmd_sim.bags.writer import BagWriter
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_JAZZY)
Imu = TS.types["sensor_msgs/msg/Imu"]
JointState = TS.types["sensor_msgs/msg/JointState"]
Header = TS.types["std_msgs/msg/Header"]
Time = TS.types["builtin_interfaces/msg/Time"]
Vector3 = TS.types["geometry_msgs/msg/Vector3"]
Quaternion = TS.types["geometry_msgs/msg/Quaternion"]
String = TS.types["std_msgs/msg/String"]
DT = 0.005
SRC = os.pathsep.join(str(d) for d in SOURCE_DIRS)
TESTS = Path(__file__).resolve().parents[1]  # tests/: the child imports this module, which imports helpers


def _header(k: int, frame: str = "floor3") -> object:
    ns = round(k * DT * 1e9)
    return Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame)


def imu_bytes(k: int, ax: float) -> bytes:
    z = np.zeros(9)
    msg = Imu(header=_header(k), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=z,
              angular_velocity=Vector3(x=0.0, y=0.0, z=k * 1e-3), angular_velocity_covariance=z,
              linear_acceleration=Vector3(x=ax, y=-ax, z=9.81), linear_acceleration_covariance=z)
    return bytes(TS.serialize_cdr(msg, "sensor_msgs/msg/Imu"))


def js_bytes(k: int, names: list[str], pos, vel, eff) -> bytes:
    msg = JointState(header=_header(k, ""), name=names, position=np.asarray(pos, float),
                     velocity=np.asarray(vel, float), effort=np.asarray(eff, float))
    return bytes(TS.serialize_cdr(msg, "sensor_msgs/msg/JointState"))


def str_bytes(text: str) -> bytes:
    return bytes(TS.serialize_cdr(String(data=text), "std_msgs/msg/String"))


def _write(path: Path, storage: str, n: int) -> None:
    with BagWriter(path, storage, flush_interval_s=0.5) as bag:
        bag.add_topic("/t/imu", "sensor_msgs/msg/Imu")
        bag.add_topic("/t/js", "sensor_msgs/msg/JointState")
        bag.add_topic("/t/ev", "std_msgs/msg/String")
        bag.set_custom_data("pcatmd.test", "hello")
        bag.write("/t/ev", 1, str_bytes("start é"))
        for k in range(n):
            t_ns = 10**9 + k * 5_000_000
            bag.write("/t/imu", t_ns, imu_bytes(k, np.sin(k * 0.1)))
            names = ["floor1", "floor2", "floor3", "atmd3"]
            bag.write("/t/js", t_ns, js_bytes(k, names, [k, 2 * k, 3 * k, 0.5], [0.1] * 4,
                                              [-k, 0.0, 1.0, 2.0]))


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_written_bag_reads_back_with_anyreader_and_numpy_decode(tmp_path, storage):
    path = tmp_path / "bag"
    _write(path, storage, 300)
    with AnyReader([path], default_typestore=TS) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        types = {c.topic: c.msgtype for c in reader.connections}
        first = next(m for c, _, m in reader.messages() if c.topic == "/t/imu")
        assert reader.deserialize(first, "sensor_msgs/msg/Imu").header.frame_id == "floor3"
    assert counts == {"/t/imu": 300, "/t/js": 300, "/t/ev": 1}
    assert types["/t/js"] == "sensor_msgs/msg/JointState"
    bag = load_bag(path)
    assert bag.complete and bag.custom_data["pcatmd.test"] == "hello"
    imu = decode_imu(bag.topics["/t/imu"])
    k = np.arange(300)
    np.testing.assert_array_equal(imu["linear_acceleration"][:, 0], np.sin(k * 0.1))
    np.testing.assert_allclose(imu["t"], k * DT, atol=1e-9)
    slow = deserialize_all(bag.topics["/t/imu"])
    assert [m.linear_acceleration.y for m in slow] == list(imu["linear_acceleration"][:, 1])
    js = decode_joint_state(bag.topics["/t/js"])
    assert js["names"] == ["floor1", "floor2", "floor3", "atmd3"]
    np.testing.assert_array_equal(js["position"][:, 2], 3 * k)
    np.testing.assert_array_equal(js["effort"][:, 0], -k)
    assert decode_strings(bag.topics["/t/ev"]) == ["start é"]


def test_joint_state_with_odd_messages_falls_back_per_message(tmp_path):
    path = tmp_path / "bag"
    with BagWriter(path) as bag:
        bag.add_topic("/js", "sensor_msgs/msg/JointState")
        for k in range(10):
            eff = [] if k == 4 else [float(k)]  # one message without effort: NaN, not garbage
            bag.write("/js", k + 1, js_bytes(k, ["atmd3"], [k * 0.01], [k * 0.1], eff))
    js = decode_joint_state(load_bag(path).topics["/js"])
    assert np.isnan(js["effort"][4, 0])
    np.testing.assert_array_equal(np.delete(js["effort"][:, 0], 4), np.delete(np.arange(10.0), 4))
    np.testing.assert_allclose(js["position"][:, 0], np.arange(10) * 0.01)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bag_of_a_killed_writer_is_readable_up_to_its_last_flush(tmp_path, storage):
    path = tmp_path / "bag"
    code = f"""
import os, signal, sys
sys.path[:0] = {SRC!r}.split(os.pathsep) + [{str(Path(__file__).parent)!r}, {str(TESTS)!r}]
from test_bag_io import imu_bytes
from pcatmd_sim.bags.writer import BagWriter
bag = BagWriter({str(path)!r}, {storage!r}, flush_interval_s=3600).open()
bag.add_topic('/t/imu', 'sensor_msgs/msg/Imu')
for k in range(500):
    bag.write('/t/imu', 10**9 + k, imu_bytes(k, 0.1 * k))
bag.flush()
for k in range(500, 700):
    bag.write('/t/imu', 10**9 + k, imu_bytes(k, 0.1 * k))
os.kill(os.getpid(), signal.SIGKILL)
"""
    proc = subprocess.run([sys.executable, "-c", code], timeout=60, capture_output=True, text=True)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert not (path / "metadata.yaml").exists()
    bag = load_bag(path)
    assert not bag.complete
    imu = decode_imu(bag.topics["/t/imu"])
    assert len(imu["t"]) == 500  # exactly what was flushed; the 200 unflushed ones are gone
    np.testing.assert_allclose(imu["linear_acceleration"][:, 0], 0.1 * np.arange(500))


def test_bad_bags_give_one_clear_line(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(PcatmdError, match="not a rosbag2 bag"):
        load_bag(empty)
    (tmp_path / "zero").mkdir()
    (tmp_path / "zero" / "zero.mcap").write_bytes(b"")
    with pytest.raises(PcatmdError, match="bag is empty"):
        load_bag(tmp_path / "zero")
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "junk.mcap").write_bytes(b"hello world, not a bag")
    with pytest.raises(PcatmdError, match="not an mcap file"):
        load_bag(tmp_path / "junk")
    (tmp_path / "junkdb").mkdir()
    (tmp_path / "junkdb" / "junkdb.db3").write_bytes(b"x" * 4096)
    with pytest.raises(PcatmdError, match="corrupt sqlite3 bag"):
        load_bag(tmp_path / "junkdb")
    # a finished bag with its metadata.yaml garbled: recovered from the mcap file, marked incomplete
    good = tmp_path / "good"
    _write(good, "mcap", 5)
    (good / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: 9}\n")
    bag = load_bag(good)
    assert not bag.complete and "recovered from the storage file" in bag.problem
    assert len(bag.topics["/t/imu"]) == 5
    # ... and with the mcap garbled as well: one line
    next(good.glob("*.mcap")).write_bytes(b"garbage")
    with pytest.raises(PcatmdError, match="unreadable bag"):
        load_bag(good)


def test_truncated_mcap_is_recovered_to_the_last_whole_chunk(tmp_path):
    path = tmp_path / "bag"
    bag = BagWriter(path, "mcap", flush_interval_s=3600).open()
    bag.add_topic("/t/imu", "sensor_msgs/msg/Imu")
    for k in range(300):
        bag.write("/t/imu", 10**9 + k, imu_bytes(k, 1.0))
        if k in (99, 199):
            bag.flush()
    bag.close()
    (path / "metadata.yaml").unlink()
    mcap = next(path.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2 + 1000])  # cuts into the middle of the second/third chunk
    got = load_bag(path)
    n = len(got.topics["/t/imu"])
    assert n in (100, 200) and got.problem and not got.complete


def test_overwritten_message_bytes_lose_their_chunk_and_never_read_as_other_numbers(tmp_path):
    # Three chunks of 100 samples. The values of the middle chunk's messages are overwritten (the
    # record lengths left whole, so the message records still parse): the chunk's CRC names it
    # damaged, its samples are missing, the chunks after it are read, and no value read differs
    # from the one written.
    path = tmp_path / "bag"
    bag = BagWriter(path, "mcap", flush_interval_s=3600).open()
    bag.add_topic("/t/imu", "sensor_msgs/msg/Imu")
    written = {}
    for k in range(300):
        written[10**9 + k] = float(np.sin(k * 0.1))
        bag.write("/t/imu", 10**9 + k, imu_bytes(k, written[10**9 + k]))
        if k in (99, 199):
            bag.flush()
    bag.close()
    mcap = next(path.glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    probe = imu_bytes(150, written[10**9 + 150])  # a message of the middle chunk, found by its bytes
    at = data.find(probe)
    assert at > 0
    value_at = at + probe.find(np.float64(written[10**9 + 150]).tobytes())
    data[value_at:value_at + 8] = np.float64(123.0).tobytes()
    mcap.write_bytes(bytes(data))
    got = load_bag(path)
    assert got.damage is not None and "chunk fails its CRC check" in got.damage
    imu = got.topics["/t/imu"]
    assert len(imu) == 200  # the first and the last chunk
    d = decode_imu(imu)
    assert 10**9 + 150 not in set(imu.times_ns)
    read = dict(zip(imu.times_ns, d["linear_acceleration"][:, 0], strict=True))
    assert all(read[t] == written[t] for t in read)


def test_chunks_written_carry_the_crc_of_their_records(tmp_path):
    # A chunk stored with CRC 0 is never checked: every chunk of ours carries the CRC32 of its
    # records (MCAP Chunk: start, end, uncompressed size, CRC, compression, records), and
    # rosbags' reader, which checks a non-zero CRC, reads every message back.
    path = tmp_path / "bag"
    _write(path, "mcap", 300)
    data = next(path.glob("*.mcap")).read_bytes()
    pos, crcs = 8, []
    while pos + 9 <= len(data):
        op, ln = data[pos], int.from_bytes(data[pos + 1:pos + 9], "little")
        rec = data[pos + 9:pos + 9 + ln]
        if op == 0x06:
            crc = int.from_bytes(rec[24:28], "little")
            n_str = int.from_bytes(rec[28:32], "little")
            assert rec[32:32 + n_str] == b""  # uncompressed
            o = 32 + n_str
            body = rec[o + 8:o + 8 + int.from_bytes(rec[o:o + 8], "little")]
            crcs.append((crc, zlib.crc32(body)))
        pos += 9 + ln
    assert crcs and all(stored == actual != 0 for stored, actual in crcs)
    with AnyReader([path], default_typestore=TS) as reader:
        assert sum(1 for _ in reader.messages()) == 1 + 2 * 300


def test_contract_msgdefs_table_equals_the_jazzy_typestore(tmp_path):
    """The recorder's table of message definitions (no typestore at start-up) is exactly what the
    rosbags Jazzy typestore generates, and a bag written from it carries the same definitions."""
    from pcatmd_sim.bags.jazzy_msgdefs import MSGDEFS, generate
    from rosbags.rosbag2 import Reader

    assert generate() == MSGDEFS
    assert {"sensor_msgs/msg/Imu", "sensor_msgs/msg/JointState", "std_msgs/msg/String"} <= set(MSGDEFS)
    out = tmp_path / "bag"
    with BagWriter(out) as w:
        for i, t in enumerate(MSGDEFS):
            w.add_topic(f"/t{i}", t)
    with Reader(out) as r:
        got = {c.msgtype: (c.msgdef.data, c.digest) for c in r.connections}
    assert got == MSGDEFS


def test_recording_contract_topics_does_not_build_the_typestore(tmp_path):
    """The recorder's start-up: contract topics are added from the table, so rosbags' Jazzy
    typestore (0.1-0.2 s of import) is not built; another type still comes from it."""
    code = ("import sys; from pcatmd_sim.bags.writer import BagWriter; "
            "from pcatmd_sim.nodes.bag_recorder_node import CONTRACT_TOPICS; "
            f"w = BagWriter({str(tmp_path / 'bag')!r}).open(); "
            "[w.add_topic('/t' + str(i), t) for i, t in enumerate(set(CONTRACT_TOPICS.values()))]; "
            "print('rosbags.typesys.stores.ros2_jazzy' in sys.modules); "
            "w.add_topic('/odd', 'geometry_msgs/msg/Twist'); w.close(); "
            "print('rosbags.typesys.stores.ros2_jazzy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True"]
