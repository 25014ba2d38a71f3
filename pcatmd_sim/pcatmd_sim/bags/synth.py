"""Write an experiment bag from an offline :class:`~pcatmd_sim.plant.offline.Response` (no ROS needed).

A stand-in experiment: the same topics, types, stamps and payloads the node set records
(docs/topics.md), filled from the offline simulator. Used by tests (analysis, campaign resume),
by the bag benchmark, and to analyse a simulation through exactly the bag path. The CDR bytes are
built with numpy from one template message per topic (serialised by the rosbags Jazzy typestore),
so they are the bytes rclpy would produce for the same message.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from pcatmd_msgs_json import encode, event
from pcatmd_sim.bags.reader import header_end, joint_state_layout, pad_to
from pcatmd_sim.bags.writer import METADATA_KEY, BagWriter, jazzy_typestore
from pcatmd_sim.plant.offline import Response


def _header(frame: str):
    ts = jazzy_typestore()
    return ts.types["std_msgs/msg/Header"](stamp=ts.types["builtin_interfaces/msg/Time"](sec=0, nanosec=0),
                                           frame_id=frame)


def _rows(arr: np.ndarray) -> list[bytes]:
    buf = arr.tobytes()
    width = arr.shape[1]
    return [buf[i:i + width] for i in range(0, len(buf), width)]


def _put_stamps(arr: np.ndarray, stamps_ns: np.ndarray) -> None:
    arr[:, 4:8] = (stamps_ns // 1_000_000_000).astype("<i4").view(np.uint8).reshape(-1, 4)
    arr[:, 8:12] = (stamps_ns % 1_000_000_000).astype("<u4").view(np.uint8).reshape(-1, 4)


def imu_messages(stamps_ns: np.ndarray, accel_x: np.ndarray, frame: str = "") -> list[bytes]:
    """sensor_msgs/Imu CDR messages with ``linear_acceleration.x`` = accel_x (m/s²)."""
    ts = jazzy_typestore()
    T = ts.types
    z = np.zeros(9)
    vec = T["geometry_msgs/msg/Vector3"]
    tmpl = bytes(ts.serialize_cdr(T["sensor_msgs/msg/Imu"](
        header=_header(frame), orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=z, angular_velocity=vec(x=0.0, y=0.0, z=0.0),
        angular_velocity_covariance=z, linear_acceleration=vec(x=0.0, y=0.0, z=0.0),
        linear_acceleration_covariance=z), "sensor_msgs/msg/Imu"))
    arr = np.tile(np.frombuffer(tmpl, np.uint8), (len(stamps_ns), 1))
    _put_stamps(arr, np.asarray(stamps_ns, np.int64))
    off = pad_to(header_end(tmpl), 8) + 8 * 25
    arr[:, off:off + 8] = np.ascontiguousarray(accel_x, "<f8").view(np.uint8).reshape(-1, 8)
    return _rows(arr)


def joint_state_messages(stamps_ns: np.ndarray, names: list[str], position: np.ndarray | None,
                         velocity: np.ndarray | None, effort: np.ndarray | None) -> list[bytes]:
    """sensor_msgs/JointState CDR messages; each given array is (n, len(names)); None -> empty field."""
    ts = jazzy_typestore()
    m = len(names)
    fields = [position, velocity, effort]
    tmpl = bytes(ts.serialize_cdr(ts.types["sensor_msgs/msg/JointState"](
        header=_header(""), name=list(names),
        position=np.zeros(m if position is not None else 0),
        velocity=np.zeros(m if velocity is not None else 0),
        effort=np.zeros(m if effort is not None else 0)), "sensor_msgs/msg/JointState"))
    _, _, arrays = joint_state_layout(tmpl)
    arr = np.tile(np.frombuffer(tmpl, np.uint8), (len(stamps_ns), 1))
    _put_stamps(arr, np.asarray(stamps_ns, np.int64))
    for values, (off, cnt) in zip(fields, arrays, strict=True):
        if values is not None and cnt:
            v = np.ascontiguousarray(np.asarray(values, "<f8").reshape(len(stamps_ns), m))
            arr[:, off:off + 8 * m] = v.view(np.uint8).reshape(len(stamps_ns), 8 * m)
    return _rows(arr)


def string_message(text: str) -> bytes:
    raw = text.encode("utf-8") + b"\x00"
    return b"\x00\x01\x00\x00" + len(raw).to_bytes(4, "little") + raw


def write_response_bag(path: str | Path, response: Response, metadata: dict, *, namespace: str = "/pcatmd",
                       storage_id: str = "mcap", atmd_floor: int | None = None,
                       stop_after: int | None = None, on_sample: Callable[[int], None] | None = None,
                       velocity_reference: np.ndarray | None = None,
                       run_finished_details: dict | None = None, skip: Iterable[int] = (),
                       stamps_ns: np.ndarray | None = None) -> Path:
    """Write the bag of one run. ``metadata`` is a run_metadata dict (validated here).

    ``stop_after`` (samples): write only that many structure samples and return without closing
    (simulates a run killed mid-way; the bag is flushed but has no metadata.yaml).
    ``velocity_reference`` (m/s): v_ref[k+1] stamped k, as the predictor publishes in servo-velocity mode.
    ``run_finished_details``: the ``details`` of the run_finished event (the plant puts its counters
    there, ``samples`` = how many it played). ``skip``: sample indices not written (samples missing
    from the bag). ``stamps_ns``: the samples' stamps (ns; default k·Δt), e.g. a real-time plant's.
    """
    md_text = encode(metadata)
    run_id = metadata["run_id"]
    n, nf = response.floor_disp.shape
    j = atmd_floor or nf
    dt = response.dt
    stamps = (np.round(np.arange(n) * dt * 1e9).astype(np.int64) if stamps_ns is None
              else np.asarray(stamps_ns, dtype=np.int64))
    skipped = set(skip)
    wall0 = time.time_ns()
    recv = wall0 + stamps
    ns = namespace.rstrip("/")
    names = [f"floor{i + 1}" for i in range(nf)] + [f"atmd{j}"]
    # The bag of the one ATMD of the run's namespace: the response's first ATMD.
    stroke, rel_velocity, force = response.stroke[:, 0], response.rel_velocity[:, 0], response.force[:, 0]
    measured = None if response.measured_accel is None else response.measured_accel[:, 0]
    filtered = None if response.filtered_accel is None else response.filtered_accel[:, 0]
    atmd_pos = response.floor_disp[:, j - 1] + stroke
    atmd_vel = response.floor_vel[:, j - 1] + rel_velocity
    atmd_acc = np.full(n, np.nan)  # the slider's absolute acceleration is not a plant output here
    topics: dict[str, tuple[str, list[bytes]]] = {
        f"{ns}/ground/acceleration": ("sensor_msgs/msg/Imu", imu_messages(stamps, response.ground_accel)),
        f"{ns}/structure/response": ("sensor_msgs/msg/JointState", joint_state_messages(
            stamps, names, np.column_stack([response.floor_disp, atmd_pos]),
            np.column_stack([response.floor_vel, atmd_vel]),
            np.column_stack([response.floor_abs_accel, atmd_acc]))),
        # effort = the force applied over the last step, as plant_node reports it (docs/topics.md)
        f"{ns}/atmd/joint_states": ("sensor_msgs/msg/JointState", joint_state_messages(
            stamps, [f"atmd{j}"], stroke[:, None], rel_velocity[:, None],
            np.append(0.0, np.nan_to_num(force)[:-1])[:, None])),
    }
    if measured is not None:
        topics[f"{ns}/floor{j}/acceleration"] = ("sensor_msgs/msg/Imu", imu_messages(
            stamps, measured, f"floor{j}"))
    if filtered is not None:
        topics[f"{ns}/floor{j}/acceleration/filtered"] = ("sensor_msgs/msg/Imu", imu_messages(
            stamps, filtered, f"floor{j}"))
    if metadata["case"] == "pca_atmd":
        topics[f"{ns}/atmd/force_command"] = ("sensor_msgs/msg/JointState", joint_state_messages(
            stamps, [f"atmd{j}"], None, None, force[:, None]))
    if velocity_reference is not None:
        topics[f"{ns}/atmd/velocity_reference"] = ("sensor_msgs/msg/JointState", joint_state_messages(
            stamps, [f"atmd{j}"], None, np.asarray(velocity_reference, float)[:, None], None))
    events = f"{ns}/experiment/events"
    bag = BagWriter(path, storage_id, flush_interval_s=0.5).open()
    bag.set_custom_data(METADATA_KEY, md_text)
    bag.add_topic(events, "std_msgs/msg/String")
    for name, (typ, _) in topics.items():
        bag.add_topic(name, typ)
    bag.write(events, wall0 - 2, string_message(md_text))
    bag.write(events, wall0 - 1, string_message(event("run_started", run_id, sim_time_s=0.0)))
    last = n if stop_after is None else min(stop_after, n)
    for k in range(last):
        if k in skipped:
            continue
        for name, (_, msgs) in topics.items():
            bag.write(name, int(recv[k]), msgs[k])
        if on_sample is not None:
            on_sample(k)
    if stop_after is not None:
        bag.flush()
        return Path(path)
    finished = event("run_finished", run_id, sim_time_s=(n - 1) * dt, details=run_finished_details)
    bag.write(events, int(recv[-1]) + 1, string_message(finished))
    bag.close()
    return Path(path)
