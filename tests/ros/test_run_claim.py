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
