"""The gains in a bag are the gains that ran: the phase controller publishes every gain set it
computes with (``atmd/applied_gains``, transient-local, with the stamp of the first sample it
answered with them), the recorder records it, and ``pcatmd analyze`` reports what ran and says
when the gains changed mid-run. Real nodes, a real bag, a real ``ros2 param set``."""

from __future__ import annotations

import math
import uuid

import numpy as np
import pytest
from helpers.paths import sources_first_on_pythonpath
from helpers.shell import ros2_param

sources_first_on_pythonpath()

from pcatmd_control.model.complete_model import PAPER_GAINS  # noqa: E402

from pcatmd_msgs_json import SchemaError, applied_gains, decode  # noqa: E402

NEW_GA = 300.0  # N·s/m: stable with the paper's ga (the controller refuses unstable sets)


def test_applied_gains_payload_round_trips_and_refuses_a_bad_one():
    text = applied_gains("/pcatmd/phase_controller_node", 420.7, 0.9, float("inf"), 5_000_000, "start", 0)
    g = decode(text, "applied_gains")
    assert (g["Ga"], g["ga"], g["force_limit_n"], g["from_stamp_ns"]) == (420.7, 0.9, None, 5_000_000)
    with pytest.raises(SchemaError, match="applied_gains.reason"):
        applied_gains("/n", 1.0, 1.0, 10.0, 0, "guessed")


def test_a_ros2_param_set_during_a_run_is_in_the_bag_and_analyze_reports_it(ros2_cli, paper_config,
                                                                          specimen, tmp_path):
    """Real time (the run lasts 20 s of wall time, so the CLI's start-up lands inside it): after
    200 commands `ros2 param set .../phase_controller_node gains.Ga 300.0`. The bag's
    applied gains are the paper's from the first sample and 300 from the sample the controller
    first answered with them -- every recorded command before that sample is the paper law's,
    every one from it on the new law's (recomputed from the recorded inputs of its stamp) -- and
    analyze says the gains changed and reports what ran."""
    from pcatmd_sim.bags.analysis import load_run
    from pcatmd_sim.bags.reader import decode_imu, decode_joint_state, load_bag
    from pcatmd_sim.cli.analyze import report
    from pcatmd_sim.experiment.launcher import GraphRun
    from pcatmd_sim.experiment.probe import GraphProbe
    from pcatmd_sim.ground_motions import load_record

    # 20 s of wall time: room for the CLI's start-up and a repeat of its 5 s service wait under load.
    record = np.resize(load_record("el_centro", pga_gal=65, dt=specimen.dt).accel, 4000)
    ns = f"/pcatmd_gains_{uuid.uuid4().hex[:8]}"
    bag = tmp_path / "bags" / "pca_atmd"
    run = GraphRun(params_file=paper_config, ground_accel=record, case="pca_atmd", clock="realtime",
                   gains=(PAPER_GAINS.Ga, PAPER_GAINS.ga), bag=bag, namespace=ns, mode="modules",
                   run_dir=tmp_path / "run",
                   # Which gains computed each command is under test: the deadline guard, which
                   # rightly goes passive on a loaded computer (tests/ros/test_interlock_faults.py),
                   # would zero commands here, and the 200 N clamp would bend them.
                   controller_params={"interlock": False, "force_limit_n": math.inf})
    probe = GraphProbe.counting(f"{ns}/atmd/force_command")
    ok = False
    try:
        run.start()
        assert probe.wait_for(200, 60, lambda: run.plant is not None and run.plant.poll() is None), \
            f"200 commands (logs in {run.run_dir})"
        r = ros2_param(ros2_cli, "set", f"{ns}/phase_controller_node", "gains.Ga", str(NEW_GA),
                       alive=lambda: run.plant is not None and run.plant.poll() is None)
        assert r.returncode == 0 and "Set parameter successful" in r.stdout, r.stdout + r.stderr
        assert run.plant is not None and run.plant.poll() is None, "the run ended before the set took effect"
        run.wait()
        run.finish()
        ok = True
    finally:
        probe.close()
        run.close(ok)
    rd = load_run(bag)
    sets = rd.applied_gains
    assert [(g["Ga"], g["ga"], g["reason"]) for g in sets] == [
        (PAPER_GAINS.Ga, PAPER_GAINS.ga, "start"), (NEW_GA, PAPER_GAINS.ga, "parameter_set")], sets
    first, second = sets
    n = len(rd.response.t)
    # The set after 200 counted commands: from a sample past them, inside the run.
    assert 200 <= second["from_k"] < n, (second, n)
    # The change took effect at from_k exactly: recompute each recorded command from the recorded
    # inputs of its stamp (u = Ga·(v_rel + ga·y_f), Eq. 12; no force limit).
    b = load_bag(bag)
    cmd = decode_joint_state(b.topics[f"{ns}/atmd/force_command"])
    vel = decode_joint_state(b.topics[f"{ns}/atmd/joint_states"])
    yf = decode_imu(b.topics[f"{ns}/floor3/acceleration/filtered"])
    v_at = dict(zip(vel["stamp_ns"].tolist(), vel["velocity"][:, 0], strict=True))
    y_at = dict(zip(yf["stamp_ns"].tolist(), yf["linear_acceleration"][:, 0], strict=True))
    k_of = np.round((cmd["stamp_ns"] - rd.t0_ns) * 1e-9 / rd.dt).astype(int)
    # The first set is stamped with the first sample the controller answered: the bag's first
    # command (however many samples a loaded start-up left unanswered before it).
    assert first["from_k"] == int(k_of.min()), (first, k_of[:5])
    checked = {"before": 0, "after": 0}
    for s, k, u in zip(cmd["stamp_ns"].tolist(), k_of, cmd["effort"][:, 0], strict=True):
        if s not in v_at or s not in y_at:
            continue
        Ga = PAPER_GAINS.Ga if k < second["from_k"] else NEW_GA
        assert u == pytest.approx(Ga * (v_at[s] + PAPER_GAINS.ga * y_at[s]), rel=1e-9, abs=1e-9), (k, second)
        checked["before" if k < second["from_k"] else "after"] += 1
    assert checked["before"] >= 150 and checked["after"] >= 150, checked
    line = next(w for w in rd.warnings if w.startswith("the controller's gains changed during the run"))
    want = f"Ga={NEW_GA:g} N·s/m, ga={PAPER_GAINS.ga:.6g} s from t = {second['from_t_s']:.3f} s "
    want += "(parameter set)"
    assert want in line, line
    # analyze: the text says it in one line; --json reports every set that ran.
    from io import StringIO

    from pcatmd_sim.bags.synth import write_response_bag
    from pcatmd_sim.plant import offline

    md = dict(rd.metadata, case="uncontrolled", gains=None, run_id="unc-" + rd.metadata["run_id"])
    unc = offline.simulate(specimen, record[:n], "uncontrolled")
    write_response_bag(tmp_path / "bags" / "uncontrolled", unc, md, namespace=ns)
    out = StringIO()
    report([tmp_path / "bags"], fmt="text", stream=out, err_stream=StringIO(), pair_by_record=True)
    said = [x for x in out.getvalue().splitlines() if "gains changed during the run" in x]
    assert len(said) == 1 and "(parameter set)" in said[0], out.getvalue()
    out = StringIO()
    report([tmp_path / "bags"], fmt="json", stream=out, err_stream=StringIO(), pair_by_record=True)
    import json

    (obj,) = json.loads(out.getvalue())
    assert obj["gains"]["Ga"] == PAPER_GAINS.Ga and "changed during the run" in obj["gains"]["source"]
    assert [g["Ga"] for g in obj["gains_applied"]] == [PAPER_GAINS.Ga, NEW_GA]
    assert obj["gains_applied"][1]["from_k"] == second["from_k"]


def test_gains_lines_say_a_change_and_gains_other_than_the_run_metadatas():
    from pcatmd_sim.bags.analysis import gains_lines

    md = {"gains": {"Ga": 420.7, "ga": 0.9}}
    one = {"Ga": 420.7, "ga": 0.9, "force_limit_n": None, "from_t_s": 0.0, "from_k": 0, "reason": "start",
           "topic": "/pcatmd/atmd/applied_gains"}
    assert gains_lines([one], md) == []  # what ran is what the metadata says: nothing to say
    other = dict(one, Ga=300.0)
    (line,) = gains_lines([other], md)
    assert line == ("the controller ran Ga=300 N·s/m, ga=0.9 s (/pcatmd/atmd/applied_gains), not the run "
                    "metadata's Ga=420.7 N·s/m, ga=0.9 s: these figures are of the gains that ran")
    (line,) = gains_lines([one, dict(other, from_t_s=1.25, from_k=250, reason="parameter_set")], md)
    assert "Ga=420.7 N·s/m, ga=0.9 s from t = 0.000 s; Ga=300 N·s/m, ga=0.9 s from t = 1.250 s " \
           "(parameter set)" in line
    # A force limit set alone is a new set too, and the line says what changed.
    (line,) = gains_lines([one, dict(one, force_limit_n=500.0, from_t_s=2.0, reason="parameter_set")], md)
    assert "ga=0.9 s from t = 0.000 s; Ga=420.7 N·s/m, ga=0.9 s, |u| <= 500 N from t = 2.000 s" in line
