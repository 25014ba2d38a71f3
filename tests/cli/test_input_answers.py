"""Issue 9, case by case: every input the issue lists gets one line naming the field or file with
exit code 2, or a correct, labelled result (docs/inputs.md). The fuzz tests
(test_input_fuzz.py) generalise these; here each reported case is pinned by name."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import uuid
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import run_pcatmd as _run
from helpers.paths import REPO
from helpers.wait import wait_until
from pcatmd_control.complete_model import PAPER_GAINS
from pcatmd_control.specimen import load_specimen

PAPER = REPO / "config" / "paper_specimen.yaml"




def _error(*argv: str) -> str:
    rc, _, err = _run(*argv)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ": error:" in ln]
    assert rc == 2 and len(errors) == 1 and "Traceback" not in err, err
    return errors[0]


def _config(tmp_path: Path, name: str, edit) -> Path:
    tree = yaml.safe_load(PAPER.read_text())
    edit(tree["/**"]["ros__parameters"])
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(tree))
    return path


# --- tracebacks that became one line --------------------------------------------------------
def test_random_bytes_config_or_gains_file_is_one_line_naming_the_file(tmp_path):
    junk = tmp_path / "junk.yaml"
    junk.write_bytes(bytes(range(256)) * 8)
    line = _error("simulate", "--config", str(junk), "--no-plots")
    assert str(junk) in line and "not a text file" in line
    line = _error("simulate", "--gains", str(junk), "--no-plots")
    assert str(junk) in line and "not a text file" in line


def test_atmd_floor_roof_names_the_key(tmp_path):
    path = _config(tmp_path, "roof", lambda p: p["specimen"]["atmd"].__setitem__("floor", "roof"))
    line = _error("design", "--config", str(path), "--no-plots", "--out", str(tmp_path / "o"))
    assert "specimen.atmd.floor: expected a whole floor number 1..3, got a string 'roof'" in line


def test_config_directory_names_the_directory():
    assert "config: is a directory" in _error("simulate", "--config", "config", "--no-plots")


def test_negative_noise_seed_is_refused_alike_by_simulate_and_experiment():
    a = _error("simulate", "--noise-seed", "-1", "--no-plots", "--gains", "paper")
    b = _error("experiment", "--noise-seed", "-1", "--gains", "paper")
    assert a.split("error: ")[1] == b.split("error: ")[1]
    assert "--noise-seed: must be a whole number in 0..9223372036854775807, got -1" in a


@pytest.mark.parametrize("out", ["/proc/x", "FILE"])
@pytest.mark.parametrize("command", [
    ["design", "--no-plots"], ["simulate", "--gains", "paper"], ["experiment", "--gains", "paper"],
    ["analyze", "BAGS"], ["records", "--plot", "el_centro"]])
def test_unwritable_out_is_refused_before_any_work(tmp_path, command, out):
    existing = tmp_path / "a_file"
    existing.write_text("x")
    argv = [str(tmp_path) if a == "BAGS" else a for a in command]
    argv += ["--out", str(existing) if out == "FILE" else out]
    rc, _, err = _run(*argv)
    assert rc == 2 and "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "--out:" in lines[0], err  # nothing ran before it: no progress lines


def test_environment_of_the_installed_entry_point():
    from pcatmd_sim.cli.environment import prepare_environment

    env: dict[str, str] = {"PATH": "/usr/bin:/bin", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    prepare_environment(env)
    assert env["AMENT_PREFIX_PATH"].split(os.pathsep)[0] == sys.prefix
    assert env["PATH"].split(os.pathsep)[0] == str(Path(sys.executable).parent)
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"  # loopback, whatever the shell says
    assert 51 <= int(env["ROS_DOMAIN_ID"]) <= 100 and env["RMW_IMPLEMENTATION"] == "rmw_fastrtps_cpp"
    # The nodes' Fast DDS profile for this process and its children too (topics over UDP).
    profile = Path(env["FASTRTPS_DEFAULT_PROFILES_FILE"])
    assert profile.name == "fastdds_discovery.xml" and "<defaultUnicastLocatorList>" in profile.read_text()
    kept = {"PATH": "/x", "ROS_DOMAIN_ID": "63", "AMENT_PREFIX_PATH": sys.prefix,
            "FASTRTPS_DEFAULT_PROFILES_FILE": "/mine.xml"}
    prepare_environment(kept)
    assert kept["ROS_DOMAIN_ID"] == "63" and kept["AMENT_PREFIX_PATH"] == sys.prefix
    assert kept["FASTRTPS_DEFAULT_PROFILES_FILE"] == "/mine.xml"  # the user's profile is kept


def _node_pids(marker: str) -> list[int]:
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if marker in cmd and "pytest" not in cmd:
                pids.append(int(d.name))
    return pids


@pytest.mark.ros
def test_installed_entry_point_runs_an_experiment_without_the_wrapper(tmp_path):
    """`.venv/bin/pcatmd experiment` with a bare environment (no AMENT_PREFIX_PATH, no venv on
    PATH, no ROS variables): the entry point sets what it needs and the run completes."""
    exe = Path(sys.executable).parent / "pcatmd"
    if not exe.is_file():
        pytest.skip("pcatmd is not installed in this interpreter's bin/")
    ns = f"/entry_{uuid.uuid4().hex[:8]}"
    env = {"HOME": os.environ.get("HOME", "/root"), "PATH": "/usr/bin:/bin",
           "ROS_DOMAIN_ID": os.environ.get("ROS_DOMAIN_ID", "13")}
    try:
        p = subprocess.run([str(exe), "experiment", "--duration", "0.3", "--gains", "paper", "--no-noise",
                            "--launch", "installed", "--namespace", ns, "--out", str(tmp_path / "bags")],
                           cwd=tmp_path, env=env, capture_output=True, text=True, timeout=240)
    finally:
        # Issue 8 (not this test's subject): node processes started through `ros2 run` may outlive
        # the command; they carry this run's unique namespace, so only they are stopped here.
        for sig in (signal.SIGINT, signal.SIGKILL):
            for pid in _node_pids(ns):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, sig)
            with contextlib.suppress(AssertionError):
                wait_until(lambda: not _node_pids(ns), 10, "the run's node processes gone")
    assert p.returncode == 0, p.stderr[-2000:]
    assert "Traceback" not in p.stderr and "AMENT_PREFIX_PATH" not in p.stderr
    assert "ours (from experiment bags)" in p.stdout
    assert (tmp_path / "bags" / "uncontrolled").is_dir() and (tmp_path / "bags" / "pca_atmd").is_dir()


# --- silent or misleading results -----------------------------------------------------------
def test_config_messages_name_the_key_as_written_with_plain_numbers(tmp_path):
    two = _config(tmp_path, "two", lambda p: p["specimen"]["building"].__setitem__("floor_masses_kg",
                                                                                   [16.97, 12.95]))
    line = _error("simulate", "--config", str(two), "--no-plots")
    want = "specimen.building.floor_masses_kg: 2 values, but specimen.building.storey_stiffness_n_per_m has 3"
    assert want in line
    neg = _config(tmp_path, "neg", lambda p: p["specimen"]["building"].__setitem__("floor_masses_kg",
                                                                                   [-16.97, 12.95, 33.93]))
    line = _error("simulate", "--config", str(neg), "--no-plots")
    want = ("specimen.building.floor_masses_kg: every value must be > 0 kg, got -16.97 in "
            "[-16.97, 12.95, 33.93]")
    assert want in line and "np.float64" not in line
    big = _config(tmp_path, "big", lambda p: p["specimen"]["building"].__setitem__(
        "storey_stiffness_n_per_m", [1e300, 7013.6, 7455.8]))
    want = "specimen.building.storey_stiffness_n_per_m: every value must be in (0, 1e+13] N/m, got 1e+300"
    assert want in _error("design", "--config", str(big), "--no-plots", "--out", str(tmp_path / "o"))
    boolean = _config(tmp_path, "bool", lambda p: p["specimen"]["atmd"].__setitem__("slider_mass_kg", True))
    assert "specimen.atmd.slider_mass_kg: expected a number, got a boolean true" in \
        _error("simulate", "--config", str(boolean), "--no-plots")
    damping = _config(tmp_path, "damp", lambda p: p["specimen"]["building"].__setitem__("damping_ratios",
                                                                                        [1.5, 1.5, 1.5]))
    assert "specimen.building.damping_ratios: every value must be in [0, 1), got 1.5" in \
        _error("design", "--config", str(damping), "--no-plots", "--out", str(tmp_path / "o"))
    stiff = _config(tmp_path, "stiff", lambda p: p["specimen"]["building"].__setitem__(
        "storey_stiffness_n_per_m", [24231.9e6, 7013.6, 7455.8]))
    assert "above the Nyquist frequency 100 Hz" in _error("simulate", "--config", str(stiff), "--no-plots")
    typo = _config(tmp_path, "typo", lambda p: p["specimen"]["building"].__setitem__("damping_ratio", [0.01]))
    want = "specimen.building.damping_ratio: unknown key (did you mean specimen.building.damping_ratios?)"
    assert want in _error("simulate", "--config", str(typo), "--no-plots")


def test_one_rule_for_the_config_gains_block(tmp_path):
    """`--gains` decides; the config's gains: block runs only with --gains config, is always
    validated, and the output says which gains ran and where from."""
    rc, out, err = _run("simulate", "--gains", "paper", "--no-plots", "--json")
    assert rc == 0 and "(paper (Sec. 4.5))" in err and "not used here: --gains config runs it" in err
    cfg = _config(tmp_path, "g", lambda p: p["gains"].update(Ga=300.0, ga=0.5))
    rc, out, err = _run("simulate", "--config", str(cfg), "--gains", "config", "--no-plots", "--json")
    obj = json.loads(out)[0]
    assert rc == 0 and obj["gains"]["Ga"] == 300.0 and obj["gains"]["ga"] == 0.5
    assert obj["gains"]["source"] == f"the gains: block of {cfg}" and "not used here" not in err
    bad = _config(tmp_path, "bad", lambda p: p["gains"].update(Ga="big"))
    assert "gains.Ga: expected a number, got a string 'big'" in _error("simulate", "--config", str(bad),
                                                                       "--gains", "paper", "--no-plots")
    neg = _config(tmp_path, "neg", lambda p: p["gains"].update(Ga=-9.7))
    assert "gains.Ga: must be >= 0 N·s/m, got -9.7" in _error("simulate", "--config", str(neg), "--no-plots")


def test_experiment_refuses_an_existing_bag_and_a_bad_namespace_at_once(tmp_path):
    (tmp_path / "pca_atmd").mkdir()
    (tmp_path / "pca_atmd" / "metadata.yaml").write_text("x")
    # the --out line, not the graph's start-up timeout: refused before any node was started
    line = _error("experiment", "--gains", "paper", "--out", str(tmp_path))
    assert f"--out: {tmp_path / 'pca_atmd'} exists" in line and "refusing to overwrite" in line
    line = _error("experiment", "--gains", "paper", "--out", str(tmp_path / "pca_atmd"))
    assert f"--out: {tmp_path / 'pca_atmd'} is itself a bag" in line
    line = _error("experiment", "--gains", "paper", "--namespace", "bad ns!")
    assert line.endswith("--namespace: 'bad ns!' has ' ' at position 4: a ROS namespace holds only letters, "
                         "digits, '_' and '/'")
    assert "'//'" in _error("experiment", "--namespace", "/a//b")
    assert "starts with a digit" in _error("experiment", "--namespace", "/lab/2nd")


def test_huge_pga_flags_stroke_and_motor_force_beyond_the_specimen(capsys):
    rc, out, _ = _run("simulate", "--gains", "paper", "--pga-gal", "1e9", "--no-plots")
    assert rc == 4  # a run beyond the specimen's limits is a failed run
    assert "warning (el_centro): pca_atmd: peak stroke" in out
    assert "exceeds the specimen's stroke limit 21.85 cm" in out
    assert "exceeds the specimen's motor force limit 200.0 N" in out and "!" in out
    rc, out, _ = _run("simulate", "--gains", "paper", "--pga-gal", "1e9", "--no-plots", "--json")
    v = {(x["case"], x["quantity"]) for x in json.loads(out)[0]["limit_violations"]}
    assert ("pca_atmd", "stroke") in v and ("pca_atmd", "motor_force") in v
    rc, out, _ = _run("simulate", "--gains", "paper", "--no-plots", "--json")  # El Centro 65 gal: within
    assert json.loads(out)[0]["limit_violations"] == []


def test_no_reduction_ratio_against_an_essentially_zero_reference():
    rc, out, _ = _run("simulate", "--gains", "paper", "--pga-gal", "0.0001", "--no-plots", "--json")
    obj = json.loads(out)[0]
    assert rc == 0 and obj["pca_atmd"]["RL1_pct"] is None and obj["pca_atmd"]["RL2_pct"] is None
    assert any("RL1/RL2 not computed" in w for w in obj["warnings"])
    rc, out, _ = _run("simulate", "--gains", "paper", "--pga-gal", "0.0001", "--no-plots")
    row = next(ln for ln in out.splitlines() if ln.startswith("el_centro  "))
    assert "—" in row and "-17" not in row


# --- numbers that are what they say ---------------------------------------------------------
def _metrics(specimen, cases, n=800):
    from pcatmd_sim.ground_motions import load_record
    from pcatmd_sim.plant.metrics import building_weight, record_metrics
    from pcatmd_sim.plant.offline import simulate_all

    xg = load_record("el_centro", 65.0, specimen.dt).accel[:n]
    res = simulate_all(specimen, xg, PAPER_GAINS, None, None, cases=cases)
    return res, record_metrics(res, building_weight(specimen))


def test_a_passive_only_pair_has_no_pca_row(specimen):
    from types import SimpleNamespace

    from pcatmd_sim.plant.table5 import format_table, record_json

    _, m = _metrics(specimen, ("uncontrolled", "passive"))
    gm = SimpleNamespace(name="el_centro", pga_gal=65.0, substitute_for=None)
    text = format_table([(gm, m)])
    main_row = next(ln for ln in text.splitlines() if ln.startswith("el_centro      65.0"))
    assert main_row.split("|")[1].split()[1:] == ["—", "—", "—", "—"]
    assert not [ln for ln in text.splitlines() if ln.startswith("el_centro    pca_atmd")]
    assert "no pca_atmd run" in text
    assert record_json(gm, m, {})["pca_atmd"] is None


def _bag(root: Path, case: str, res, experiment_id, n=None, record="el_centro"):
    from pcatmd_sim.bags.synth import write_response_bag

    from pcatmd_msgs_json import run_metadata

    specimen = load_specimen(PAPER)
    md = run_metadata(run_id=f"{case}-{uuid.uuid4().hex[:6]}", specimen_name=specimen.name,
                      specimen_parameters={}, record_key=record, substitute_for=None, provenance={},
                      pga_gal=65.0, case=case, gains=None, filter_sos=None, clock="lockstep",
                      actuator="force", noise=None, dt_s=specimen.dt, experiment_id=experiment_id)
    r = res[case]
    if n is not None:
        r = replace(r, **{k: v[:n] for k, v in vars(r).items() if isinstance(v, np.ndarray)})
    return write_response_bag(root / case, r, md)


def test_analyze_pairs_by_experiment_id_and_refuses_ambiguity(specimen, tmp_path):
    from pcatmd_sim.bags.analysis import analyze_paths

    res, _ = _metrics(specimen, ("uncontrolled", "pca_atmd"))
    _bag(tmp_path / "A", "uncontrolled", res, "exp-A", n=2)  # a 2-sample run of another experiment
    _bag(tmp_path / "B", "pca_atmd", res, "exp-B")
    evaluations, problems = analyze_paths([tmp_path / "A", tmp_path / "B"])
    assert evaluations == [] and len(problems) == 2  # neither run has a partner of its experiment
    pca = next(p for p in problems if p.startswith(str(tmp_path / "B" / "pca_atmd")))
    assert "experiment exp-B has no uncontrolled partner" in pca
    assert "another experiment is there" in pca and "--pair-by-record" in pca
    assert any("experiment exp-A has no controlled partner" in p for p in problems)
    evaluations, problems = analyze_paths([tmp_path / "A", tmp_path / "B"], pair_by_record=True)
    assert problems == [] and any("paired across experiments" in w for w in evaluations[0].warnings)
    _bag(tmp_path / "B2", "uncontrolled", res, "exp-B")
    _bag(tmp_path / "B3", "uncontrolled", res, "exp-B")
    evaluations, problems = analyze_paths([tmp_path / "B", tmp_path / "B2", tmp_path / "B3"])
    assert evaluations == [] and "ambiguous: 2 uncontrolled runs of el_centro at 65 gal of experiment exp-B" \
        in problems[0]
    evaluations, problems = analyze_paths([tmp_path / "B", tmp_path / "B2"])
    assert problems == [] and evaluations[0].experiment_id == "exp-B"


def test_damaged_bags_name_the_file_and_from_when(specimen, tmp_path):
    from pcatmd_sim.bags.analysis import analyze_paths

    res, _ = _metrics(specimen, ("uncontrolled", "pca_atmd"), n=4000)
    unc = _bag(tmp_path, "uncontrolled", res, "e")
    pca = _bag(tmp_path, "pca_atmd", res, "e")
    mcap = pca / "pca_atmd.mcap"
    data = bytearray(mcap.read_bytes())
    mid = len(data) // 2
    data[mid:mid + 4096] = np.random.default_rng(1).integers(0, 256, 4096, dtype=np.uint8).tobytes()
    mcap.write_bytes(bytes(data))
    evaluations, problems = analyze_paths([tmp_path])
    assert problems == []
    text = " ".join(evaluations[0].warnings)
    assert f"{mcap} is damaged" in text and "metadata.yaml counts are unreadable" in text
    assert "samples from t = " in text and " are missing" in text
    assert "compared over the" in text  # on the samples both runs hold, not shifted
    umcap = unc / "uncontrolled.mcap"
    os.truncate(umcap, 100_000)
    rc, _, err = _run("analyze", str(tmp_path))
    line = next(ln for ln in err.splitlines() if "uncontrolled" in ln and "damaged" in ln)
    assert str(umcap) in line and "not a pcatmd experiment bag" not in err
    # ... and the run left without its partner points at the unreadable bag, not at a missing one
    error = next(ln for ln in err.splitlines() if ": error:" in ln)
    assert "no uncontrolled partner" in error and f"it may be the unreadable {unc} (see above)" in error
    assert rc == 2


def test_experiment_help_documents_every_option():
    rc, out, _ = _run("experiment", "--help")
    assert rc == 0
    from pcatmd_sim.cli.main import build_parser

    parser = build_parser(["experiment"])
    sub = next(a for a in parser._actions if a.dest == "command").choices["experiment"]
    for action in sub._actions:
        assert action.help, f"{action.option_strings} has no help text"
    assert "--clock" in out and "lockstep (default)" in out and "servo-velocity" in out


@pytest.fixture(scope="module")
def servo_experiment(tmp_path_factory):
    """One short servo-velocity experiment with friction and quantisation, all three cases,
    composed (the recorder that lost the end of a run under load there now takes every sample:
    tests/ros/test_recorder_drain.py)."""
    out = tmp_path_factory.mktemp("servo") / "bags"
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    p = subprocess.run([sys.executable, "-m", "pcatmd_sim.cli", "experiment", "--duration", "2",
                        "--actuator", "servo-velocity", "--friction", "--quantize", "--launch", "composed",
                        "--cases", "uncontrolled,passive,pca_atmd", "--namespace",
                        f"/servo_{uuid.uuid4().hex[:6]}", "--out", str(out), "--json"],
                       cwd=REPO, env=env, capture_output=True, text=True, timeout=400)
    assert p.returncode == 0, p.stderr[-3000:]
    return out, json.loads(p.stdout)[0], p.stderr


@pytest.mark.ros
def test_experiment_json_and_analyze_agree_on_both_forces(servo_experiment):
    out, obj, _ = servo_experiment
    _, text, _ = _run("analyze", str(out), "--json")
    again = json.loads(text)[0]
    for case in ("uncontrolled", "passive", "pca_atmd"):
        for key in ("peak_command_force_N", "peak_motor_force_N", "peak_stroke_m", "RL1_pct", "RL2_pct"):
            assert obj[case][key] == again[case][key], (case, key)
    assert obj["passive"]["peak_command_force_N"] == 0.0 < obj["passive"]["peak_motor_force_N"]
    assert obj["pca_atmd"]["peak_motor_force_N"] != obj["pca_atmd"]["peak_command_force_N"]
    for key in ("criteria_definitions", "lqr_design", "plots", "force_definitions", "warnings",
                "limit_violations", "experiment_id"):
        assert key in obj, key
    assert obj["lqr_design"] is None and obj["plots"] and all(Path(p).is_file() for p in obj["plots"])
    # every sample reached the bag (a bag short of what the plant played would say so too)
    assert any("played 2.000 s of the record's 53.72 s" in w for w in obj["warnings"]), obj["warnings"]
    assert not [w for w in obj["warnings"] if "the bag holds" in w], obj["warnings"]


@pytest.mark.ros
def test_run_metadata_records_what_ran(servo_experiment):
    from pcatmd_sim.bags.reader import load_bag, run_metadata_text

    out, obj, _ = servo_experiment
    mds = {c: json.loads(run_metadata_text(load_bag(out / c)))
           for c in ("uncontrolled", "passive", "pca_atmd")}
    assert len({m["experiment_id"] for m in mds.values()}) == 1
    pca = mds["pca_atmd"]
    assert pca["version"] == 2 and pca["played_duration_s"] == pytest.approx(2.0)
    assert pca["record"]["duration_s"] == pytest.approx(53.72)
    assert pca["friction"] == {"coulomb_n": 2.0, "viscous_n_s_per_m": 5.0, "smoothing_m_per_s": 0.001}
    assert pca["quantize"]["resolution_m"] == pytest.approx(40e-3 / 131072)
    assert pca["gains"] == {"Ga": obj["gains"]["Ga"], "ga": obj["gains"]["ga"]}  # what ran ...
    assert pca["gains_source"].startswith("designed")
    # ... not the config's gains: block
    assert not [k for k in pca["specimen"]["parameters"] if not k.startswith("specimen.")]
    assert mds["uncontrolled"]["gains"] is None and mds["passive"]["gains"] is None
    assert mds["uncontrolled"]["actuator"] == "force"  # a locked slider runs no servo loop


# --- docs/inputs.md is checked, so it cannot go stale ---------------------------------------------
DOC = REPO / "docs" / "inputs.md"


def test_docs_inputs_names_only_tests_that_exist():
    import re

    named = set(re.findall(r"`(test_[a-z0-9_]+)`", DOC.read_text(encoding="utf-8")))
    defined = {m for f in (REPO / "tests").rglob("test_*.py")
               for m in re.findall(r"^def (test_[a-z0-9_]+)", f.read_text(encoding="utf-8"), re.M)}
    assert named and not named - defined, sorted(named - defined)


def _doc_examples() -> list[str]:
    text = DOC.read_text(encoding="utf-8")
    block = text.split("```\n", 2)[1]
    return [ln for ln in block.splitlines() if ln.strip()]


def test_docs_inputs_example_messages_are_what_the_loader_prints(tmp_path, monkeypatch):
    from pcatmd_control.errors import ConfigError

    monkeypatch.chdir(tmp_path)
    (tmp_path / "config").mkdir()
    text = PAPER.read_text()

    def tree(edit):
        t = yaml.safe_load(text)
        edit(t["/**"]["ros__parameters"]["specimen"])
        return yaml.safe_dump(t)

    def setter(section, key, value):
        return lambda s: s[section].__setitem__(key, value)

    files = {
        "atmd.floor": tree(setter("atmd", "floor", "roof")),
        "2 values": tree(setter("building", "floor_masses_kg", [16.97, 12.95])),
        "every value must be > 0 kg": tree(setter("building", "floor_masses_kg", [-16.97, 12.95, 33.93])),
        "1e+300": tree(setter("building", "storey_stiffness_n_per_m", [1e300, 7013.6, 7455.8])),
        "boolean": tree(setter("atmd", "slider_mass_kg", True)),
        "[0, 1)": tree(setter("building", "damping_ratios", [1.5, 1.5, 1.5])),
        "unknown key": tree(setter("building", "damping_ratio", [0.01])),
        "ATMD's mode": text.replace("stiffness_n_per_m: 413.865", "stiffness_n_per_m: 1e7", 1),
        "mixes whole numbers": text.replace("[16.97, 12.95, 33.93]", "[17, 12.95, 34]", 1),
        "given twice": text.replace("        floor: 3\n", "        floor: 3\n        floor: 1\n", 1),
    }
    lines = _doc_examples()
    assert len(lines) == len(files) + 2, lines
    for line in lines:
        if line.startswith("config: is a directory"):
            path = "config"
        elif line.startswith("/dev/zero"):
            path = "/dev/zero"
        else:
            (word,) = [w for w in files if w in line]
            path = "config/x.yaml"
            Path(path).write_text(files[word])
        with pytest.raises(ConfigError) as info:
            load_specimen(path)
        assert str(info.value) == line


#: Where each command's work starts: the edge-value test stops there (an accepted value).
_WORK = {
    "design": ["pcatmd_control.design_command.design_phase_gains"],
    "records": ["pcatmd_sim.ground_motions.spectrum.response_spectrum"],
    "simulate": ["pcatmd_sim.cli.simulate.resolve_gains"],
    "experiment": ["pcatmd_sim.plant.run_inputs.resolve_gains", "pcatmd_sim.cli.experiment.run_one"],
    "benchmark": ["pcatmd_sim.bench.stats.machine_state"],
    "faults": ["pcatmd_sim.experiment.faults.run_fault_table"],
}


class _WorkStartedError(Exception):
    pass


def _edge_rows() -> list[tuple[str, str, str, str]]:
    text = DOC.read_text(encoding="utf-8")
    body = text.split("<!-- edge-table: begin -->", 1)[1].split("<!-- edge-table: end -->", 1)[0]
    rows = []
    for ln in body.strip().splitlines()[2:]:
        cells = [c.strip() for c in ln.strip().strip("|").split(" | ")]
        rows.append(tuple(cells))
    return rows


def test_the_edge_value_table_is_what_the_commands_answer(tmp_path, monkeypatch):
    from unittest import mock

    rows = _edge_rows()
    assert len(rows) >= 25
    for command, option, value, answer in rows:
        value = "" if value == "(empty)" else value
        base = {"records": ["--plot", "el_centro", "--out", str(tmp_path / "rec")],
                "design": ["--no-plots", "--out", str(tmp_path / "des")],
                "benchmark": ["ros" if option == "--realtime-seconds" else "offline"]}.get(command, [])
        if option in base:
            i = base.index(option)
            del base[i:i + 2]
        given = ([value] if option == "(path)" else
                 [f"{option}={value}"] if value.startswith("-") else [option, value])
        argv = [command, *base, *given]

        def stop(*_a, **_k):
            raise _WorkStartedError

        with contextlib.ExitStack() as stack:
            for target in _WORK.get(command, []):
                stack.enter_context(mock.patch(target, stop))
            try:
                rc, _, err = _run(*argv)
            except _WorkStartedError:
                assert answer.startswith("accepted"), (argv, answer)
                continue
        assert answer.startswith("refused: `"), (argv, rc, err)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert rc == 2 and lines == [f"pcatmd {command}: error: {answer[len('refused: `'):-1]}"], (argv, err)
