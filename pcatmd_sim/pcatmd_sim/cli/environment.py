"""The environment ``scripts/env.sh`` sets, set by the installed ``pcatmd`` entry point itself.

So ``.venv/bin/pcatmd experiment ...`` (or ``python -m pcatmd_sim.cli``) works without the
``./pcatmd`` wrapper: the ament index points at this interpreter's prefix (where
``share/ament_index`` and ``lib/<pkg>/<exe>`` are installed, REFERENCE §5), the venv's ``bin`` (and
so its ``ros2``) is on PATH, DDS stays on loopback, and a ROS domain is picked when none is given.
A value the caller set is kept, except the discovery range: every process pcatmd starts keeps DDS
on loopback (the brief's ground rule), whatever the shell says, unless ``PCATMD_NETWORK=subnet``
asks for the hosts' subnet (:mod:`pcatmd_control.graph.network`).
"""

from __future__ import annotations

import os
import sys
from collections.abc import MutableMapping
from pathlib import Path

#: scripts/env.sh: pcatmd runs take ROS domains 51-100, test runs 1-50 (0-101 is Linux's safe range).
RUN_DOMAIN_BASE = 51


def _prepend(environ: MutableMapping[str, str], name: str, entry: str) -> None:
    parts = [p for p in environ.get(name, "").split(os.pathsep) if p]
    if entry not in parts:
        environ[name] = os.pathsep.join([entry, *parts])


def prepare_environment(environ: MutableMapping[str, str] | None = None) -> None:
    """Fill in what ``scripts/env.sh`` would have set (idempotent; caller's values win)."""
    env = os.environ if environ is None else environ
    prefix = sys.prefix
    if sys.prefix != sys.base_prefix:  # running from a venv
        env.setdefault("VIRTUAL_ENV", prefix)
    _prepend(env, "PATH", str(Path(sys.executable).parent))
    _prepend(env, "AMENT_PREFIX_PATH", prefix)
    env.setdefault("ROS_DOMAIN_ID", str(os.getpid() % 50 + RUN_DOMAIN_BASE))
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env.setdefault("MPLBACKEND", "Agg")
    # Loopback unless PCATMD_NETWORK=subnet, and the nodes' Fast DDS profile, for this process's
    # own participants (graph check, fault probes), the ros2 daemon it may start and the nodes
    # (pcatmd_control.graph.network; no rclpy import). Every ROS process, not only the nodes: a
    # participant on Fast DDS's default profile takes topics over shared memory, and a node's
    # samples to it went through the shared-memory health check, which can sleep 333 ms in the
    # sending thread (measured: 336 ms lock-step stalls in 2 of 8 runs with a `ros2 daemon` on
    # the default profile, none with it on the nodes' one).
    from pcatmd_control.graph.network import apply_network

    apply_network(env)
    root = Path(prefix).parent  # the repo that holds .venv/
    if "PCATMD_ROOT" not in env and (root / "config" / "paper_specimen.yaml").is_file():
        env["PCATMD_ROOT"] = str(root)
