"""One run per namespace and per /clock, even when two start together (run_claim).

The graph check alone missed a run started 0.3 s earlier (its nodes were not discovered yet):
both ran, and the second one's table showed the first one's samples. Pinned here: the claim is a
lock per ROS domain and namespace (and per domain's /clock in lock-step) that a second process
cannot take while the first holds it, released when the holder ends; and two `pcatmd
experiment` runs started 0.3 s apart in one pinned domain -- same namespace with different and
with the same --out, and different namespaces (a second /clock) -- end with exactly one run and
one refusal in one line, the run's bag holding its own samples only.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
import time
import uuid
from pathlib import Path

import pytest
from pcatmd_sim.experiment import run_claim
from pcatmd_sim.experiment.errors import ClockInUseError, NamespaceInUseError

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def lock_dir(tmp_path, monkeypatch):
    d = tmp_path / "claims"
    monkeypatch.setenv("PCATMD_LOCK_DIR", str(d))
    return d


HOLDER = textwrap.dedent("""
    import sys
    from pcatmd_sim.experiment.run_claim import claim_run
    claim = claim_run(sys.argv[1] or None, sys.argv[2])
    print("held", flush=True)
    sys.stdin.readline()  # hold it until the test closes stdin
""")


def _holder(ns: str | None, clock: str) -> subprocess.Popen:
    env = dict(os.environ)
    src = [str(REPO / s) for s in ("pcatmd_msgs_json", "pcatmd_control", "pcatmd_sim")]
    env["PYTHONPATH"] = os.pathsep.join([*src, *filter(None, [env.get("PYTHONPATH")])])
    p = subprocess.Popen([sys.executable, "-c", HOLDER, ns or "", clock], env=env, stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "held"
    return p


def _release(p: subprocess.Popen) -> None:
    p.stdin.close()
    p.wait(timeout=30)


def test_a_namespace_held_by_another_process_is_refused_in_one_line_naming_it(lock_dir):
    ns = f"/pcatmd_claim_{uuid.uuid4().hex[:6]}"
    other = _holder(ns, "realtime")
    try:
        with pytest.raises(NamespaceInUseError) as info:
            run_claim.claim_run(ns, "realtime")
        text = str(info.value)
        assert "\n" not in text
        assert text.startswith(f"namespace {ns} is in use by another run (pid {other.pid} ")
        assert text.endswith("stop them or pass --namespace")
        # Another namespace in the same domain, in real time (no /clock), is free.
        run_claim.claim_run(ns + "_b", "realtime").release()
    finally:
        _release(other)
    # The holder ended: the claim went with it.
    run_claim.claim_run(ns, "realtime").release()


def test_a_second_lockstep_run_in_the_domain_is_refused_whatever_its_namespace(lock_dir):
    other = _holder(f"/pcatmd_claim_{uuid.uuid4().hex[:6]}", "lockstep")
    try:
        with pytest.raises(ClockInUseError) as info:
            run_claim.claim_run(f"/pcatmd_claim_{uuid.uuid4().hex[:6]}", "lockstep")
        text = str(info.value)
        assert "\n" not in text and f"pid {other.pid}" in text
        assert text.startswith(f"/clock of ROS_DOMAIN_ID {run_claim.domain_id()} is already published by")
        with pytest.raises(ClockInUseError):
            run_claim.claim_run(None, "lockstep")  # a fresh namespace still shares /clock
        run_claim.claim_run(f"/pcatmd_claim_{uuid.uuid4().hex[:6]}", "realtime").release()
    finally:
        _release(other)


def test_another_domain_has_its_own_claims(lock_dir, monkeypatch):
    ns = f"/pcatmd_claim_{uuid.uuid4().hex[:6]}"
    other = _holder(ns, "lockstep")
    try:
        monkeypatch.setenv("ROS_DOMAIN_ID", str(run_claim.domain_id() + 1))
        run_claim.claim_run(ns, "lockstep").release()
    finally:
        _release(other)


def test_a_claim_is_reentrant_in_one_process_and_held_until_the_last_release(lock_dir):
    ns = f"/pcatmd_claim_{uuid.uuid4().hex[:6]}"
    outer = run_claim.claim_run(ns, "lockstep")  # the experiment command
    inner = run_claim.claim_run(ns, "lockstep")  # each of its runs
    inner.release()
    probe = subprocess.run([sys.executable, "-c", HOLDER, ns, "realtime"], env=dict(
        os.environ, PYTHONPATH=os.pathsep.join(str(REPO / s) for s in ("pcatmd_msgs_json", "pcatmd_control",
                                                                       "pcatmd_sim"))),
        input="", capture_output=True, text=True, timeout=60)
    assert probe.returncode != 0 and "is in use by another run" in probe.stderr
    outer.release()
    assert not run_claim._HELD


def test_a_claim_removes_its_lock_files_when_it_ends(lock_dir):
    """One lock file per namespace used would pile up: each is removed when its claim ends, in
    this process and in a holder process that lets go."""
    for _ in range(3):
        run_claim.claim_run(f"/pcatmd_claim_{uuid.uuid4().hex[:6]}", "lockstep").release()
    assert list(lock_dir.iterdir()) == []
    ns = f"/pcatmd_claim_{uuid.uuid4().hex[:6]}"
    other = _holder(ns, "lockstep")
    assert len(list(lock_dir.iterdir())) == 2  # its namespace and the domain's /clock
    _release(other)
    assert list(lock_dir.iterdir()) == []
    run_claim.claim_run(ns, "lockstep").release()  # free again


def test_leftover_lock_files_of_killed_holders_are_swept_and_live_claims_are_not(lock_dir):
    """A holder killed outright leaves its files (unlocked); the first claim of a later process
    removes them and only them: a file a live process holds stays through a sweep, and that
    claim still refuses a second one."""
    lock_dir.mkdir(parents=True)
    leftovers = [lock_dir / "domain7.ns.pcatmd_killed.lock", lock_dir / "domain7.clock.lock"]
    for f in leftovers:
        f.write_text("pid 999999 (pcatmd experiment)\n")
    live_ns = f"/pcatmd_claim_{uuid.uuid4().hex[:6]}"
    other = _holder(live_ns, "realtime")  # a fresh process: its first claim sweeps
    try:
        assert [f.exists() for f in leftovers] == [False, False]
        assert len(list(lock_dir.iterdir())) == 1  # the live holder's namespace file
        assert run_claim.sweep_leftovers() == 0
        with pytest.raises(NamespaceInUseError):
            run_claim.claim_run(live_ns, "realtime")
        leftovers[0].write_text("")
        assert run_claim.sweep_leftovers() == 1
    finally:
        _release(other)
    assert list(lock_dir.iterdir()) == []


def test_a_claimant_that_opened_a_lock_file_its_holder_then_removed_does_not_take_it(lock_dir):
    """Unlink while another is about to lock: a claimant that opened the file before the holder
    removed it gets the flock of a removed file, which claims nothing (:func:`_is_current`), and
    the next claim takes the file at the path; two claims never both hold."""
    import fcntl

    ns = f"/pcatmd_claim_{uuid.uuid4().hex[:6]}"
    first = run_claim.claim_run(ns, "realtime")
    path = next(lock_dir.iterdir())
    early = os.open(path, os.O_RDWR)  # opened while the first claim holds it
    try:
        first.release()  # removes the file, then lets go of its lock
        fcntl.flock(early, fcntl.LOCK_EX | fcntl.LOCK_NB)  # the removed file's lock is free...
        assert not run_claim._is_current(early, path)  # ...but it is no claim
        second = run_claim.claim_run(ns, "realtime")  # the file at the path is a new one
        assert run_claim._is_current(run_claim._HELD[path][0], path)
        held = _holder_probe(ns)
        assert held.returncode != 0 and "is in use by another run" in held.stderr
        second.release()
    finally:
        os.close(early)
    assert list(lock_dir.iterdir()) == []


def _holder_probe(ns: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", HOLDER, ns, "realtime"], env=dict(
        os.environ, PYTHONPATH=os.pathsep.join(str(REPO / s) for s in ("pcatmd_msgs_json", "pcatmd_control",
                                                                       "pcatmd_sim"))),
        input="", capture_output=True, text=True, timeout=60)


# --- two experiments started together ---------------------------------------------------------

def _experiment(ns: str, out: Path, env: dict[str, str]) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "pcatmd_sim.cli", "experiment", "--record", "el_centro", "--duration", "0.5",
           "--launch", "modules", "--namespace", ns, "--out", str(out)]
    return subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _two_together(tmp_path: Path, ns_a: str, ns_b: str, out_a: Path, out_b: Path):
    env = dict(os.environ)
    src = [str(REPO / s) for s in ("pcatmd_msgs_json", "pcatmd_control", "pcatmd_sim")]
    env["PYTHONPATH"] = os.pathsep.join([*src, *filter(None, [env.get("PYTHONPATH")])])
    env["PCATMD_LOCK_DIR"] = str(tmp_path / "claims")
    a = _experiment(ns_a, out_a, env)
    time.sleep(0.3)  # the scenario's 0.3 s between the two starts, not a synchronisation
    b = _experiment(ns_b, out_b, env)
    res = []
    for p in (a, b):
        out, err = p.communicate(timeout=600)
        res.append((p.returncode, out, err))
    return res


def _one_ran_one_refused(res, refusal: str):
    codes = sorted(r[0] for r in res)
    assert codes == [0, 2], [(r[0], r[2][-2000:]) for r in res]
    ran = next(r for r in res if r[0] == 0)
    refused = next(r for r in res if r[0] == 2)
    lines = [ln for ln in refused[2].splitlines() if ln.strip()]
    assert len(lines) == 1, lines
    assert lines[0].startswith("pcatmd experiment: error: ") and refusal in lines[0], lines
    # The run that ran played alone: no passive fallback (nobody else's commands), no duplicate
    # samples dropped from its bag (nobody else's samples), the table from its own bag.
    fallbacks = re.findall(r"passive-fallback samples (\d+)", ran[2])
    assert fallbacks == ["0", "0"] and "duplicate" not in ran[2].lower(), ran[2]
    return ran


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize("same_out", [False, True], ids=["different_out", "same_out"])
def test_two_experiments_started_together_in_one_namespace_one_runs_one_is_refused(tmp_path, same_out):
    from pcatmd_sim.bags.reader import load_bag

    ns = f"/pcatmd_race_{uuid.uuid4().hex[:6]}"
    out_a, out_b = tmp_path / "a", tmp_path / ("a" if same_out else "b")
    res = _two_together(tmp_path, ns, ns, out_a, out_b)
    _one_ran_one_refused(res, f"namespace {ns} is in use by another run")
    outs = [p for p in {out_a, out_b} if (p / "uncontrolled").is_dir()]
    assert len(outs) == 1  # the refused run made no bag, and left the other's alone
    for case in ("uncontrolled", "pca_atmd"):
        bag = load_bag(outs[0] / case)
        assert bag.complete, case
        responses = [t for n, t in bag.topics.items() if n.endswith("/structure/response")]
        assert [len(t) for t in responses] == [100], case  # 0.5 s at 200 Hz: its own samples, once each


@pytest.mark.ros
@pytest.mark.slow
def test_two_lockstep_experiments_in_other_namespaces_share_no_clock(tmp_path):
    ns_a, ns_b = (f"/pcatmd_race_{uuid.uuid4().hex[:6]}" for _ in range(2))
    res = _two_together(tmp_path, ns_a, ns_b, tmp_path / "a", tmp_path / "b")
    _one_ran_one_refused(res, "/clock of ROS_DOMAIN_ID")


# --- plants started by hand ----------------------------------------------------------------------

def _plant_params(tmp_path: Path, name: str, wait: bool) -> dict:
    """A lock-step plant of 200 samples: ``wait`` keeps it before sample 0 (a reader nobody
    starts), else it plays the uncontrolled case through and exits 0."""
    import numpy as np

    np.save(tmp_path / "rec.npy", 0.2 * np.sin(np.arange(200) * 0.05))
    params = {"clock": "lockstep", "case": "pca_atmd" if wait else "uncontrolled",
              "record_file": str(tmp_path / "rec.npy"), "result_file": str(tmp_path / f"{name}.npz"),
              "startup_timeout_s": 300.0}
    return {**params, "wait_subscribers": ["nobody/listens:1"]} if wait else params


def test_a_second_hand_started_lockstep_plant_in_the_domain_is_refused_in_one_line(
        ros2_cli, paper_config, tmp_path, lock_dir):
    """Two `ros2 run pcatmd_sim plant_node` in one domain, other namespaces, lock-step: the second
    is refused in one line naming the first and exits 2 before it publishes a sample; once the
    first is gone a plant runs again, and no lock file is left."""
    from helpers.wait import wait_until
    from pcatmd_sim.experiment.launcher import Launcher, NodeSpec, wait_for_exit

    def launcher(sub: str) -> Launcher:
        ns = f"/pcatmd_clk_{uuid.uuid4().hex[:6]}"
        return Launcher(paper_config, ns, "installed", tmp_path / sub, ros2_cli)

    first, second = launcher("a"), launcher("b")
    try:
        one = first.start(NodeSpec("pcatmd_sim", "plant_node", _plant_params(tmp_path, "a", wait=True)))
        # "ready": built, so it holds the domain's /clock
        wait_until(lambda: "ready" in first.log_tail("plant_node", 20), 120, "the first plant ready",
                   alive=[one])
        two = second.start(NodeSpec("pcatmd_sim", "plant_node", _plant_params(tmp_path, "b", wait=False)))
        assert wait_for_exit(two, 120) == 2, second.log_tail("plant_node", 20)
        lines = [ln for ln in second.log_tail("plant_node", 40).splitlines() if ln.strip()]
        refusal = [ln for ln in lines if "/clock of ROS_DOMAIN_ID" in ln]
        assert len(refusal) == 1 and refusal[0].startswith("error: "), lines
        assert "another lock-step plant (pid " in refusal[0] and "plant_node" in refusal[0], refusal
        assert "-p clock:=realtime" in refusal[0]
        assert not any("Traceback" in ln for ln in lines), lines
        assert not (tmp_path / "b.npz").exists()
        first.stop_all()
        again = second.start(NodeSpec("pcatmd_sim", "plant_node", _plant_params(tmp_path, "c", wait=False)))
        assert wait_for_exit(again, 180) == 0, second.log_tail("plant_node", 20)
    finally:
        first.stop_all()
        second.stop_all()
    assert list(lock_dir.iterdir()) == []


def test_a_lockstep_plant_that_sees_another_clock_publisher_on_the_graph_exits_2(paper_config, tmp_path,
                                                                                   lock_dir):
    """A ``/clock`` publisher this host's claim files cannot see (a plant on another host of a
    ``--network subnet`` graph; here a probe's publisher): the plant, waiting for its graph, says
    so in one error line and exits 2 instead of starting."""
    import rclpy
    from pcatmd_sim.experiment.launcher import Launcher, NodeSpec, wait_for_exit
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node(f"other_host_{uuid.uuid4().hex[:6]}", context=ctx)
    node.create_publisher(Clock, "/clock", QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                                                      reliability=ReliabilityPolicy.BEST_EFFORT))
    la = Launcher(paper_config, f"/pcatmd_clk_{uuid.uuid4().hex[:6]}", "modules", tmp_path / "a")
    try:
        plant = la.start(NodeSpec("pcatmd_sim", "plant_node", _plant_params(tmp_path, "a", wait=True)))
        assert wait_for_exit(plant, 180) == 2, la.log_tail("plant_node", 20)
        log = la.log_tail("plant_node", 40)
        assert log.count("/clock of ROS_DOMAIN_ID") == 1 and "other_host_" in log, log
    finally:
        la.stop_all()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert list(lock_dir.iterdir()) == []
