"""Relative names of an ATMD's loop topics (docs/topics.md), for one ATMD and for several.

One ATMD (a config without ``specimen.atmds``): its topics are in the run's namespace and name
what they are in the building -- the accelerometer on floor j and the device:
``floor<j>/acceleration``, ``floor<j>/acceleration/filtered``, ``atmd/joint_states``,
``atmd/force_command``, ``atmd/velocity_reference``, ``atmd/applied_gains``.

Several ATMDs: each ATMD's node set runs in its own namespace ``atmd_<name>`` below the run's. That
namespace already names the device (and, with the default names ``floor<j>``, its floor), so inside
it every name is one level per concept: ``acceleration``, ``acceleration/filtered``,
``joint_states``, ``force_command``, ``velocity_reference``, ``applied_gains`` (and the
controller's service ``rearm_interlock``), e.g.
``/pcatmd/atmd_floor10/acceleration`` and ``/pcatmd/atmd_floor10/force_command``. The names stay
relative, so ``-r __ns:=...`` moves a node set and ``-r acceleration:=/imu/data`` remaps one.

Pure: importable without rclpy (the bag analysis reads these names too).
"""

from __future__ import annotations

import re

#: What an ATMD's loop topics carry (and its controller's re-arm service), as keys of :func:`atmd_topic`.
KEYS = ("acceleration", "filtered", "joint_states", "force_command", "velocity_reference", "applied_gains",
        "rearm_interlock")

#: Names inside an ATMD's own namespace (several ATMDs).
_OWN = {"acceleration": "acceleration", "filtered": "acceleration/filtered", "joint_states": "joint_states",
        "force_command": "force_command", "velocity_reference": "velocity_reference",
        "applied_gains": "applied_gains", "rearm_interlock": "rearm_interlock"}


def atmd_namespace(name: str) -> str:
    """The namespace of ATMD ``name``'s node set, relative to the run's: ``atmd_<name>``."""
    return f"atmd_{name}"


def atmd_topic(key: str, floor: int, own_namespace: bool = False) -> str:
    """The relative name of ATMD topic ``key`` (:data:`KEYS`) of the ATMD on floor ``floor``: the
    one-ATMD name in the run's namespace, or the name inside the ATMD's own namespace
    (``own_namespace``: a node set of a config with several ATMDs)."""
    if own_namespace:
        return _OWN[key]
    return {"acceleration": f"floor{floor}/acceleration", "filtered": f"floor{floor}/acceleration/filtered",
            "joint_states": "atmd/joint_states", "force_command": "atmd/force_command",
            "velocity_reference": "atmd/velocity_reference", "applied_gains": "atmd/applied_gains",
            "rearm_interlock": "atmd/rearm_interlock"}[key]


def run_topic(key: str, floor: int, prefix: str = "") -> str:
    """ATMD topic ``key`` relative to the *run's* namespace: ``prefix`` '' is the one-ATMD graph
    (:func:`atmd_topic`), ``atmd_<name>/`` an ATMD's namespace among several."""
    return prefix + atmd_topic(key, floor, own_namespace=bool(prefix))


def own_topic_key(rel: str) -> str | None:
    """The key of a name inside an ATMD's namespace (``force_command`` -> ``force_command``,
    ``acceleration/filtered`` -> ``filtered``); None when it is none of them."""
    return next((k for k, v in _OWN.items() if v == rel), None)


def is_applied_gains_topic(name: str) -> bool:
    """Whether the resolved name ``name`` is an ATMD's ``applied_gains`` (one ATMD:
    ``.../atmd/applied_gains``; several: ``.../atmd_<name>/applied_gains``)."""
    return bool(re.search(r"/(atmd|atmd_[A-Za-z][A-Za-z0-9_]*)/applied_gains$", name))


def atmd_namespace_of(name: str) -> str | None:
    """The ATMD namespace (``atmd_<name>``) a resolved topic name is in, None outside one."""
    m = re.search(r"/(atmd_[A-Za-z][A-Za-z0-9_]*)/", name)
    return m.group(1) if m else None
