"""The multi-ATMD list form (pcatmd_control.config.atmd_config) and the 2- and 3-ATMD tall-building
configs written in it: they hold what placement, tuning and the filter designer give, and they build
a complete model with one filter per ATMD."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pcatmd_control.config.atmd_config import AtmdEntry, atmd_entries_from_parameters, atmds_parameter_tree
from pcatmd_control.config.bundled_buildings import load_bundled_building
from pcatmd_control.config.generated_configs import sadek_atmd_per_floor_parameters, tall_devices
from pcatmd_control.config.specimen import flatten, load_specimen, read_parameter_file
from pcatmd_control.design.placement import paper_mass_ratio, place_atmds
from pcatmd_control.errors import ConfigError
from pcatmd_control.filter.filter_design import design_filter_for_building
from pcatmd_control.model.building import BuildingWithAtmds
from pcatmd_control.model.complete_model import CompleteModel
from pcatmd_control.model.state_space import StructureModel

DT = 0.005


@pytest.fixture(scope="module")
def sadek():
    return load_bundled_building("sadek_1997_10storey").building


def _config(repo_root: Path, n: int) -> dict:
    return read_parameter_file(repo_root / "config" / f"sadek_10storey_{n}atmd.yaml")


@pytest.mark.parametrize("n, strategy, name", [(2, "first_mode", "2atmd"), (3, "first_mode", "3atmd"),
                                                (2, "modes", "modes12")])
def test_config_holds_placement_tuning_and_designed_filters(repo_root, sadek, n, strategy, name):
    params = read_parameter_file(repo_root / "config" / f"sadek_10storey_{name}.yaml")
    assert params == flatten(sadek_atmd_per_floor_parameters(n, strategy))
    entries = atmd_entries_from_parameters(params, sadek, DT)
    placements = place_atmds(sadek, n, strategy)
    expected = tall_devices(sadek, placements)
    assert len(entries) == n
    for e, p, a in zip(entries, placements, expected, strict=True):
        assert e.name == f"floor{p.floor}" and e.atmd.floor == p.floor and e.target_mode == p.target_mode
        for attr in ("slider_mass", "inertial_mass", "stiffness", "damping"):
            assert getattr(e.atmd, attr) == pytest.approx(getattr(a, attr), rel=1e-12)
        assert not e.filter_designed
    # Same total slider mass as the one-ATMD config.
    one = read_parameter_file(repo_root / "config" / "sadek_10storey.yaml")
    assert sum(e.atmd.slider_mass for e in entries) == pytest.approx(one["specimen.atmd.slider_mass_kg"],
                                                                      rel=1e-12)


def test_the_tall_devices_have_the_papers_mass_ratio_and_little_rotating_inertia(repo_root, sadek):
    """md over the roof-normalised modal mass of mode 1 is Table 2's 3.54 % (the paper's specimen
    gives 3.545 % on the same definition); mi is 5 % of md, not 2.7 times it."""
    one = load_specimen(repo_root / "config" / "sadek_10storey.yaml")
    (a,) = tall_devices(sadek, place_atmds(sadek, 1))
    for attr in ("slider_mass", "inertial_mass", "stiffness", "damping"):
        assert getattr(one.atmd, attr) == pytest.approx(getattr(a, attr), rel=1e-12)
    assert paper_mass_ratio(sadek, 10, one.atmd.slider_mass) == pytest.approx(0.0354, rel=1e-12)
    assert one.atmd.inertial_mass == pytest.approx(0.05 * one.atmd.slider_mass, rel=1e-12)
    paper = load_specimen(repo_root / "config" / "paper_specimen.yaml")
    assert paper_mass_ratio(paper.system.building, 3, paper.atmd.slider_mass) == pytest.approx(0.03545,
                                                                                                abs=5e-5)
    assert one.limits.motor_force_n == 218000.0 and one.limits.stroke_m == 1.0
    assert one.design.response_limits.motor_force_peak_n == 218000.0


def test_the_mode_2_unit_has_a_filter_that_passes_its_mode_at_zero_phase(repo_root, sadek):
    s = load_specimen(repo_root / "config" / "sadek_10storey_modes12.yaml")
    unit = s.entries[1]
    assert unit.target_mode == 2 and unit.atmd.floor == 9
    f = sadek.natural_frequencies_hz()
    h = unit.filter.frequency_response(f, DT)
    assert abs(h[1]) == pytest.approx(1.0, abs=0.01) and abs(np.angle(h[1], deg=True)) < 1.0
    assert abs(h[0]) < 0.3 and abs(h[2]) < 0.6  # modes 1 and 3 attenuated


def test_three_atmds_build_a_complete_model_with_one_filter_each(repo_root, sadek):
    entries = atmd_entries_from_parameters(_config(repo_root, 3), sadek, DT)
    system = BuildingWithAtmds(sadek, tuple(e.atmd for e in entries))
    model = CompleteModel.build(StructureModel.build(system, DT), tuple(e.filter for e in entries))
    n_filter_states = sum(e.filter.order for e in entries)
    assert model.n_atmds == 3
    assert model.n_states == 2 * (10 + 3) + n_filter_states
    # Passive (u = 0): the open loop is stable, and each filter block sees its own floor.
    assert model.spectral_radius(model.A) < 1.0
    assert model.D.shape == (3, 3)
    for i, e in enumerate(entries):
        c_sa, _ = model.structure.absolute_acceleration(e.atmd.floor)
        assert model.C_sa[i] == pytest.approx(c_sa)


def test_missing_filter_is_designed_for_the_atmds_target_mode(sadek):
    (e,) = _entries_for(sadek, [("roof", 10, None)])
    assert e.filter_designed
    assert np.array_equal(e.filter.sos, design_filter_for_building(sadek, DT).filter.sos)


def test_parameter_tree_round_trips(repo_root, sadek):
    entries = atmd_entries_from_parameters(_config(repo_root, 3), sadek, DT)
    params = flatten({"specimen": {"atmds": atmds_parameter_tree(entries)}})
    back = atmd_entries_from_parameters(params, sadek, DT)
    key = lambda x: (x.name, x.atmd, x.target_mode)  # noqa: E731
    assert [key(b) for b in back] == [key(e) for e in entries]
    assert all(np.array_equal(b.filter.sos, e.filter.sos) for b, e in zip(back, entries, strict=True))


def _entries_for(sadek, spec: list[tuple[str, int, list[float] | None]]) -> tuple[AtmdEntry, ...]:
    params: dict = {"specimen.atmds.names": [n for n, _, _ in spec]}
    for name, floor, sos in spec:
        base = f"specimen.atmds.{name}"
        params.update({f"{base}.floor": floor, f"{base}.slider_mass_kg": 100.0,
                       f"{base}.inertial_mass_kg": 50.0, f"{base}.stiffness_n_per_m": 1e3,
                       f"{base}.damping_n_s_per_m": 10.0})
        if sos is not None:
            params[f"{base}.filter.sos"] = sos
    return atmd_entries_from_parameters(params, sadek, DT)


@pytest.mark.parametrize(("spec", "match"), [
    ([("roof", 10, None), ("top", 10, None)],
     "specimen.atmds.top.floor: floor 10 already carries ATMD 'roof'"),
    ([("roof", 11, None)], r"specimen.atmds.roof.floor: must be in 1\.\.10"),
    ([("9th", 9, None)], "not a valid name"),
    ([("roof", 10, None), ("roof", 9, None)], "names must be unique"),
    ([("roof", 10, [1.0, 2.0])], "specimen.atmds.roof.filter.sos: .*6 numbers per section"),
])
def test_bad_list_entries_name_the_key(sadek, spec, match):
    with pytest.raises(ConfigError, match=match):
        _entries_for(sadek, spec)


def test_missing_names_and_missing_mass_are_named(sadek):
    with pytest.raises(ConfigError, match="specimen.atmds.names: missing key"):
        atmd_entries_from_parameters({}, sadek, DT)
    params = {"specimen.atmds.names": ["roof"], "specimen.atmds.roof.floor": 10}
    with pytest.raises(ConfigError, match="specimen.atmds.roof.slider_mass_kg: missing key"):
        atmd_entries_from_parameters(params, sadek, DT)
