"""A config that gives no filter gets one designed for its building (the loader's hook), and
``specimen_with_designed_filter`` is what ``pcatmd design --design-filter`` runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from pcatmd_control.config.filter_config import filter_spec_from_parameters, specimen_with_designed_filter
from pcatmd_control.config.specimen import load_specimen
from pcatmd_control.design.gain_design import phase_cost
from pcatmd_control.errors import ConfigError
from pcatmd_control.filter.filter_design import FilterDesignError, FilterSpec, design_filter_for_building
from pcatmd_control.filter.iir_filter import IirFilter
from pcatmd_control.model.complete_model import PAPER_GAINS


def _without_filter(paper_config: Path, tmp_path: Path, design: dict | None = None) -> Path:
    tree = yaml.safe_load(paper_config.read_text())
    spec = tree["/**"]["ros__parameters"]["specimen"]
    del spec["filter"]
    if design is not None:
        spec["filter"] = {"design": design}
    path = tmp_path / "no_filter.yaml"
    path.write_text(yaml.safe_dump(tree))
    return path


def test_config_without_filter_loads_with_the_designed_one(paper_config, tmp_path, specimen):
    s = load_specimen(_without_filter(paper_config, tmp_path))
    expected = design_filter_for_building(s.system.building, s.dt).filter
    assert np.array_equal(s.filter.sos, expected.sos)
    # On the paper frame that is the printed filter: same poles, same J at the paper's gains.
    assert s.filter.sos[:, 3:] == pytest.approx(IirFilter.paper().sos[:, 3:], rel=1e-9)
    assert phase_cost(s, PAPER_GAINS) == pytest.approx(phase_cost(specimen, PAPER_GAINS), rel=5e-4)


def test_filter_design_keys_in_the_config_are_honoured(paper_config, tmp_path):
    path = _without_filter(paper_config, tmp_path, {"phase_target_deg": 0.0, "next_phase_target_deg": -360.0})
    s = load_specimen(path)
    h = s.filter.frequency_response(s.system.building.natural_frequencies_hz()[:2], s.dt)
    assert np.degrees(np.angle(h)) == pytest.approx([0.0, 0.0], abs=1e-6)


def test_infeasible_design_in_the_config_is_one_error_naming_the_modes(paper_config, tmp_path):
    # The paper frame's mode 3 (7.27 Hz) is only 1.44x above mode 2: no filter of this structure.
    with pytest.raises(FilterDesignError, match=r"mode 3 .* mode 2 .*1\.44x apart"):
        load_specimen(_without_filter(paper_config, tmp_path, {"target_mode": 2}))


@pytest.mark.parametrize(("key", "value", "match"), [
    ("target_mode", 1.5, "specimen.filter.design.target_mode: expected a whole mode number"),
    ("target_mode", True, "specimen.filter.design.target_mode"),
    ("phase_target_deg", "zero", "specimen.filter.design.phase_target_deg: expected a finite number"),
    ("phase_tolerance_deg", 400.0, "specimen.filter.design: .*phase_tolerance_deg"),
])
def test_bad_filter_design_key_names_the_key(key, value, match):
    with pytest.raises(ConfigError, match=match):
        filter_spec_from_parameters({f"specimen.filter.design.{key}": value})


def test_spec_from_parameters_defaults_and_target_mode_fallback():
    assert filter_spec_from_parameters({}) == FilterSpec()
    assert filter_spec_from_parameters({}, target_mode=2).target_mode == 2
    p = {"x.design.target_mode": 3}
    assert filter_spec_from_parameters(p, prefix="x.design", target_mode=2).target_mode == 3


def test_specimen_with_designed_filter_replaces_only_the_filter(specimen):
    literal = FilterSpec(phase_target_deg=0.0, next_phase_target_deg=-360.0)
    s, d = specimen_with_designed_filter(specimen, literal)
    assert s.filter is d.filter and s.system is specimen.system and s.dt == specimen.dt
    assert s.gains == specimen.gains and s.design == specimen.design
    assert d.ok and d.mode_phase_deg[0] == pytest.approx(0.0, abs=1e-6)


def test_a_filter_for_another_sample_time_is_named_when_the_design_fails(paper_config, tmp_path):
    from pcatmd_control.config.filter_config import filter_mismatch_note

    assert filter_mismatch_note(load_specimen(paper_config)) == ""  # the paper's filter peaks at mode 1
    # The same coefficients at 50 Hz pass 0.38 Hz most: the first mode (1.43 Hz) gets 6.6 % of that.
    slow = tmp_path / "slow.yaml"
    slow.write_text(paper_config.read_text().replace("sample_time_s: 0.005", "sample_time_s: 0.02", 1))
    note = filter_mismatch_note(load_specimen(slow))
    assert "the filter passes 0.381 Hz most and the first mode (1.429 Hz) at 6.6 % of that" in note
    assert "sample_time_s = 0.02 s" in note and "Leave specimen.filter out" in note
