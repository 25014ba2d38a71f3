"""Limits on what the hardware delivers: the motor's whole force u + kd·s + cd·ṡ (Eq. 2's slider
row), the slider's velocity and the motor's power, per ATMD in either config form; imposed in the
gain design (design.response_limits.motor_force_peak_n / velocity_peak_m_s) and checked in every
simulation."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from pcatmd_control.config.specimen import (
    SpecimenLimits,
    load_specimen,
    read_parameter_file,
    specimen_from_parameters,
)
from pcatmd_control.design.gain_design import design_phase_gains, design_problem
from pcatmd_control.design.response_limits import ResponseLimits
from pcatmd_control.errors import ConfigError
from pcatmd_sim.plant.failures import run_failures
from pcatmd_sim.plant.metrics import motor_force
from pcatmd_sim.plant.offline import simulate


@pytest.fixture(scope="module")
def tall(repo_root):
    return load_specimen(repo_root / "config" / "sadek_10storey.yaml")


def _with_limits(specimen, **limits):
    lim = ResponseLimits(stroke_peak_m=None, force_peak_n=None, peak_factor=3.0, ground_psd_m2_s3=0.035,
                         **limits)
    return dataclasses.replace(specimen, design=dataclasses.replace(specimen.design, response_limits=lim))


def test_a_motor_force_limit_binds_the_whole_force_not_only_u_in_design_and_white_noise_run(tall):
    """On the tall building's roof ATMD the virtual spring and damper dominate the motor's force: a
    limit on the whole force (150 kN peak, factor 3) ends the design on it, the design's RMS of u
    alone is well below it, and the offline simulator under white ground acceleration of the stated
    PSD gives that RMS of metrics.motor_force (the row kd·stroke + cd·v_rel + u is the simulator's)."""
    s = _with_limits(tall, motor_force_peak_n=150000.0)
    d = design_phase_gains(s, robust=False)
    (rms,) = design_problem(s).output_rms(d.G)
    assert rms == pytest.approx(150000.0 / 3.0, rel=1e-5)
    assert "RMS motor force floor10" in d.margin_reason
    n = int(400 / s.dt)
    xg = np.random.default_rng(5).standard_normal(n) * s.design.response_limits.excitation_scale(s.dt)
    r = simulate(s, xg, "pca_atmd", d.all_gains, noise=np.zeros((n, 1)))
    f = motor_force(r.stroke[:, 0], r.rel_velocity[:, 0], r.force[:, 0], s.atmd)[n // 10:]
    u = r.force[n // 10:, 0]
    assert float(np.sqrt(np.mean(f**2))) == pytest.approx(150000.0 / 3.0, rel=0.15)
    assert float(np.sqrt(np.mean(u**2))) < 0.5 * 150000.0 / 3.0


def test_a_velocity_limit_holds_for_each_of_several_atmds(repo_root):
    s = load_specimen(repo_root / "config" / "sadek_10storey_2atmd.yaml")
    s = _with_limits(s, velocity_peak_m_s=0.3)
    p = design_problem(s)
    assert [o.name for o in p.output_limits if o.name.startswith("velocity")] == ["velocity floor10",
                                                                                  "velocity floor9"]
    from pcatmd_control.design.decentralised_design import design_decentralised_gains

    d = design_decentralised_gains(s, robust=False)
    rms = p.output_rms(d.G)
    vel = [r for o, r in zip(p.output_limits, rms, strict=True) if o.name.startswith("velocity")]
    assert max(vel) <= 0.1 * (1 + 1e-6)


def _tall_params(repo_root, extra):
    p = read_parameter_file(repo_root / "config" / "sadek_10storey_2atmd.yaml")
    p.update(extra)
    return p


def test_each_listed_atmd_reads_its_own_limits(repo_root):
    s = specimen_from_parameters(_tall_params(repo_root, {
        "specimen.atmds.floor10.limits.motor_force_n": 50000.0,
        "specimen.atmds.floor10.limits.power_w": 2e4,
        "specimen.atmds.floor9.limits.velocity_m_s": 0.5}))
    base = load_specimen(repo_root / "config" / "sadek_10storey_2atmd.yaml").atmd_limits
    expected = (dataclasses.replace(base[0], motor_force_n=50000.0, power_w=2e4),
                dataclasses.replace(base[1], velocity_m_s=0.5))
    assert s.atmd_limits == expected and expected[0] != expected[1]
    assert s.atmd_view("floor9").limits == expected[1]


@pytest.mark.parametrize(("key", "value", "message"), [
    ("velocity_m_s", -1.0, "must be > 0"),
    ("power_w", "fast", "expected a number"),
    ("force_n", 1.0, "unknown key"),
])
def test_a_bad_atmd_limit_is_refused_in_one_line(repo_root, key, value, message):
    full = f"specimen.atmds.floor9.limits.{key}"
    with pytest.raises(ConfigError) as err:
        specimen_from_parameters(_tall_params(repo_root, {full: value}))
    assert f"{full}: {message}" in str(err.value) and "\n" not in str(err.value)


def test_velocity_and_power_beyond_their_limits_fail_the_run_per_atmd():
    t = np.arange(4) * 0.005
    stroke = np.zeros((4, 2))
    vel = np.array([[0.1, 0.1], [0.2, 0.9], [0.1, 0.1], [0.0, 0.0]])
    motor = np.array([[10.0, 10.0], [10.0, 10.0], [500.0, 10.0], [0.0, 0.0]])
    lims = (SpecimenLimits(power_w=40.0), SpecimenLimits(velocity_m_s=0.5))
    out = run_failures("rec pca_atmd", t, stroke, motor, lims, names=("a", "b"), rel_velocity=vel)
    assert len(out) == 2
    out = sorted(out, key=lambda line: "velocity" in line)
    assert ("motor power (a) 50.0 W beyond the specimen's limit 40.0 W "
            "(specimen.atmds.a.limits.power_w)") in out[0]
    assert "t=0.010 s" in out[0]
    assert "velocity (b) 0.900 m/s beyond the specimen's limit 0.500 m/s" in out[1] and "t=0.005 s" in out[1]


def test_the_motors_whole_force_holds_the_rotating_inertia_as_eq_2_says():
    """Eq. 2's slider row: the motor's force -(u + kd·s + cd·ṡ) accelerates the slider
    (md·ẍ_d,abs) and the screw's rotating parts (mi·s̈); so metrics.motor_force needs no inertia term
    beside it. Checked on the continuous model at random states, forces and ground accelerations,
    for each ATMD of a list-form config."""
    s = load_specimen(Path(__file__).resolve().parents[2] / "config" / "sadek_10storey_modes12.yaml")
    sm = s.structure_model()
    c = sm.continuous
    rng = np.random.default_rng(7)
    for _ in range(5):
        z = rng.standard_normal(sm.n_states)
        u = rng.standard_normal(s.n_atmds) * 1e4
        xg = float(rng.standard_normal())
        dz = c.A @ z + c.B @ u + c.E[:, 0] * xg
        for i, a in enumerate(s.system.atmds):
            s_dd = float(sm.relative_velocity_row(i) @ dz)
            floor_dd = float(sm.velocity_row(a.floor) @ dz)
            slider_abs = s_dd + floor_dd + xg
            f = motor_force(np.array([sm.stroke_row(i) @ z]), np.array([sm.relative_velocity_row(i) @ z]),
                            np.array([u[i]]), a)[0]
            assert a.slider_mass * slider_abs + a.inertial_mass * s_dd == pytest.approx(-f, rel=1e-9)
