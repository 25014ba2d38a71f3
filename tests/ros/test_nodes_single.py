"""Each node alone on a real ROS 2 graph (its own process) against a test publisher/subscriber:
a known input gives the pure object's output; parameters are set and refused through the real
parameter services. Every wait has a deadline."""

from __future__ import annotations

import math
import time
import uuid

import numpy as np
import pytest
from helpers.paths import TALL3, sources_first_on_pythonpath
from helpers.ros import probe_node

sources_first_on_pythonpath()

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from pcatmd_control.filter.iir_filter import IirFilter  # noqa: E402
from pcatmd_control.law.phase_control import PhaseControlLaw  # noqa: E402
from pcatmd_control.law.velocity_predictor import VelocityPredictor  # noqa: E402
from pcatmd_control.model.complete_model import PAPER_GAINS, PhaseGains  # noqa: E402
from pcatmd_control.nodes.base import ns_stamp, sample_ns, stamp_ns  # noqa: E402
from pcatmd_control.nodes.qos import data_qos  # noqa: E402
from pcatmd_sim.experiment.launcher import Launcher, NodeSpec  # noqa: E402
from rcl_interfaces.msg import Parameter as ParamMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from sensor_msgs.msg import Imu, JointState  # noqa: E402

DT = 0.005
NODES = {"filter": "filter_node", "ctrl": "phase_controller_node", "pred": "velocity_predictor_node"}


@pytest.fixture(scope="module")
def graph(paper_config, tmp_path_factory):
    """The three controller-side nodes, each alone in its own namespace, plus a test node."""
    tag = uuid.uuid4().hex[:8]
    launchers = {}
    for key, exe in NODES.items():
        ns = f"/pcatmd_test_{tag}_{key}"
        la = Launcher(paper_config, ns, "modules", tmp_path_factory.mktemp(key))
        la.start(NodeSpec("pcatmd_control", exe, {"stale_timeout_s": 0.3} if key == "ctrl" else {}))
        launchers[key] = la
    try:
        with probe_node(f"pcatmd_test_{tag}") as (node, ex):
            yield {"node": node, "ex": ex, "ns": {k: la.namespace for k, la in launchers.items()},
                   "launchers": launchers}
    finally:
        for la in launchers.values():
            codes = la.stop_all()
            assert all(c is not None for c in codes.values()), codes


#: Longest wait (s) for a counted answer: it only bounds a hang (a loaded 2-core machine took more
#: than 3 s for one answer), no speed claim.
DEADLINE_S = 30.0


def spin_until(g, cond, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        g["ex"].spin_once(timeout_sec=0.02)
    return cond()


def connect(g, pubs, sub_topic, msg_type, timeout=20.0):
    """Wait (deadline) until our publishers and subscription are matched with the node."""
    got = []
    sub = g["node"].create_subscription(msg_type, sub_topic, got.append, data_qos())
    # Matched, not merely seen on the graph: a publisher seen before it has matched our
    # subscription would drop the first outputs.
    ok = spin_until(g, lambda: all(p.get_subscription_count() > 0 for p in pubs)
                    and sub.get_publisher_count() > 0, timeout)
    assert ok, f"graph not connected within {timeout} s"
    return got, sub


def imu(k, x):
    m = Imu()
    m.header.stamp = ns_stamp(sample_ns(k, DT))
    m.linear_acceleration.x = float(x)
    return m


def joint(k, pos, vel):
    m = JointState()
    m.header.stamp = ns_stamp(sample_ns(k, DT))
    m.name = ["atmd3"]
    m.position, m.velocity, m.effort = [float(pos)], [float(vel)], [0.0]
    return m


def test_filter_node_output_equals_the_iir_filter_and_rejects_nan(graph, specimen):
    g, ns = graph, graph["ns"]["filter"]
    pub = g["node"].create_publisher(Imu, f"{ns}/floor3/acceleration", data_qos())
    diags = []
    g["node"].create_subscription(DiagnosticArray, "/diagnostics", diags.append, 50)
    got, _ = connect(g, [pub], f"{ns}/floor3/acceleration/filtered", Imu)
    x = np.random.default_rng(3).normal(0, 1, 60)
    bad = {10: math.nan, 25: math.inf}
    for k in range(60):
        pub.publish(imu(k, bad.get(k, x[k])))
        spin_until(g, lambda k=k: len(got) >= k + 1 - sum(1 for b in bad if b <= k), 2.0)
    pub.publish(imu(59, 123.0))  # a repeated stamp: answered from the cache, registers untouched
    assert spin_until(g, lambda: len(got) >= 59, DEADLINE_S)
    good = [k for k in range(60) if k not in bad]
    expected = IirFilter(specimen.filter.sos).filter(x[good])
    out = {stamp_ns(m.header.stamp): m.linear_acceleration.x for m in got}
    assert sorted(out) == [sample_ns(k, DT) for k in good]
    np.testing.assert_allclose([out[sample_ns(k, DT)] for k in good], expected, rtol=1e-12, atol=1e-18)
    assert all(math.isfinite(v) for v in out.values())

    def rejected():
        for arr in diags:
            for st in arr.status:
                if ns in st.name:
                    kv = {v.key: v.value for v in st.values}
                    if kv.get("rejected_samples") == "2":
                        return True
        return False

    assert spin_until(g, rejected, DEADLINE_S), \
        "filter_node did not report the 2 rejected samples on /diagnostics"


def _set(g, ns, node_name, **values):
    cli = g["node"].create_client(SetParameters, f"{ns}/{node_name}/set_parameters")
    assert cli.wait_for_service(timeout_sec=20.0), "parameter service not available"
    req = SetParameters.Request()
    for name, v in values.items():
        value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v)
        req.parameters.append(ParamMsg(name=name.replace("__", "."), value=value))
    fut = cli.call_async(req)
    assert spin_until(g, fut.done, DEADLINE_S), "set_parameters did not answer"
    g["node"].destroy_client(cli)
    return fut.result().results


def test_phase_controller_pairs_by_stamp_and_retunes_through_parameter_service(graph, specimen):
    g, ns = graph, graph["ns"]["ctrl"]
    pa = g["node"].create_publisher(Imu, f"{ns}/floor3/acceleration/filtered", data_qos())
    pj = g["node"].create_publisher(JointState, f"{ns}/atmd/joint_states", data_qos())
    got, _ = connect(g, [pa, pj], f"{ns}/atmd/force_command", JointState)
    rng = np.random.default_rng(5)
    yf, vr = rng.normal(0, 0.1, 20), rng.normal(0, 0.01, 20)  # |u| well inside the 200 N clamp
    law = PhaseControlLaw(PAPER_GAINS)
    for k in range(10):
        pj.publish(joint(k, 0.0, vr[k]))  # joint first, accel second: pairing by stamp, not by order
        pa.publish(imu(k, yf[k]))
        assert spin_until(g, lambda k=k: len(got) >= k + 1, DEADLINE_S)
    for k in range(10):
        assert stamp_ns(got[k].header.stamp) == sample_ns(k, DT)
        assert got[k].effort[0] == pytest.approx(law.force(vr[k], yf[k])[0], rel=1e-12)

    # A stable retune is taken...
    res = _set(g, ns, "phase_controller_node", gains__Ga=300.0, gains__ga=0.8)
    assert all(r.successful for r in res), [r.reason for r in res]
    new = PhaseControlLaw(PhaseGains(300.0, 0.8))
    pj.publish(joint(10, 0.0, vr[10]))
    pa.publish(imu(10, yf[10]))
    assert spin_until(g, lambda: len(got) >= 11, DEADLINE_S)
    assert got[10].effort[0] == pytest.approx(new.force(vr[10], yf[10])[0], rel=1e-12)
    # ...an unstable one (ga far beyond the ~150 % margin of Fig. 14) is refused with the reason,
    res = _set(g, ns, "phase_controller_node", gains__ga=0.9026 * 4)
    assert not res[0].successful and "unstable" in res[0].reason
    # and so are NaN and a non-positive force limit.
    res = _set(g, ns, "phase_controller_node", gains__Ga=math.nan)
    assert not res[0].successful and "gains.Ga" in res[0].reason
    res = _set(g, ns, "phase_controller_node", force_limit_n=-1.0)
    assert not res[0].successful and "force_limit_n" in res[0].reason
    # The refused sets changed nothing; a force limit is then applied (saturation).
    res = _set(g, ns, "phase_controller_node", force_limit_n=1.0)
    assert res[0].successful
    pj.publish(joint(11, 0.0, 0.0))  # at rest: the whole motor force is u (no spring, no damper term)
    pa.publish(imu(11, 1.0))
    assert spin_until(g, lambda: len(got) >= 12, DEADLINE_S)
    assert got[11].effort[0] == pytest.approx(1.0)
    diags = []
    g["node"].create_subscription(DiagnosticArray, "/diagnostics", diags.append, 50)
    # Stale input: only one of the pair arrives -> the node says so.
    pj.publish(joint(12, 0.0, 0.1))

    def stale():
        return any("stale input" in st.message for a in diags for st in a.status if ns in st.name)

    assert spin_until(g, stale, DEADLINE_S)


def test_velocity_predictor_node_equals_the_pure_predictor(graph, specimen):
    g, ns = graph, graph["ns"]["pred"]
    pa = g["node"].create_publisher(Imu, f"{ns}/floor3/acceleration", data_qos())
    pj = g["node"].create_publisher(JointState, f"{ns}/atmd/joint_states", data_qos())
    pf = g["node"].create_publisher(JointState, f"{ns}/atmd/force_command", data_qos())
    got, _ = connect(g, [pa, pj, pf], f"{ns}/atmd/velocity_reference", JointState)
    rng = np.random.default_rng(9)
    pred = VelocityPredictor(specimen.atmd, DT)
    expected = []
    ks = [*range(15), *range(20, 25)]  # a gap: the predictor restarts from the measured velocity
    for i, k in enumerate(ks):
        a, s, v, u = rng.normal(0, 1), rng.normal(0, 0.01), rng.normal(0, 0.1), rng.normal(0, 10)
        if k == 20:
            pred.reset()
        expected.append(pred.step(s, u, a, measured_velocity=v))
        f = JointState()
        f.header.stamp = ns_stamp(sample_ns(k, DT))
        f.effort = [u]
        pf.publish(f)
        pj.publish(joint(k, s, v))
        pa.publish(imu(k, a))
        assert spin_until(g, lambda i=i: len(got) >= i + 1, DEADLINE_S)
    assert [stamp_ns(m.header.stamp) for m in got] == [sample_ns(k, DT) for k in ks]
    np.testing.assert_allclose([m.velocity[0] for m in got], expected, rtol=1e-12, atol=1e-15)


def test_nodes_stop_on_sigint_within_the_deadline(graph):
    # The fixture's teardown asserts exit codes; here: a node killed mid-run leaves nothing behind.
    la = graph["launchers"]["filter"]
    proc = la.procs["filter_node"]
    assert proc.poll() is None
    assert la.stop("filter_node") == 0


def _controller(*ros_args: str):
    """A phase_controller_node built in this process from ``--ros-args ros_args`` (real rclpy),
    and its context; the caller destroys both."""
    import rclpy
    from pcatmd_control.nodes.phase_controller_node import PhaseControllerNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=["test", "--ros-args", "-r", f"__ns:=/pcatmd_brk_{uuid.uuid4().hex[:8]}",
                                  *ros_args])
    return PhaseControllerNode(context=ctx), ctx


def test_a_hand_started_controller_runs_its_atmds_block_of_the_designed_gains(tmp_path):
    """``pcatmd design`` on a list-form config writes ``gains: {<name>: {Ga, ga}}`` "(a
    --params-file)"; a controller started with it and ``atmd:=floor9`` ran Ga = 420.7233,
    ga = 0.9026 -- the paper specimen's gains from config/paper_specimen.yaml -- without a word."""
    import rclpy

    gains = tmp_path / "gains.yaml"
    gains.write_text("/**:\n  ros__parameters:\n    gains:\n"
                     "      floor10: {Ga: 1.5e+05, ga: 2.0}\n"
                     "      floor9: {Ga: 2.5e+05, ga: 3.5}\n"
                     "      floor8: {Ga: 3.5e+05, ga: 4.5}\n")
    node, ctx = _controller("--params-file", str(TALL3), "--params-file", str(gains), "-p", "atmd:=floor9")
    try:
        assert (node.law.gains.Ga, node.law.gains.ga) == (2.5e5, 3.5)
        assert node.get_parameter("gains.Ga").value == 2.5e5
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    # Given gains.Ga / gains.ga (what the launcher passes) still win over the block.
    node, ctx = _controller("--params-file", str(TALL3), "--params-file", str(gains), "-p", "atmd:=floor8",
                            "-p", "gains.Ga:=1000.0")
    try:
        assert (node.law.gains.Ga, node.law.gains.ga) == (1000.0, 4.5)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_gains_origin_names_a_specimen_without_gains():
    """The controller's start-up log says where its gains came from; '' (then a warning) when they
    are the repo's paper-specimen default under another specimen's parameters."""
    from pcatmd_control.nodes.base import PcatmdNode

    assert PcatmdNode.gains_origin({"specimen.name": "x"}) == ""
    assert PcatmdNode.gains_origin({"gains.Ga": 1.0, "gains.ga": 2.0}) == "given (gains.Ga, gains.ga)"
    own = {"atmd": "floor9", "gains.floor9.Ga": 1.0, "gains.floor9.ga": 2.0}
    assert PcatmdNode.gains_origin(own) == "the config's gains.floor9 block"
