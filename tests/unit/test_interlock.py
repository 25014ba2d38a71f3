"""The interlocks (pcatmd_control.law.interlock), the end stops (pcatmd_sim.plant.end_stop) and a failed
run that fails (exit 4 unless --allow-limit-violations)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pcatmd_control.config.specimen import SpecimenLimits, default_config_path, load_specimen
from pcatmd_control.law.interlock import DeadlineGuard, Interlock, InterlockSettings, clamp_motor_force
from pcatmd_control.model.building import Atmd
from pcatmd_control.model.complete_model import PAPER_GAINS
from pcatmd_sim.cli import main
from pcatmd_sim.plant.failures import RUN_FAILED_EXIT
from pcatmd_sim.plant.offline import simulate, simulate_stepwise
from pcatmd_sim.plant.shaking_table import ShakingTablePlant
from pcatmd_sim.plant.table5 import interlock_settings

ATMD = Atmd(floor=3, slider_mass=1.4, inertial_mass=3.73, stiffness=413.865, damping=18.436)
LIMITS = SpecimenLimits(stroke_m=0.2185, motor_force_n=200.0)


def test_clamp_keeps_the_motors_whole_force_and_the_command_within_the_limit():
    for u, s, v in [(500.0, 0.1, 0.5), (-500.0, -0.2, -1.0), (150.0, 0.2, 0.0), (-150.0, -0.2, -3.0)]:
        out, clamped = clamp_motor_force(u, s, v, ATMD.stiffness, ATMD.damping, 200.0)
        assert clamped
        assert abs(out) <= 200.0 and abs(out + ATMD.stiffness * s + ATMD.damping * v) <= 200.0 + 1e-9
    assert clamp_motor_force(10.0, 0.01, 0.1, ATMD.stiffness, ATMD.damping, 200.0) == (10.0, False)
    assert clamp_motor_force(1e6, 1.0, 1.0, ATMD.stiffness, ATMD.damping, math.inf) == (1e6, False)


def test_default_settings_come_from_the_specimen_and_inf_only_when_asked():
    s = InterlockSettings.for_atmd(ATMD, LIMITS)
    assert s.force_limit_n == 200.0 and s.stroke_trip_m == pytest.approx(0.9 * 0.2185)
    assert InterlockSettings.for_atmd(ATMD, LIMITS, math.inf).force_limit_n == math.inf
    none = InterlockSettings.for_atmd(ATMD, None)  # a list-form config: no limits
    assert none.force_limit_n == math.inf and none.stroke_trip_m == math.inf


def test_stroke_trip_latches_the_passive_tmd_until_rearmed():
    lock = Interlock(InterlockSettings.for_atmd(ATMD, LIMITS))
    assert lock.command(5.0, 0.10, 0.0, 0.0, 1.0) == 5.0
    assert lock.command(5.0, 0.197, 0.0, 0.0, 1.005) == 0.0
    assert lock.tripped and lock.trip_kind == "stroke" and lock.trip_t == 1.005 and lock.trips == 1
    assert lock.command(5.0, 0.0, 0.0, 0.0, 2.0) == 0.0  # latched: the stroke is back, still passive
    assert lock.rearm() and lock.command(5.0, 0.0, 0.0, 0.0, 2.005) == 5.0


@pytest.mark.parametrize("u, accel, kind", [(math.nan, 0.0, "divergence"), (5.0, math.inf, "divergence"),
                                            (2001.0, 0.0, "divergence"), (5.0, 51.0, "divergence")])
def test_divergence_detector_trips_on_non_finite_and_unphysical_values(u, accel, kind):
    lock = Interlock(InterlockSettings.for_atmd(ATMD, LIMITS))
    assert lock.command(u, 0.0, 0.0, accel, 0.5) == 0.0
    assert lock.trip_kind == kind and "divergence" in lock.trip_reason


def test_deadline_guard_trips_past_the_fraction_of_its_window():
    g = DeadlineGuard(window=10, max_fraction=0.2)
    assert not any(g.record(m) for m in [True, True, False, False, False])  # 2 of 10: at the limit
    assert g.record(True)  # 3 misses within 10 samples
    g2 = DeadlineGuard(window=10, max_fraction=0.2)
    # A miss every fifth sample (20 %) never trips, however long the run.
    assert not any(g2.record(k % 5 == 0) for k in range(1000))


PERIOD_NS = 5_000_000


def _answer_all(g: DeadlineGuard, stamps: list[int], late_ns: int = 0) -> bool:
    tripped, last = False, -1
    for ns in stamps:
        tripped = g.answer(ns, last, ns + late_ns, PERIOD_NS) or tripped
        last = ns
    return tripped


def test_deadline_guard_counts_no_miss_for_the_handshake_resends_of_sample_0():
    # The plant re-sends sample 0 with a fresh stamp every 0.1 s until the loop answers; then
    # ticks every period. The 19 periods between two re-sends are not skipped samples.
    g = DeadlineGuard(window=100, max_fraction=0.2)
    resends = [i * 100_000_000 for i in range(5)]
    run = [resends[-1] + k * PERIOD_NS for k in range(1, 300)]
    assert not _answer_all(g, resends + run)
    assert g.armed and g.misses == 0


def test_deadline_guard_once_armed_counts_skipped_and_late_samples():
    g = DeadlineGuard(window=100, max_fraction=0.2)
    assert not _answer_all(g, [k * PERIOD_NS for k in range(10)])
    # 21 samples skipped between two answered ones: more than 20 % of the window.
    assert g.answer(31 * PERIOD_NS, 9 * PERIOD_NS, 31 * PERIOD_NS, PERIOD_NS)
    late = DeadlineGuard(window=100, max_fraction=0.2)
    assert not _answer_all(late, [k * PERIOD_NS for k in range(21)], late_ns=2 * PERIOD_NS)
    assert late.misses == 20  # armed at the second sample: 20 late ones, at the limit
    assert late.answer(21 * PERIOD_NS, 20 * PERIOD_NS, 23 * PERIOD_NS, PERIOD_NS)  # the 21st trips


def test_deadline_guard_arms_after_a_window_when_the_loop_never_runs_at_the_sample_rate():
    # Every third sample answered (two skipped each time): never two answers one period apart,
    # the guard arms at the window's 100th answer and trips within the next 11 answers.
    g = DeadlineGuard(window=100, max_fraction=0.2)
    stamps = [3 * k * PERIOD_NS for k in range(120)]
    tripped_at = next(i for i in range(len(stamps))
                      if g.answer(stamps[i], stamps[i - 1] if i else -1, stamps[i], PERIOD_NS))
    assert 99 <= tripped_at <= 110


def test_end_stop_keeps_the_plant_finite_and_counts_the_impact():
    sp = load_specimen(default_config_path())
    xg = np.zeros(400)
    plant = ShakingTablePlant(sp, xg, "pca_atmd", "force")
    peak = 0.0
    for _ in range(399):
        plant.sample()
        plant.advance(-400.0)  # a constant push beyond the motor (clamped to 200 N) drives the slider out
        peak = max(peak, abs(float(plant.sample().true_stroke)))
    assert peak == pytest.approx(0.2185) and plant.end_stop.impacts[0] == 1
    assert plant.motor_saturated_samples[0] > 0


def test_offline_interlock_is_the_stepwise_loop_and_trips_on_a_large_record():
    sp = load_specimen(default_config_path())
    from pcatmd_sim.plant.run_inputs import load_input

    xg = load_input(sp, "el_centro", 200.0).accel[:1200]  # three times the paper's PGA
    lock = interlock_settings(sp)
    fast = simulate(sp, xg, "pca_atmd", PAPER_GAINS, interlock=lock, end_stop_m=0.2185)
    step = simulate_stepwise(sp, xg, "pca_atmd", PAPER_GAINS, interlock=lock, end_stop_m=0.2185)
    (status,) = fast.interlock
    assert status["interlock_trips"] == 1 and status["trip_k"] is not None
    np.testing.assert_array_equal(fast.stroke, step.stroke)
    k = status["trip_k"]
    assert np.all(fast.force[k:] == 0.0) and np.max(np.abs(fast.stroke)) <= 0.2185
    w = sp.atmd.stiffness * fast.stroke + sp.atmd.damping * fast.rel_velocity
    assert np.max(np.abs(fast.force + w)[:k]) <= 200.0 + 1e-9


def test_interlock_that_never_acts_leaves_the_linear_run_as_it_was():
    sp = load_specimen(default_config_path())
    from pcatmd_sim.plant.run_inputs import load_input

    xg = load_input(sp, "el_centro", 65.0).accel[:1000]
    plain = simulate(sp, xg, "pca_atmd", PAPER_GAINS)
    locked = simulate(sp, xg, "pca_atmd", PAPER_GAINS, interlock=interlock_settings(sp), end_stop_m=0.2185)
    np.testing.assert_array_equal(plain.stroke, locked.stroke)
    assert locked.interlock[0]["interlock_trips"] == 0


def test_simulate_exits_4_naming_the_trip_and_0_with_allow_limit_violations(capsys):
    args = ["simulate", "--record", "el_centro", "--pga-gal", "200", "--gains", "paper", "--no-noise"]
    assert main(args) == RUN_FAILED_EXIT
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("run failed:")]
    assert lines and "el_centro pca_atmd: interlock tripped" in lines[0] and " t=" in lines[0]
    assert main([*args, "--allow-limit-violations"]) == 0
    nominal = ["simulate", "--record", "el_centro", "--pga-gal", "65", "--gains", "paper", "--no-noise"]
    assert main(nominal) == 0


def test_a_command_held_at_the_clamp_trips_the_divergence_detector():
    lock = Interlock(InterlockSettings.for_atmd(ATMD, LIMITS))
    out = [lock.command(500.0 * (-1) ** k, 0.0, 0.0, 0.0, k * 0.005) for k in range(60)]
    assert lock.tripped and lock.trip_kind == "divergence" and "clamped" in lock.trip_reason
    assert abs(out[49]) == 200.0 and out[-1] == 0.0  # 51 clamped samples of 100 trip it
