"""Bad input to any command is answered in one line naming the option, key or file it is about
(exit 2), before any work starts: no traceback, no run, no output directory (docs/inputs.md; the
fuzz tests, test_input_fuzz.py, generalise these cases). docs/inputs.md is checked here too, so it
cannot go stale."""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

import pytest
import yaml
from conftest import run_pcatmd as _run
from helpers.paths import PAPER, REPO, TALL2, TALL3
from helpers.runs import RunStarted, stop_at_run_one
from pcatmd_control.config.specimen import load_specimen


@pytest.mark.parametrize("command", ["simulate", "experiment"])
def test_noise_std_beyond_the_plant_nodes_range_is_refused_before_any_node(command, monkeypatch):
    """`experiment --noise-std 1e300` passed the option check, started the graph and ended in the
    plant node's own refusal ("noise_std: 1e+300 is outside [0, 100]") with the ros2run noise."""
    from pcatmd_sim.nodes.plant_node import PARAMS

    stop_at_run_one(monkeypatch)  # a run that started would raise RunStarted: the test fails
    high = next(s for s in PARAMS if s.name == "noise_std").high
    extra = "--no-plots" if command == "simulate" else "--no-friction"
    rc, _, err = _run(command, "--record", "el_centro", "--noise-std", "1e300", extra)
    assert rc == 2, err
    assert err.strip() == f"pcatmd {command}: error: --noise-std: must be in [0, {high:g}] m/s², got 1e+300"


def test_a_config_key_a_node_would_refuse_stops_experiment_before_the_graph(tmp_path, monkeypatch):
    """The config goes to every node as --params-file; a typo such as ``stale_timout_s`` next to
    ``gains:`` let `experiment` start the graph and end in the plant's refusal."""
    stop_at_run_one(monkeypatch)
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
    with pytest.raises(RunStarted):
        _run("experiment", "--record", "el_centro", "--config", str(ok), "--out", str(tmp_path / "o2"))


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


def test_a_misspelt_atmd_name_in_the_list_names_both_spellings(tmp_path):
    """`names: ["floor10", "flor9"]` with a `floor9:` block was answered "specimen.atmds.floor9.
    damping_n_s_per_m: unknown key (did you mean specimen.atmds.flor9.damping_n_s_per_m?)": rename
    the block to the typo."""
    from pcatmd_control.config.specimen import load_specimen
    from pcatmd_control.errors import ConfigError

    path = tmp_path / "typo.yaml"
    text = TALL2.read_text()
    assert "names: [floor10, floor9]" in text
    path.write_text(text.replace("names: [floor10, floor9]", 'names: ["floor10", "flor9"]'))
    with pytest.raises(ConfigError) as err:
        load_specimen(path)
    assert str(err.value).endswith(
        "specimen.atmds.floor9.damping_n_s_per_m: unknown key (block 'floor9' is not in "
        "specimen.atmds.names: floor10, flor9; specimen.atmds.names lists 'flor9', which has no block: "
        "one of the two is misspelt)")


@pytest.mark.parametrize("key, value, says", [
    ("slider_mass_kg", "-3779.7", "specimen.atmds.floor10.slider_mass_kg: must be > 0 kg, got -3779.7"),
    ("damping_n_s_per_m", "-1.0", "specimen.atmds.floor10.damping_n_s_per_m: must be >= 0 N·s/m, got -1.0"),
])
def test_a_bad_atmd_value_names_the_configs_key(tmp_path, key, value, says):
    """A negative slider mass in a list-form block was answered "specimen.atmds.floor10:
    atmd.slider_mass: must be > 0 kg": a key the config does not have."""
    import re

    from pcatmd_control.config.specimen import load_specimen
    from pcatmd_control.errors import ConfigError

    path = tmp_path / "bad.yaml"
    path.write_text(re.sub(rf"{key}: [0-9.e+-]+", f"{key}: {value}", TALL2.read_text(), count=1))
    with pytest.raises(ConfigError) as err:
        load_specimen(path)
    assert str(err.value).endswith(says), str(err.value)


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
    "design": ["pcatmd_sim.cli.design.design_gains"],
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
