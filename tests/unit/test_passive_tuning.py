"""The passive baseline's tuning: closed forms, the numerical optimum on the H2 cost, and that the
optimum is an optimum."""

from __future__ import annotations

import numpy as np
import pcatmd_control.design.passive_tuning as pt
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pcatmd_control.config.specimen import load_specimen
from pcatmd_control.errors import ConfigError
from pcatmd_control.model.building import Atmd, BuildingWithAtmds, Damping, ShearBuilding

from tests.helpers.paths import REPO


def _one_storey(mu: float, f_hz: float = 1.0, zeta: float = 0.0, mi: float = 0.0) -> BuildingWithAtmds:
    m = 1000.0
    frame = ShearBuilding((m,), (m * (2 * np.pi * f_hz) ** 2,), Damping("modal", (zeta,)))
    return BuildingWithAtmds(frame, (Atmd(1, mu * m, mi, 1.0, 1.0),))


@settings(max_examples=20, deadline=None)
@given(mu=st.floats(0.005, 0.1), f_hz=st.floats(0.3, 5.0))
def test_the_numerical_optimum_on_one_storey_is_warburtons_closed_form(mu: float, f_hz: float) -> None:
    system = _one_storey(mu, f_hz)
    opt = pt.optimal_passive(system, pt.displacement_weight(system, 1), start=(pt.Tuning(0.9 * f_hz, 0.05),))
    w = pt.warburton_optimum(mu)
    assert opt.tunings[0].frequency_hz / f_hz == pytest.approx(w.frequency_ratio, rel=1e-6)
    assert opt.tunings[0].damping_ratio == pytest.approx(w.damping_ratio, rel=1e-6)


def test_den_hartog_and_warburton_differ_as_published_for_two_percent() -> None:
    # Den Hartog (harmonic force): f = 1/1.02 = 0.98039, ζ = sqrt(0.06/8.48966) = 0.08407;
    # Warburton (white-noise base acceleration): f = 0.97548, ζ = 0.07019.
    dh, wb = pt.den_hartog_optimum(0.02), pt.warburton_optimum(0.02)
    assert dh.frequency_ratio == pytest.approx(0.980392, abs=1e-6)
    assert dh.damping_ratio == pytest.approx(0.084068, abs=1e-6)
    assert wb.frequency_ratio == pytest.approx(0.975478, abs=1e-6)
    assert wb.damping_ratio == pytest.approx(0.070191, abs=1e-6)


def test_the_optimum_is_no_worse_than_any_neighbour() -> None:
    spec = load_specimen(REPO / "config" / "paper_specimen.yaml")
    Q = pt.energy_weight(spec.system)
    opt = pt.optimal_passive(spec.system, Q)
    t = opt.tunings[0]
    for df, dz in ((1.01, 1.0), (0.99, 1.0), (1.0, 1.05), (1.0, 0.95)):
        near = pt.tuned_system(spec.system, [pt.Tuning(t.frequency_hz * df, t.damping_ratio * dz)])
        assert pt.h2_cost(near, Q) > opt.cost
    # The configured tuning (Table 2) is not the optimum of the same cost.
    assert pt.h2_cost(spec.system, Q) > opt.cost


def test_inertial_mass_tunes_on_the_moving_mass_and_absorbs_nothing() -> None:
    # mi acts on the relative motion only (Eq. 2): it enters the device's frequency but takes no
    # ground load, so the same md with extra mi is a worse absorber once both are tuned.
    plain, heavy = _one_storey(0.02), _one_storey(0.02, mi=60.0)
    c_plain = pt.optimal_passive(plain, pt.displacement_weight(plain, 1)).cost
    c_heavy = pt.optimal_passive(heavy, pt.displacement_weight(heavy, 1)).cost
    assert c_heavy > c_plain


def test_every_device_of_a_building_is_tuned_and_the_cost_falls() -> None:
    spec = load_specimen(REPO / "config" / "sadek_10storey_3atmd.yaml")
    Q = pt.energy_weight(spec.system)
    opt = pt.optimal_passive(spec.system, Q)
    assert len(opt.tunings) == 3 and opt.cost < opt.start_cost
    assert opt.cost < pt.h2_cost(spec.system, Q)


def test_tuning_of_reads_back_what_tuned_system_set() -> None:
    system = _one_storey(0.03)
    back = pt.tuning_of(pt.tuned_system(system, [pt.Tuning(0.97, 0.08)]).atmds[0])
    assert back.frequency_hz == pytest.approx(0.97, rel=1e-12)
    assert back.damping_ratio == pytest.approx(0.08, rel=1e-12)


@pytest.mark.parametrize("mu", [0.0, -0.1, 1.0, float("nan")])
def test_a_mass_ratio_outside_zero_one_is_refused_naming_it(mu: float) -> None:
    with pytest.raises(ConfigError, match="mass ratio"):
        pt.warburton_optimum(mu)


def test_a_wrong_number_of_tunings_is_refused() -> None:
    with pytest.raises(ConfigError, match="expected 1"):
        pt.tuned_system(_one_storey(0.02), [pt.Tuning(1, 0.1), pt.Tuning(1, 0.1)])


def test_the_stroke_limited_optimum_sits_on_the_limit_and_costs_more_than_the_free_one() -> None:
    system = _one_storey(0.05, 1.0, zeta=0.02)
    Q = pt.displacement_weight(system, 1)
    free = pt.optimal_passive(system, Q)
    sigma_free = float(pt.stroke_rms(free.system, 1.0)[0])
    limited = pt.optimal_passive_limited(system, Q, 0.5 * sigma_free, 1.0)
    assert float(pt.stroke_rms(limited.system, 1.0)[0]) == pytest.approx(0.5 * sigma_free, rel=1e-4)
    assert limited.cost > free.cost
    # Less stroke from the same mass: more damping.
    assert limited.tunings[0].damping_ratio > free.tunings[0].damping_ratio


def test_a_stroke_limit_the_free_optimum_keeps_changes_nothing() -> None:
    system = _one_storey(0.02, 2.0, zeta=0.02)
    Q = pt.displacement_weight(system, 1)
    free = pt.optimal_passive(system, Q)
    loose = pt.optimal_passive_limited(system, Q, 2.0 * float(pt.stroke_rms(free.system, 1.0)[0]), 1.0)
    assert loose.tunings == free.tunings
