"""The nodes' Fast DDS profile (pcatmd_control/nodes/fastdds_discovery.xml) takes effect: a node
process takes its topics over UDP on loopback, so it opens no shared-memory port -- the port a
SIGKILLed reader leaves behind is what held a restarted controller's samples back for 1-3 s
(issue 8, point 9; docs/nodes.md, Start-up). Checked on the node's open files (Fast DDS locks
``/dev/shm/fastrtps_port<N>_el`` for each port it listens on), against the same node on a profile
without the UDP locator, which does listen on one: the check can fail."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from helpers.paths import REPO
from helpers.wait import wait_until

SHM = Path("/dev/shm")
pytestmark = pytest.mark.skipif(not SHM.is_dir() or not Path("/proc/self/fd").is_dir(),
                                reason="Linux only: /dev/shm (Fast DDS SHM ports) and /proc")


def _own_shm_ports(pid: int) -> set[str]:
    """The shared-memory ports process ``pid`` listens on: Fast DDS holds an ``flock`` on each
    one's ``fastrtps_port<N>_el`` file, through an open descriptor, while it reads the port (a
    writer to another participant's port opens no lock file; a stale file in /dev/shm is not
    counted)."""
    out = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        name = Path(target).name
        if target.startswith(str(SHM)) and name.startswith("fastrtps_port") and name.endswith("_el"):
            out.add(name)
    return out


def _listening_ports_of_a_node(profile: str | None, tmp_path: Path, expect_some: bool = False) -> set[str]:
    """The shared-memory ports a filter node listens on once it is built (its participant and
    transports exist by then); ``expect_some``: waited for until there is one."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO / p) for p in ("pcatmd_msgs_json", "pcatmd_control",
                                                                  "pcatmd_sim")])
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PCATMD_STARTUP_TRACE"] = "1"
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    if profile is not None:
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = profile
    log = tmp_path / "node.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen([sys.executable, "-m", "pcatmd_control.nodes.filter_node", "--ros-args",
                                 "--params-file", str(REPO / "config" / "paper_specimen.yaml"),
                                 "-r", "__ns:=/pcatmd_profile_test"], env=env, stdout=out,
                                stderr=subprocess.STDOUT)
    try:
        built = lambda: "startup-trace node built" in log.read_text(errors="replace")  # noqa: E731
        wait_until(built, 60, "the node built", alive=[proc])
        if expect_some:
            return wait_until(lambda: _own_shm_ports(proc.pid), 30, "a shared-memory port", alive=[proc])
        return _own_shm_ports(proc.pid)
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def test_a_node_on_the_profile_opens_no_shared_memory_port(tmp_path):
    # The node's own choice (no profile in the environment): spin.use_fast_discovery.
    assert _listening_ports_of_a_node(None, tmp_path) == set()


def test_without_the_udp_locator_the_same_node_opens_one(tmp_path):
    xml = (REPO / "pcatmd_control" / "pcatmd_control" / "nodes" / "fastdds_discovery.xml").read_text()
    start, end = xml.index("<defaultUnicastLocatorList>"), xml.index("</defaultUnicastLocatorList>")
    shm_profile = tmp_path / "shm.xml"
    shm_profile.write_text(xml[:start] + xml[end + len("</defaultUnicastLocatorList>"):])
    assert _listening_ports_of_a_node(str(shm_profile), tmp_path, expect_some=True)
