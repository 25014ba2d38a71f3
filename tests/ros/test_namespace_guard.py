"""A run never joins another run (issue 8, point 2): the launcher looks at the ROS graph first and
refuses a namespace that nodes already use, with one line naming them."""

from __future__ import annotations

import os
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
from helpers.paths import REPO, sources_first_on_pythonpath
from helpers.wait import wait_until
from pcatmd_sim.experiment import graph_check
from pcatmd_sim.experiment.launcher import Launcher, NamespaceInUseError, NodeSpec, run_graph


@pytest.fixture
def running_filter(paper_config, tmp_path):
    """A filter node (process of its own) in a fresh namespace, on the graph."""
    ns = f"/pcatmd_busy_{uuid.uuid4().hex[:8]}"
    la = Launcher(paper_config, ns, "modules", tmp_path / "busy")
    la.start(NodeSpec("pcatmd_control", "filter_node"))
    watch = graph_check.watch()
    wait_until(lambda: watch.users(ns), 60, "the filter on the graph")
    assert watch.users(ns) == [f"{ns}/filter_node"]
    yield la
    la.stop_all()


def test_a_run_in_a_namespace_in_use_is_refused_naming_the_nodes(paper_config, running_filter, tmp_path):
    ns = running_filter.namespace
    with pytest.raises(NamespaceInUseError) as info:
        run_graph(params_file=paper_config, ground_accel=np.zeros(20), case="uncontrolled", namespace=ns,
                  mode="modules", run_dir=tmp_path / "second")
    assert str(info.value) == f"namespace {ns} is in use by {ns}/filter_node: stop them or pass --namespace"
    assert not (tmp_path / "second").exists()  # refused before anything was started
    assert running_filter.alive("filter_node")  # and the running set is left alone


def test_pcatmd_experiment_refuses_the_namespace_in_one_line(running_filter):
    env = dict(os.environ)
    sources_first_on_pythonpath(env)
    ns = running_filter.namespace
    p = subprocess.run([sys.executable, "-m", "pcatmd_sim.cli", "experiment", "--record", "el_centro",
                        "--duration", "0.5", "--launch", "modules", "--namespace", ns, "--out",
                        str(running_filter.run_dir / "bags")], cwd=REPO, env=env, capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 2
    lines = [ln for ln in p.stderr.splitlines() if ln.strip() and not ln.startswith("gains:")]
    assert lines == [f"pcatmd experiment: error: namespace {ns} is in use by {ns}/filter_node: "
                     "stop them or pass --namespace"]
    assert not (running_filter.run_dir / "bags" / "uncontrolled").exists()


def test_a_sigkilled_node_does_not_hold_its_namespace(paper_config, running_filter):
    """A SIGKILLed participant stays in DDS discovery until its lease ends (~20 s); its PID is
    gone, so the namespace counts as free at once."""
    ns = running_filter.namespace
    running_filter.kill("filter_node")
    assert graph_check.watch().wait_users(ns) == []


def test_a_free_namespace_is_declared_free_only_after_the_discovery_window(monkeypatch):
    watch = graph_check.watch()
    looked_at: list[float] = []  # the watch's age (s) after each look at the graph
    users = watch.users

    def counted_users(namespace: str) -> list[str]:
        found = users(namespace)
        looked_at.append(watch.age_s)
        return found

    monkeypatch.setattr(watch, "users", counted_users)
    free = f"/pcatmd_free_{uuid.uuid4().hex[:8]}"
    assert watch.wait_users(free) == []
    assert watch.age_s >= graph_check.DISCOVERY_S
    # Ends with the window, not at some later timeout (a participant lease is ~20 s): at most one
    # look once the window is over, whatever the load made the looks before it cost.
    assert looked_at and sum(age >= graph_check.DISCOVERY_S for age in looked_at) <= 1, looked_at
    # An old watch answers at once: one look.
    looked_at.clear()
    assert watch.wait_users(free) == []
    assert len(looked_at) == 1


def test_a_hidden_node_does_not_make_a_namespace_busy():
    """The `ros2` CLI's daemon (`/_ros2cli_daemon_...`) sits in the root namespace: a run there is
    not refused for it, while a visible node in the same namespace still counts."""
    import rclpy

    ns = f"/pcatmd_hidden_{uuid.uuid4().hex[:8]}"
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    hidden = rclpy.create_node("_hidden_daemon", namespace=ns, context=ctx)
    try:
        watch = graph_check.watch()
        wait_until(lambda: ("_hidden_daemon", ns) in watch.node.get_node_names_and_namespaces(), 30,
                   "the hidden node on the graph")
        assert watch.users(ns) == []
        visible = rclpy.create_node("filter_node", namespace=ns, context=ctx)
        wait_until(lambda: watch.users(ns), 30, "the visible node on the graph")
        assert watch.users(ns) == [f"{ns}/filter_node"]
        visible.destroy_node()
    finally:
        hidden.destroy_node()
        rclpy.try_shutdown(context=ctx)


class _GraphAnswers:
    """What rmw answered in the ghost case, which a test cannot bring about on purpose (it comes
    from the order of two discovery messages): a node list that a participant's last graph message
    brought back after the participant was gone, with none of its endpoints left. The real
    watch's queries are these six calls; the rule under test is graph_check's own."""

    def __init__(self, nodes, endpoints):
        self.nodes, self.endpoints = nodes, endpoints  # endpoints: topic -> [(node, ns, pid)]

    def get_node_names_and_namespaces(self):
        return self.nodes

    def get_name(self):
        return "_pcatmd_graph_watch_test"

    def get_namespace(self):
        return "/"

    def get_topic_names_and_types(self):
        return [(t, ["std_msgs/msg/String"]) for t in self.endpoints]

    def get_publishers_info_by_topic(self, topic):
        from types import SimpleNamespace

        def gid(pid: int) -> bytes:  # Fast DDS: vendor 01.0f, host id, PID low 16 bits, ...
            return b"\x01\x0f\x00\x00" + (pid & 0xFFFF).to_bytes(2, "little") + bytes(18)

        return [SimpleNamespace(node_name=n, node_namespace=ns, endpoint_gid=gid(pid))
                for n, ns, pid in self.endpoints[topic]]

    def get_subscriptions_info_by_topic(self, topic):
        return []


def test_a_node_the_graph_names_without_endpoints_is_a_ghost_not_a_user():
    watch = object.__new__(graph_check.GraphWatch)
    watch.name, watch.started = "_pcatmd_graph_watch_test", time.monotonic() - 60
    dead = 1
    while (os.getpid() & 0xFFFF) == dead or Path(f"/proc/{dead}").exists():
        dead += 1  # a PID (low 16 bits) no process of this host has
    watch.node = _GraphAnswers(
        [("plant_node", "/run1"), ("filter_node", "/run1"), ("phase_controller_node", "/run1")],
        {"/run1/floor3/acceleration": [("filter_node", "/run1", os.getpid()),
                                       ("phase_controller_node", "/run1", dead)],
         # the watch's own endpoint, which tells it this host's part of the GUIDs
         "/parameter_events": [("_pcatmd_graph_watch_test", "/", os.getpid())]})
    # filter_node: an endpoint of a live process -> a user; the controller: only a dead PID's
    # endpoints (SIGKILLed) -> not; plant_node: named, no endpoint at all (a ghost) -> not.
    assert watch.users("/run1") == ["/run1/filter_node"]
    assert watch.users("/") == ["/run1/filter_node"]
    watch.node.endpoints["/run1/floor3/acceleration"].pop(0)
    assert watch.users("/") == []


def test_the_graph_watch_reads_its_host_from_its_own_endpoints(running_filter):
    """The host part of the watch's GUIDs equals that of a node this host runs, so a node of
    this host is judged by this host's process table and one of another host is not."""
    ns = running_filter.namespace
    watch = graph_check.watch()
    host = graph_check.own_host(watch.node)
    assert host is not None and len(host) == 2
    hosts = {bytes(i.endpoint_gid)[2:4] for t, _ in watch.node.get_topic_names_and_types()
             for i in watch.node.get_publishers_info_by_topic(t) if i.node_namespace == ns}
    assert hosts == {host}
