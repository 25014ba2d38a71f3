"""Message definitions and RIHS01 hashes of the recorder's contract types, as the rosbags ROS 2
Jazzy typestore gives them (``Typestore.generate_msgdef(t, ros_version=2)``, ``hash_rihs01(t)``).

Why a table: building that typestore imports rosbags' chain of per-distro modules (Jazzy <- Iron
<- ... <- Dashing, some 180 dataclasses each), 0.1-0.2 s of a recorder's start before its first
subscription. The bag gets exactly what the typestore would have written:
tests/unit/test_bag_io.py compares every entry with the typestore, and a type not listed here is
taken from the typestore as before. Regenerate with ``python -m pcatmd_sim.bags.jazzy_msgdefs``.
"""

from __future__ import annotations

#: type -> (message definition (ros2msg text with its dependencies), RIHS01 hash)
MSGDEFS: dict[str, tuple[str, str]] = {
    'sensor_msgs/msg/Imu': (
        (
            'std_msgs/Header header\n'
            'geometry_msgs/Quaternion orientation\n'
            'float64[9] orientation_covariance\n'
            'geometry_msgs/Vector3 angular_velocity\n'
            'float64[9] angular_velocity_covariance\n'
            'geometry_msgs/Vector3 linear_acceleration\n'
            'float64[9] linear_acceleration_covariance\n'
            '================================================================================\n'
            'MSG: std_msgs/Header\n'
            'builtin_interfaces/Time stamp\n'
            'string frame_id\n'
            '================================================================================\n'
            'MSG: builtin_interfaces/Time\n'
            'int32 sec\n'
            'uint32 nanosec\n'
            '================================================================================\n'
            'MSG: geometry_msgs/Quaternion\n'
            'float64 x\n'
            'float64 y\n'
            'float64 z\n'
            'float64 w\n'
            '================================================================================\n'
            'MSG: geometry_msgs/Vector3\n'
            'float64 x\n'
            'float64 y\n'
            'float64 z\n'
        ),
        'RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b',
    ),
    'sensor_msgs/msg/JointState': (
        (
            'std_msgs/Header header\n'
            'string[] name\n'
            'float64[] position\n'
            'float64[] velocity\n'
            'float64[] effort\n'
            '================================================================================\n'
            'MSG: std_msgs/Header\n'
            'builtin_interfaces/Time stamp\n'
            'string frame_id\n'
            '================================================================================\n'
            'MSG: builtin_interfaces/Time\n'
            'int32 sec\n'
            'uint32 nanosec\n'
        ),
        'RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e',
    ),
    'std_msgs/msg/String': (
        (
            'string data\n'
        ),
        'RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18',
    ),
    'diagnostic_msgs/msg/DiagnosticArray': (
        (
            'std_msgs/Header header\n'
            'diagnostic_msgs/DiagnosticStatus[] status\n'
            '================================================================================\n'
            'MSG: std_msgs/Header\n'
            'builtin_interfaces/Time stamp\n'
            'string frame_id\n'
            '================================================================================\n'
            'MSG: builtin_interfaces/Time\n'
            'int32 sec\n'
            'uint32 nanosec\n'
            '================================================================================\n'
            'MSG: diagnostic_msgs/DiagnosticStatus\n'
            'byte OK=0\n'
            'byte WARN=1\n'
            'byte ERROR=2\n'
            'byte STALE=3\n'
            'byte level\n'
            'string name\n'
            'string message\n'
            'string hardware_id\n'
            'diagnostic_msgs/KeyValue[] values\n'
            '================================================================================\n'
            'MSG: diagnostic_msgs/KeyValue\n'
            'string key\n'
            'string value\n'
        ),
        'RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e',
    ),
    'rosgraph_msgs/msg/Clock': (
        (
            'builtin_interfaces/Time clock\n'
            '================================================================================\n'
            'MSG: builtin_interfaces/Time\n'
            'int32 sec\n'
            'uint32 nanosec\n'
        ),
        'RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564',
    ),
}


def generate(types: list[str] | None = None) -> dict[str, tuple[str, str]]:
    """The entries from the rosbags Jazzy typestore itself (what the table must equal)."""
    from pcatmd_sim.bags.writer import jazzy_typestore

    store = jazzy_typestore()
    return {t: (store.generate_msgdef(t, ros_version=2)[0], store.hash_rihs01(t)) for t in types or MSGDEFS}


if __name__ == "__main__":
    for name, (msgdef, rihs01) in generate().items():
        lines = "\n".join(f"            {line!r}" for line in msgdef.splitlines(keepends=True))
        print(f"    {name!r}: (\n        (\n{lines}\n        ),\n        {rihs01!r},\n    ),")
