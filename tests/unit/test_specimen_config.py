"""Bad specimen files stop with one line naming the field (library and `pcatmd design`)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from helpers.paths import PAPER
from pcatmd_control.config.specimen import gains_parameter_file_text, load_gains, load_specimen
from pcatmd_control.errors import ConfigError, UnstableError
from pcatmd_control.model.complete_model import PhaseGains
from pcatmd_sim.cli import main


def _spec_tree(paper_config: Path) -> dict:
    return yaml.safe_load(paper_config.read_text())


def _write(tmp_path: Path, tree: dict, name: str) -> Path:
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump(tree))
    return p


def _bad_mass(s):
    s["building"]["floor_masses_kg"][1] = -12.95


def _bad_floor(s):
    s["atmd"]["floor"] = 4


def _bad_R(s):
    s["design"]["control_weight_R"] = 0.0


def _missing(s):
    del s["sample_time_s"]


def _unstable_filter(s):
    sos = list(s["filter"]["sos"])
    sos[10], sos[11] = -1.9, 1.01  # second section, a1 and a2: pole radius sqrt(1.01)
    s["filter"]["sos"] = sos


def _overdamped(s):
    s["building"]["damping_ratios"] = [1.5, 1.5, 1.5]  # issue 9: designed Ga = -9.7 before


def _critically_damped(s):
    s["building"]["damping_ratios"] = [1.0]


def _bad_robustness(s):
    s["design"]["robustness"]["Ga_scale"] = 0.5


CASES = [
    ("bad_mass", _bad_mass, ConfigError, "floor_masses"),
    ("bad_floor", _bad_floor, ConfigError, "atmd.floor"),
    ("bad_R", _bad_R, ConfigError, "control_weight_R"),
    ("missing_key", _missing, ConfigError, "sample_time_s"),
    ("unstable_filter", _unstable_filter, UnstableError, "section 2"),
    ("overdamped", _overdamped, ConfigError, r"building\.damping_ratios: every value must be in \[0, 1\), "
                                             r"got 1\.5 in \[1\.5, 1\.5, 1\.5\]"),
    ("critically_damped", _critically_damped, ConfigError,
     r"building\.damping_ratios: .*got 1(\.0)? in \[1(\.0)?\]"),
    ("bad_robustness", _bad_robustness, ConfigError, r"specimen\.design\.robustness\.Ga_scale"),
]


@pytest.mark.parametrize(("name", "edit", "error", "field"), CASES, ids=[c[0] for c in CASES])
def test_bad_config_names_the_field(tmp_path, paper_config, capsys, name, edit, error, field):
    tree = _spec_tree(paper_config)
    edit(tree["/**"]["ros__parameters"]["specimen"])
    path = _write(tmp_path, tree, name)
    with pytest.raises(error, match=field):
        load_specimen(path)
    rc = main(["design", "--config", str(path), "--out", str(tmp_path / "out"), "--no-plots"])
    captured = capsys.readouterr()
    assert rc == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pcatmd design: error:") and re.search(field, lines[0])
    assert "Traceback" not in captured.err and captured.out == ""


def test_design_subprocess_bad_config_exits_2_with_one_line(tmp_path, paper_config, repo_root):
    tree = _spec_tree(paper_config)
    _bad_R(tree["/**"]["ros__parameters"]["specimen"])
    path = _write(tmp_path, tree, "bad_R")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        str(repo_root / d) for d in ("pcatmd_msgs_json", "pcatmd_control", "pcatmd_sim"))
    python = repo_root / ".venv" / "bin" / "python"
    proc = subprocess.run(
        [str(python if python.exists() else sys.executable), "-m", "pcatmd_sim.cli", "design",
         "--config", str(path), "--out", str(tmp_path / "out")],
        capture_output=True, text=True, env=env, timeout=120,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "control_weight_R" in lines[0], proc.stderr


@pytest.mark.parametrize(("block", "named"), [
    ({"GA": 1000.0, "gA": 0.7}, r"gains\.GA: unknown key \(did you mean gains\.Ga\? the keys are case"),
    ({"Ga": 1000.0, "gA": 0.7}, r"gains\.gA: unknown key \(did you mean gains\.ga\?"),
    ({"Ga": 1000.0, "ga": 0.7, "Gain": 3.0}, r"gains\.Gain: unknown key \(did you mean gains\.Ga\?\)"),
])
def test_a_misspelt_gains_key_is_named_not_ignored(paper_config: Path, tmp_path: Path, block, named) -> None:
    # Both keys misspelt used to drop the whole block: designed gains ran, exit 0, not a word.
    data = yaml.safe_load(paper_config.read_text())
    node = next(iter(data))
    data[node]["ros__parameters"]["gains"] = block
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=named):
        load_specimen(cfg)


def _paper_text_with(paper_config: Path, tmp_path: Path, old: str, new: str, name: str) -> Path:
    text = paper_config.read_text()
    assert old in text
    path = tmp_path / name
    path.write_text(text.replace(old, new, 1))
    return path


def test_nyquist_check_names_the_key_whose_mode_is_too_high(paper_config, tmp_path):
    # The ATMD's own mode above Nyquist is the ATMD's stiffness, not the building's.
    stiff_atmd = _paper_text_with(paper_config, tmp_path, "stiffness_n_per_m: 413.865",
                                  "stiffness_n_per_m: 1.0e7", "atmd.yaml")
    with pytest.raises(ConfigError) as info:
        load_specimen(stiff_atmd)
    msg = str(info.value)
    assert msg.startswith(f"{stiff_atmd}: specimen.atmd.stiffness_n_per_m: the ATMD's mode"), msg
    assert "above the Nyquist frequency 100 Hz" in msg and "storey_stiffness" not in msg
    stiff_frame = _paper_text_with(paper_config, tmp_path, "[24231.9, 7013.6, 7455.8]",
                                   "[24231.9e6, 7013.6, 7455.8]", "frame.yaml")
    want = r"specimen\.building\.storey_stiffness_n_per_m: .*building's highest"
    with pytest.raises(ConfigError, match=want):
        load_specimen(stiff_frame)


def test_an_array_mixing_whole_numbers_and_decimals_is_refused(paper_config, tmp_path):
    # rcl_yaml_param_parser refuses it ("Sequence should be of same type"): experiment's nodes
    # could not start with the file, so the commands refuse it too, with the fix.
    masses = "[16.97, 12.95, 33.93]"
    mixed = _paper_text_with(paper_config, tmp_path, masses, "[17, 12.95, 34]", "mixed.yaml")
    with pytest.raises(ConfigError) as info:
        load_specimen(mixed)
    assert str(info.value) == (f"{mixed}: specimen.building.floor_masses_kg: mixes whole numbers and "
                               "decimals in [17, 12.95, 34]; a ROS 2 parameter array holds one type: "
                               "write 17.0 for 17")
    floats = _paper_text_with(paper_config, tmp_path, masses, "[17.0, 12.95, 34.0]", "f.yaml")
    assert load_specimen(floats).system.building.floor_masses[0] == 17.0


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
