"""design.response_limits (issue 11 pt 2): peak stroke / force per ATMD as RMS constraints of the
gain design under a stated white ground-acceleration PSD and peak factor; robust margins imposed on
the decentralised design; the paper's specimen unchanged (it has no limits)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import yaml
from pcatmd_control.config.robustness_config import RobustnessSpec
from pcatmd_control.config.specimen import load_specimen, specimen_from_parameters
from pcatmd_control.design.decentralised_design import design_decentralised_gains, robustness_report
from pcatmd_control.design.gain_design import design_phase_gains, design_problem
from pcatmd_control.design.response_limits import ResponseLimits
from pcatmd_control.errors import ConfigError
from pcatmd_sim.cli import main

PREFIX = "specimen.design.response_limits"


@pytest.fixture(scope="module")
def tall(repo_root):
    return load_specimen(repo_root / "config" / "sadek_10storey.yaml")


def _params(repo_root, **limits):
    from pcatmd_control.config.specimen import read_parameter_file

    p = read_parameter_file(repo_root / "config" / "sadek_10storey.yaml")
    p = {k: v for k, v in p.items() if not k.startswith(PREFIX)}
    p.update({f"{PREFIX}.{k}": v for k, v in limits.items()})
    return p


def test_the_tall_configs_carry_limits_and_the_paper_specimen_none(repo_root, paper_config):
    assert load_specimen(paper_config).design.response_limits is None
    assert design_problem(load_specimen(paper_config)).output_limits == ()
    lim = load_specimen(repo_root / "config" / "sadek_10storey.yaml").design.response_limits
    assert lim == ResponseLimits(stroke_peak_m=1.0, force_peak_n=None, peak_factor=3.0,
                                 ground_psd_m2_s3=0.035, motor_force_peak_n=218000.0)
    assert lim.stroke_rms_m == pytest.approx(1.0 / 3.0) and lim.rms("motor_force_peak_n") == pytest.approx(
        218000.0 / 3.0)


@pytest.mark.parametrize(("limits", "message"), [
    ({"stroke_peak_m": -1.0, "peak_factor": 3.0, "ground_psd_m2_s3": 0.035},
     f"{PREFIX}.stroke_peak_m: must be in [0.0001, 100] m, got -1.0"),
    ({"stroke_peak_m": 1.0, "peak_factor": 0.5, "ground_psd_m2_s3": 0.035},
     f"{PREFIX}.peak_factor: must be in [1, 10], got 0.5"),
    ({"force_peak_n": 1e4, "peak_factor": 3.0, "ground_psd_m2_s3": 0.0},
     f"{PREFIX}.ground_psd_m2_s3: must be in (0, 100] m²/s³, got 0.0"),
    ({"stroke_peak_m": "1 m", "peak_factor": 3.0, "ground_psd_m2_s3": 0.035},
     f"{PREFIX}.stroke_peak_m: expected a number, got '1 m'"),
    ({"stroke_peak_m": 1.0, "ground_psd_m2_s3": 0.035}, f"{PREFIX}.peak_factor: missing key"),
    ({"peak_factor": 3.0, "ground_psd_m2_s3": 0.035}, "give at least one of stroke_peak_m, force_peak_n"),
    ({"stroke_peak": 1.0, "peak_factor": 3.0, "ground_psd_m2_s3": 0.035},
     f"{PREFIX}.stroke_peak: unknown key"),
])
def test_bad_limits_are_refused_in_one_line(repo_root, limits, message):
    with pytest.raises(ConfigError) as err:
        specimen_from_parameters(_params(repo_root, **limits))
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_bad_limit_stops_the_design_command_with_exit_2(repo_root, tmp_path, capsys):
    tree = yaml.safe_load((repo_root / "config" / "sadek_10storey_3atmd.yaml").read_text())
    tree["/**"]["ros__parameters"]["specimen"]["design"]["response_limits"]["force_peak_n"] = -5.0
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(yaml.safe_dump(tree))
    rc = main(["design", "--config", str(cfg), "--out", str(tmp_path / "out"), "--no-plots", "--json"])
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert rc == 2 and cap.out == "" and "Traceback" not in cap.err and len(lines) == 1
    assert f"{PREFIX}.force_peak_n: must be in [0.001, 1e+09] N, got -5.0" in lines[0]


def test_rms_gradient_is_the_derivative(tall):
    p = design_problem(tall)
    G = design_phase_gains(tall, robust=False).G * 1.3
    rms, grads = p.output_rms_grad(G)
    assert rms == pytest.approx(p.output_rms(G), rel=1e-10)
    for j in range(G.shape[1]):
        d = np.zeros_like(G)
        d[0, j] = 1e-6 * abs(G[0, j])
        fd = (p.output_rms(G + d) - p.output_rms(G - d)) / (2 * d[0, j])
        assert np.array([g[0, j] for g in grads]) == pytest.approx(fd, rel=1e-4)


def test_a_binding_stroke_limit_holds_in_the_design_and_in_a_white_noise_run(tall):
    """Stroke limit 0.6 m peak / factor 3 beside the device's motor force limit: the design ends on
    it (RMS 0.2 m) instead of the optimum under a loose motor limit (an interior minimum), and the
    offline simulator under white ground acceleration of the stated PSD gives that RMS stroke (the
    G0/(2Δt) scaling of the constraint is the simulator's)."""
    lim = ResponseLimits(stroke_peak_m=0.6, force_peak_n=None, peak_factor=3.0, ground_psd_m2_s3=0.035,
                         motor_force_peak_n=218000.0)
    loose = dataclasses.replace(lim, stroke_peak_m=None, motor_force_peak_n=400000.0)
    s = dataclasses.replace(tall, design=dataclasses.replace(tall.design, response_limits=lim))
    free = dataclasses.replace(tall, design=dataclasses.replace(tall.design, response_limits=loose))
    d = design_phase_gains(s, robust=False)
    p_free = design_problem(s)  # the limited problem's RMS at the loose optimum
    G_free = design_phase_gains(free, robust=False).G
    assert p_free.output_rms(G_free)[0] > 0.22  # the limit binds
    rms = design_problem(s).output_rms(d.G)[0]
    assert rms == pytest.approx(0.2, rel=1e-5) and "RMS stroke floor10" in d.margin_reason
    from pcatmd_sim.plant.offline import simulate

    rng = np.random.default_rng(5)
    n = int(400 / s.dt)
    xg = rng.standard_normal(n) * lim.excitation_scale(s.dt)
    r = simulate(s, xg, "pca_atmd", d.all_gains, noise=np.zeros((n, 1)))
    stroke = r.stroke[n // 10:, 0]
    assert float(np.sqrt(np.mean(stroke**2))) == pytest.approx(0.2, rel=0.12)


def test_the_one_atmd_tall_design_keeps_its_motor_force_limit(tall):
    from pcatmd_control.design.gains import design_gains
    from pcatmd_sim.cli.design import _limits_section

    d = design_gains(tall)
    p = design_problem(tall)
    rms = p.output_rms(d.G)
    assert rms[0] <= 1.0 / 3.0 and rms[1] == pytest.approx(218000.0 / 3.0, rel=1e-6)
    assert d.decided_by.startswith("constraint decided: RMS motor force floor10")
    # What `pcatmd design` on this config puts in its JSON (response_limits).
    section = _limits_section(tall, d)
    force = section["designed"][1]
    assert force["name"] == "motor force floor10" and force["peak"] == pytest.approx(218000.0, rel=1e-6)


def test_robust_margins_are_imposed_on_several_atmds_not_only_checked(repo_root):
    """ga_scale 25 on two ATMDs: the nominal optimum's ATMDs lose stability when their ga is scaled
    by about 15.1 and 14.0, so the robust design must differ from it and hold the margins it misses."""
    s = load_specimen(repo_root / "config" / "sadek_10storey_2atmd.yaml")
    spec = RobustnessSpec(ga_scale=25.0, max_corners=0, random_samples=0)
    s = dataclasses.replace(s, design=dataclasses.replace(s.design, robustness=spec))
    nominal = design_decentralised_gains(s, robust=False)
    robust = design_decentralised_gains(s)
    bad = {x["name"] for x in robustness_report(s, nominal.gains)["gain_scaling"] if not x["stable"]}
    assert bad == {"ga[1]", "ga[2]"} and not nominal.robustness["all_held"]
    assert robustness_report(s, robust.gains)["all_held"] and robust.robustness["all_held"]
    assert robust.gains != nominal.gains and robust.cost_J > robust.cost_J_nominal
    assert robust.cost_J_nominal == pytest.approx(nominal.cost_J, rel=1e-12)
    assert {"ga[1] x 25", "ga[2] x 25"} <= set(robust.active)
    assert np.all(design_problem(s).output_slacks(robust.G) >= -1e-6)  # the limits still hold


def test_nominal_and_monte_carlo_on_three_atmds(repo_root, tmp_path, capsys):
    cfg = str(repo_root / "config" / "sadek_10storey_3atmd.yaml")
    rc = main(["design", "--config", cfg, "--out", str(tmp_path), "--json", "--no-plots", "--nominal",
               "--check-robustness", "4"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["design"] == "nominal" and out["files"] == ["gains.yaml", "report.txt"]
    mc = out["monte_carlo"]
    assert mc["n_models"] == 4 and mc["designed"]["stable_count"] == 4
    assert mc["designed"]["RL2_pct"]["min"] > 0 and mc["designed"]["worst_floor_RL1_pct"] is not None
    lim = out["response_limits"]
    assert [r["name"] for r in lim["designed"]][:2] == ["stroke floor10", "motor force floor10"]
    assert all(r["peak"] <= r["peak_limit"] * (1 + 1e-6) for r in lim["designed"])
    report = (tmp_path / "report.txt").read_text()
    assert "Monte Carlo check: 4 models" in report and "response limits" in report
