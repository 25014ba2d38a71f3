"""Findings of the third dev/break pass (a researcher on the tall building, a ROS 2 engineer on the
several-ATMD node sets, the new tooling), one test each: every test here failed on the code before
its fix."""

from __future__ import annotations

import re
import uuid
from pathlib import Path

import numpy as np
import pytest
from conftest import run_pcatmd as _run
from helpers.paths import REPO

TALL1 = REPO / "config" / "sadek_10storey.yaml"
TALL2 = REPO / "config" / "sadek_10storey_2atmd.yaml"
TALL3 = REPO / "config" / "sadek_10storey_3atmd.yaml"




def _controller(*ros_args: str):
    """A phase_controller_node built in this process from ``--ros-args ros_args`` (real rclpy),
    and its context; the caller destroys both."""
    import rclpy
    from pcatmd_control.nodes.phase_controller_node import PhaseControllerNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=["test", "--ros-args", "-r", f"__ns:=/pcatmd_brk_{uuid.uuid4().hex[:8]}",
                                  *ros_args])
    return PhaseControllerNode(context=ctx), ctx


# --- hand-started node sets of a tall building ------------------------------------------------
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
    from pcatmd_control.nodes.common import PcatmdNode

    assert PcatmdNode.gains_origin({"specimen.name": "x"}) == ""
    assert PcatmdNode.gains_origin({"gains.Ga": 1.0, "gains.ga": 2.0}) == "given (gains.Ga, gains.ga)"
    own = {"atmd": "floor9", "gains.floor9.Ga": 1.0, "gains.floor9.ga": 2.0}
    assert PcatmdNode.gains_origin(own) == "the config's gains.floor9 block"


# --- experiment --kill-controller -------------------------------------------------------------
@pytest.mark.parametrize("when", ["60", "53.72", "1e9"])
def test_a_kill_time_past_the_end_is_refused_before_any_run(tmp_path, when):
    """El Centro plays 53.72 s: ``floor9@60`` ran the uncontrolled and the pca_atmd runs (about 2
    min) and then failed with "floor9's controller answered 10744 samples, not 12000 (node logs
    kept in /tmp/...)". Now one line before anything starts, and no bag directory."""
    out = tmp_path / "bags"
    rc, _, err = _run("experiment", "--config", str(TALL2), "--record", "el_centro", "--out", str(out),
                      "--kill-controller", f"floor9@{when}")
    assert rc == 2
    assert "--kill-controller:" in err and "53.720 s the run plays" in err and "10744 samples" in err
    assert "uncontrolled:" not in err and not out.exists()
    assert len(err.strip().splitlines()) == 1


def test_a_kill_time_past_a_duration_is_refused_before_any_run(tmp_path):
    rc, _, err = _run("experiment", "--config", str(TALL2), "--record", "el_centro", "--duration", "5",
                      "--out", str(tmp_path / "b"), "--kill-controller", "floor9@6")
    assert rc == 2 and "--kill-controller: 6 s is not within the --duration 5 s" in err


# --- analyze: a bag with gaps is not a shorter run --------------------------------------------
def _pair(specimen, tmp_path, n: int = 2000):
    """An uncontrolled + pca_atmd pair of bags of the first ``n`` samples of El Centro (the whole
    record as far as the metadata say), loaded."""
    from pcatmd_control.complete_model import PAPER_GAINS
    from pcatmd_sim.bags.analysis import load_run
    from pcatmd_sim.bags.synth import write_response_bag
    from pcatmd_sim.ground_motions.library import load_record
    from pcatmd_sim.plant.offline import simulate_all

    from pcatmd_msgs_json import run_metadata

    gm = load_record("el_centro", 65.0, specimen.dt)
    res = simulate_all(specimen, gm.accel[:n], PAPER_GAINS, None, None, cases=("uncontrolled", "pca_atmd"))
    runs = []
    for case in ("uncontrolled", "pca_atmd"):
        md = run_metadata(
            run_id=case, specimen_name=specimen.name, specimen_parameters={}, record_key="el_centro",
            substitute_for=None, provenance=None, pga_gal=65.0, case=case,
            gains=None if case == "uncontrolled" else {"Ga": PAPER_GAINS.Ga, "ga": PAPER_GAINS.ga},
            filter_sos=None, clock="lockstep", actuator="force", noise=None, dt_s=specimen.dt,
            duration_s=n * specimen.dt, played_duration_s=n * specimen.dt, experiment_id="x",
            specimen_limits=specimen.limits.as_dict())
        runs.append(load_run(write_response_bag(tmp_path / case, res[case], md)))
    return runs


def test_gaps_in_a_bag_are_not_called_a_shorter_run(specimen, tmp_path):
    """The README's first command on a loaded machine: the recorder missed 148 samples in the
    middle of the pca_atmd run, and the table also said "played 52.980 s of the record's 53.72 s:
    peaks and RL cover only that part" of a run that played every sample."""
    import dataclasses

    from pcatmd_sim.bags.analysis import _select, evaluate

    unc, full = _pair(specimen, tmp_path)
    keep = np.r_[0:1000, 1148:2000]  # 148 samples lost in the middle
    pca = dataclasses.replace(full, k=full.k[keep], response=_select(full.response, keep))
    (ev,), problems = evaluate([unc, pca])
    assert not problems
    assert ev.assessment.played_s == pytest.approx(2000 * specimen.dt)
    assert not any(w.startswith("played ") for w in ev.assessment.warnings), ev.assessment.warnings
    assert any("compared over the 1852 of 2000 samples" in w for w in ev.warnings), ev.warnings
    # A bag whose end is missing still covers only that part.
    head = np.arange(1500)
    cut = dataclasses.replace(full, k=full.k[head], response=_select(full.response, head))
    (ev2,), _ = evaluate([unc, cut])
    assert any(w.startswith("played 7.500 s of the record's 10.00 s") for w in ev2.assessment.warnings)


def _multi_bag(path: Path, missing: dict[str, int], n: int = 200) -> Path:
    """A pca_atmd bag of a 2-ATMD run (floors 10 and 9, namespaces atmd_<name>) in the layout the
    plant and recorder give it; ATMD ``name``'s first ``missing[name]`` commands are not in it."""
    from pcatmd_sim.bags.synth import joint_state_messages, string_message
    from pcatmd_sim.bags.writer import METADATA_KEY, BagWriter

    from pcatmd_msgs_json import encode, run_metadata

    atmds = [{"name": f"floor{j}", "floor": j, "namespace": f"/pcatmd/atmd_floor{j}", "gains": None,
              "filter": None} for j in (10, 9)]
    md = run_metadata(run_id="p", specimen_name="tall", specimen_parameters={}, record_key="r",
                      substitute_for=None, provenance=None, pga_gal=10.0, case="pca_atmd", gains=None,
                      filter_sos=None, clock="lockstep", actuator="force", noise=None, dt_s=0.005,
                      atmds=atmds)
    stamps = np.arange(n, dtype=np.int64) * 5_000_000
    names = [f"floor{i}" for i in range(1, 11)] + ["atmd10", "atmd9"]
    rng = np.random.default_rng(0)
    vals = rng.normal(size=(n, 12))
    bag = BagWriter(path).open()
    bag.set_custom_data(METADATA_KEY, encode(md))
    topics = {"/pcatmd/structure/response": joint_state_messages(stamps, names, vals, vals, vals)}
    for a in atmds:
        skip = missing.get(a["name"], 0)
        topics[f"{a['namespace']}/atmd/force_command"] = joint_state_messages(
            stamps[skip:], [f"atmd{a['floor']}"], None, None, vals[skip:, :1])
    bag.add_topic("/pcatmd/experiment/events", "std_msgs/msg/String")
    for name in topics:
        bag.add_topic(name, "sensor_msgs/msg/JointState")
    bag.write("/pcatmd/experiment/events", 1, string_message(encode(md)))
    for name, msgs in topics.items():
        offset = n - len(msgs)
        for i, m in enumerate(msgs):
            bag.write(name, 10 + int(stamps[offset + i]), m)
    bag.close()
    return path


def test_a_missing_command_of_one_atmd_is_warned_once(tmp_path):
    """`experiment --kill-controller floor10@5` printed "…/atmd_floor10/atmd/force_command: no
    command for 9745 of 10744 samples (taken as 0 N)" twice: the one-ATMD reading of the bag found
    the first ATMD's command topic by its suffix and warned too."""
    from pcatmd_sim.bags.analysis import load_run

    warnings = load_run(_multi_bag(tmp_path / "p", {"floor10": 30})).warnings
    lines = [w for w in warnings if "no command for" in w]
    assert lines == ["/pcatmd/atmd_floor10/atmd/force_command: no command for 30 of 200 samples "
                     "(taken as 0 N)"]


# --- simulate / analyze with several ATMDs: what each force is ----------------------------------
def test_the_multi_table_says_its_force_is_the_command_and_gives_the_motor_force():
    """The several-ATMD table had a column "force kN" (and "peak force kN" per ATMD): the
    commanded u, 0.00 for the passive TMDs whose motors carry 5 kN; the one-ATMD table says
    "u cmd" and "motor". Now "u cmd" and every ATMD's peak motor force."""
    rc, out, _ = _run("simulate", "--config", str(TALL2), "--record", "el_centro", "--no-noise")
    assert rc == 0
    lines = out.splitlines()
    head = next(ln for ln in lines if ln.startswith("record ") and "roof pk" in ln)
    assert head.split()[-2:] == ["cmd", "drift"] and "u cmd" in head and " force " not in head
    assert "per ATMD (peak stroke cm / peak u cmd kN / RMS u cmd kN / peak motor force kN)" in out
    passive = next(ln for ln in lines if ln.split()[:2] == ["el_centro", "passive"] and "floor10:" in ln)
    motor = float(passive.split("floor10:")[1].split(";")[0].split("/")[3])
    assert motor > 1.0  # kN: the passive ATMD's virtual spring and damper


# --- the paper's Table 5 beside another building ------------------------------------------------
def test_the_paper_columns_are_not_shown_beside_another_specimen():
    """`simulate --config config/sadek_10storey.yaml` printed the 10-storey building's roof figures
    "| paper Table 5 (experiment)" 3.770 1.262 10.07 66.5 80.1 -- the 3-storey specimen's."""
    import json

    rc, out, _ = _run("simulate", "--config", str(TALL1), "--record", "el_centro", "--no-noise")
    assert rc == 0
    row = next(ln for ln in out.splitlines() if ln.startswith("el_centro "))
    assert "3.770" not in row and "80.1" not in row and row.rstrip().endswith("—")
    assert "not this one" in out.splitlines()[0]
    rc, out, _ = _run("simulate", "--config", str(TALL1), "--record", "el_centro", "--no-noise", "--json")
    assert json.loads(out)[0]["paper_table5"] is None
    rc, out, _ = _run("simulate", "--record", "el_centro", "--no-noise", "--json")
    assert json.loads(out)[0]["paper_table5"]["RL2_pct"] == 80.1


# --- a result beyond what the specimen bears ---------------------------------------------------
def test_a_specimen_without_limits_says_its_strokes_are_not_checked():
    """The tall configs have no limits: a 73 cm (one ATMD) or 1.7 m (two) stroke and 0.26-0.49 MN
    passed without a word; the paper specimen's limits (21.85 cm, 200 N) flag its rows."""
    import json

    from pcatmd_sim.plant.metrics import NO_LIMITS, NO_LIMITS_MULTI

    rc, out, _ = _run("simulate", "--config", str(TALL1), "--record", "el_centro", "--no-noise", "--json")
    assert rc == 0 and NO_LIMITS in json.loads(out)[0]["warnings"]
    rc, out, _ = _run("simulate", "--config", str(TALL2), "--record", "el_centro", "--no-noise")
    assert rc == 0 and NO_LIMITS_MULTI in out
    rc, out, _ = _run("simulate", "--record", "el_centro", "--no-noise", "--json")
    assert NO_LIMITS not in json.loads(out)[0]["warnings"]


# --- pcatmd design's report on the tall building ------------------------------------------------
def test_the_design_report_keeps_its_columns_apart_and_says_where_a_sweep_stopped(tmp_path):
    """On config/sadek_10storey.yaml the robustness table read "217401.0, 5.3719217401.0, 5.3719"
    (two cells run together), and "stable ranges" said "Ga: 0.0 .. inf %" where the sweep had
    stopped at 2000 % (the exact range above it: 0.0..4996.8)."""
    rc, out, err = _run("design", "--config", str(TALL1), "--out", str(tmp_path / "d"), "--no-plots")
    assert rc == 0, err
    row = next(ln for ln in out.splitlines() if ln.strip().startswith("Ga, ga"))
    # Three "Ga, ga" cells, each a pair of its own (the designed gains twice, the paper's last);
    # the gains themselves follow the design, so only the layout is pinned.
    cells = row.split()[2:]
    assert len(cells) == 6 and all(c.endswith(",") for c in cells[0::2]), row
    assert [float(c.rstrip(",")) for c in cells[0::2]] and cells[4:] == ["420.7,", "0.9026"], row
    ranges = out.split("stable ranges (% of the point, other gain fixed):")[1].splitlines()[1]
    # A sweep that stops at stability.MAX_PCT says ">2000", never "inf" (the designed gains of
    # this config no longer reach it, so the form is pinned, not the value).
    assert re.search(r"Ga: 0\.0 \.\. (\d+\.\d|>2000) %", ranges) and "inf" not in ranges, ranges


# --- the fault table and the restart bench: bad input ------------------------------------------
def test_faults_refuse_a_list_form_config_at_once(tmp_path):
    """`pcatmd faults --config config/sadek_10storey_3atmd.yaml` waited 90 s for a loop run that
    could not start (its node set had no atmd:=<name>) and ended in a RuntimeError traceback."""
    rc, _, err = _run("faults", "--config", str(TALL3), "--out", str(tmp_path / "f"))
    assert rc == 2 and not (tmp_path / "f").exists()
    assert err.strip() == (f"pcatmd faults: error: --config: {TALL3} lists its ATMDs (specimen.atmds); "
                           "the fault runs take a one-ATMD config (specimen.atmd, e.g. "
                           "config/paper_specimen.yaml)")


@pytest.mark.parametrize("argv, says", [
    (["--gap", "nan"], "--gap must be a finite number of seconds >= 0, got nan"),
    (["--settle", "inf"], "--settle must be a finite number of seconds >= 0, got inf"),
    (["--window", "0"], "--window must be a finite number of seconds > 0, got 0.0"),
    (["--config", "/nonexistent/x.yaml"], "/nonexistent/x.yaml: no such config file"),
    (["--config", str(TALL3)], "lists its ATMDs (specimen.atmds)"),
])
def test_the_restart_bench_answers_bad_input_in_one_line(argv, says, capsys):
    """NaN / inf gave a traceback from the record length, --window 0 was refused as "must be >= 0",
    a missing or list-form --config gave a traceback (the latter after 90 s)."""
    from pcatmd_sim.bench.restart import main

    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("restart bench: error: ") and says in err and len(err.strip().splitlines()) == 1


# --- list-form configs with typos ---------------------------------------------------------------
def test_a_misspelt_atmd_name_in_the_list_names_both_spellings(tmp_path):
    """`names: ["floor10", "flor9"]` with a `floor9:` block was answered "specimen.atmds.floor9.
    damping_n_s_per_m: unknown key (did you mean specimen.atmds.flor9.damping_n_s_per_m?)": rename
    the block to the typo."""
    from pcatmd_control.errors import ConfigError
    from pcatmd_control.specimen import load_specimen

    path = tmp_path / "typo.yaml"
    path.write_text(TALL2.read_text().replace('names: ["floor10", "floor9"]', 'names: ["floor10", "flor9"]'))
    with pytest.raises(ConfigError) as err:
        load_specimen(path)
    assert str(err.value).endswith(
        "specimen.atmds.floor9.damping_n_s_per_m: unknown key (block 'floor9' is not in "
        "specimen.atmds.names: floor10, flor9; specimen.atmds.names lists 'flor9', which has no block: "
        "one of the two is misspelt)")


def test_the_multi_design_says_it_is_designing_before_it_starts(monkeypatch, capsys, tmp_path):
    """`simulate --config` with 10 ATMDs (one per floor) sat more than 5 minutes in the
    decentralised design without a line; now the command says what it is doing first."""
    monkeypatch.setenv("PCATMD_CACHE_DIR", str(tmp_path / "cache"))  # designs, not reads it back
    from pcatmd_control.errors import PcatmdError
    from pcatmd_control.specimen import load_specimen
    from pcatmd_sim.plant.run_inputs import resolve_gains

    from pcatmd_control import decentralised_design

    def stop(_specimen, *_args, **_kwargs):
        raise PcatmdError("stopped by the test")

    monkeypatch.setattr(decentralised_design, "design_decentralised_gains", stop)
    with pytest.raises(PcatmdError):
        resolve_gains(load_specimen(TALL3), None)
    assert "designing the gains of the 3 ATMDs at once" in capsys.readouterr().err


@pytest.mark.parametrize("key, value, says", [
    ("slider_mass_kg", "-3779.7", "specimen.atmds.floor10.slider_mass_kg: must be > 0 kg, got -3779.7"),
    ("damping_n_s_per_m", "-1.0", "specimen.atmds.floor10.damping_n_s_per_m: must be >= 0 N·s/m, got -1.0"),
])
def test_a_bad_atmd_value_names_the_configs_key(tmp_path, key, value, says):
    """A negative slider mass in a list-form block was answered "specimen.atmds.floor10:
    atmd.slider_mass: must be > 0 kg": a key the config does not have."""
    import re

    from pcatmd_control.errors import ConfigError
    from pcatmd_control.specimen import load_specimen

    path = tmp_path / "bad.yaml"
    path.write_text(re.sub(rf"{key}: [0-9.e+-]+", f"{key}: {value}", TALL2.read_text(), count=1))
    with pytest.raises(ConfigError) as err:
        load_specimen(path)
    assert str(err.value).endswith(says), str(err.value)
