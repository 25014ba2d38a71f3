"""The nodes' raw JointState and Clock bytes (joint_state_cdr) are what rclpy and rosbags read:
written values deserialise exactly, rclpy's own serialisation reads back exactly, for names,
frame ids and sequence lengths of every alignment; and a plant->recorder bag of raw JointStates
decodes with the project's numpy reader."""

from __future__ import annotations

import random

import pytest
from pcatmd_control.nodes.joint_state_cdr import JointStateWriter, clock_bytes, read_joint_state
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

NAMES = [[], ["atmd3"], ["floor1", "floor2", "floor3", "atmd3"], ["a", "bb", "ccc", "dddd", "eeeee"]]
FRAMES = ["", "x", "table", "abcdefgh"]
LENGTHS = [(0, 0, 1), (1, 1, 1), (0, 1, 0), (3, 0, 2), (4, 4, 4)]


@pytest.mark.parametrize("names", NAMES)
@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("lengths", LENGTHS)
def test_joint_state_bytes_round_trip_through_rclpy(names, frame, lengths):
    rng = random.Random(hash((len(names), frame, lengths)))
    w = JointStateWriter(names, *lengths, frame_id=frame)
    for _ in range(5):
        vals = [[rng.uniform(-1, 1) * 10.0 ** rng.randint(-30, 30) for _ in range(n)] for n in lengths]
        sec, nsec = rng.randrange(2**31), rng.randrange(10**9)
        raw = w.bytes(sec, nsec, *vals)
        m = deserialize_message(raw, JointState)
        assert (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id) == (sec, nsec, frame)
        assert list(m.name) == names
        assert [list(m.position), list(m.velocity), list(m.effort)] == vals
        assert read_joint_state(raw) == (sec, nsec, *map(tuple, vals))
        ref = JointState(name=names, position=vals[0], velocity=vals[1], effort=vals[2])
        ref.header.stamp.sec, ref.header.stamp.nanosec, ref.header.frame_id = sec, nsec, frame
        assert read_joint_state(serialize_message(ref)) == (sec, nsec, *map(tuple, vals))


def test_joint_state_reader_refuses_big_endian_and_truncated_bytes():
    import struct

    raw = JointStateWriter(["atmd3"], 1, 1, 1).bytes(1, 2, (0.1,), (0.2,), (0.3,))
    with pytest.raises(ValueError):
        read_joint_state(b"\x00\x00" + raw[2:])
    with pytest.raises(struct.error):
        read_joint_state(raw[:-4])


def test_clock_bytes_are_a_rosgraph_clock():
    m = deserialize_message(clock_bytes(12, 345_000_000), Clock)
    assert (m.clock.sec, m.clock.nanosec) == (12, 345_000_000)
    c = Clock()
    c.clock.sec, c.clock.nanosec = 12, 345_000_000
    assert serialize_message(c) == clock_bytes(12, 345_000_000)


def test_raw_joint_states_in_a_bag_decode_with_the_numpy_reader(tmp_path):
    import numpy as np
    from pcatmd_sim.bags.reader import decode_joint_state, load_bag
    from pcatmd_sim.bags.writer import BagWriter

    names = ["floor1", "floor2", "floor3", "atmd3"]
    w = JointStateWriter(names, 4, 4, 4)
    bag = BagWriter(tmp_path / "bag").open()
    bag.add_topic("/ns/structure/response", "sensor_msgs/msg/JointState")
    for k in range(50):
        ns = round(k * 0.005 * 1e9)
        bag.write("/ns/structure/response", ns, w.bytes(ns // 10**9, ns % 10**9, [k, 2 * k, 3 * k, 4.0],
                                                        [0.5] * 4, [1.0, 2.0, 3.0, float("nan")]))
    bag.close()
    js = decode_joint_state(load_bag(tmp_path / "bag").topics["/ns/structure/response"])
    assert js["names"] == names
    np.testing.assert_array_equal(js["stamp_ns"], [round(k * 0.005 * 1e9) for k in range(50)])
    np.testing.assert_array_equal(js["position"][:, 2], 3.0 * np.arange(50))
    assert np.isnan(js["effort"][:, 3]).all()
