"""sensor_msgs/JointState and rosgraph_msgs/Clock as CDR bytes: read and write without rclpy's
Python message objects.

Why: in the composed lock-step graph the interpreter, not DDS, bounds the speed, and building or
converting a JointState (a Header, a Time, four Python lists) is a large part of each hop
(about 8 ``Time``, 4 ``Header`` and 2 ``JointState`` objects per step). The loop's JointState
topics (``atmd/joint_states``, ``atmd/force_command``, ``atmd/velocity_reference``,
``structure/response``) and ``/clock`` are therefore published as bytes and the nodes that read
them subscribe with ``raw=True`` (as they already do for Imu, :mod:`imu_cdr`). The bytes
deserialise to exactly the values written (tests/unit/test_cdr.py), padding bytes are zero.

Layout (XCDR1, little endian; alignment counted from the end of the 4-byte encapsulation
header): ``stamp.sec`` int32, ``stamp.nanosec`` uint32, ``frame_id`` (uint32 length incl. the NUL
+ bytes), then ``name`` (uint32 count, each string 4-aligned: uint32 length + bytes + NUL), then
``position``, ``velocity``, ``effort``: each a uint32 count (4-aligned) and, if not empty, the
doubles 8-aligned.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

_CDR_LE = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_DOUBLES: dict[int, struct.Struct] = {}


def _doubles(n: int) -> struct.Struct:
    s = _DOUBLES.get(n)
    if s is None:
        s = _DOUBLES[n] = struct.Struct(f"<{n}d")
    return s


def _align(pos: int, a: int) -> int:
    """``pos`` (from the buffer start) rounded up to ``a`` counted from byte 4."""
    return pos + (-(pos - 4)) % a


def _skip_string(raw: bytes | bytearray, pos: int) -> int:
    pos = _align(pos, 4)
    return pos + 4 + _U32.unpack_from(raw, pos)[0]


def read_joint_state(raw: bytes | bytearray) -> tuple[int, int, tuple[float, ...], tuple[float, ...],
                                                      tuple[float, ...]]:
    """``(stamp.sec, stamp.nanosec, position, velocity, effort)`` of a little-endian CDR JointState.

    Raises:
        ValueError: not little-endian CDR (the caller then deserialises with rclpy).
        struct.error: truncated bytes.
    """
    if raw[:2] != b"\x00\x01":
        raise ValueError("JointState: not little-endian CDR")
    sec, nsec = _STAMP.unpack_from(raw, 4)
    pos = _skip_string(raw, 12)
    pos = _align(pos, 4)
    (n_names,) = _U32.unpack_from(raw, pos)
    pos += 4
    for _ in range(n_names):
        pos = _skip_string(raw, pos)
    out = []
    for _ in range(3):
        pos = _align(pos, 4)
        (n,) = _U32.unpack_from(raw, pos)
        pos += 4
        if n:
            pos = _align(pos, 8)
            out.append(_doubles(n).unpack_from(raw, pos))
            pos += 8 * n
        else:
            out.append(())
    return sec, nsec, out[0], out[1], out[2]


def joint_state_sample(raw: bytes | bytearray) -> tuple[int, int, tuple[float, ...], tuple[float, ...],
                                                        tuple[float, ...]]:
    """``(stamp.sec, stamp.nanosec, position, velocity, effort)`` of any serialised JointState:
    read from the bytes (:func:`read_joint_state`), or, where they are not little-endian CDR,
    converted by rclpy."""
    try:
        return read_joint_state(raw)
    except (ValueError, struct.error):
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import JointState

        msg = deserialize_message(bytes(raw), JointState)
        return (msg.header.stamp.sec, msg.header.stamp.nanosec, tuple(msg.position), tuple(msg.velocity),
                tuple(msg.effort))


class JointStateWriter:
    """CDR bytes of JointStates with fixed ``names`` and fixed lengths of position, velocity and
    effort; :meth:`bytes` patches the stamp and the values into the template."""

    def __init__(self, names: Sequence[str], n_position: int, n_velocity: int, n_effort: int,
                 frame_id: str = "") -> None:
        buf = bytearray(_CDR_LE)
        buf += _STAMP.pack(0, 0)

        def put_string(text: str) -> None:
            data = text.encode() + b"\x00"
            buf.extend(b"\x00" * ((-(len(buf) - 4)) % 4))
            buf.extend(_U32.pack(len(data)) + data)

        put_string(frame_id)
        buf.extend(b"\x00" * ((-(len(buf) - 4)) % 4))
        buf.extend(_U32.pack(len(names)))
        for name in names:
            put_string(name)
        self._at: list[int] = []
        self._n = (n_position, n_velocity, n_effort)
        for n in self._n:
            buf.extend(b"\x00" * ((-(len(buf) - 4)) % 4))
            buf.extend(_U32.pack(n))
            if n:
                buf.extend(b"\x00" * ((-(len(buf) - 4)) % 8))
                self._at.append(len(buf))
                buf.extend(b"\x00" * (8 * n))
            else:
                self._at.append(-1)
        self._buf = buf

    def bytes(self, sec: int, nanosec: int, position: Sequence[float] = (), velocity: Sequence[float] = (),
              effort: Sequence[float] = ()) -> bytes:
        """The message stamped ``sec``/``nanosec`` with these values (lengths as constructed)."""
        buf = self._buf
        _STAMP.pack_into(buf, 4, sec, nanosec)
        for at, n, values in zip(self._at, self._n, (position, velocity, effort), strict=True):
            if n:
                _doubles(n).pack_into(buf, at, *values)
        return bytes(buf)


_CLOCK = struct.Struct("<4siI")


def clock_bytes(sec: int, nanosec: int) -> bytes:
    """CDR of rosgraph_msgs/Clock (a builtin_interfaces/Time)."""
    return _CLOCK.pack(_CDR_LE, sec, nanosec)
