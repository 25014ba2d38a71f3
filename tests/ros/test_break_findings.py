"""Findings of the dev/break pass (a new user and a ROS 2 engineer against main), one test each:
every test here failed on the code before its fix."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import run_pcatmd as _run
from helpers.paths import REPO
from pcatmd_control.complete_model import PhaseGains
from pcatmd_control.errors import ConfigError
from pcatmd_control.specimen import gains_parameter_file_text, load_gains, load_specimen

PAPER = REPO / "config" / "paper_specimen.yaml"




# --- numbers as ROS 2 reads them ----------------------------------------------------------------
def test_exponent_without_a_dot_is_a_number_as_for_the_nodes(tmp_path):
    """rcl's parameter parser (strtod) reads ``3e-4`` and ``4e2`` as doubles, so the nodes run a
    config that has them; PyYAML's YAML 1.1 rules made them strings and the commands refused the
    same file ("expected a number, got a string '3e-4'")."""
    text = PAPER.read_text().replace("control_weight_R: 1.5e-4", "control_weight_R: 3e-4")
    text = text.replace("Ga: 420.7233", "Ga: 4e2")
    path = tmp_path / "exp.yaml"
    path.write_text(text)
    spec = load_specimen(path)
    assert spec.design.control_weight_R == pytest.approx(3e-4)
    assert load_gains(path) == PhaseGains(Ga=400.0, ga=0.9026)


def test_a_quoted_exponent_is_still_a_string(tmp_path):
    path = tmp_path / "quoted.yaml"
    path.write_text(PAPER.read_text().replace("Ga: 420.7233", 'Ga: "4e2"'))
    with pytest.raises(ConfigError, match="gains.Ga: expected a number, got a string '4e2'"):
        load_gains(path)


def test_a_gains_file_with_tiny_or_huge_gains_reads_back(tmp_path):
    """``gains_parameter_file_text`` writes ``repr(float)``, which is ``5e-05`` / ``1e+16``: those
    did not read back as numbers."""
    for gains in (PhaseGains(Ga=1e16, ga=5e-05), PhaseGains(Ga=2.5e-7, ga=3e+20)):
        path = tmp_path / "gains.yaml"
        path.write_text(gains_parameter_file_text(gains, "test"))
        assert load_gains(path) == gains


# --- a hand-started plant's run metadata ---------------------------------------------------------
def test_a_hand_started_plant_records_the_record_length_and_what_it_ran(paper_config, specimen, tmp_path):
    """docs/nodes.md's ``ros2 run`` script plays 5 s of El Centro; the plant's own metadata said
    the record was 5 s long (the cut length), so ``pcatmd analyze`` did not warn that the run is
    not comparable with Table 5, and it left out friction, the encoder and the specimen limits."""
    import uuid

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


# --- /diagnostics while an input stays silent ----------------------------------------------------
def test_stale_status_keeps_the_silence_current_on_every_beat(paper_config, tmp_path):
    """A node whose input stopped said "nothing on ... for 0.26 s" on every 1 Hz beat afterwards,
    however long the silence had lasted."""
    import time
    import uuid

    from diagnostic_msgs.msg import DiagnosticStatus
    from pcatmd_sim.experiment.launcher import Launcher, NodeSpec
    from test_node_conventions import _Probe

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


# --- the design cache ---------------------------------------------------------------------------
def _cached_entry(tmp_path, monkeypatch, specimen):
    import json

    from pcatmd_sim.plant.run_inputs import resolve_gains

    monkeypatch.setenv("PCATMD_CACHE_DIR", str(tmp_path / "cache"))
    designed, _ = resolve_gains(specimen, "designed")
    (entry,) = (tmp_path / "cache").rglob("phase_gains-*.json")
    return designed, entry, json.loads(entry.read_text())


def test_a_cache_entry_with_unstable_gains_is_designed_afresh(tmp_path, monkeypatch, specimen, capsys):
    """A cache file holding gains that make the loop unstable (another code's, hand-edited) stopped
    every later `simulate` with "gains ... make the sampled-data loop unstable" -- blaming the
    gains, not the cache -- and was never replaced."""
    import json

    from pcatmd_sim.plant.run_inputs import resolve_gains

    designed, entry, doc = _cached_entry(tmp_path, monkeypatch, specimen)
    doc["value"] = [{"Ga": 1e6, "ga": 50.0}]
    entry.write_text(json.dumps(doc))
    capsys.readouterr()
    gains, source = resolve_gains(specimen, "designed")
    assert gains == designed and "read from the design cache" not in source
    err = capsys.readouterr().err
    assert f"ignoring the unreadable design cache file {entry}" in err and "unstable" in err
    assert json.loads(entry.read_text())["value"] == [{"Ga": g.Ga, "ga": g.ga} for g in designed]
    assert "read from the design cache" in resolve_gains(specimen, "designed")[1]


def test_a_cache_file_of_nested_brackets_is_not_a_traceback(tmp_path, monkeypatch, specimen, capsys):
    from pcatmd_sim.plant.run_inputs import resolve_gains

    designed, entry, _ = _cached_entry(tmp_path, monkeypatch, specimen)
    entry.write_text("[" * 100_000)
    capsys.readouterr()
    assert resolve_gains(specimen, "designed")[0] == designed  # RecursionError escaped before
    assert "ignoring the unreadable design cache file" in capsys.readouterr().err


# --- options checked before a node starts ------------------------------------------------------
@pytest.mark.parametrize("command", ["simulate", "experiment"])
def test_noise_std_beyond_the_plant_nodes_range_is_refused_before_any_node(command, monkeypatch):
    """`experiment --noise-std 1e300` passed the option check, started the graph and ended in the
    plant node's own refusal ("noise_std: 1e+300 is outside [0, 100]") with the ros2run noise."""
    import pcatmd_sim.cli.experiment as exp
    from pcatmd_sim.nodes.plant_node import PARAMS

    def no_graph(spec):
        raise AssertionError(f"a node was started: {spec}")

    monkeypatch.setattr(exp, "run_one", no_graph)
    high = next(s for s in PARAMS if s.name == "noise_std").high
    extra = "--no-plots" if command == "simulate" else "--no-friction"
    rc, _, err = _run(command, "--record", "el_centro", "--noise-std", "1e300", extra)
    assert rc == 2, err
    assert err.strip() == f"pcatmd {command}: error: --noise-std: must be in [0, {high:g}] m/s², got 1e+300"


# --- analyze: a bag of a run stopped before its first sample ------------------------------------
def test_a_bag_with_an_empty_response_topic_is_not_called_foreign(tmp_path):
    """Ctrl-C of docs/nodes.md's script before run 2's first sample left a bag with the topic
    but no message; analyze said "not a pcatmd experiment bag (no */structure/response messages;
    topics: ..., /pcatmd/structure/response)" -- the topic it said was missing, in the list."""
    from pcatmd_sim.bags.analysis import BagError, load_run
    from pcatmd_sim.bags.synth import string_message
    from pcatmd_sim.bags.writer import BagWriter

    bag = tmp_path / "pca_atmd"
    with BagWriter(bag) as w:
        w.add_topic("/pcatmd/structure/response", "sensor_msgs/msg/JointState")
        w.add_topic("/pcatmd/experiment/events", "std_msgs/msg/String")
        w.write("/pcatmd/experiment/events", 1, string_message('{"event": "recorder_started"}'))
    with pytest.raises(BagError) as err:
        load_run(bag)
    msg = str(err.value)
    assert "not a pcatmd experiment bag" not in msg
    assert msg == (f"{bag}: /pcatmd/structure/response holds no sample: the run recorded nothing to "
                   "analyse (stopped before the plant's first sample?)")


# --- docs/nodes.md's script and Ctrl-C ---------------------------------------------------------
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


# --- analyze --csv says what the table says -----------------------------------------------------
def test_analyze_csv_gives_the_tables_warnings_on_stderr(specimen, tmp_path, capsys):
    """`analyze --csv` printed the numbers of a 10 s run of a 53.7 s record with a stroke beyond
    the specimen's 21.85 cm and said nothing (the text table warns about both)."""
    from pcatmd_control.complete_model import PAPER_GAINS
    from pcatmd_sim.bags.synth import write_response_bag
    from pcatmd_sim.ground_motions.library import load_record
    from pcatmd_sim.plant.offline import simulate_all

    from pcatmd_msgs_json import run_metadata
    from pcatmd_sim import cli

    gm = load_record("el_centro", 300.0, specimen.dt)
    n = 2000
    res = simulate_all(specimen, gm.accel[:n], PAPER_GAINS, None, None, cases=("uncontrolled", "pca_atmd"))
    for case in ("uncontrolled", "pca_atmd"):
        md = run_metadata(
            run_id=case, specimen_name=specimen.name, specimen_parameters={}, record_key="el_centro",
            substitute_for=None, provenance=None, pga_gal=300.0, case=case,
            gains=None if case == "uncontrolled" else {"Ga": PAPER_GAINS.Ga, "ga": PAPER_GAINS.ga},
            filter_sos=None, clock="lockstep", actuator="force", noise=None, dt_s=specimen.dt,
            duration_s=gm.accel.size * specimen.dt, played_duration_s=n * specimen.dt,
            experiment_id="x", specimen_limits=specimen.limits.as_dict())
        write_response_bag(tmp_path / case, res[case], md)
    assert cli.main(["analyze", str(tmp_path), "--csv"]) == 4  # a run beyond the stroke limit failed
    out, err = capsys.readouterr()
    assert out.startswith("record,pga_gal,") and "warning" not in out
    warnings = [ln for ln in err.splitlines() if ln.startswith("pcatmd analyze: warning (el_centro): ")]
    assert any("played 10.000 s of the record's 53.72 s" in w for w in warnings), (out, err)
    assert any("exceeds the specimen's stroke limit 21.85 cm" in w for w in warnings), err


# --- analyze: a closed bag whose metadata.yaml is damaged ----------------------------------------
@pytest.mark.parametrize("content", [b"", b"\xff\xfe", b"garbage: [", b"- 1\n"])
def test_a_damaged_metadata_yaml_is_named_not_called_an_unclosed_bag(specimen, tmp_path, content):
    """An empty, binary or broken metadata.yaml beside a complete storage file was reported as
    "bag was not closed cleanly; data after t=... may be missing" -- the bag had been closed."""
    from pcatmd_control.complete_model import PAPER_GAINS
    from pcatmd_sim.bags.analysis import load_run
    from pcatmd_sim.bags.synth import write_response_bag
    from pcatmd_sim.plant.offline import simulate

    from pcatmd_msgs_json import run_metadata

    res = simulate(specimen, np.sin(np.arange(400) * 0.05), "uncontrolled", PAPER_GAINS)
    md = run_metadata(run_id="u", specimen_name=specimen.name, specimen_parameters={}, record_key="r",
                      substitute_for=None, provenance=None, pga_gal=10.0, case="uncontrolled", gains=None,
                      filter_sos=None, clock="lockstep", actuator="force", noise=None, dt_s=specimen.dt)
    bag = write_response_bag(tmp_path / "unc", res, md)
    (bag / "metadata.yaml").write_bytes(content)
    run = load_run(bag)
    assert len(run.response.roof_abs_accel) == 400
    assert not any("not closed cleanly" in w for w in run.warnings), run.warnings
    assert any(w.startswith("the bag's metadata.yaml does not read (") for w in run.warnings), run.warnings


# --- experiment: config keys every node would refuse --------------------------------------------
def test_a_config_key_a_node_would_refuse_stops_experiment_before_the_graph(tmp_path, monkeypatch):
    """The config goes to every node as --params-file; a typo such as ``stale_timout_s`` next to
    ``gains:`` let `experiment` start the graph and end in the plant's refusal."""
    import pcatmd_sim.cli.experiment as exp

    class StartedError(Exception):
        pass

    def stand_in(spec):
        raise StartedError

    monkeypatch.setattr(exp, "run_one", stand_in)
    typo = tmp_path / "typo.yaml"
    typo.write_text(PAPER.read_text().replace("    gains:", "    stale_timout_s: 0.3\n    gains:", 1))
    rc, _, err = _run("experiment", "--record", "el_centro", "--config", str(typo),
                      "--out", str(tmp_path / "o"))
    assert rc == 2 and err.count("\n") == 1, err
    assert err.startswith(f"pcatmd experiment: error: {typo}: stale_timout_s: not a parameter of "
                          "plant_node, bag_recorder_node, filter_node, phase_controller_node (did you mean "
                          "'stale_timeout_s'?)"), err
    ok = tmp_path / "ok.yaml"  # keys every node declares pass
    ok.write_text(PAPER.read_text().replace("    gains:", "    executor: single\n    use_sim_time: true\n"
                                            "    gains:", 1))
    with pytest.raises(StartedError):
        _run("experiment", "--record", "el_centro", "--config", str(ok), "--out", str(tmp_path / "o2"))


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


# --- analyze: a PCA-ATMD run that was partly passive -------------------------------------------
def test_passive_fallback_and_deadline_misses_are_warned(specimen, tmp_path):
    """`pcatmd faults`' loop run: the plant ran 4976 of its 7200 samples as the passive TMD (the
    controller or filter killed) and the analysis of its bag gave the PCA-ATMD row without a word."""
    from pcatmd_control.complete_model import PAPER_GAINS
    from pcatmd_sim.bags.analysis import load_run
    from pcatmd_sim.bags.synth import write_response_bag
    from pcatmd_sim.plant.offline import simulate

    from pcatmd_msgs_json import run_metadata

    res = simulate(specimen, np.sin(np.arange(400) * 0.05), "pca_atmd", PAPER_GAINS)
    md = run_metadata(run_id="p", specimen_name=specimen.name, specimen_parameters={}, record_key="r",
                      substitute_for=None, provenance=None, pga_gal=10.0, case="pca_atmd",
                      gains={"Ga": PAPER_GAINS.Ga, "ga": PAPER_GAINS.ga}, filter_sos=None,
                      clock="realtime", actuator="force", noise=None, dt_s=specimen.dt)
    bag = write_response_bag(tmp_path / "p", res, md, run_finished_details={
        "samples": 400, "passive_fallback_samples": 250, "fallback_events": 2, "deadline_misses": 7})
    warnings = load_run(bag).warnings
    assert ("the plant ran 250 of 400 samples as the passive TMD (no command within command_timeout_s; "
            "2 fallback events): these figures include them") in warnings
    assert "7 real-time deadline misses (the previous command was held for those samples)" in warnings
    clean = write_response_bag(tmp_path / "q", res, dict(md, run_id="q"), run_finished_details={
        "samples": 400, "passive_fallback_samples": 0, "fallback_events": 0, "deadline_misses": 0})
    assert not any("passive TMD" in w or "deadline" in w for w in load_run(clean).warnings)
