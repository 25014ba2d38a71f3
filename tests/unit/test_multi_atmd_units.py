"""Several ATMDs on different modes: the modal coordinates that show spillover, and one unit failed
(passive or locked) -- pcatmd_sim.plant.atmd_units and `simulate --fail-unit / --modal`."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import run_pcatmd as _run
from helpers.paths import CONFIG, TALL2
from pcatmd_control.config.specimen import load_specimen
from pcatmd_control.errors import ConfigError
from pcatmd_control.model.complete_model import PhaseGains
from pcatmd_sim.plant.atmd_units import PASSIVE_GAINS, failed_gains, modal_coordinates, with_unit_locked
from pcatmd_sim.plant.offline import simulate

MODES12 = CONFIG / "sadek_10storey_modes12.yaml"


def test_a_floor_displacement_in_one_mode_shape_is_that_modal_coordinate_alone():
    b = load_specimen(TALL2).system.building
    _, phi = b.modes()  # rows top floor first
    x = np.vstack([2.0 * phi[::-1, 1], -0.5 * phi[::-1, 0]])  # columns floor 1..N
    q = modal_coordinates(x, b)
    assert q[0] == pytest.approx(np.eye(b.n_floors)[1] * 2.0, abs=1e-12)
    assert q[1] == pytest.approx(np.eye(b.n_floors)[0] * -0.5, abs=1e-12)


def test_a_failed_unit_is_passive_and_a_wrong_name_is_refused():
    g = (PhaseGains(1.0, 2.0), PhaseGains(3.0, 4.0))
    assert failed_gains(g, ("a", "b"), "b") == (g[0], PASSIVE_GAINS)
    with pytest.raises(ConfigError, match="'c' is not an ATMD of this config"):
        failed_gains(g, ("a", "b"), "c")


def test_a_locked_unit_leaves_the_uncontrolled_reference_unchanged_and_its_mass_on_its_floor():
    s = load_specimen(MODES12)
    locked, gains = with_unit_locked(s, (PhaseGains(1.0, 1.0), PhaseGains(2.0, 2.0)), "floor9")
    assert locked.names == ("floor10",) and gains == (PhaseGains(1.0, 1.0),)
    assert locked.entries[0].target_mode == 1 and locked.atmd_limits == s.atmd_limits[:1]
    xg = np.random.default_rng(1).standard_normal(600)
    a = simulate(s, xg, "uncontrolled").floor_disp
    b = simulate(locked, xg, "uncontrolled").floor_disp
    assert np.allclose(a, b, rtol=1e-9, atol=1e-12)
    masses = np.array(locked.system.building.floor_masses) - np.array(s.system.building.floor_masses)
    assert masses[8] == pytest.approx(s.system.atmds[1].slider_mass) and np.count_nonzero(masses) == 1


def test_a_bad_fail_unit_is_one_line_before_any_design():
    rc, out, err = _run("simulate", "--config", str(MODES12), "--fail-unit", "roof", "--duration", "2")
    assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert "--fail-unit: 'roof' is not an ATMD of this config (ATMDs: floor10, floor9)" in err
    rc, _, err = _run("simulate", "--config", str(MODES12), "--locked", "--duration", "2")
    assert rc == 2 and "--locked: goes with --fail-unit NAME" in err


def test_the_modal_view_and_a_failed_unit_run_through_simulate(tmp_path):
    gains = tmp_path / "gains.yaml"
    gains.write_text("/**:\n  ros__parameters:\n    gains:\n"
                     "      floor10: {Ga: 30000.0, ga: 1.5}\n      floor9: {Ga: 30000.0, ga: 1.5}\n")
    common = ("simulate", "--config", str(MODES12), "--gains", str(gains), "--no-noise", "--record", "kobe",
              "--duration", "20", "--modal", "--json", "--allow-limit-violations")
    import json

    rc, out, err = _run(*common)
    assert rc == 0, err
    (obj,) = json.loads(out)
    assert set(obj["modal_rms_ratio"]) == {"passive", "pca_atmd", "lqr"}
    assert len(obj["modal_rms_ratio"]["pca_atmd"]) == 3
    assert "mass ratio (the paper's definition" in err and "floor9 " in err
    rc, out, err = _run(*common, "--fail-unit", "floor9")
    (failed,) = json.loads(out)
    assert rc == 0 and "floor9 failed: its u = 0" in err
    assert [a["peak_force_N"] for a in failed["pca_atmd"]["atmds"]][1] == 0.0
    assert failed["passive"] == obj["passive"]
    rc, out, err = _run(*common, "--fail-unit", "floor9", "--locked")
    (locked,) = json.loads(out)
    assert rc == 0 and [a["name"] for a in locked["pca_atmd"]["atmds"]] == ["floor10"]
