"""sensor_msgs/Imu as CDR bytes: read the stamp and ``linear_acceleration.x``, write from a template.

Why: on the lock-step hot path rclpy's conversion of an Imu to and from Python objects (a Header,
a Time, a Quaternion, two Vector3 and three 9-element covariance arrays per message) cost more
than the filter and the control law together (about 36 µs per received Imu, 20 µs per publish,
measured with cProfile in the composed graph). The nodes only use the stamp and one float, so
they subscribe with ``raw=True`` and publish bytes; the bytes are exactly what
``rclpy.serialization.serialize_message`` produces (tests/ros/test_node_executors.py checks it).

Layout (XCDR1, little endian, alignment counted from the end of the 4-byte encapsulation
header): ``stamp.sec`` int32, ``stamp.nanosec`` uint32, ``frame_id`` (uint32 length incl. the NUL
+ bytes), padding to 8, then 25 + 3 + 9 doubles of which ``linear_acceleration`` starts at
double 25 (orientation 4, orientation_covariance 9, angular_velocity 3, its covariance 9).
"""

from __future__ import annotations

import struct

_CDR_LE = b"\x00\x01"  # encapsulation kind CDR_LE (rmw_fastrtps writes this on x86/arm)
_STAMP = struct.Struct("<iI")
_U32 = struct.Struct("<I")
_F64 = struct.Struct("<d")
_ACCEL_X_DOUBLES = 4 + 9 + 3 + 9


def _accel_x_offset(raw: bytes | bytearray) -> int:
    n = _U32.unpack_from(raw, 12)[0]
    body = 12 + n  # bytes after the encapsulation header: 4 + 4 + 4 + n
    body += -body % 8
    return 4 + body + 8 * _ACCEL_X_DOUBLES


def is_little_endian_cdr(raw: bytes | bytearray) -> bool:
    return raw[:2] == _CDR_LE


def read_imu(raw: bytes | bytearray) -> tuple[int, int, float]:
    """(stamp.sec, stamp.nanosec, linear_acceleration.x in m/s²) of a little-endian CDR Imu."""
    if not is_little_endian_cdr(raw):
        raise ValueError("Imu: not little-endian CDR")
    sec, nsec = _STAMP.unpack_from(raw, 4)
    return sec, nsec, _F64.unpack_from(raw, _accel_x_offset(raw))[0]


def frame_id_of(raw: bytes | bytearray) -> bytes:
    n = _U32.unpack_from(raw, 12)[0]
    return bytes(raw[16:16 + n - 1]) if n else b""


def imu_sample(raw: bytes | bytearray) -> tuple[int, int, float, bytes]:
    """(stamp.sec, stamp.nanosec, linear_acceleration.x in m/s², frame_id) of any serialised Imu:
    read from the bytes (:func:`read_imu`), or, where they are not little-endian CDR, converted
    by rclpy."""
    try:
        sec, nsec, x = read_imu(raw)
        return sec, nsec, x, frame_id_of(raw)
    except (ValueError, struct.error):
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import Imu

        msg = deserialize_message(bytes(raw), Imu)
        return (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.linear_acceleration.x,
                msg.header.frame_id.encode())


def unknown_orientation_imu(frame_id: str = ""):
    """The Imu every pcatmd node publishes before its stamp and ``linear_acceleration.x`` are set:
    orientation and angular velocity are not measured, which REP-145 says with element 0 of their
    covariance = -1 (a consumer must ignore them); everything else 0."""
    from sensor_msgs.msg import Imu

    m = Imu()
    m.header.frame_id = frame_id
    m.orientation_covariance[0] = -1.0
    m.angular_velocity_covariance[0] = -1.0
    return m


class ImuWriter:
    """Builds the CDR bytes of an Imu that is :func:`unknown_orientation_imu` except ``header`` and
    ``linear_acceleration.x`` (what every pcatmd node publishes on an Imu topic)."""

    def __init__(self, frame_id: str = "") -> None:
        self._frame = b"\x00"
        self._buf = bytearray()
        self._x_at = 0
        self.set_frame_id(frame_id.encode())

    def set_frame_id(self, frame_id: bytes) -> None:
        if frame_id + b"\x00" == self._frame and self._buf:
            return
        from rclpy.serialization import serialize_message

        m = unknown_orientation_imu(frame_id.decode("utf-8", errors="replace"))
        self._buf = bytearray(serialize_message(m))
        self._frame = frame_id + b"\x00"
        self._x_at = _accel_x_offset(self._buf)

    def bytes(self, sec: int, nanosec: int, accel_x: float) -> bytes:
        _STAMP.pack_into(self._buf, 4, sec, nanosec)
        _F64.pack_into(self._buf, self._x_at, accel_x)
        return bytes(self._buf)
