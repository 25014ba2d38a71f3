"""The delay margin: the sampled closed loop with the command held d extra samples
(pcatmd_control.law.command_delay), its constraint in the robust design for one and for N ATMDs, and
the config key ``design.robustness.command_delay_samples``."""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest
import yaml
from pcatmd_control.config.robustness_config import RobustnessSpec, robustness_from_parameters
from pcatmd_control.config.specimen import load_specimen
from pcatmd_control.design.decentralised_design import design_decentralised_gains, robustness_report
from pcatmd_control.design.design_cache import fingerprint
from pcatmd_control.design.gain_design import design_phase_gains
from pcatmd_control.errors import ConfigError
from pcatmd_control.law.command_delay import (
    delay_margin,
    delay_margin_report,
    delayed_loop_matrices,
    delayed_sampled_loop,
    delayed_spectral_radii,
)
from pcatmd_control.law.phase_control import PhaseControlLaw
from pcatmd_control.model.complete_model import PAPER_GAINS, PhaseGains
from pcatmd_sim.plant.shaking_table import ShakingTablePlant

#: The robust default before the delay constraint (design.robustness without command_delay_samples).
OLD_ROBUST_DEFAULT = PhaseGains(1014.7296041397749, 0.7023201914997504)
#: The `--nominal` optimum on the paper's specimen.
NOMINAL = PhaseGains(1471.6321, 0.7007)


def _with_delay(specimen, D: int):
    rob = dataclasses.replace(specimen.design.robustness, command_delay_samples=D)
    return dataclasses.replace(specimen, design=dataclasses.replace(specimen.design, robustness=rob))


@pytest.fixture(scope="module")
def default_design(specimen):
    return design_phase_gains(specimen)


def test_zero_delay_loop_is_the_sampled_closed_loop(specimen):
    model = specimen.complete_model()
    for g in (PAPER_GAINS, OLD_ROBUST_DEFAULT):
        np.testing.assert_allclose(delayed_sampled_loop(model, g, 0), model.sampled_closed_loop(g), rtol=0,
                                   atol=1e-12)


@pytest.mark.parametrize("d", [0, 1, 2])
def test_delayed_loop_is_the_plant_holding_the_command_d_samples(specimen, d):
    """The model against the shaking-table plant (force mode) driven step by step, the command
    applied d samples after the sample it answers (what a d-sample-late controller gets: the
    plant holds the latest command it has), the filter and Eq. 12 as the nodes run them."""
    rng = np.random.default_rng(5)
    xg = np.convolve(rng.normal(0.0, 1.0, 400), np.hanning(20), mode="same")
    # The linear plant the model describes: no end stop, no motor limit.
    plant = ShakingTablePlant(specimen, xg, end_stop_m=math.inf, motor_force_limit_n=math.inf)
    filt = copy.deepcopy(specimen.filter)
    filt.reset()
    law = PhaseControlLaw(PAPER_GAINS)
    sent: list[float] = []
    stroke_plant = []
    for _ in range(xg.size):
        s = plant.sample()
        stroke_plant.append(s.true_stroke)
        u, _sat = law.force(s.rel_velocity, filt.step(s.measured_accel))
        sent.append(u)
        plant.advance(sent[-1 - d] if len(sent) > d else 0.0)
    model = specimen.complete_model()
    A_cl = delayed_sampled_loop(model, PAPER_GAINS, d)
    E = np.zeros(A_cl.shape[0])
    E[: model.n_states] = model.E[:, 0]
    row = np.zeros(A_cl.shape[0])
    row[: model.structure.n_states] = model.structure.stroke_row(0)
    x = np.zeros(A_cl.shape[0])
    stroke_model = []
    for a in xg:
        stroke_model.append(row @ x)
        x = A_cl @ x + E * a
    scale = np.max(np.abs(stroke_plant))
    assert scale > 0
    np.testing.assert_allclose(stroke_model, stroke_plant, rtol=0, atol=1e-9 * scale)


def test_old_default_and_nominal_gains_lose_the_loop_at_two_and_one_samples(specimen):
    """The full sampled loop confirms the velocity-loop estimate: the robust gains designed
    without the delay constraint are unstable with the command held 2 samples, `--nominal`'s
    with 1, the paper's stay stable up to 3."""
    model = specimen.complete_model()
    old = delayed_spectral_radii(model, OLD_ROBUST_DEFAULT, 3)
    assert old[0] < 1 and old[1] < 1 and old[2] > 1.1 and old[3] > 1.1
    nom = delayed_spectral_radii(model, NOMINAL, 3)
    assert nom[0] < 1 and min(nom[1:]) > 1.1
    assert delay_margin(model, OLD_ROBUST_DEFAULT) == 1
    assert delay_margin(model, NOMINAL) == 0
    assert delay_margin(model, PAPER_GAINS) == 3


def test_default_robust_design_keeps_the_loop_stable_with_the_command_held_up_to_two_samples(
        specimen, default_design):
    assert specimen.design.robustness.command_delay_samples == 2
    model = specimen.complete_model()
    radii = delayed_spectral_radii(model, default_design.gains, 2)
    assert max(radii) <= specimen.design.max_spectral_radius + 1e-9 and max(radii) < 1.0
    assert delay_margin(model, default_design.gains) >= 2
    # The constraint is what holds the gains back here, and it costs little J.
    assert default_design.active == ("command delay 2 samples",), default_design.margin_reason
    assert default_design.gains.Ga < OLD_ROBUST_DEFAULT.Ga
    assert 0 < default_design.cost_of_robustness_pct < 0.5


def test_a_design_asked_for_three_samples_keeps_three(specimen, default_design):
    s3 = _with_delay(specimen, 3)
    d3 = design_phase_gains(s3)
    model = specimen.complete_model()
    assert max(delayed_spectral_radii(model, d3.gains, 3)) < 1.0
    assert d3.cost_J > default_design.cost_J


def test_without_the_delay_constraint_the_design_is_decided_by_the_gain_margin(specimen):
    d0 = design_phase_gains(_with_delay(specimen, 0))
    assert d0.active == ("Ga x 2",), d0.margin_reason
    assert d0.gains.Ga == pytest.approx(OLD_ROBUST_DEFAULT.Ga, rel=1e-4)
    assert delayed_spectral_radii(specimen.complete_model(), d0.gains, 2)[2] > 1.0


def test_decentralised_design_keeps_the_same_delay_margin_as_the_one_atmd_design(specimen, default_design,
                                                                                 repo_root):
    """The N-ATMD path (one ATMD given as a list) takes the delay constraint from the same place."""
    d = design_decentralised_gains(specimen)
    assert "command delay 2 samples" in d.active
    model = specimen.complete_model()
    assert max(delayed_spectral_radii(model, d.gains, 2)) < 1.0
    assert d.gains[0].Ga == pytest.approx(default_design.gains.Ga, rel=1e-4)
    assert d.gains[0].ga == pytest.approx(default_design.gains.ga, rel=1e-4)
    # Its report says the delay margin holds; the gains designed without it do not keep it.
    assert d.robustness["command_delay"]["within_limit"] and d.robustness["all_held"]
    old = robustness_report(specimen, (OLD_ROBUST_DEFAULT,))
    assert old["command_delay"]["spectral_radius_by_delay"][2] > 1.0
    assert not old["command_delay"]["within_limit"] and not old["all_held"]
    # Two ATMDs' loop matrices: each ATMD's command has its own d registers.
    two = load_specimen(repo_root / "config" / "sadek_10storey_2atmd.yaml").complete_model()
    A_d, B_d, V_d = delayed_loop_matrices(two, 2)
    n = two.n_states
    assert A_d.shape == (n + 6, n + 6) and B_d.shape == (n + 6, 2) and V_d.shape == (4, n + 6)


def test_delay_margin_report_in_samples_and_ms(specimen):
    model = specimen.complete_model()
    r = delay_margin_report(model, PAPER_GAINS, 5)
    assert r["samples"] == 3 and r["ms"] == pytest.approx(15.0) and not r["at_least"]
    assert len(r["spectral_radius_by_delay"]) == 6 and r["spectral_radius_by_delay"][4] > 1
    r = delay_margin_report(model, PAPER_GAINS, 2)
    assert r["samples"] == 2 and r["at_least"]


@pytest.mark.parametrize("value, why", [(11, "0..10"), (-1, "0..10"), (2.5, "whole number"),
                                         ("two", "whole number"), (True, "whole number")])
def test_command_delay_samples_is_a_whole_number_of_samples_in_0_to_10(value, why):
    key = "specimen.design.robustness.command_delay_samples"
    with pytest.raises(ConfigError) as err:
        robustness_from_parameters({key: value})
    msg = str(err.value)
    assert key in msg and why in msg and "\n" not in msg
    assert robustness_from_parameters({key: 3}).command_delay_samples == 3
    assert RobustnessSpec().command_delay_samples == 2


def test_a_bad_command_delay_in_the_config_is_one_line_and_exit_2(tmp_path, paper_config, capsys):
    from pcatmd_sim.cli import main

    tree = yaml.safe_load(paper_config.read_text())
    tree["/**"]["ros__parameters"]["specimen"]["design"]["robustness"]["command_delay_samples"] = 12
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(yaml.safe_dump(tree))
    rc = main(["design", "--config", str(cfg), "--out", str(tmp_path / "out"), "--no-plots"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert "design.robustness.command_delay_samples" in err[-1] and "0..10" in err[-1]
    assert "Traceback" not in "\n".join(err)


def test_the_design_cache_key_depends_on_the_command_delay(specimen):
    assert fingerprint(specimen) != fingerprint(_with_delay(specimen, 3))
    assert fingerprint(specimen) == fingerprint(_with_delay(specimen, 2))


def test_every_robustness_key_is_a_specimen_parameter_the_nodes_accept(paper_config):
    """The nodes load the same config file: a design key they did not know would stop them."""
    from pcatmd_control.config.specimen import read_parameter_file
    from pcatmd_control.nodes.parameters import SPECIMEN, specimen_specs

    for name in RobustnessSpec.__dataclass_fields__:
        assert f"specimen.design.robustness.{name}" in SPECIMEN, name
    params = read_parameter_file(paper_config)
    assert params["specimen.design.robustness.command_delay_samples"] == 2
    names = {s.name for s in specimen_specs(params)}
    assert "specimen.design.robustness.command_delay_samples" in names
