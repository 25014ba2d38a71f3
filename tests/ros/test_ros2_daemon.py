"""The `ros2` CLI's daemon: `ros2 node list` in a test starts one in the test run's domain on the
nodes' Fast DDS profile, and the test session stops it at its end (tests/conftest.py), so a test
run leaves no daemon behind. Skipped where ros2cli is not installed."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from conftest import ros2_daemons, stop_ros2_daemons
from helpers.paths import REPO
from helpers.wait import wait_until

PROFILE = REPO / "pcatmd_control" / "pcatmd_control" / "nodes" / "fastdds_discovery.xml"


def _environ(pid: int) -> dict[str, str]:
    items = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
    return dict(i.decode(errors="replace").split("=", 1) for i in items if b"=" in i)


def test_ros2_node_list_starts_a_daemon_of_this_domain_on_the_nodes_profile(ros2_cli):
    r = subprocess.run([ros2_cli, "node", "list"], env=os.environ, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    # `ros2 node list` spawns the daemon detached and does not wait for it: under load (10 on two
    # cores) its interpreter and rclpy take seconds to come up (not seen within 10 s once).
    wait_until(ros2_daemons, 30, "the ros2 daemon of this domain")
    pids = ros2_daemons()
    assert len(pids) == 1, pids
    env = _environ(pids[0])
    assert env.get("ROS_DOMAIN_ID") == os.environ["ROS_DOMAIN_ID"]
    assert Path(env.get("FASTRTPS_DEFAULT_PROFILES_FILE", "")).resolve() == PROFILE.resolve(), env.get(
        "FASTRTPS_DEFAULT_PROFILES_FILE")
    assert env.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST"


def test_a_test_session_stops_the_daemon_it_started(ros2_cli, tmp_path):
    """A pytest session of its own runs the test above (which starts a daemon) and ends: no
    daemon of this domain is left. This session's own daemon is stopped first (it would be
    reused, hence not the inner session's to stop); a later test starts a new one if it needs."""
    stop_ros2_daemons()
    assert not ros2_daemons()
    inner = test_ros2_node_list_starts_a_daemon_of_this_domain_on_the_nodes_profile.__name__
    test = f"{Path(__file__).resolve()}::{inner}"
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", test], cwd=REPO,
                       env=os.environ, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "1 passed" in r.stdout
    assert not ros2_daemons(), f"left behind: {ros2_daemons()}"
