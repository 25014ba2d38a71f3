"""The decentralised local-sensor output feedback baseline: each unit's command is its own sensors
times its own gains, its cost lies between the full-state LQR's and the passive devices', and its
gradient is the cost's."""

from __future__ import annotations

import numpy as np
import pytest
from pcatmd_control.config.specimen import load_specimen
from pcatmd_control.design.lqr import lqr_gain
from pcatmd_sim.plant.local_feedback import CostProblem, local_measurements, local_sof
from pcatmd_sim.plant.offline import simulate
from pcatmd_sim.plant.run_inputs import load_input

from tests.helpers.paths import REPO

#: A weight near the tall configs' equal-peak-force designs (q_scale 0.002-0.003).
Q_TALL = 3e-3


@pytest.fixture(scope="module")
def tall3():
    return load_specimen(REPO / "config" / "sadek_10storey_3atmd.yaml")


@pytest.fixture(scope="module")
def design3(tall3):
    return local_sof(tall3, Q_TALL)


def test_each_units_command_is_its_own_floor_acceleration_stroke_and_velocity_times_its_gains(
        tall3, design3) -> None:
    # Simulated as u = -K_eq z_s; the command must still be the local law of the unit's own sensors
    # at the same sample. The simulator reports a floor's acceleration at t_k with the command held
    # over the previous step (D_sa u[k-1]); the law sees it with the command it produces (Eq. 13's
    # algebraic loop, D_sa u[k]).
    xg = load_input(tall3, "el_centro", None)
    r = simulate(tall3, xg, "lqr", lqr_gain=design3.lqr_gain)
    assert np.max(np.abs(r.force)) > 1e3
    _, D = local_measurements(tall3.structure_model())
    du = r.force - np.vstack([np.zeros((1, r.force.shape[1])), r.force[:-1]])
    for i, a in enumerate(tall3.system.atmds):
        acc = r.floor_abs_accel[:, a.floor - 1] + du @ D[3 * i]
        local = design3.gains[i] @ np.vstack([acc, r.stroke[:, i], r.rel_velocity[:, i]])
        assert np.max(np.abs(local - r.force[:, i])) <= 1e-6 * np.max(np.abs(r.force[:, i]))


def test_the_local_design_costs_more_than_the_full_state_lqr_and_less_than_no_control(tall3, design3) -> None:
    # The LQR minimises the same cost over every state feedback: a lower bound for any local law.
    prob = CostProblem.build(tall3, Q_TALL)
    j_lqr = prob.state_cost(-lqr_gain(tall3, Q_TALL))[0]
    j_passive = prob.cost(np.zeros((3, 3)))[0]
    assert j_lqr < design3.cost < j_passive
    assert design3.spectral_radius < 1.0


def test_the_gradient_is_the_costs_derivative(tall3, design3) -> None:
    prob = CostProblem.build(tall3, Q_TALL)
    g0 = 0.5 * design3.gains
    J, grad = prob.cost(g0)
    for i, j in ((0, 0), (1, 1), (2, 2), (0, 2)):
        h = 1e-6 * max(abs(g0[i, j]), 1.0)
        up, dn = g0.copy(), g0.copy()
        up[i, j] += h
        dn[i, j] -= h
        fd = (prob.cost(up)[0] - prob.cost(dn)[0]) / (2 * h)
        assert grad[i, j] == pytest.approx(fd, rel=1e-4, abs=1e-9 * J)


def test_more_weight_on_the_structure_asks_for_more_force(tall3) -> None:
    low = local_sof(tall3, 1e-4)
    high = local_sof(tall3, 1e-2, start=low.gains)
    assert np.max(np.abs(high.gains[:, 0])) > np.max(np.abs(low.gains[:, 0]))
