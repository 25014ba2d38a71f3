"""A bag written by the real recorder node opens in readers that are not ours: Foxglove's own
MCAP libraries (``mcap`` + ``mcap_ros2``, what Foxglove Studio uses to decode ROS 2 bags from
the message definitions stored in the file), and their values equal our fast numpy decoder's."""

from __future__ import annotations

import re
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from pcatmd_control.model.complete_model import PAPER_GAINS
from pcatmd_sim.bags.reader import decode_imu, decode_joint_state, load_bag
from pcatmd_sim.experiment.single_run import run_one

from pcatmd_msgs_json import decode


@pytest.fixture(scope="module")
def recorded_bag(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("thirdparty")
    run_one({"record": "el_centro", "pga_gal": 65.0, "case": "pca_atmd", "gains": PAPER_GAINS,
             "noise_seed": 2, "clock": "lockstep", "actuator": "force", "bag_path": str(root / "bag"),
             "launch": "modules", "duration_s": 1.0, "run_dir": str(root / "logs")})
    return root / "bag"


def _foxglove_decode(bag_dir: Path) -> tuple[object, dict[str, list], dict[str, str]]:
    (mcap_file,) = bag_dir.glob("*.mcap")
    decoded: dict[str, list] = defaultdict(list)
    with mcap_file.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        schemas = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
        encodings = {c.topic: c.message_encoding for c in summary.channels.values()}
        for _schema, channel, _message, msg in reader.iter_decoded_messages():
            decoded[channel.topic].append(msg)
    assert all(e == "cdr" for e in encodings.values())
    assert all(s.encoding == "ros2msg" for s in schemas.values())
    return header, decoded, {t: s.name for t, s in schemas.items()}


def test_foxglove_mcap_reader_decodes_every_message_of_a_recorder_bag(recorded_bag: Path) -> None:
    header, decoded, types = _foxglove_decode(recorded_bag)
    assert header.profile == "ros2"
    ns = next(t for t in types if t.endswith("/atmd/force_command")).rsplit("/atmd/", 1)[0]
    assert types[f"{ns}/floor3/acceleration"] == "sensor_msgs/msg/Imu"
    assert types[f"{ns}/structure/response"] == "sensor_msgs/msg/JointState"
    assert types[f"{ns}/experiment/events"] == "std_msgs/msg/String"
    n = round(1.0 / 0.005)
    for topic in ("floor3/acceleration", "floor3/acceleration/filtered", "atmd/joint_states",
                  "atmd/force_command", "structure/response", "ground/acceleration"):
        msgs = decoded[f"{ns}/{topic}"]
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in msgs]
        # Every sample once; only sample 0 may repeat (the plant re-sends it during the
        # lock-step handshake while endpoints are still matching, which a loaded machine shows).
        assert sorted(set(stamps)) == [k * 5_000_000 for k in range(n)], topic
        assert all(s == 0 for s in stamps[: len(stamps) - n]), topic
        assert stamps.count(0) == len(stamps) - n + 1, topic
    # The plant's run metadata (its own transient-local topic, once), valid against our schema.
    (meta_msg,) = decoded[f"{ns}/experiment/run_metadata"]
    meta = decode(meta_msg.data)
    assert meta["case"] == "pca_atmd"
    assert meta["gains"] == {"Ga": PAPER_GAINS.Ga, "ga": PAPER_GAINS.ga}


def test_foxglove_decoded_values_equal_our_numpy_decoder(recorded_bag: Path) -> None:
    _, decoded, types = _foxglove_decode(recorded_bag)
    ours = load_bag(recorded_bag)
    assert ours.complete
    for topic, msgtype in types.items():
        msgs = decoded[topic]
        if not msgs:  # e.g. velocity_reference: recorded topic, unused in force mode
            assert ours.topic(topic) is None or len(ours.topic(topic)) == 0
            continue
        stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in msgs]
                          ) if msgs and hasattr(msgs[0], "header") else None
        if msgtype == "sensor_msgs/msg/Imu":
            arr = decode_imu(ours.topic(topic))
            np.testing.assert_array_equal(arr["stamp_ns"], np.sort(stamps))
            order = np.argsort(stamps, kind="stable")
            fox = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z]
                            for m in msgs])[order]
            np.testing.assert_array_equal(arr["linear_acceleration"], fox)
        elif msgtype == "sensor_msgs/msg/JointState":
            arr = decode_joint_state(ours.topic(topic))
            order = np.argsort(stamps, kind="stable")
            assert arr["names"] == list(msgs[0].name)
            for key in ("position", "velocity", "effort"):
                fox = [list(getattr(msgs[i], key)) for i in order]
                if fox and len(fox[0]) == len(arr["names"]):
                    np.testing.assert_array_equal(arr[key], np.array(fox, dtype=float))


def test_a_recorder_bag_replays_as_recorded_jazzy_and_the_offered_qos(recorded_bag: Path) -> None:
    """metadata.yaml says ``ros_distro: jazzy`` and, per topic, the QoS its writers offered
    (rosbag2 Jazzy's format), so ``ros2 bag play`` offers them again: the run metadata stays
    transient-local (a late reader still gets it), the controller's commands keep their lease."""
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import QosDurability, QosLiveliness, QosReliability
    from rosbags.typesys import Stores, get_typestore

    text = (recorded_bag / "metadata.yaml").read_text()
    assert re.search(r"^\s*ros_distro: jazzy$", text, re.M), text[-400:]
    with AnyReader([recorded_bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    assert all(qos.values()), [t for t, q in qos.items() if not q]  # every topic says what it offered
    meta = next(q for t, q in qos.items() if t.endswith("/experiment/run_metadata"))
    assert [p.durability for p in meta] == [QosDurability.TRANSIENT_LOCAL]
    assert all(p.reliability == QosReliability.RELIABLE for p in meta)
    cmd = next(q for t, q in qos.items() if t.endswith("/atmd/force_command"))
    assert {p.liveliness for p in cmd} == {QosLiveliness.MANUAL_BY_TOPIC}
    assert {(p.liveliness_lease_duration.sec, p.liveliness_lease_duration.nsec) for p in cmd} == {(1, 0)}
