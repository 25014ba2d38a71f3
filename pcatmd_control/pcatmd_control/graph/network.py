"""Where the pcatmd processes' DDS traffic goes: loopback (default) or the hosts' subnet.

``PCATMD_NETWORK`` (``pcatmd experiment --network`` sets it for the run and its nodes):

* ``loopback`` (default): ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and the Fast DDS profile
  ``nodes/fastdds_discovery.xml`` (topics over UDP on 127.0.0.1): nothing leaves the host.
* ``subnet``: ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` and ``nodes/fastdds_subnet.xml`` (the same
  announcement and heartbeat periods, topics over UDPv4 on every interface, no shared memory),
  so node sets on other computers of the subnet exchange data with the plant (docs/nodes.md,
  "An ATMD per computer").

Pure: no rclpy; every function edits an environment mapping before the first participant exists.
A profile file the user chose (``FASTRTPS_DEFAULT_PROFILES_FILE`` naming another file) is kept.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping
from pathlib import Path

from pcatmd_control.errors import ConfigError

#: Environment variable choosing the network (values: :data:`NETWORKS`).
NETWORK_ENV = "PCATMD_NETWORK"
NETWORKS = ("loopback", "subnet")
_NODES = Path(__file__).resolve().parents[1] / "nodes"  # the profiles live beside the nodes
#: network -> (ROS_AUTOMATIC_DISCOVERY_RANGE, Fast DDS profile file)
_SETTINGS = {"loopback": ("LOCALHOST", _NODES / "fastdds_discovery.xml"),
             "subnet": ("SUBNET", _NODES / "fastdds_subnet.xml")}


def network(env: MutableMapping[str, str] | None = None) -> str:
    """The network ``PCATMD_NETWORK`` names (unset or empty: ``loopback``); another value is a
    :class:`ConfigError` naming the variable and what it allows."""
    env = os.environ if env is None else env
    value = env.get(NETWORK_ENV, "").strip().lower() or "loopback"
    if value not in NETWORKS:
        raise ConfigError(f"{NETWORK_ENV}: expected one of {', '.join(NETWORKS)}, got {env[NETWORK_ENV]!r}")
    return value


def profile_file(net: str) -> Path:
    """The Fast DDS profile of ``net`` (``loopback`` | ``subnet``)."""
    return _SETTINGS[net][1]


def apply_network(env: MutableMapping[str, str] | None = None, net: str | None = None) -> str:
    """Set the discovery range and the Fast DDS profile of ``net`` (default: ``network(env)``)
    in ``env``, and ``PCATMD_NETWORK`` so the children do the same; returns the network.

    The discovery range is always set (every process pcatmd starts stays on loopback unless the
    subnet is asked for, whatever the shell says); the profile only where none is set or where
    it is the other network's pcatmd profile."""
    env = os.environ if env is None else env
    net = network(env) if net is None else net
    if net not in NETWORKS:
        raise ConfigError(f"--network: expected one of {', '.join(NETWORKS)}, got {net!r}")
    rng, profile = _SETTINGS[net]
    env[NETWORK_ENV] = net
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = rng
    current = env.get("FASTRTPS_DEFAULT_PROFILES_FILE", "")
    # Kept: a user's own file, and this network's profile wherever it was found (the repo's or
    # the installed copy); replaced: none, or the other network's profile.
    others = {p.name for n, (_, p) in _SETTINGS.items() if n != net}
    if profile.is_file() and (not current or Path(current).name in others):
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)
    return net
