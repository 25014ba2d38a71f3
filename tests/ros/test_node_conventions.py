"""ROS conventions of the node processes (issue 8 points 4-8), each against a real graph:

- parameters: a misspelled key in a params file, an out-of-range or wrongly typed value, an
  unknown specimen key are refused at start, one line naming the key, exit 2 (pt 7); the declared
  specimen tree is the one the config and ``specimen_from_parameters`` use;
- real-time QoS: a sample older than one period is dropped and counted, a fresh one answered (pt 5);
- liveness: a node whose input stops reports STALE on /diagnostics, and OK again when it resumes;
  with ``exit_on_run_end`` it exits 0 when the plant announces the end of the run (pt 6);
- run metadata on a transient-local topic: a recorder started after the plant still stores it (pt 8);
- one time base: lock-step bags are on sim time (receive times, /diagnostics stamps), real time
  has no /clock at all (pt 4).

Every wait has a deadline; nothing asserts a speed (the measured delays are printed)."""

from __future__ import annotations

import json
import subprocess
import sys
import time
import uuid

import numpy as np
import pytest
from helpers.paths import REPO, sources_first_on_pythonpath
from helpers.ros import FilterProbe as _Probe
from helpers.ros import fresh_namespace
from helpers.wait import wait_until

sources_first_on_pythonpath()

from pcatmd_control.nodes import parameters as prm  # noqa: E402
from pcatmd_sim.experiment.launcher import Launcher, NodeSpec, child_env, wait_for_exit  # noqa: E402


def _ns() -> str:
    return fresh_namespace("pcatmd_conv")


def _start_node(module: str, *ros_args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, "--ros-args", "-r", f"__ns:={_ns()}", *ros_args],
                          env=child_env(), capture_output=True, text=True, timeout=120)


# --- parameters (pt 7) -------------------------------------------------------------------------

def test_a_misspelled_params_file_key_is_refused_at_start_with_its_name(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    stale_timout_s: 0.3\n")
    r = _start_node("pcatmd_control.nodes.filter_node", "--params-file",
                    str(REPO / "config" / "paper_specimen.yaml"), "--params-file", str(bad))
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert "unknown parameter 'stale_timout_s' (did you mean 'stale_timeout_s'?)" in lines[0]


@pytest.mark.parametrize("args, says", [
    (["-p", "stale_timeout_s:=-1.0"], "stale_timeout_s: -1 is outside [0.01, 60]"),
    (["-p", "clock:=wallclock"], "clock: expected one of lockstep, realtime, got 'wallclock'"),
    (["-p", "min_subscribers:=true"], "min_subscribers: expected an integer, got True"),
    (["-p", "specimen.atmd.flor:=3"], "specimen.atmd.flor: not a specimen parameter "
                                      "(did you mean 'specimen.atmd.floor'?)"),
])
def test_a_bad_parameter_value_is_one_line_naming_the_key(args, says):
    r = _start_node("pcatmd_control.nodes.phase_controller_node", *args)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"error: {says}"), r.stderr


def test_declared_specimen_tree_is_the_configs_and_builds_the_same_specimen(specimen):
    """Every specimen key of the config is declared with its kind, and the values a node declares
    rebuild the config's specimen (the model a node runs is the one the offline tools use)."""
    from pcatmd_control.config.specimen import (
        default_config_path,
        read_parameter_file,
        specimen_from_parameters,
    )

    flat = read_parameter_file(default_config_path())
    keys = {k for k in flat if k.startswith("specimen.")}
    assert keys and keys <= set(prm.SPECIMEN), sorted(keys - set(prm.SPECIMEN))
    specs = {s.name: s for s in prm.specimen_specs(flat)}
    values = {name: specs[name].check(flat[name]) for name in specs}
    assert all(specs[k].read_only for k in keys)
    rebuilt = specimen_from_parameters(values)
    assert rebuilt.dt == specimen.dt
    np.testing.assert_array_equal(rebuilt.filter.sos, specimen.filter.sos)
    np.testing.assert_array_equal(rebuilt.system.building.mass_matrix(),
                                  specimen.system.building.mass_matrix())
    d = specs["specimen.atmd.slider_mass_kg"].descriptor()
    assert "(kg)" in d.description and d.floating_point_range[0].from_value == 0.0 and d.read_only


def test_realtime_filter_drops_stale_samples_reports_stale_input_and_exits_on_run_end(paper_config, tmp_path):
    """Real time (system clock stamps): fresh samples are answered, one older than a period is
    dropped and counted; no input for stale_timeout_s -> STALE on /diagnostics, input again -> OK;
    the plant's run_finished event -> exit code 0 (exit_on_run_end)."""
    from diagnostic_msgs.msg import DiagnosticStatus
    from std_msgs.msg import String

    ns = _ns()
    probe = _Probe(ns)
    la = Launcher(paper_config, ns, "modules", tmp_path)
    try:
        proc = la.start(NodeSpec("pcatmd_control", "filter_node", {
            "clock": "realtime", "stale_timeout_s": 0.25, "exit_on_run_end": True}))
        probe.spin_until(lambda: probe.pub.get_subscription_count() > 0
                         and probe.sub.get_publisher_count() > 0, 60, "filter matched", proc)
        # Fresh samples at 200 Hz until 5 are answered (on a loaded machine a delivery late by more
        # than a period is itself dropped: that is the point of the rule).
        sent: list[int] = []

        def send_fresh() -> None:
            sent.append(probe.now_ns())
            probe.pub.publish(probe.imu(sent[-1], 0.1))
            probe.spin_for(0.005)  # the source's 200 Hz period, not a wait

        wait_until(lambda: len(probe.out) >= 5, 60, "5 filtered samples", alive=(proc,), tick=send_fresh)
        newest_ns = sent[-1]
        quiet = time.monotonic()
        probe.spin_until(lambda: any(t > quiet + 0.1 for t, _ in probe.diag), 30, "a diagnostics beat", proc)
        dropped = int(probe.last_value("stale_samples_dropped"))
        # Newer than anything answered (an older stamp is a repeat, ignored) yet >= 0.1 s old: late
        # by 20 periods and more.
        old_ns = newest_ns + 1000
        probe.pub.publish(probe.imu(old_ns, 0.1))
        last_input = time.monotonic()
        probe.spin_until(lambda: probe.last_value("stale_samples_dropped") == str(dropped + 1), 30,
                         "the stale sample dropped and counted", proc)
        from pcatmd_control.nodes.base import stamp_ns

        assert old_ns not in {stamp_ns(m.header.stamp) for m in probe.out}  # never answered
        probe.spin_until(lambda: any(st.level == DiagnosticStatus.STALE for t, st in probe.diag
                                     if t > last_input), 30, "STALE on /diagnostics", proc)
        t_stale = next(t for t, st in probe.diag if t > last_input and st.level == DiagnosticStatus.STALE)
        st = next(st for t, st in probe.diag if t == t_stale)
        print(f"STALE reported {t_stale - last_input:.3f} s after the last input (stale_timeout_s 0.25): "
              f"{st.message}")
        # The text names the state; the figure (the silence so far) is a value (values[]).
        assert st.message == f"stale input: nothing on {ns}/floor3/acceleration"
        assert float({kv.key: kv.value for kv in st.values}["silent_s"]) > 0.25
        probe.pub.publish(probe.imu(probe.now_ns(), 0.1))
        resumed = time.monotonic()
        # STALE ends at once (OK, or WARN while the beat still counts most of the input dropped:
        # under load many of the samples above were late by more than a period).
        probe.spin_until(lambda: any(t > resumed and s.level in (DiagnosticStatus.OK, DiagnosticStatus.WARN)
                                     for t, s in probe.diag), 30, "not STALE after the input resumed", proc)
        assert int(probe.last_value("stale_events")) >= 1  # (also while the test waited for a beat)
        probe.events.publish(String(data=json.dumps({"event": "run_finished"})))
        assert wait_for_exit(proc, 30) == 0
        assert "exiting (exit_on_run_end)" in la.log_tail("filter_node", 20)
    finally:
        la.stop_all()
        probe.close()


def test_a_recorder_started_after_the_plant_still_stores_the_run_metadata(paper_config, specimen, tmp_path):
    """experiment/run_metadata is transient-local: the plant publishes it once at start, a recorder
    that joins later gets it, and the bag is then analysable on its own."""
    from pcatmd_sim.bags.reader import load_bag, run_metadata_text

    from pcatmd_msgs_json import decode

    ns = _ns()
    np.save(tmp_path / "rec.npy", np.sin(np.arange(200) * 0.05))
    la = Launcher(paper_config, ns, "modules", tmp_path)
    try:
        plant = la.start(NodeSpec("pcatmd_sim", "plant_node", {
            "case": "uncontrolled", "record_file": str(tmp_path / "rec.npy"), "use_sim_time": True,
            "campaign": "late_joiner", "wait_subscribers": ["structure/response:1"]}))
        # its metadata is out before it says ready: the recorder joins late
        wait_until(lambda: "ready" in la.log_tail("plant_node", 20), 60, "the plant ready", alive=[plant])
        rec = la.start(NodeSpec("pcatmd_sim", "bag_recorder_node", {
            "output": str(tmp_path / "bag"), "use_sim_time": True, "exit_on_run_end": True}))
        assert wait_for_exit(plant, 120) == 0, la.log_tail("plant_node", 20)
        assert wait_for_exit(rec, 60) == 0, la.log_tail("bag_recorder_node", 20)
    finally:
        la.stop_all()
    bag = load_bag(tmp_path / "bag")
    assert bag.complete
    md = decode(run_metadata_text(bag), "run_metadata")
    assert (md["case"], md["campaign"], md["record"]["key"]) == ("uncontrolled", "late_joiner", "rec")
    assert md["record"]["duration_s"] == pytest.approx(200 * specimen.dt)


# --- one time base (pt 4) ----------------------------------------------------------------------

def _run_recorded(paper_config, tmp_path, clock: str) -> tuple[object, str, int]:
    """Plant (uncontrolled, 300 samples) + recorder; returns the bag, the namespace and the most
    /clock publishers a probe saw on the graph during the run."""
    from pcatmd_sim.bags.reader import load_bag

    ns = _ns()
    np.save(tmp_path / "rec.npy", np.sin(np.arange(300) * 0.05))
    sim = clock == "lockstep"
    probe = _Probe(ns)
    from pcatmd_control.nodes.qos import data_qos
    from sensor_msgs.msg import JointState

    # The plant waits for this reader too, so the probe has discovered the plant before it plays.
    probe.node.create_subscription(JointState, f"{ns}/structure/response", lambda raw: None, data_qos(),
                                   raw=True)
    clock_pubs = 0
    la = Launcher(paper_config, ns, "modules", tmp_path)
    try:
        rec = la.start(NodeSpec("pcatmd_sim", "bag_recorder_node", {
            "output": str(tmp_path / "bag"), "use_sim_time": sim, "exit_on_run_end": True,
            "topics": ["structure/response", "floor3/acceleration", "/diagnostics"]}))
        plant = la.start(NodeSpec("pcatmd_sim", "plant_node", {
            "case": "uncontrolled", "clock": clock, "record_file": str(tmp_path / "rec.npy"),
            "use_sim_time": sim, "clock_period_s": 0.005,
            # the recorder's events reader too: it exits on the plant's run_finished
            "wait_subscribers": ["structure/response:2", "floor3/acceleration:1", "experiment/events:1"]}))
        seen = [clock_pubs]

        def count_clocks() -> None:
            seen.append(probe.node.count_publishers("/clock"))
            probe.spin_for(0.02)

        wait_until(lambda: plant.poll() is not None, 120, "the plant finished", tick=count_clocks)
        clock_pubs = max(seen)
        assert plant.returncode == 0, la.log_tail("plant_node", 20)
        assert wait_for_exit(rec, 60) == 0, la.log_tail("bag_recorder_node", 20)
    finally:
        la.stop_all()
        probe.close()
    return load_bag(tmp_path / "bag"), ns, clock_pubs


def test_lockstep_bags_are_on_sim_time(paper_config, specimen, tmp_path):
    """Lock-step with use_sim_time: /clock is k·Δt, the recorder's receive times and the nodes'
    /diagnostics stamps are sim time (inside the record's 1.5 s), not the wall clock."""
    from diagnostic_msgs.msg import DiagnosticArray
    from pcatmd_sim.bags.reader import decode_joint_state
    from rclpy.serialization import deserialize_message

    bag, ns, clock_pubs = _run_recorded(paper_config, tmp_path, "lockstep")
    assert clock_pubs == 1  # the plant
    span_ns = 300 * specimen.dt * 1e9
    truth = decode_joint_state(bag.topics[f"{ns}/structure/response"])
    assert truth["stamp_ns"][-1] == round(299 * specimen.dt * 1e9)
    t = np.array(bag.topics[f"{ns}/structure/response"].times_ns)
    assert 0 < t.max() <= span_ns + 1e9, t.max()  # the recorder's clock is sim time: not ~1.8e18 ns
    stamps = [deserialize_message(d, DiagnosticArray).header.stamp for d in bag.topics["/diagnostics"].data]
    assert stamps and all(s.sec < 10 for s in stamps), stamps[:3]


def test_realtime_has_no_clock_and_stamps_are_ros_time(paper_config, tmp_path):
    from pcatmd_sim.bags.reader import decode_joint_state

    before = time.time_ns()
    bag, ns, clock_pubs = _run_recorded(paper_config, tmp_path, "realtime")
    assert clock_pubs == 0
    truth = decode_joint_state(bag.topics[f"{ns}/structure/response"])
    assert truth["stamp_ns"].size == 300
    assert truth["stamp_ns"][0] >= before and truth["stamp_ns"][-1] <= time.time_ns()  # the system clock
    assert np.all(np.diff(truth["stamp_ns"]) > 0)


def test_a_hand_started_plant_records_the_record_length_and_what_it_ran(paper_config, specimen, tmp_path):
    """docs/nodes.md's ``ros2 run`` script plays 5 s of El Centro; the plant's own metadata said
    the record was 5 s long (the cut length), so ``pcatmd analyze`` did not warn that the run is
    not comparable with Table 5, and it left out friction, the encoder and the specimen limits."""

    import numpy as np
    from pcatmd_sim.bags.reader import load_bag, run_metadata_text
    from pcatmd_sim.experiment.launcher import Launcher, NodeSpec, wait_for_exit
    from pcatmd_sim.plant.shaking_table import ENCODER_RESOLUTION_M

    from pcatmd_msgs_json import decode

    np.save(tmp_path / "rec.npy", np.sin(np.arange(200) * 0.05))
    la = Launcher(paper_config, f"/pcatmd_brk_{uuid.uuid4().hex[:8]}", "modules", tmp_path)
    try:
        rec = la.start(NodeSpec("pcatmd_sim", "bag_recorder_node", {
            "output": str(tmp_path / "bag"), "use_sim_time": True, "exit_on_run_end": True}))
        plant = la.start(NodeSpec("pcatmd_sim", "plant_node", {
            "case": "passive", "record_file": str(tmp_path / "rec.npy"), "use_sim_time": True,
            "duration_s": 50 * specimen.dt, "friction": True, "quantize": True,
            "wait_subscribers": ["structure/response:1"]}))
        assert wait_for_exit(plant, 120) == 0, la.log_tail("plant_node", 20)
        assert wait_for_exit(rec, 60) == 0, la.log_tail("bag_recorder_node", 20)
    finally:
        la.stop_all()
    md = decode(run_metadata_text(load_bag(tmp_path / "bag")), "run_metadata")
    assert md["record"]["duration_s"] == pytest.approx(200 * specimen.dt)
    assert md["played_duration_s"] == pytest.approx(50 * specimen.dt)
    assert md["friction"]["coulomb_n"] == pytest.approx(2.0)
    assert md["quantize"] == {"resolution_m": pytest.approx(ENCODER_RESOLUTION_M)}
    assert md["specimen_limits"] == specimen.limits.as_dict()


def test_stale_status_keeps_the_silence_current_on_every_beat(paper_config, tmp_path):
    """A node whose input stopped said "nothing on ... for 0.26 s" on every 1 Hz beat afterwards,
    however long the silence had lasted."""
    import time

    from diagnostic_msgs.msg import DiagnosticStatus
    from pcatmd_sim.experiment.launcher import Launcher, NodeSpec

    ns = f"/pcatmd_brk_{uuid.uuid4().hex[:8]}"
    probe = _Probe(ns)
    la = Launcher(paper_config, ns, "modules", tmp_path)
    try:
        proc = la.start(NodeSpec("pcatmd_control", "filter_node",
                                 {"clock": "realtime", "stale_timeout_s": 0.25}))
        probe.spin_until(lambda: probe.pub.get_subscription_count() > 0
                         and probe.sub.get_publisher_count() > 0, 60, "filter matched", proc)
        probe.pub.publish(probe.imu(probe.now_ns(), 0.1))
        last_input = time.monotonic()
        probe.spin_until(lambda: any(t > last_input + 2.5 and st.level == DiagnosticStatus.STALE
                                     for t, st in probe.diag), 60, "a STALE beat 2.5 s on", proc)
    finally:
        la.stop_all()
        probe.close()
    t, st = next((t, st) for t, st in probe.diag
                 if t > last_input + 2.5 and st.level == DiagnosticStatus.STALE)
    silent = float({kv.key: kv.value for kv in st.values}["silent_s"])  # a value, not in the text
    assert silent >= 2.0, st.message  # the silence so far (beat and check timer lag below 0.5 s)
    assert silent <= t - last_input + 0.05, st.message
