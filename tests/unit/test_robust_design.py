"""Robust gain design (issue 10): margins by default, on the paper's specimen and the 28 kg-roof
variant (config/variant_28kg_roof.yaml), the constrained optimiser, the error set and refusals."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pcatmd_control.config.robustness_config import RobustnessSpec, robustness_from_parameters
from pcatmd_control.config.specimen import load_specimen, read_parameter_file
from pcatmd_control.design.gain_design import (
    NEUTRAL_GAINS,
    DesignError,
    _robust_stage,
    design_phase_gains,
    design_problem,
    positive_lower_bounds,
)
from pcatmd_control.design.output_feedback import (
    Margin,
    OutputFeedbackProblem,
    Scenario,
    infeasible_reason,
    optimise_constrained,
    optimise_output_feedback,
    tied_tightest,
)
from pcatmd_control.design.robustness import (
    ErrorSet,
    ModelStack,
    check_models,
    draw_models,
    stability_fractions,
)
from pcatmd_control.design.stability import stability_map, stable_range
from pcatmd_control.errors import ConfigError
from pcatmd_control.law.command_delay import delay_scenarios
from pcatmd_control.model.building import Atmd, BuildingWithAtmds, Damping, ShearBuilding
from pcatmd_control.model.complete_model import PAPER_GAINS, PhaseGains

SPECIMENS = ("paper", "variant_28kg_roof")


@pytest.fixture(scope="module")
def specimens(repo_root):
    return {"paper": load_specimen(repo_root / "config" / "paper_specimen.yaml"),
            "variant_28kg_roof": load_specimen(repo_root / "config" / "variant_28kg_roof.yaml")}


@pytest.fixture(scope="module")
def designs(specimens):
    return {k: design_phase_gains(s) for k, s in specimens.items()}


def _without_delay_margin(spec):
    """The specimen with ``design.robustness.command_delay_samples: 0`` (the gain margins and the
    error set only)."""
    rob = dataclasses.replace(spec.design.robustness, command_delay_samples=0)
    return dataclasses.replace(spec, design=dataclasses.replace(spec.design, robustness=rob))


@pytest.fixture(scope="module")
def designs_no_delay(specimens):
    return {k: design_phase_gains(_without_delay_margin(s)) for k, s in specimens.items()}


def test_variant_config_is_the_28kg_roof_frame_tuned_like_the_paper(specimens):
    s = specimens["variant_28kg_roof"]
    b, a = s.system.building, s.atmd
    assert b.floor_masses == (16.97, 12.95, 28.0)
    assert (a.slider_mass, a.inertial_mass) == (1.2, 3.0)
    f1 = b.natural_frequencies_hz()[0]
    tuned = Atmd.tuned(3, 1.2, 3.0, float(f1), 0.2)
    assert a.stiffness == pytest.approx(tuned.stiffness, rel=1e-12)
    assert a.damping == pytest.approx(tuned.damping, rel=1e-12)


@pytest.mark.parametrize("name", SPECIMENS)
def test_robust_design_keeps_the_gain_margins_at_under_half_a_percent_of_J(specimens, designs,
                                                                         designs_no_delay, name):
    spec, d = specimens[name], designs[name]
    model = spec.complete_model()
    r_Ga = stable_range(model, d.gains, "Ga")
    r_ga = stable_range(model, d.gains, "ga")
    assert r_Ga.lo_pct == 0.0 and r_Ga.hi_pct >= 200.0
    assert r_ga.lo_pct == 0.0 and r_ga.hi_pct >= 125.0
    nominal = design_phase_gains(spec, robust=False)  # what `--nominal` runs
    assert d.nominal.cost_J == pytest.approx(nominal.cost_J, rel=1e-9)
    assert nominal.cost_J <= d.cost_J <= 1.005 * nominal.cost_J
    assert d.cost_of_robustness_pct == pytest.approx(100 * (d.cost_J / nominal.cost_J - 1))
    # Where the nominal optimum gives the margin away, the robust design without the delay
    # margin is decided by it; with the default delay margin (2 samples) that decides, lower.
    assert stable_range(model, nominal.gains, "Ga").hi_pct < 200.0
    d0 = designs_no_delay[name]
    assert d0.robust and d0.active == ("Ga x 2",), d0.margin_reason
    assert "Ga x 2: spectral radius" in d0.margin_reason
    assert d.robust and d.active == ("command delay 2 samples",), d.margin_reason
    assert "command delay 2 samples: spectral radius" in d.margin_reason
    assert 0 < d.gains.Ga < d0.gains.Ga and d.gains.ga > 0
    assert d0.cost_J <= d.cost_J


@pytest.mark.parametrize("name", SPECIMENS)
def test_monte_carlo_1000_draws_of_the_default_error_set_are_all_stable(specimens, designs, name):
    spec, d = specimens[name], designs[name]
    stack = draw_models(spec, 1000, seed=1)
    frac = stability_fractions(spec, stack, {"designed": d.gains, "nominal": d.nominal.gains})
    assert frac["designed"]["stable_count"] == 1000
    assert frac["designed"]["worst_spectral_radius"] < 1.0
    if name == "variant_28kg_roof":  # the nominal optimum sits on the boundary: half the draws fail
        assert frac["nominal"]["stable_fraction"] < 0.9


@pytest.mark.parametrize("name", SPECIMENS)
def test_every_model_of_the_check_set_is_stable_with_the_designed_gains(specimens, designs, name):
    spec, d = specimens[name], designs[name]
    model = spec.complete_model()
    rho = d.check_set.spectral_radii(model.local_gain_matrix(d.gains))
    assert len(d.check_set) == 512 + 128
    assert np.all(rho <= spec.design.max_spectral_radius)


def _free_gradients(problem, G, scenario):
    """dJ/dG (analytic) and d rho_scenario/dG (central differences) on the free entries, in the
    gains' own units (x = G / |G|)."""
    mask = problem.free
    gJ = problem.evaluate(G).grad[mask] * np.abs(G[mask])
    g_rho = np.zeros(gJ.size)
    for k, idx in enumerate(zip(*np.nonzero(mask), strict=True)):
        h = 1e-6 * abs(G[idx])
        Gp, Gm = G.copy(), G.copy()
        Gp[idx] += h
        Gm[idx] -= h
        g_rho[k] = (scenario.spectral_radius(Gp) - scenario.spectral_radius(Gm)) / (2 * h) * abs(G[idx])
    return gJ, g_rho


@pytest.mark.parametrize("delay", [False, True])
@pytest.mark.parametrize("name", SPECIMENS)
def test_robust_optimum_is_a_kkt_point_of_J_on_the_active_margin(specimens, designs, designs_no_delay, name,
                                                                 delay):
    """Without the delay margin the Ga x 2 scaling is active, with it (the default) the loop with
    the command held 2 samples: stationary on either."""
    spec, d = specimens[name], (designs if delay else designs_no_delay)[name]
    model = spec.complete_model()
    problem = design_problem(spec, model)
    A, B, V, F = model.A, model.B, model.output_matrix(), model.output_feedthrough()
    if delay:
        scen = delay_scenarios(model, 2, spec.design.max_spectral_radius)[2]
    else:
        scen = Scenario("Ga x 2", A, B, V, F, F, np.array([[2.0, 2.0]]), spec.design.max_spectral_radius)
    assert scen.spectral_radius(d.G) == pytest.approx(spec.design.max_spectral_radius, abs=1e-9)
    gJ, g_rho = _free_gradients(problem, d.G, scen)
    # Stationary on the boundary: grad J = -mu grad rho with mu > 0 (J falls only outwards).
    cos = gJ @ g_rho / (np.linalg.norm(gJ) * np.linalg.norm(g_rho))
    assert cos < -1 + 1e-5


@pytest.mark.parametrize("name", SPECIMENS)
def test_lyapunov_residuals_psd_H_and_gradient_hold_at_the_robust_design(specimens, designs, name):
    spec, d = specimens[name], designs[name]
    model = spec.complete_model()
    problem = design_problem(spec, model)
    ev = problem.evaluate(d.G)
    Acl = problem.closed_loop(d.G)
    K = d.G @ problem.V
    Qbar = problem.Q + K.T @ problem.R @ K
    assert np.linalg.norm(Acl.T @ ev.H @ Acl - ev.H + Qbar) < 1e-9 * np.linalg.norm(Qbar)
    assert np.linalg.norm(Acl @ ev.L @ Acl.T - ev.L + problem.Z0) < 1e-9 * np.linalg.norm(problem.Z0)
    w = np.linalg.eigvalsh(0.5 * (ev.H + ev.H.T))
    assert w[0] >= -1e-9 * w[-1]  # H positive semi-definite (REFERENCE §4)
    # Eq. A11 against central differences, in the gains' own units (dJ/d ln G), relative to J:
    # one entry is near its stationary value, so a plain relative test would compare noise.
    for idx in ((0, 0), (0, 1)):
        h = 1e-5 * abs(d.G[idx])
        Gp, Gm = d.G.copy(), d.G.copy()
        Gp[idx] += h
        Gm[idx] -= h
        fd = (problem.cost(Gp) - problem.cost(Gm)) / (2 * h)
        assert ev.grad[idx] * d.G[idx] == pytest.approx(fd * d.G[idx], abs=1e-7 * ev.J)


@pytest.mark.parametrize("name", SPECIMENS)
def test_constrained_optimiser_reaches_the_same_point_from_two_starts(specimens, name):
    spec = specimens[name]
    model = spec.complete_model()
    problem = design_problem(spec, model)
    low = positive_lower_bounds(1)
    stack = check_models(spec)
    starts = [model.phase_gain_matrix(NEUTRAL_GAINS), model.phase_gain_matrix(PhaseGains(300.0, 0.4))]
    results = [_robust_stage(model, problem, G0, spec.design.robustness, low, stack) for G0 in starts]
    a, b = results
    assert a.feasible and b.feasible
    assert pytest.approx(b.J, rel=1e-8) == a.J
    np.testing.assert_allclose(a.G, b.G, rtol=1e-4)
    assert a.active == b.active == ["command delay 2 samples"]


def test_constrained_optimiser_on_a_general_system_with_many_gains():
    """Mask-aware and any size: 2 inputs x 3 outputs, 4 free gains, a scaled-gain scenario."""
    rng = np.random.default_rng(3)
    n, m, p = 6, 2, 3
    A = rng.normal(size=(n, n))
    A *= 0.7 / np.max(np.abs(np.linalg.eigvals(A)))
    B, V = 0.2 * rng.normal(size=(n, m)), rng.normal(size=(p, n))
    Mq, E = rng.normal(size=(n, n)), rng.normal(size=(n, 1))
    free = np.array([[True, True, False], [False, True, True]])
    prob = OutputFeedbackProblem(A, B, V, Mq @ Mq.T, np.diag([0.5, 2.0]), E @ E.T, free=free,
                                 margin=Margin(0.999))
    free_opt = optimise_output_feedback(prob, np.zeros((m, p)))
    F = np.zeros((p, m))
    scen = Scenario("G x 3", A, B, V, F, F, np.full((m, p), 3.0), 0.75)
    assert scen.spectral_radius(free_opt.G) > 0.75  # the unconstrained optimum breaks it
    res = optimise_constrained(prob, np.zeros((m, p)), [scen])
    assert res.feasible and res.active == ["G x 3"]
    assert np.all(res.G[~free] == 0)
    assert scen.spectral_radius(res.G) == pytest.approx(0.75, abs=1e-9)
    assert res.J > free_opt.J
    # Locally optimal: no feasible neighbour (0.1 % steps in every free gain) has lower J.
    r = np.random.default_rng(0)
    for _ in range(300):
        G = res.G.copy()
        G[free] *= 1 + 1e-3 * r.normal(size=free.sum())
        if scen.spectral_radius(G) <= 0.75:
            assert prob.cost(G) >= res.J * (1 - 1e-10)


def test_building_where_the_paper_gains_are_unstable_designs_normally(specimen):
    f1 = float(specimen.system.building.natural_frequencies_hz()[0])
    light = dataclasses.replace(specimen, system=BuildingWithAtmds(
        specimen.system.building, (Atmd.tuned(3, 0.3, 0.5, f1, 0.2),)))
    model = light.complete_model()
    assert model.spectral_radius(model.closed_loop(PAPER_GAINS)) > 1.0
    d = design_phase_gains(light)
    assert not d.paper_gains_stable and np.isnan(d.cost_J_paper_gains)
    assert stable_range(model, d.gains, "Ga").hi_pct >= 200.0
    assert stable_range(model, d.gains, "ga").hi_pct >= 125.0


def test_a_negative_gain_is_never_reported_as_a_design(specimen):
    # 50 % structural damping: J's unconstrained minimum has Ga < 0 (Ga = -8.3, ga = -0.04).
    b = dataclasses.replace(specimen.system.building, damping=Damping("modal", (0.5,)))
    heavy = dataclasses.replace(specimen, system=BuildingWithAtmds(b, specimen.system.atmds))
    for robust in (False, True):
        with pytest.raises(DesignError, match="no positive gains to report"):
            design_phase_gains(heavy, robust=robust)


@pytest.mark.parametrize(("margin", "named"), [
    # The max-min point equalises these two slacks (to 1e-11): both are named, whatever BLAS does.
    (Margin(0.99934, 0.0, 0.005), r"2 constraints tie and cannot be met together: ga x 0 \(best spectral "
     r"radius 0.99953\d, limit 0.99934\); model k -10/-10/-10 %, m \+10/\+10/\+10 %, kd \+10 %, cd \+10 %, "
     r"mass -5 % \(best spectral radius 0.99953\d, limit 0.99934\)$"),
    (Margin(1.0, 0.05, 0.005), "nominal damping ratio cannot be met"),
])
def test_when_no_gains_meet_the_margins_the_one_that_cannot_be_met_is_named(specimen, margin, named):
    with pytest.raises(DesignError, match="no gains meet the margins: " + named) as err:
        design_phase_gains(specimen, margin=margin)
    assert "\n" not in str(err.value)


def test_constraints_tied_at_the_phase_one_point_are_named_together_in_list_order():
    worst = ("b", -0.5, 0.9995, 0.999)
    tied = tied_tightest([("a", -0.5 + 1e-9, 0.9995, 0.999), ("c", 0.1, 0.5, 0.999), worst,
                          ("d", -0.4, 0.9994, 0.999)])
    assert [c[0] for c in tied] == ["a", "b"]
    assert infeasible_reason(tied).startswith(
        "no gains meet the margins: 2 constraints tie and cannot be met together: "
        "a (best spectral radius 0.9995, limit 0.999); b ")
    assert infeasible_reason([worst]) == infeasible_reason(worst)


def test_error_set_corners_samples_and_perturbations(specimen):
    es = ErrorSet.of(specimen)
    assert es.n_parameters == 9  # 3 storeys k, 3 floors m, kd, cd, mass
    corners = es.corners()
    assert corners.shape == (512, 9) and len({c.tobytes() for c in corners}) == 512
    pts = es.check_points()
    assert pts.shape == (640, 9) and np.array_equal(pts, es.check_points())  # seeded
    assert np.all(np.abs(pts) <= 1)
    pert = es.perturbation(np.array([1, -1, 0, 0, 0, 1, -1, 1, 1.0]))
    p = pert.apply(specimen)
    b0, b1 = specimen.system.building, p.system.building
    k0 = b0.storey_stiffnesses
    assert b1.storey_stiffnesses == pytest.approx([k0[0] * 1.1, k0[1] * 0.9, k0[2]])
    assert b1.floor_masses == pytest.approx([*b0.floor_masses[:2], b0.floor_masses[2] * 1.1])
    a0, a1 = specimen.atmd, p.atmd
    assert (a1.stiffness, a1.damping) == pytest.approx((0.9 * a0.stiffness, 1.1 * a0.damping))
    masses = (a1.slider_mass, a1.inertial_mass)
    assert masses == pytest.approx((1.05 * a0.slider_mass, 1.05 * a0.inertial_mass))
    assert pert.describe() == "k +10/-10/+0 %, m +0/+0/+10 %, kd -10 %, cd +10 %, mass +5 %"
    # A tall building has too many corners: a fixed number of distinct random ones.
    tall = dataclasses.replace(specimen, system=BuildingWithAtmds(
        ShearBuilding((20.0,) * 10, (30000.0,) * 10), (specimen.atmd,)))
    es10 = ErrorSet.of(tall)
    assert es10.n_parameters == 23
    c10 = es10.corners()
    assert c10.shape == (512, 23) and len({c.tobytes() for c in c10}) == 512


def test_model_stack_closed_loops_equal_each_perturbed_models_own(specimen):
    es = ErrorSet.of(specimen)
    pts = es.samples(3, np.random.default_rng(5))
    stack = ModelStack.build(specimen, es, pts)
    g = PhaseGains(900.0, 0.75)
    K = specimen.complete_model().local_gain_matrix(g)
    loops = stack.closed_loops(K)
    for i in range(3):
        own = stack.perturbations[i].apply(specimen).complete_model().closed_loop(g)
        np.testing.assert_allclose(loops[i], own, rtol=1e-12, atol=1e-14)


def test_robustness_section_defaults_and_bad_values_name_the_key(paper_config):
    params = read_parameter_file(paper_config)
    assert robustness_from_parameters(params) == RobustnessSpec()
    assert load_specimen(paper_config).design.robustness == RobustnessSpec()
    key = "specimen.design.robustness."
    assert robustness_from_parameters({key + "Ga_scale": 3}).Ga_scale == 3.0
    for name, value, msg in (("Ga_scale", 0.5, r"Ga_scale: must be a number in \[1, 100\]"),
                             ("floor_mass_pct", 150, r"floor_mass_pct: must be a percentage"),
                             ("atmd_mass_pct", True, "atmd_mass_pct: expected a number, got True"),
                             ("seed", 1.5, "seed: expected a whole number"),
                             ("ga_scael", 1.25, "ga_scael: unknown key")):
        with pytest.raises(ConfigError, match=f"specimen.design.robustness.{msg}"):
            robustness_from_parameters({key + name: value})


def test_stability_map_holds_the_spectral_radius_at_each_grid_point(specimen):
    model = specimen.complete_model()
    smap = stability_map(model, 3000.0, 1.6, n_Ga=7, n_ga=5)
    assert smap.rho.shape == (5, 7)
    for i, j in ((0, 0), (2, 3), (4, 6), (3, 1)):
        g = PhaseGains(smap.Ga[j], smap.ga[i])
        assert smap.rho[i, j] == pytest.approx(model.spectral_radius(model.closed_loop(g)), rel=1e-12)
    d = smap.as_dict()
    assert len(d["spectral_radius"]) == 5 and len(d["spectral_radius"][0]) == 7
