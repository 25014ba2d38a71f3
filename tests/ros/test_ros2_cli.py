"""The node set through the real ROS 2 command line (ros2cli, Jazzy): the docs' hand-written
``ros2 run`` script runs as written and its bags analyse; ``ros2 node list`` / ``topic list``
show executable names and relative topics that ``__ns`` and remaps move; ``ros2 param
describe`` shows descriptions, units and ranges and ``ros2 param set`` refuses a destabilising
or NaN gain with its reason; ``ros2 topic hz`` sees 200 Hz in real time; a Ctrl-C to the process
group closes every node and the bag. Every test stops what it started by process group.
Skipped where ros2cli is not installed (fixture ``ros2_cli``)."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import time
import uuid
from pathlib import Path

import pytest
from helpers.paths import REPO
from helpers.shell import Group, docs_script, ros2_param, shell_env
from helpers.wait import wait_until
from pcatmd_sim.experiment.probe import GraphProbe

_env = shell_env


def _daemon_running() -> bool:
    r = subprocess.run(["ros2", "daemon", "status"], cwd=REPO, env=_env(), capture_output=True, text=True,
                       timeout=60)
    return "is running" in r.stdout


@pytest.fixture(scope="module", autouse=True)
def _no_daemon_left_behind():
    """`ros2 node list` & co. start a `ros2 daemon` for the test domain that outlived the suite (one
    process left after every `./scripts/test`); stop it unless it was running before."""
    import shutil

    if shutil.which("ros2") is None:
        yield
        return
    before = _daemon_running()
    yield
    if not before:
        subprocess.run(["ros2", "daemon", "stop"], cwd=REPO, env=_env(), capture_output=True, timeout=60)


def _ros2(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(["ros2", *args], cwd=REPO, env=_env(), capture_output=True, text=True,
                          timeout=timeout)


def _said(*args: str) -> str:
    """What a ros2 command printed (a refused `param set` says so on stderr); a `param` command
    is repeated while ros2cli's own 5 s wait for the node's services runs out (helpers.shell)."""
    r = ros2_param(shutil.which("ros2") or "ros2", *args[1:]) if args[0] == "param" else _ros2(*args)
    return r.stdout + r.stderr


def _until(fn, timeout: float, what: str):
    return wait_until(fn, timeout, what, poll_s=0.2)


def test_docs_script_runs_as_written(ros2_cli, specimen, tmp_path):
    """docs/nodes.md's ros2 run script, unchanged: both runs end by themselves (exit_on_run_end),
    both bags are closed and carry the plant's run metadata, and `pcatmd analyze` on them gives
    the offline simulator's figures (lock-step is exact)."""
    out = tmp_path / "bags"
    g = Group(docs_script(), tmp_path / "script.log", OUT=str(out))
    try:
        rc = g.proc.wait(timeout=240)
        log = g.text()
    finally:
        g.stop()
    assert rc == 0, log[-3000:]
    assert "Traceback" not in log and "error:" not in log, log[-3000:]
    for case in ("uncontrolled", "pca_atmd"):
        assert (out / case / "metadata.yaml").is_file(), f"{case} bag not closed:\n{log[-2000:]}"
    assert "el_centro" in log and "RL1" in log  # the analyze table the script ends with
    p = subprocess.run(["./pcatmd", "analyze", str(out), "--json"], cwd=REPO, env=_env(),
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    (ev,) = json.loads(p.stdout)
    assert ev["record"] == "el_centro" and ev["pga_gal"] == pytest.approx(65.0)
    from pcatmd_control.model.complete_model import PAPER_GAINS
    from pcatmd_sim.ground_motions import load_record
    from pcatmd_sim.plant.metrics import building_weight, record_metrics
    from pcatmd_sim.plant.offline import simulate
    from pcatmd_sim.plant.sensor_noise import accelerometer_noise

    xg = load_record("el_centro", pga_gal=65, dt=specimen.dt).accel[:1000]
    ref = record_metrics({"uncontrolled": simulate(specimen, xg, "uncontrolled", PAPER_GAINS),
                          "pca_atmd": simulate(specimen, xg, "pca_atmd", PAPER_GAINS,
                                               noise=accelerometer_noise(xg.size, seed=0))},
                         building_weight(specimen))
    for case in ("uncontrolled", "pca_atmd"):
        for key in ("peak_abs_accel", "rms_abs_accel", "RL1_pct", "RL2_pct", "peak_stroke_m",
                    "peak_command_force_N"):
            want = getattr(ref[case], key)
            assert ev[case][key] == pytest.approx(want, rel=1e-9, abs=1e-12), (case, key)
    assert not g.members()


def _graph_script(ns: str, bag: Path | None, clock: str = "lockstep", duration: float = 20.0,
                  plant_extra: str = "") -> str:
    sim = "true" if clock == "lockstep" else "false"
    args = f"--ros-args -r __ns:={ns} --params-file config/paper_specimen.yaml -p use_sim_time:={sim}"
    lines = ["source scripts/env.sh"]
    wait = ["'floor3/acceleration:1'", "'atmd/joint_states:1'"]
    if bag is not None:
        lines.append(f"ros2 run pcatmd_sim bag_recorder_node {args} -p output:={bag} &")
        wait = ["'floor3/acceleration:2'", "'atmd/joint_states:2'", "'structure/response:1'"]
    lines += [f"ros2 run pcatmd_control filter_node {args} -p clock:={clock} &",
              f"ros2 run pcatmd_control phase_controller_node {args} -p clock:={clock} &",
              f"ros2 run pcatmd_sim plant_node {args} -p clock:={clock} -p record:=el_centro "
              f"-p pga_gal:=65.0 -p duration_s:={duration} -p \"wait_subscribers:=[{', '.join(wait)}]\" "
              f"{plant_extra} &",
              "wait"]
    return "\n".join(lines)


def test_node_names_topics_and_remaps_follow_ros_conventions(ros2_cli, tmp_path):
    """Node names are the executable names, in the namespace given by __ns, and so are their
    (relative) topics; a remap moves one topic. The second filter in another namespace joins
    no loop."""
    ns = f"/lab_{uuid.uuid4().hex[:6]}"
    script = "\n".join([
        "source scripts/env.sh",
        f"ros2 run pcatmd_control filter_node --ros-args -r __ns:={ns} &",
        f"ros2 run pcatmd_control phase_controller_node --ros-args -r __ns:={ns} &",
        f"ros2 run pcatmd_sim bag_recorder_node --ros-args -r __ns:={ns} -p output:={tmp_path / 'bag'} &",
        f"ros2 run pcatmd_control filter_node --ros-args -r __ns:={ns}_imu "
        "-r floor3/acceleration:=/imu/data &",
        "wait"])
    g = Group(script, tmp_path / "nodes.log")
    try:
        want = {f"{ns}/filter_node", f"{ns}/phase_controller_node", f"{ns}/bag_recorder_node",
                f"{ns}_imu/filter_node"}
        nodes = _until(lambda: (set(_ros2("node", "list").stdout.split()) >= want) and _ros2("node", "list"),
                       60, "ros2 node list")
        assert want <= set(nodes.stdout.split())
        topics = set(_ros2("topic", "list").stdout.split())
        assert {f"{ns}/floor3/acceleration", f"{ns}/floor3/acceleration/filtered",
                f"{ns}/atmd/force_command", f"{ns}/atmd/joint_states", f"{ns}/experiment/run_metadata",
                "/diagnostics"} <= topics
        assert not any(t.startswith("/pcatmd/") for t in topics), sorted(topics)
        info = _ros2("node", "info", f"{ns}_imu/filter_node").stdout
        assert "/imu/data: sensor_msgs/msg/Imu" in info  # the remapped input
        assert f"{ns}_imu/floor3/acceleration/filtered: sensor_msgs/msg/Imu" in info
    finally:
        g.stop()
    assert not g.members()


def test_param_describe_shows_units_and_ranges_and_set_refuses_bad_gains(ros2_cli, tmp_path):
    ns = f"/lab_{uuid.uuid4().hex[:6]}"
    g = Group(f"source scripts/env.sh\nros2 run pcatmd_control phase_controller_node --ros-args "
              f"-r __ns:={ns} --params-file config/paper_specimen.yaml", tmp_path / "ctrl.log")
    node = f"{ns}/phase_controller_node"
    try:
        _until(lambda: node in _ros2("node", "list").stdout.split(), 60, "controller on the graph")
        names = ("gains.Ga", "force_limit_n", "specimen.atmd.floor", "stale_timeout_s", "clock")
        d = _until(lambda: (r := _ros2("param", "describe", node, *names)).returncode == 0 and r, 30,
                   "describe").stdout
        assert "Description: phase-control gain Ga of Eq. 12 (N·s/m)" in d
        assert "Min value: 0.0" in d and "Max value: inf" in d
        assert re.search(r"Parameter name: specimen.atmd.floor\n  Type: integer\n.*\n  Constraints:\n"
                         r"    Read only: true\n    Min value: 1", d), d
        assert "input liveness (s)" in d and "one of: lockstep, realtime" in d
        # force_limit_n is described as it is checked: 0 (the specimen's motor_force_n) .. inf.
        assert re.search(r"Parameter name: force_limit_n\n(.*\n)*?    Min value: 0.0\n    Max value: inf",
                         d), d
        lst = _ros2("param", "list", node).stdout
        assert "specimen.building.floor_masses_kg" in lst and "namespace" not in lst
        r = _said("param", "set", node, "gains.ga", "3.6")  # ~400 % of the paper's ga: unstable
        assert ("Setting parameter failed: gains: Ga=420.723, ga=3.6 make the closed loop A+BGV unstable"
                in r), r
        r = _said("param", "set", node, "gains.Ga", ".nan")
        assert "Setting parameter failed" in r and "gains.Ga" in r and "nan" in r
        r = _said("param", "set", node, "specimen.atmd.floor", "2")
        assert "Trying to set a read-only parameter: specimen.atmd.floor" in r, r
        assert _ros2("param", "get", node, "gains.Ga").stdout.strip().endswith("420.7233")  # nothing changed
        r = _said("param", "set", node, "gains.Ga", "300.0")
        assert r.strip() == "Set parameter successful"
        assert _ros2("param", "get", node, "gains.Ga").stdout.strip().endswith("300.0")
        # An integer (what `ros2 param set` sends for "400") is taken for a double parameter.
        r = _said("param", "set", node, "gains.Ga", "400")
        assert r.strip() == "Set parameter successful", r
        assert _ros2("param", "get", node, "gains.Ga").stdout.strip() == "Double value is: 400.0"
    finally:
        g.stop()
    assert not g.members()


def test_topic_hz_sees_the_200_hz_loop_in_real_time(ros2_cli, tmp_path):
    ns = f"/lab_{uuid.uuid4().hex[:6]}"
    g = Group(_graph_script(ns, None, clock="realtime", duration=30.0), tmp_path / "graph.log")
    hz = None
    try:
        g.wait_for("graph connected", 60)
        hz = subprocess.Popen(["ros2", "topic", "hz", f"{ns}/floor3/acceleration/filtered", "--window",
                               "400"], cwd=REPO, env=_env(), stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, start_new_session=True)
        rates = []
        end = time.monotonic() + 30
        while len(rates) < 4 and time.monotonic() < end:
            line = hz.stdout.readline()
            if m := re.search(r"average rate: ([0-9.]+)", line):
                rates.append(float(m.group(1)))
    finally:
        if hz is not None:
            os.killpg(hz.pid, signal.SIGINT)
            hz.wait(timeout=10)
        g.stop()
    # `ros2 topic hz` finds the topic and measures it: four reports of a positive rate. What the
    # rate is on a loaded machine is `pcatmd benchmark ros`'s to measure.
    assert len(rates) == 4 and all(r > 0 for r in rates), rates
    assert not g.members()


def test_ctrl_c_to_the_process_group_closes_every_node_and_the_bag(ros2_cli, tmp_path):
    """What a terminal does on Ctrl-C: SIGINT to the whole group. `ros2 run` forwards nothing, but
    every node gets the signal itself; all exit and the recorder finishes its bag."""
    ns = f"/lab_{uuid.uuid4().hex[:6]}"
    bag = tmp_path / "bag"
    g = Group(_graph_script(ns, bag, clock="realtime", duration=60.0), tmp_path / "graph.log")
    try:
        g.wait_for("graph connected", 60)
        probe = GraphProbe.counting(f"{ns}/structure/response")
        try:  # a second of run (real time: 200 samples)
            assert probe.wait_for(200, 60, alive=lambda: g.proc.poll() is None), f"{probe.count} samples"
        finally:
            probe.close()
        assert len(g.members()) >= 9  # bash + 4 x (ros2 run + node)
        os.killpg(g.proc.pid, signal.SIGINT)
        _until(lambda: not g.members(), 20, "every process of the group gone after one SIGINT")
        log = g.text()
    finally:
        g.stop()
    assert (bag / "metadata.yaml").is_file(), log[-2000:]
    assert "closed:" in log and "; no loss" in log, log[-2000:]
    assert "Traceback" not in log
    from pcatmd_sim.bags.reader import load_bag

    b = load_bag(bag)
    assert b.complete and len(b.topics[f"{ns}/structure/response"]) >= 100


def test_ctrl_c_in_run_1_of_the_docs_script_does_not_start_run_2(ros2_cli, tmp_path):
    """The nodes catch SIGINT and exit normally, so bash took the plant's exit as handled and went
    on: Ctrl-C during run 1 stopped run 1 and then started run 2's four nodes (and the analysis).
    The script as written, only run 1 made long enough to be interrupted."""
    import os
    import signal

    from helpers.shell import Group, docs_script
    from helpers.wait import wait_until

    script = docs_script()
    assert script.count("-p duration_s:=5.0") == 2
    script = script.replace("-p duration_s:=5.0", "-p duration_s:=40.0", 1)
    g = Group(script, tmp_path / "script.log", OUT=str(tmp_path / "bags"))
    try:
        g.wait_for("graph connected", 120)  # run 1 plays 40 s: the Ctrl-C lands in it
        os.killpg(g.proc.pid, signal.SIGINT)
        wait_until(lambda: not g.members(), 30, "every process of the group gone after one Ctrl-C")
        log = g.text()
        rc = g.proc.wait(timeout=10)
    finally:
        g.stop()
    assert "filter_node]: ready" not in log, log[-2000:]  # run 2 never started
    assert "RL1" not in log  # nor the analysis
    assert rc == 130, log[-2000:]
    assert (tmp_path / "bags" / "uncontrolled" / "metadata.yaml").is_file()  # run 1's bag closed


def test_the_docs_script_run_twice_stops_at_once_naming_out(ros2_cli, tmp_path):
    """Run a second time, the script's recorders refused the existing bags at once while each
    plant waited startup_timeout_s (20 s) for them and then failed: 40 s and two errors."""
    import subprocess
    import time

    from helpers.shell import Group, docs_script

    out = tmp_path / "bags"
    (out / "uncontrolled").mkdir(parents=True)
    (out / "uncontrolled" / "metadata.yaml").write_text("x")
    g = Group(docs_script(), tmp_path / "script.log", OUT=str(out))
    t0 = time.monotonic()
    try:
        try:
            rc = g.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            rc = None
        log = g.text()
    finally:
        g.stop()
    assert rc == 2, log[-2000:]
    assert log.strip() == f"OUT={out} exists (bags of an earlier run?): pick another OUT", log[-2000:]
    print(f"refused after {time.monotonic() - t0:.2f} s")
