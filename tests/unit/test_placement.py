"""ATMD placement by mode shapes (pcatmd_control.design.placement)."""

from __future__ import annotations

import numpy as np
import pytest
from pcatmd_control.config.bundled_buildings import load_bundled_building
from pcatmd_control.design.placement import (
    PAPER_SLIDER_FRACTION,
    Placement,
    mode_shapes,
    place_atmds,
    tuned_atmds,
)
from pcatmd_control.errors import ConfigError
from pcatmd_control.model.building import Damping, ShearBuilding


@pytest.fixture(scope="module")
def sadek() -> ShearBuilding:
    return load_bundled_building("sadek_1997_10storey").building


def test_first_mode_rule_takes_the_floors_of_largest_mode_1_amplitude(sadek):
    assert [(p.floor, p.target_mode) for p in place_atmds(sadek, 1)] == [(10, 1)]
    assert [p.floor for p in place_atmds(sadek, 2)] == [10, 9]
    three = place_atmds(sadek, 3)
    assert [p.floor for p in three] == [10, 9, 8]
    assert [p.amplitude for p in three] == pytest.approx([1.0, 0.9718, 0.9184], abs=1e-4)
    assert all(p.frequency_hz == pytest.approx(0.5004, abs=1e-4) for p in three)


def test_modes_rule_tunes_by_participation_at_each_modes_largest_free_amplitude(sadek):
    three = place_atmds(sadek, 3, "modes")
    assert [(p.floor, p.target_mode) for p in three] == [(10, 1), (9, 2), (6, 3)]
    assert [p.participation_pct for p in three] == pytest.approx([80.06, 11.77, 4.13], abs=0.01)
    # Mode 2 and 3 also peak at the roof, which mode 1 took: they go to their largest free floor.
    _, shapes = mode_shapes(sadek)
    taken: set[int] = set()
    for p in three:
        amp = np.abs(shapes[:, p.target_mode - 1])
        assert np.argmax(amp) == 9  # every one of these modes peaks at the roof
        assert p.amplitude == pytest.approx(max(amp[f - 1] for f in range(1, 11) if f not in taken))
        taken.add(p.floor)


def test_every_placement_is_the_largest_amplitude_among_free_floors():
    b = ShearBuilding((3.0, 2.0, 5.0, 1.0, 4.0, 2.5), (9e4, 7e4, 8e4, 3e4, 6e4, 2e4),
                      Damping("modal", (0.02,)))
    _, shapes = mode_shapes(b)
    for strategy in ("first_mode", "modes"):
        taken: set[int] = set()
        for p in place_atmds(b, 4, strategy):
            amp = np.abs(shapes[:, p.target_mode - 1])
            assert amp[p.floor - 1] == pytest.approx(max(amp[f - 1] for f in range(1, 7) if f not in taken))
            taken.add(p.floor)
        assert len(taken) == 4


def test_equal_amplitudes_go_to_the_higher_floor():
    # m1 = 2 m2 and k1 = 2 k2 make mode 2 exactly [1, -1]: equal |shape| on both floors.
    b = ShearBuilding((2.0, 1.0), (2.0e4, 1.0e4), Damping("modal", (0.02,)))
    _, shapes = mode_shapes(b)
    assert abs(shapes[0, 1]) == pytest.approx(abs(shapes[1, 1]))
    assert place_atmds(b, 1, "modes")[0].floor == 2
    assert [p.floor for p in place_atmds(b, 2, "modes")] == [2, 1]


def test_tuned_atmds_share_the_mass_and_are_tuned_to_their_mode(sadek):
    total = 0.02 * sum(sadek.floor_masses)
    for n in (1, 2, 3):
        atmds = tuned_atmds(sadek, place_atmds(sadek, n), total)
        assert sum(a.moving_mass for a in atmds) == pytest.approx(total, rel=1e-12)
        for a in atmds:
            assert a.slider_mass / a.moving_mass == pytest.approx(PAPER_SLIDER_FRACTION)
            f = np.sqrt(a.stiffness / a.moving_mass) / (2 * np.pi)
            assert f == pytest.approx(sadek.natural_frequencies_hz()[0], rel=1e-12)
            zeta = a.damping / (2 * a.moving_mass * 2 * np.pi * f)
            assert zeta == pytest.approx(0.2, rel=1e-12)


def test_paper_atmd_is_what_tuned_atmds_gives_for_the_paper_frame(specimen):
    b = specimen.system.building
    (a,) = tuned_atmds(b, place_atmds(b, 1), 1.40 + 3.73)
    assert a.floor == 3
    assert a.slider_mass == pytest.approx(1.40) and a.inertial_mass == pytest.approx(3.73)
    # Table 2 prints kd = 413.865 N/m, cd = 18.436 N·s/m (ratio 1.0, ζ 0.2 on md + mi); tuned to
    # the computed 1.42926 Hz they come out 413.713 and 18.433 (Table 2 tuned to about 1.4295 Hz).
    assert a.stiffness == pytest.approx(specimen.atmd.stiffness, rel=5e-4)
    assert a.damping == pytest.approx(specimen.atmd.damping, rel=5e-4)


@pytest.mark.parametrize(("n", "strategy", "match"), [
    (0, "first_mode", r"integer in 1\.\.10"),
    (11, "first_mode", r"integer in 1\.\.10"),
    (2.0, "first_mode", "integer"),
    (2, "everywhere", "strategy must be one of first_mode, modes"),
])
def test_bad_placement_requests_are_refused(sadek, n, strategy, match):
    with pytest.raises(ConfigError, match=match):
        place_atmds(sadek, n, strategy)


def test_bad_tuning_requests_are_refused(sadek):
    p = place_atmds(sadek, 2)
    with pytest.raises(ConfigError, match="total moving mass"):
        tuned_atmds(sadek, p, 0.0)
    with pytest.raises(ConfigError, match="two ATMDs on one floor"):
        tuned_atmds(sadek, (p[0], p[0]), 100.0)
    with pytest.raises(ConfigError, match="floor 11"):
        tuned_atmds(sadek, (Placement(11, 1, 0.5, 1.0, 80.0),), 100.0)
    with pytest.raises(ConfigError, match="slider fraction"):
        tuned_atmds(sadek, p, 100.0, slider_fraction=0.0)
