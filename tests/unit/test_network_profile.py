"""Which network the pcatmd processes' DDS uses (pcatmd_control.graph.network): loopback unless
PCATMD_NETWORK=subnet asks for the hosts' subnet; a bad value is one line, exit 2."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from helpers.paths import REPO, sources_first_on_pythonpath
from pcatmd_control.errors import ConfigError
from pcatmd_control.graph.network import apply_network, profile_file


def test_loopback_is_the_default_whatever_the_shell_says():
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    assert apply_network(env) == "loopback"
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert Path(env["FASTRTPS_DEFAULT_PROFILES_FILE"]) == profile_file("loopback")
    assert "<address>127.0.0.1</address>" in profile_file("loopback").read_text()


def test_subnet_takes_the_subnet_range_and_the_profile_without_a_loopback_locator():
    env = {"PCATMD_NETWORK": "subnet", "FASTRTPS_DEFAULT_PROFILES_FILE": str(profile_file("loopback"))}
    assert apply_network(env) == "subnet"
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
    xml = Path(env["FASTRTPS_DEFAULT_PROFILES_FILE"]).read_text()
    assert "127.0.0.1" not in xml and "<type>UDPv4</type>" in xml
    assert "<useBuiltinTransports>false</useBuiltinTransports>" in xml  # no shared memory


def test_a_users_own_profile_is_kept_on_either_network():
    for net in ("loopback", "subnet"):
        env = {"PCATMD_NETWORK": net, "FASTRTPS_DEFAULT_PROFILES_FILE": "/mine.xml"}
        apply_network(env)
        assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == "/mine.xml"


def test_the_option_wins_over_the_environment_and_is_passed_on():
    env = {"PCATMD_NETWORK": "loopback"}
    apply_network(env, "subnet")
    assert env["PCATMD_NETWORK"] == "subnet" and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"


def test_a_bad_network_is_one_line_naming_the_variable():
    with pytest.raises(ConfigError, match=r"^PCATMD_NETWORK: expected one of loopback, subnet, got 'wan'$"):
        apply_network({"PCATMD_NETWORK": "wan"})


@pytest.mark.parametrize("cmd", [["-m", "pcatmd_sim.cli", "simulate", "--duration", "0.1"],
                                 ["-m", "pcatmd_control.nodes.filter_node"]], ids=["cli", "node"])
def test_a_bad_network_stops_the_cli_and_a_node_in_one_line(cmd):
    env = dict(os.environ, PCATMD_NETWORK="wan")
    sources_first_on_pythonpath(env)
    p = subprocess.run([sys.executable, *cmd], env=env, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, lines
    assert "PCATMD_NETWORK: expected one of loopback, subnet, got 'wan'" in lines[0], lines


def test_a_malformed_launch_prefix_is_one_line_before_anything_starts(tmp_path):
    env = dict(os.environ)
    sources_first_on_pythonpath(env)
    p = subprocess.run([sys.executable, "-m", "pcatmd_sim.cli", "experiment", "--record", "el_centro",
                        "--duration", "0.5", "--launch-prefix", "atmd_floor9", "--out", str(tmp_path / "b")],
                       env=env, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert lines == ["pcatmd experiment: error: --launch-prefix: expected SET=COMMAND entries separated by "
                     "';' (SET: plant or atmd_<name>), got 'atmd_floor9'"], lines
    assert not (tmp_path / "b").exists()


def test_launch_prefixes_parse_sets_and_commands():
    from pcatmd_sim.experiment.launcher import launch_prefixes

    assert launch_prefixes("atmd_floor9=ip netns exec h2; plant=nice -n 5") == {
        "atmd_floor9": ["ip", "netns", "exec", "h2"], "": ["nice", "-n", "5"]}
    assert launch_prefixes("") == {}
