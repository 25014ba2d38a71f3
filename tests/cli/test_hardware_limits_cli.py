"""`pcatmd simulate` against what the hardware delivers: a run beyond an ATMD's motor force,
velocity or power limit is marked `!` on its row and exits 4; `--saturate` clips the motor's whole
force at its limit in the offline plant, keeping the command as `u cmd`."""

from __future__ import annotations

import json

import numpy as np
from conftest import run_pcatmd as _run
from helpers.paths import PAPER, TALL2
from pcatmd_control.config.specimen import load_specimen
from pcatmd_sim.plant.offline import simulate

SHORT = ("--gains", "paper", "--no-noise", "--duration", "8", "--no-plots", "--no-interlock")


def _config(tmp_path, old: str, new: str):
    text = PAPER.read_text()
    assert old in text
    path = tmp_path / "specimen.yaml"
    path.write_text(text.replace(old, new, 1))
    return path


def _row(out: str, case: str) -> str:
    return next(ln for ln in out.splitlines() if ln.split()[:2] == ["el_centro", case])


def test_a_passive_motor_beyond_its_whole_force_limit_is_marked_and_exits_4(tmp_path):
    """u = 0 in the passive case, yet the motor makes the virtual spring and damper: 4 N is below
    what they need at El Centro, so the passive row carries `!` and the run fails."""
    cfg = _config(tmp_path, "motor_force_n: 200.0", "motor_force_n: 4.0")
    rc, out, err = _run("simulate", "--config", str(cfg), *SHORT)
    assert rc == 4
    assert _row(out, "passive").split()[8].endswith("!")  # the motor column
    assert "run failed: el_centro passive: motor force" in err
    assert "(specimen.atmd.limits.motor_force_n)" in err


def test_a_velocity_or_power_limit_marks_the_row_without_a_column(tmp_path):
    cfg = _config(tmp_path, "motor_force_n: 200.0", "motor_force_n: 200.0\n          velocity_m_s: 0.05\n"
                  "          power_w: 0.5")
    rc, out, err = _run("simulate", "--config", str(cfg), *SHORT)
    assert rc == 4 and _row(out, "pca_atmd").rstrip().endswith("!")
    assert "peak slider velocity" in out and "(specimen.atmd.limits.velocity_m_s)" in out
    assert "motor power" in err and "(specimen.atmd.limits.power_w)" in err
    rc, out, _ = _run("simulate", "--config", str(cfg), *SHORT, "--json")
    v = {(x["case"], x["quantity"]) for x in json.loads(out)[0]["limit_violations"]}
    assert {("pca_atmd", "velocity"), ("pca_atmd", "motor_power")} <= v


def test_saturate_clips_the_applied_whole_force_and_keeps_the_command(tmp_path):
    cfg = _config(tmp_path, "motor_force_n: 200.0", "motor_force_n: 4.0")
    _, out, _ = _run("simulate", "--config", str(cfg), *SHORT, "--saturate", "--json")
    obj = json.loads(out)[0]
    assert obj["saturation"]["motor_force_limit_N"] == [4.0]
    passive = obj["passive"]
    assert passive["peak_motor_force_N"] <= 4.0 * (1 + 1e-9) and passive["peak_command_force_N"] == 0.0
    assert not any(v["quantity"] == "motor_force" for v in obj["limit_violations"])
    assert any("motor saturated (--saturate)" in w for w in obj["warnings"])


def test_saturation_in_the_offline_loop_holds_every_sample_and_changes_nothing_below_it():
    s = load_specimen(PAPER)
    rng = np.random.default_rng(3)
    xg = rng.standard_normal(2000) * 0.5
    free = simulate(s, xg, "passive")
    kd, cd = s.atmd.stiffness, s.atmd.damping
    whole = free.force[:, 0] + kd * free.stroke[:, 0] + cd * free.rel_velocity[:, 0]
    F = 0.5 * float(np.max(np.abs(whole)))
    sat = simulate(s, xg, "passive", saturate=(F,))
    applied = sat.applied_force[:, 0] + kd * sat.stroke[:, 0] + cd * sat.rel_velocity[:, 0]
    assert np.max(np.abs(applied)) <= F * (1 + 1e-12)
    assert np.any(np.abs(applied) >= F * (1 - 1e-12)) and np.all(sat.force == 0.0)
    same = simulate(s, xg, "passive", saturate=(10 * float(np.max(np.abs(whole))),))
    assert same.applied_force is None and np.array_equal(same.stroke, free.stroke)


def test_saturate_without_a_motor_force_limit_is_one_line_exit_2(tmp_path):
    bare = tmp_path / "no_motor_limit.yaml"
    bare.write_text("".join(ln for ln in TALL2.read_text().splitlines(keepends=True)
                            if "motor_force_n:" not in ln))
    rc, out, err = _run("simulate", "--config", str(bare), "--no-noise", "--duration", "2", "--saturate")
    assert rc == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "--saturate: the config gives no motor force limit" in lines[0]
    assert "specimen.atmds.floor10.limits.motor_force_n" in lines[0] and "Traceback" not in err


def test_a_baseline_beyond_the_atmds_limits_ends_its_row_in_a_mark_and_exits_4(tmp_path):
    """The same device passive, H2-optimal, strokes 3.9 cm at El Centro: beyond a 3 cm guide. The
    slider-only TMD has a real spring: its stroke is checked, its force is not a motor's."""
    cfg = _config(tmp_path, "stroke_m: 0.2185", "stroke_m: 0.03")
    rc, out, err = _run("baselines", "--config", str(cfg), "--record", "el_centro", "--passive-only")
    assert rc == 4
    rows = {ln.split("|")[1].strip(): ln for ln in out.splitlines() if ln.startswith("| ")}
    assert rows["same device, H2-optimal"].endswith(" !")
    assert not rows["same device, configured tuning"].endswith("!")
    assert "run failed: same device, H2-optimal (el_centro): peak stroke" in err
    rc, _, _ = _run("baselines", "--config", str(cfg), "--record", "el_centro", "--passive-only",
                    "--allow-limit-violations")
    assert rc == 0
