"""The fault table: `pcatmd faults --json` runs once for this module (six real-time runs, one
process per node, recorder on: about 140 s quiet, 560 s beside 4 busy loops) and each row is
pinned by a test of what the system did. Time-to-detect figures are measured, not asserted (they
move with the load of this machine); what is asserted is what must hold whatever the load: a
loaded machine drops late commands and the plant falls back and resumes by itself, so whether
control goes on is counted (controlled samples after a fault), never bounded in samples."""

from __future__ import annotations

import json
import os
import re
import sys
import uuid

import numpy as np
import pytest
from helpers.paths import REPO, sources_first_on_pythonpath
from helpers.procs import run_while_progressing
from pcatmd_sim.experiment.faults import INTERLOCK_ROWS
from pcatmd_sim.experiment.faults import ROWS as ALL_ROWS
from pcatmd_sim.experiment.processes import RUN_MARKER_ENV, describe, marked_processes

MARKER = f"test-faults-{uuid.uuid4().hex[:8]}"
#: The longest the table may go without a line on its stderr (s) -- each run says when it is
#: done: a bound on a hang, counted per run, not on the whole table, whose length follows the
#: load (its loop run took 211 s beside 4 busy loops at load 25).
RUN_HANG_S = 420.0
#: The interlock rows have their own module (tests/ros/test_interlock_faults.py).
ROWS = tuple(r for r in ALL_ROWS if r not in INTERLOCK_ROWS)


@pytest.fixture(scope="module")
def table(tmp_path_factory) -> dict[str, dict]:
    """The fault table's rows by key. The tests that read it are marked ``full`` (CI, --full):
    the table takes minutes of real-time runs."""
    out = tmp_path_factory.mktemp("faults") / "runs"
    env = dict(os.environ)
    sources_first_on_pythonpath(env)
    env[RUN_MARKER_ENV] = MARKER
    # SIGTERM, if it must be stopped: the table stops its node groups. Its stdout (the JSON, every
    # row's details) is kept beside the runs for a failure's reader.
    rc, table_json, err = run_while_progressing(
        [sys.executable, "-m", "pcatmd_sim.cli", "faults", "--json", "--only", ",".join(ROWS),
         "--out", str(out)], cwd=REPO, env=env, idle_s=RUN_HANG_S, what="fault_table", out_dir=out.parent)
    assert rc == 0, err[-3000:]
    rows = {r["key"]: r for r in json.loads(table_json)}
    assert list(rows) == list(ROWS)
    return rows


@pytest.mark.full
def test_the_fault_table_leaves_no_process_behind(table):
    left = marked_processes(MARKER)
    assert not left, describe(left)


def _control_went_on(c: dict) -> bool:
    """Whether a fault window's control counts (``control_counts``) show control going on: some
    controlled samples, and if any went without a command, controlled ones after the first."""
    return c["controlled"] > 0 and (c["longest_uncontrolled_stretch"] == 0
                                    or c["controlled_after_first_uncontrolled"] > 0)


def _bag_ok(row: dict) -> None:
    assert row["bag"].startswith("yes"), row["bag"]
    assert row["details"]["bag"]["metadata_yaml"] and row["details"]["bag"]["third_party"] is True


@pytest.mark.full
def test_controller_sigkill_falls_back_to_passive_and_a_restart_takes_over(table):
    r = table["controller_sigkill_restart"]
    assert r["detected_s"] is not None and "fallback_passive" in r["detected_by"]
    assert r["details"]["restart_to_control_s"] is not None, r["action"]  # control came back
    # ... timed from the controller's node process too (not the `ros2 run` wrapper), which starts
    # after the command and is the one that takes control.
    own = r["details"]["node_start_to_control_s"]
    assert own is not None and 0 < own <= r["details"]["restart_to_control_s"], r["details"]
    assert f"{own:.2f} s after its node process started" in r["action"]
    assert r["uncontrolled_samples"] > 0 and r["details"]["plant"]["fallback_events"] >= 3
    _bag_ok(r)


@pytest.mark.full
def test_controller_sigstop_falls_back_and_resumes_after_sigcont(table):
    r = table["controller_sigstop"]
    assert r["detected_s"] is not None and "fallback_passive" in r["detected_by"]
    # Control came back after SIGCONT, as the plant's own per-sample record has it (counted, not
    # timed: the harness's view of the control_resumed event may come late on a loaded machine).
    # The stretch without commands is not bounded in samples: how many the plant plays in the 2 s
    # depends on the machine (264 of 400 with 4 busy loops beside it at load 14).
    c = r["details"]["control"]
    assert c["longest_uncontrolled_stretch"] > 0 and c["controlled_after_first_uncontrolled"] > 0, \
        (r["action"], c)
    _bag_ok(r)


@pytest.mark.full
def test_filter_sigkill_leaves_the_plant_passive_for_the_rest_of_the_run(table):
    r = table["filter_sigkill"]
    assert r["detected_s"] is not None
    assert r["details"]["window_samples"][1] is None and r["uncontrolled_samples"] > 0
    # ... for the rest of the run: the time it says covers the samples it lost, within the run.
    rest = re.search(r"rest of the run \(([-0-9.e+]+) s\)", r["action"])
    assert rest and 0 < float(rest.group(1)) < 36.0, r["action"]
    assert r["uncontrolled_samples"] * 0.005 <= float(rest.group(1)) + 0.05
    _bag_ok(r)


@pytest.mark.full
def test_plant_sigkill_stops_every_node_and_closes_the_bag(table):
    r = table["plant_sigkill"]
    assert r["detected_s"] is not None
    assert "killed by SIGKILL" in r["action"] and "bag closed" in r["action"]
    assert all(c is not None for c in r["details"]["exit_codes"].values())
    assert r["missing_from_bag"] <= 10  # what reached the recorder before the plant died is in the bag
    assert r["uncontrolled_samples"] is None  # the plant died: no history of its commands
    _bag_ok(r)


@pytest.mark.full
def test_recorder_sigkill_leaves_a_bag_analyze_reads_and_repair_finishes(table):
    r = table["recorder_sigkill"]
    facts = r["details"]["bag"]
    assert r["detected_s"] is not None and "recorder" in r["detected_by"]
    assert not facts["metadata_yaml"] and facts["third_party"] != True  # noqa: E712 - a reason string
    assert facts["analyze"] == "ok" and facts["samples_in_bag"] > 0
    assert facts["third_party_after_repair"] is True and "AnyReader, mcap" in r["bag"]
    assert r["details"]["played_at_kill"] - facts["samples_in_bag"] <= 1.2 / 0.005  # flush every 1 s
    # The run itself goes on to its end under control: the writers' samples to the dead recorder
    # are UDP datagrams the kernel drops (fastdds_discovery.xml, item 3; over shared memory they
    # went into its zombie port, which once cost the loop ~2 s, 392 samples). A loaded machine
    # may still fall back for a few samples anywhere in the run (seen: 2 samples, 2.9 s after
    # the kill), not because of it.
    # What the kill would cost is one long stretch without commands (over shared memory: ~2 s, 392
    # samples, in one piece); a loaded machine's late commands are short ones. Counted: no stretch
    # after the kill as long as 1 s, and control after it.
    after = r["details"]["control_after_kill"]
    assert r["details"]["played"] == 1000 and after["controlled"] > 0, r["action"]
    assert after["longest_uncontrolled_stretch"] < 1.0 / 0.005, (r["action"], after)
    # The row's two counts, each what its name says: the loop's samples without a command, and
    # the samples played that the unfinished bag lacks.
    assert r["uncontrolled_samples"] == r["details"]["uncontrolled"]
    assert r["missing_from_bag"] == r["details"]["played"] - facts["samples_in_bag"] > 0


@pytest.mark.full
@pytest.mark.parametrize("key, code", [("launcher_sigterm", 143), ("launcher_sigkill", -9)])
def test_a_signalled_launcher_leaves_no_process_and_a_closed_bag(table, key, code):
    r = table[key]
    assert r["details"]["left"] == [] and r["detected_s"] is not None, r["action"]
    assert r["details"]["processes"] >= 4 and r["details"]["launcher_exit"] == code
    _bag_ok(r)


@pytest.mark.full
def test_a_nan_sample_is_rejected_by_the_filter_and_control_goes_on(table):
    r = table["nan_sample"]
    assert r["detected_s"] is not None and "filter_node" in r["detected_by"]
    assert "rejected_samples 1" in r["action"] and "(0 non-finite)" in r["action"]
    # The NaN never entered the registers (it would make every later output NaN) nor got an output.
    check = r["details"]["filter_vs_offline"]
    assert check["max_abs_diff"] <= 1e-12 and check["outputs_without_input"] == 0
    # Real-time stamps: the NaN was stamped after the real sample it followed, and named the next one.
    assert r["details"]["stamp_ns"] > r["details"]["after_stamp_ns"] and r["details"]["k"] > 200
    # A NaN inside the loop would end control for the rest of the run (non-finite commands are
    # refused by the plant): no controlled sample after it. A loaded machine drops late commands
    # on its own (seen: 255 of 554 samples at load 25), and control comes back.
    assert _control_went_on(r["details"]["control"]), r["details"]
    _bag_ok(r)


@pytest.mark.full
def test_duplicated_and_old_samples_advance_the_filter_once(table):
    r = table["duplicate_out_of_order"]
    d = r["details"]
    # The duplicate is answered from the cache (2 equal answers) or, if the next sample was in
    # first, dropped like any old sample; the sample 5 steps back is not filtered again. Whether
    # the filter took the original k-5 at all is the machine's: under load it drops samples that
    # come a period late (seen: 3589 of 7200, every one of 4 tries' k-5), so the count is at
    # most one; an old sample taken out of order would also shift every later output (below).
    # The same for sample k itself (seen: 0 filtered messages for k after 4 tries at load 6-16):
    # then the row says so, and the registers' check below still covers every injected sample.
    assert d["filtered_at_k"] in (0, 1, 2) and d["duplicate_answers_equal"], r["action"]
    assert d["filtered_at_k"] > 0 or "never took sample k" in r["action"], r["action"]
    assert d["filtered_at_k_minus_5"] <= 1, r["action"]
    # Every filter output equals the offline filter run once over the samples in stamp order.
    check = d["filter_vs_offline"]
    assert check["compared"] > 2000 and check["outputs_without_input"] == 0
    assert check["max_abs_diff"] <= 1e-12
    # The duplicate never makes a second command for stamp k (none, if sample k itself came late).
    assert d["commands_at_k"] <= 1, (r["action"], d["attempts"], d["stamps_tried_ns"])
    # Control goes on (a sample that entered the loop twice or out of order would not end it, but
    # a NaN would): controlled samples after the first one without a command.
    assert _control_went_on(d["control"]), d
    _bag_ok(r)


@pytest.mark.full
def test_a_second_node_set_on_the_namespace_is_refused(table):
    r = table["second_node_set"]
    d = r["details"]
    assert d["exit_code"] == 2 and not d["bag_created"]
    assert "is in use by" in r["action"] and "stop them or pass --namespace" in r["action"]
    # Refused before it started a node: the running set keeps control. Starting a second Python
    # launcher on a loaded 2-core machine costs late commands (seen: 30; 163 under load 15); a
    # set that lost control would show none controlled after its first sample without one.
    assert _control_went_on(d["control"]), d


@pytest.mark.full
def test_one_atmds_controller_sigkill_leaves_the_others_controlling(table):
    """Decentralisation (issue 11): on the 3-ATMD building one ATMD loses its controller; the plant
    says so for that ATMD alone, runs it passive to the end, the other two never miss a command,
    and the row says what it cost against every controller (offline, same record)."""
    from pcatmd_sim.experiment.faults import MULTI_VICTIM

    r = table["atmd_controller_sigkill"]
    d = r["details"]
    assert r["detected_by"] == f"plant_node fallback_passive event ({MULTI_VICTIM} only)"
    # Detected (the victim's one fallback event, counted below); how soon is the table's figure,
    # a time, not a test's bound.
    assert r["detected_s"] is not None
    by = {a["name"]: a for a in d["atmds"]}
    assert by[MULTI_VICTIM]["fallback_events"] == 1
    assert r["uncontrolled_samples"] == by[MULTI_VICTIM]["passive_fallback_samples"]
    # Passive from the kill to the end. The probe counts the victim's commands as they reach it:
    # the SIGKILL can come after the probe got command k but before the plant did (one writer, two
    # readers), so the plant may lose that one too; never more (no command k+1 before sample k+1).
    killed_after = d["controller_killed"]["after_samples"]
    assert 0 < r["uncontrolled_samples"] <= d["samples"] - killed_after + 1
    assert all(a["passive_fallback_samples"] == 0 and a["fallback_events"] == 0
               for n, a in by.items() if n != MULTI_VICTIM)
    lost, full = d["killed"]["rms_force_kN"], d["every_controller_offline"]["rms_force_kN"]
    assert lost[MULTI_VICTIM] < full[MULTI_VICTIM]
    assert "the others kept controlling" in r["action"] and "roof RL1" in r["action"]
    _bag_ok(r)


def test_the_markdown_table_prints_every_cell_and_says_what_was_not_detected():
    from pcatmd_sim.experiment.faults import FaultRow, format_table

    rows = [FaultRow("nan_sample", "NaN sample", 0.00047, "filter_node", "rejected", 0, 2, "yes"),
            FaultRow("filter_sigkill", "filter SIGKILL", 0.25, "plant", "passive", 1974, 0, "yes"),
            FaultRow("plant_sigkill", "plant SIGKILL", 0.01, "launcher", "stopped", None, 3, "yes"),
            FaultRow("second_node_set", "second set", None, "nothing", "NOT refused", None, None, "no (x)")]
    lines = format_table(rows).splitlines()
    # Two counts, two columns, each named for what it counts.
    assert lines[0] == ("| fault | time to detect | detected by | what the system did | samples without a "
                        "command | samples missing from the bag | bag readable |")
    assert lines[2] == "| NaN sample | 0.5 ms | filter_node | rejected | 0 | 2 | yes |"
    assert lines[3] == "| filter SIGKILL | 0.25 s | plant | passive | 1974 | 0 | yes |"
    assert lines[4] == "| plant SIGKILL | 10.0 ms | launcher | stopped | — | 3 | yes |"
    assert lines[5] == "| second set | not detected | nothing | NOT refused | — | — | no (x) |"
    assert "samples lost" not in format_table(rows)


def test_missing_from_the_bag_is_counted_per_fault_window():
    from pcatmd_sim.experiment.faults.harness import missing_in_windows

    seen = [100, 200, 300, 400, 500, 600, 700]  # stamps (ns) the harness saw played
    bag = np.array([100, 300, 400, 700])  # the bag lacks 200, 500, 600
    marks = {"b": 400, "a": 150}  # the windows: a = [150, 400), b = [400, end)
    assert missing_in_windows(seen, bag, marks) == {"a": 1, "b": 2}
    assert missing_in_windows(seen, np.array(seen), marks) == {"a": 0, "b": 0}


def test_control_counts_tell_a_stretch_without_commands_from_scattered_late_ones():
    from pcatmd_sim.experiment.faults.harness import control_counts

    scattered = np.ones(100, bool)
    scattered[[10, 30, 31, 70]] = False
    assert control_counts(scattered) == {"controlled": 96, "longest_uncontrolled_stretch": 2,
                                         "controlled_after_first_uncontrolled": 86}
    lost = np.ones(100, bool)
    lost[40:] = False  # control ended at sample 40
    assert control_counts(lost) == {"controlled": 40, "longest_uncontrolled_stretch": 60,
                                    "controlled_after_first_uncontrolled": 0}
    assert control_counts(lost, 50) == {"controlled": 0, "longest_uncontrolled_stretch": 50,
                                        "controlled_after_first_uncontrolled": 0}
    assert control_counts(np.ones(5, bool))["longest_uncontrolled_stretch"] == 0


def test_a_refused_faults_call_leaves_no_directory_and_says_what_config_applies_to(tmp_path, monkeypatch):
    import tempfile

    from conftest import run_pcatmd

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    rc, _, err = run_pcatmd("faults", "--only", "no_such_fault")
    assert rc == 2 and "--only: unknown fault no_such_fault" in err
    rc, _, err = run_pcatmd("faults", "--only", "atmd_controller_sigkill", "--config",
                            str(REPO / "config" / "paper_specimen.yaml"))
    assert rc == 2 and "--config: the atmd_controller_sigkill row always runs" in err
    assert list(tmp_path.iterdir()) == []  # no empty pcatmd_faults_* left behind
