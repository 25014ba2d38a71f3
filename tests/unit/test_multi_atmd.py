"""N ATMDs (issue 11, points 2-3): the list-form specimen, the decentralised design of all gains at
once, the centralised LQR baseline, the N-ATMD simulator and its per-floor / per-ATMD metrics."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from pcatmd_control.config.specimen import (
    Specimen,
    atmd_gains_parameter_file_text,
    load_atmd_gains,
    load_specimen,
    read_parameter_file,
    specimen_from_parameters,
)
from pcatmd_control.design.decentralised_design import (
    centralised_lqr,
    design_decentralised_gains,
    velocity_loop_guards,
)
from pcatmd_control.design.gain_design import design_phase_gains
from pcatmd_control.design.lqr import matched_lqr
from pcatmd_control.errors import ConfigError, PcatmdError
from pcatmd_control.model.complete_model import PAPER_GAINS, PhaseGains
from pcatmd_sim.plant.metrics import building_weight, record_metrics
from pcatmd_sim.plant.offline import (
    CASES,
    OutputRows,
    atmds_noise,
    closed_loop,
    simulate,
    simulate_all,
    simulate_stepwise,
)
from pcatmd_sim.plant.sensor_noise import accelerometer_noise
from pcatmd_sim.plant.table5 import per_floor_record_metrics

GAINS3 = (PhaseGains(1.0e5, 3.0), PhaseGains(2.0e5, 4.0), PhaseGains(1.5e5, 5.0))


@pytest.fixture(scope="module")
def three(three_atmd_specimen) -> Specimen:
    return three_atmd_specimen


@pytest.fixture(scope="module")
def three_design(three_atmd_design):
    return three_atmd_design


def _record(n: int = 3000, seed: int = 1) -> np.ndarray:
    """A band-limited ground acceleration (m/s²) at 0.005 s, about 1 m/s² peak."""
    rng = np.random.default_rng(seed)
    x = np.convolve(rng.normal(0, 1, n), np.hanning(40), mode="same")
    return x / np.max(np.abs(x))


# --- the specimen --------------------------------------------------------------------------
def test_list_form_loads_with_each_filter_on_its_floor(three):
    assert three.list_form
    assert three.names == ("floor10", "floor9", "floor8") and three.floors == (10, 9, 8)
    model = three.complete_model()
    assert model.filters == three.filters and model.n_atmds == 3
    for i, f in enumerate(three.floors):
        c_sa, _ = model.structure.absolute_acceleration(f)
        assert np.array_equal(model.C_sa[i], c_sa)
    # The shared sections went through the one-ATMD loader.
    assert three.design.control_weight_R == 6.9e-09 and three.dt == 0.005
    assert three.system.building.n_floors == 10


def test_one_atmd_config_is_a_list_of_one_atmd_with_its_filter_and_gains(specimen):
    assert not specimen.list_form and specimen.n_atmds == 1 and specimen.names == ("floor3",)
    (entry,) = specimen.entries
    assert entry.atmd == specimen.atmd and entry.target_mode == 1 and entry.filter is specimen.filter
    assert specimen.filters == (specimen.filter,) and specimen.atmd_gains == (PAPER_GAINS,)
    assert specimen.atmd_view("floor3") is specimen
    # The model of the list of one is the model with the filter given alone (Eqs. 8-10, m = 1).
    from pcatmd_control.model.complete_model import CompleteModel

    alone = CompleteModel.build(specimen.structure_model(), specimen.filter)
    assert np.array_equal(specimen.complete_model().A, alone.A)


def test_design_gains_chooses_the_strategy_by_the_number_of_atmds(specimen, three, monkeypatch):
    """One entry point, one typed result: the strategy follows from the specimen (a list of one ATMD
    is the one-ATMD search), and the result says which ran."""
    from pcatmd_control.design import gains as entry

    calls = []

    def record(strategy):
        def stand_in(s, *a, **k):
            calls.append((strategy, s.n_atmds))
            raise _ChosenError(strategy)
        return stand_in

    monkeypatch.setattr(entry, "design_phase_gains", record("phase"))
    monkeypatch.setattr(entry, "design_decentralised_gains", record("decentralised"))
    for s in (specimen, three):
        with pytest.raises(_ChosenError):
            entry.design_gains(s, robust=False)
    assert calls == [("phase", 1), ("decentralised", 3)]


class _ChosenError(Exception):
    pass


def test_the_design_entry_point_answers_one_typed_result_for_one_and_for_three_atmds(
        specimen, three, three_design, monkeypatch):
    """The one-ATMD search's numbers come back unchanged in the one result type; the decentralised
    design's too (its search stood in by the session's design), and each says which strategy ran."""
    from pcatmd_control.design import gains as entry

    one = entry.design_gains(specimen, robust=False)
    alone = design_phase_gains(specimen, robust=False)
    assert isinstance(one, entry.GainDesign) and one.strategy == "phase" and one.n_atmds == 1
    assert one.gains == alone.all_gains and one.cost_J == alone.cost_J
    assert one.decided_by == alone.margin_reason
    assert one.paper_gains_stable and one.cost_J_paper_gains == alone.cost_J_paper_gains
    assert one.cost_J < one.cost_J_passive and one.relative_gradient == alone.rel_grad
    monkeypatch.setattr(entry, "design_decentralised_gains", lambda s, *a, **k: three_design)
    several = entry.design_gains(three)
    assert isinstance(several, entry.GainDesign) and several.strategy == "decentralised"
    assert several.gains == three_design.gains and several.cost_J == three_design.cost_J
    assert several.n_atmds == 3 and not several.paper_gains_stable and several.relative_gradient is None
    assert several.cost_of_robustness_pct == three_design.cost_of_robustness_pct


def _params(repo_root) -> dict:
    return read_parameter_file(repo_root / "config" / "sadek_10storey_2atmd.yaml")


def test_gains_per_atmd_are_read_and_bad_ones_are_named(repo_root):
    p = _params(repo_root)
    p.update({"gains.floor10.Ga": 1.0e5, "gains.floor10.ga": 2.0,
              "gains.floor9.Ga": 3.0e5, "gains.floor9.ga": 4.0})
    ms = specimen_from_parameters(p)
    assert ms.atmd_gains == (PhaseGains(1.0e5, 2.0), PhaseGains(3.0e5, 4.0))
    bad = dict(p)
    del bad["gains.floor9.ga"]
    with pytest.raises(ConfigError, match=r"^gains\.floor9\.ga: missing key$"):
        specimen_from_parameters(bad)
    bad = dict(p, **{"gains.roof.Ga": 1.0})
    with pytest.raises(ConfigError, match="gains.roof.Ga: not an ATMD of this config"):
        specimen_from_parameters(bad)
    bad = dict(_params(repo_root), **{"gains.Ga": 1.0, "gains.ga": 1.0})
    with pytest.raises(ConfigError, match="given per ATMD"):
        specimen_from_parameters(bad)
    bad = dict(p, **{"gains.floor9.Ga": True})
    with pytest.raises(ConfigError, match="gains.floor9.Ga: expected a number"):
        specimen_from_parameters(bad)


def test_both_forms_at_once_are_refused(repo_root):
    p = dict(_params(repo_root), **{"specimen.atmd.floor": 10})
    with pytest.raises(ConfigError,
                       match="specimen.atmd.floor: the config lists its ATMDs under specimen.atmds"):
        specimen_from_parameters(p)


def test_shared_sections_are_validated_by_the_one_atmd_loader(repo_root):
    p = dict(_params(repo_root), **{"specimen.building.floor_masses_kg": [-1.0] * 10})
    with pytest.raises(ConfigError, match="floor_mass"):
        specimen_from_parameters(p)


def test_gains_file_round_trips(tmp_path, three):
    path = tmp_path / "gains.yaml"
    path.write_text(atmd_gains_parameter_file_text(three.names, GAINS3, "a comment"))
    assert load_atmd_gains(path, three.names) == GAINS3
    with pytest.raises(ConfigError, match="gains.floor7.Ga: missing key"):
        load_atmd_gains(path, ("floor10", "floor9", "floor8", "floor7"))
    # A one-ATMD gains file is read for a one-ATMD specimen.
    one = tmp_path / "one.yaml"
    one.write_text("/**:\n  ros__parameters:\n    gains:\n      Ga: 420.7233\n      ga: 0.9026\n")
    assert load_atmd_gains(one, ("floor3",)) == (PAPER_GAINS,)


def test_load_specimen_reads_either_form(repo_root):
    assert load_specimen(repo_root / "config" / "paper_specimen.yaml").names == ("floor3",)
    assert load_specimen(repo_root / "config" / "sadek_10storey_2atmd.yaml").floors == (10, 9)


# --- the simulator -------------------------------------------------------------------------
def test_one_gain_pair_and_a_list_of_one_run_the_same_one_atmd_specimen(specimen):
    xg = _record(1500)
    K = matched_lqr(specimen, PAPER_GAINS).K
    noise = accelerometer_noise(xg.size, 0.05, 3)
    one = simulate_all(specimen, xg, PAPER_GAINS, K, noise)
    multi = simulate_all(specimen, xg, (PAPER_GAINS,), K, atmds_noise(xg.size, 1, 0.05, 3))
    assert set(one) == set(multi) == set(CASES)
    for case in CASES:
        a, b = one[case], multi[case]
        assert a.stroke.shape == (xg.size, 1)
        for name in ("roof_abs_accel", "floor_abs_accel", "drift", "floor_disp", "stroke", "force",
                     "rel_velocity"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), (case, name)
    assert np.array_equal(one["pca_atmd"].filtered_accel, multi["pca_atmd"].filtered_accel)
    # And the Table 5 figures are the roof of the per-floor view.
    w = building_weight(specimen)
    m1, m2 = record_metrics(one, w), per_floor_record_metrics(multi, w)
    for case in CASES:
        for key in ("peak_abs_accel", "RL1_pct", "RL2_pct", "peak_stroke_m", "peak_drift_m"):
            assert getattr(m1[case], key) == m2[case][key]
        assert m1[case].peak_command_force_N == m2[case]["peak_command_force_N"]
        assert m1[case].criteria == pytest.approx(m2[case]["criteria"], rel=1e-12)


@pytest.mark.parametrize("case", ["uncontrolled", "passive", "pca_atmd", "lqr"])
def test_three_atmds_fast_path_equals_the_sample_by_sample_loop(three, case):
    xg = _record(1200)
    K = np.random.default_rng(0).normal(0, 1e3, (3, three.structure_model().n_states))
    noise = atmds_noise(xg.size, 3, 0.05, 7)
    fast = simulate(three, xg, case, GAINS3, K, noise)
    slow = simulate_stepwise(three, xg, case, GAINS3, K, noise)
    for name in ("floor_abs_accel", "drift", "stroke", "force", "rel_velocity"):
        a, b = getattr(fast, name), getattr(slow, name)
        assert np.max(np.abs(a - b)) <= 1e-9 * max(np.max(np.abs(b)), 1e-12), name
    if case == "pca_atmd":
        err = np.max(np.abs(fast.filtered_accel - slow.filtered_accel))
        assert err <= 1e-9 * np.max(np.abs(slow.filtered_accel))
        assert np.all(np.abs(fast.force) > 0)  # every ATMD acts


def test_each_atmd_force_sees_only_its_own_signals(three):
    """Decentralised: u_i depends on its own filter registers and accelerometer noise only."""
    loop = closed_loop(three, "pca_atmd", GAINS3)
    ns = three.structure_model().n_states
    orders = [f.state_space().Af.shape[0] for f in three.filters]
    off = np.concatenate([[ns], ns + np.cumsum(orders)])
    rows = OutputRows(three.system.building.n_floors, 3)
    for i in range(3):
        u_row, u_w = loop.C[rows.force_row(i)], loop.D[rows.force_row(i)]
        for j in range(3):
            blk = u_row[off[j]:off[j + 1]]
            assert (np.any(blk != 0) if i == j else np.all(blk == 0)), (i, j)
            assert (u_w[1 + j] != 0) == (i == j)
        # ... and on the structure only through its own stroke velocity and its own floor.
        sm = three.structure_model()
        Ga, ga = GAINS3[i].Ga, GAINS3[i].ga
        Df = three.filters[i].state_space().Df
        c_sa, _ = sm.absolute_acceleration(three.floors[i])
        expected = Ga * sm.relative_velocity_row(i) + Ga * ga * Df * c_sa
        assert np.allclose(u_row[:ns], expected, rtol=1e-12, atol=0)


def test_force_limit_saturates_each_atmd_and_is_counted(three):
    xg = 3.0 * _record(800)
    free = simulate(three, xg, "pca_atmd", GAINS3)
    limit = 0.5 * float(np.min(np.max(np.abs(free.force), axis=0)))
    sat = simulate(three, xg, "pca_atmd", GAINS3, force_limit=limit)
    assert np.max(np.abs(sat.force)) <= limit * (1 + 1e-12)
    assert all(n > 0 for n in sat.saturated_samples) and len(sat.saturated_samples) == 3


def test_noise_and_gains_shapes_are_checked(three):
    xg = _record(100)
    with pytest.raises(PcatmdError, match=r"noise: expected shape \(100, 3\)"):
        simulate(three, xg, "pca_atmd", GAINS3, noise=np.zeros(100))
    with pytest.raises(PcatmdError, match=r"gains: expected one \(Ga, ga\) per ATMD \(3\), got 1"):
        simulate(three, xg, "pca_atmd", (PAPER_GAINS,))
    with pytest.raises(PcatmdError, match=r"lqr_gain: expected shape \(3, 26\)"):
        simulate(three, xg, "lqr", lqr_gain=np.zeros((1, 26)))


def test_per_floor_and_per_atmd_metrics(three):
    xg = _record(3000)
    res = simulate_all(three, xg, GAINS3, None, atmds_noise(xg.size, 3, 0.0, None))
    m = per_floor_record_metrics(res, building_weight(three), three.names, three.system.atmds)
    assert set(m) == {"uncontrolled", "passive", "pca_atmd"}
    pca = m["pca_atmd"]
    assert [f["floor"] for f in pca["floors"]] == list(range(1, 11))
    roof = pca["floors"][-1]
    assert roof["RL1_pct"] == pca["RL1_pct"] and roof["peak_abs_accel"] == pca["peak_abs_accel"]
    w = pca["worst_floor"]
    assert w["RL1_pct"] == min(f["RL1_pct"] for f in pca["floors"])
    assert w["RL2_pct"] == min(f["RL2_pct"] for f in pca["floors"])
    assert pca["floors"][w["RL1_floor"] - 1]["RL1_pct"] == w["RL1_pct"]
    assert [a["floor"] for a in pca["atmds"]] == [10, 9, 8]
    for i, a in enumerate(pca["atmds"]):
        assert a["peak_force_N"] == pytest.approx(np.max(np.abs(res["pca_atmd"].force[:, i])), rel=1e-15)
        f = res["pca_atmd"].force[:, i]
        assert a["rms_force_N"] == pytest.approx(np.sqrt(np.mean(f**2)), rel=1e-12)
    assert pca["peak_command_force_N"] == max(a["peak_force_N"] for a in pca["atmds"])
    assert all(a["peak_force_N"] == 0 and a["peak_stroke_m"] > 0 for a in m["passive"]["atmds"])
    assert all(f["RL1_pct"] == 0 for f in m["uncontrolled"]["floors"])
    # Per-floor drift peak is the storey's own.
    assert pca["floors"][0]["peak_drift_m"] == pytest.approx(np.max(np.abs(res["pca_atmd"].floor_disp[:, 0])))


# --- the design ----------------------------------------------------------------------------
@pytest.mark.parametrize("limits", [True, False])
def test_decentralised_design_of_one_atmd_is_the_one_atmd_design(repo_root, limits):
    s = load_specimen(repo_root / "config" / "sadek_10storey.yaml")
    if not limits:  # without design.response_limits: J decides (the design before the limits)
        s = dataclasses.replace(s, design=dataclasses.replace(s.design, response_limits=None))
    ref = design_phase_gains(s)
    d = design_decentralised_gains(s)
    assert d.cost_J == pytest.approx(ref.cost_J, rel=1e-9)
    assert d.gains[0].Ga == pytest.approx(ref.gains.Ga, rel=1e-4)
    assert d.gains[0].ga == pytest.approx(ref.gains.ga, rel=1e-4)
    if limits:  # the config's force limit decides both, the same way
        assert d.decided_by.startswith("constraint decided: RMS motor force floor10")
        assert ref.margin_reason.startswith("constraint decided: RMS motor force floor10")
    else:
        assert d.decided_by.startswith("J decided")


def test_decentralised_design_of_three_atmds(three, three_design):
    d = three_design
    assert len(d.gains) == 3 and all(g.Ga > 0 and g.ga > 0 for g in d.gains)
    # Block-diagonal G: each u_i has gains on its own (v_rel, y_f) only.
    mask = np.zeros((3, 6), dtype=bool)
    for i in range(3):
        mask[i, 2 * i:2 * i + 2] = True
    assert np.all(d.G[~mask] == 0)
    guards = velocity_loop_guards(three)
    assert all(g.Ga <= b * (1 + 1e-9) for g, b in zip(d.gains, guards, strict=True))
    assert d.spectral_radius <= three.design.max_spectral_radius
    assert d.cost_J < d.cost_J_passive
    # At least as good as the best two-parameter law (same ga, Ga in proportion to the mass) and
    # as the one-ATMD-per-mass start: all gains optimised at once.
    model = three.complete_model()
    from pcatmd_control.design.gain_design import design_problem

    p = design_problem(three, model)
    # ... among the two-parameter points that keep the config's response limits (design.response_limits).
    feasible = []
    for frac in (1e-4, 3e-4, 1e-3, 3e-3, 0.01, 0.04):
        for ga in (1.0, 5.37, 20.0, 50.0):
            G = model.phase_gain_matrix(tuple(PhaseGains(frac * b, ga) for b in guards))
            if p.within_margin(G) and np.all(p.output_slacks(G) >= 0):
                feasible.append(p.cost(G))
    assert feasible and d.cost_J < min(feasible)
    # Every ATMD is used, and each is held by its motor's whole-force limit (all three at it;
    # the robust margins may be active beside them).
    assert sum(n.startswith("RMS motor force") for n in d.active) == 3
    assert np.all(p.output_slacks(d.G) >= -1e-6)


@pytest.mark.full
def test_the_decentralised_design_of_three_atmds_is_deterministic(three, three_design):
    """A second design in the same process gives the same gains, to the bit (a second 3-ATMD
    design: about 30 s, so CI's run only)."""
    again = design_decentralised_gains(three)
    assert again.gains == three_design.gains


def test_centralised_lqr_drives_every_atmd_from_the_full_state_h2_matched(three, three_design):
    lqr = centralised_lqr(three, three_design.gains)
    ns = three.structure_model().n_states
    assert lqr.K.shape == (3, ns)
    assert np.count_nonzero(np.abs(lqr.K) > 1e-9 * np.max(np.abs(lqr.K))) > 0.9 * lqr.K.size
    assert lqr.h2 == pytest.approx(lqr.h2_target, rel=1e-6)


# --- the commands --------------------------------------------------------------------------
def _json(capsys, argv: list[str]):
    from pcatmd_sim.cli import main

    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_design_and_simulate_commands_on_three_atmds(capsys, tmp_path, repo_root, three_design):
    cfg = str(repo_root / "config" / "sadek_10storey_3atmd.yaml")
    out = _json(capsys, ["design", "--config", cfg, "--out", str(tmp_path), "--json"])
    assert [a["floor"] for a in out["atmds"]] == [10, 9, 8]
    assert [(a["Ga"], a["ga"]) for a in out["atmds"]] == [(g.Ga, g.ga) for g in three_design.gains]
    assert out["lqr"]["h2_roof_abs_acc"] == pytest.approx(out["h2_roof_abs_acc"]["pca"], rel=1e-6)
    # Robust by default (issue 10's margins imposed), and the design plots for three ATMDs.
    assert out["design"] == "robust" and out["robustness"]["all_held"]
    plots = {"frf_displacement.png", "frf_acceleration.png", "atmd_phase.png", "stability_Ga.png",
             "stability_ga.png",
             "stability_map.png", "filter_bode.png"}
    assert plots <= set(out["files"]) and all((tmp_path / f).stat().st_size > 10_000 for f in plots)
    assert all(set(a["stable_range_pct"]) == {"Ga", "ga"} for a in out["atmds"])
    gains_file = tmp_path / "gains.yaml"
    assert load_atmd_gains(gains_file, ("floor10", "floor9", "floor8")) == three_design.gains
    recs = _json(capsys, ["simulate", "--config", cfg, "--record", "el_centro", "--gains", str(gains_file),
                          "--no-plots", "--json"])
    (rec,) = recs
    for case in CASES:
        c = rec[case]
        assert len(c["floors"]) == 10 and len(c["atmds"]) == 3
        for a in c["atmds"]:
            assert {"floor", "peak_stroke_m", "peak_force_N", "rms_force_N"} <= set(a)
        assert {"RL1_pct", "RL1_floor", "RL2_pct", "RL2_floor"} == set(c["worst_floor"])
    assert [a["Ga"] for a in rec["atmd_gains"]] == [g.Ga for g in three_design.gains]
    assert rec["pca_atmd"]["RL2_pct"] > rec["passive"]["RL2_pct"]


def test_per_floor_on_the_paper_specimen_keeps_the_roof_figures(capsys):
    from pcatmd_sim.plant.table5 import CASE_KEYS

    base = ["simulate", "--record", "el_centro", "--gains", "paper", "--no-plots", "--json"]
    one = _json(capsys, base)[0]
    per = _json(capsys, [*base, "--per-floor"])[0]
    for case in CASES:
        # The per-floor run pins one BLAS thread, the one-ATMD run does not: sums may round apart.
        for key in CASE_KEYS:  # incl. the commanded and the motor force
            assert per[case][key] == pytest.approx(one[case][key], rel=1e-12, abs=1e-12), (case, key)
        assert per[case]["atmds"][0]["peak_motor_force_N"] == pytest.approx(one[case]["peak_motor_force_N"],
                                                                           rel=1e-12, abs=1e-12)
        assert per[case]["criteria"] == pytest.approx(one[case]["criteria"], rel=1e-12)


def test_paper_gains_on_three_atmds_is_one_line(capsys, repo_root):
    from pcatmd_sim.cli import main

    cfg = str(repo_root / "config" / "sadek_10storey_3atmd.yaml")
    assert main(["simulate", "--config", cfg, "--gains", "paper", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the paper's gains are for one ATMD, this config has 3" in err[0]



def test_a_perturbed_copy_builds_its_model_from_its_own_system(three):
    """What the robustness checks do: dataclasses.replace with a perturbed system."""
    import dataclasses

    atmds = tuple(dataclasses.replace(a, stiffness=1.1 * a.stiffness) for a in three.system.atmds)
    other = dataclasses.replace(three, system=dataclasses.replace(three.system, atmds=atmds))
    assert other.filters == three.filters and other.names == three.names
    assert not np.array_equal(other.complete_model().A, three.complete_model().A)
    moved = tuple(dataclasses.replace(a, floor=a.floor - 1) for a in three.system.atmds)
    with pytest.raises(ConfigError, match="different floors"):
        dataclasses.replace(three, system=dataclasses.replace(three.system, atmds=moved))


def test_an_unknown_key_in_an_atmd_block_is_named(repo_root):
    p = dict(_params(repo_root), **{"specimen.atmds.floor9.slider_mass": 1.0})
    want = r"^specimen\.atmds\.floor9\.slider_mass: unknown key \(did you mean .*slider_mass_kg\?\)$"
    with pytest.raises(ConfigError, match=want):
        specimen_from_parameters(p)
    p = dict(_params(repo_root), **{"specimen.atmds.floor7.floor": 7})
    with pytest.raises(ConfigError, match="specimen.atmds.floor7.floor: unknown key"):
        specimen_from_parameters(p)


def test_the_three_atmd_design_keeps_every_robust_margin_of_issue_10(three, three_design):
    rob = three_design.robustness
    assert rob is not None and rob["all_held"]
    assert [x["name"] for x in rob["gain_scaling"]] == ["Ga[1]", "ga[1]", "Ga[2]", "ga[2]", "Ga[3]", "ga[3]"]
    assert all(x["stable"] and x["first_unstable_scale"] is None for x in rob["gain_scaling"])
    assert rob["check_set"]["models"] > 0 and rob["check_set"]["within_limit"]
    # The guard is what keeps the Ga margin: every velocity loop below 0.95·2/k_Ga.
    k = three.design.robustness.Ga_scale
    assert max(three_design.velocity_loop_fraction) <= 0.95 * 2 / k * (1 + 1e-9)


def test_one_atmds_stable_range_among_three_ends_where_the_loop_crosses_the_unit_circle(three, three_design):
    """stable_range of ATMD i (any number of ATMDs): its Ga (its whole row of K) or its ga scaled,
    every other gain held; the exact ends are where the paper-model loop's radius crosses 1."""
    from pcatmd_control.design.stability import stable_range

    model = three.complete_model()
    gains = tuple(three_design.gains)
    rho = model.spectral_radius(model.closed_loop(gains))
    finite = 0
    for which in ("Ga", "ga"):
        r = stable_range(model, gains, which, max_pct=5000.0, n_curve=11, atmd=1)
        assert r.method == "nyquist" and r.lo_pct <= 100.0 <= r.hi_pct, (which, r.lo_pct, r.hi_pct)
        assert r.rho.size == 11
        if np.isfinite(r.hi_pct):
            finite += 1
            for f, inside in ((1 - 1e-3, True), (1 + 1e-3, False)):
                g = list(gains)
                k = r.hi_pct / 100.0 * f
                g[1] = (PhaseGains(gains[1].Ga * k, gains[1].ga) if which == "Ga"
                        else PhaseGains(gains[1].Ga, gains[1].ga * k))
                assert (model.spectral_radius(model.closed_loop(tuple(g))) < 1.0) is inside, (which, f)
    assert rho < 1.0 and finite >= 1


def test_one_atmds_stability_map_among_three_is_the_loops_radius_at_each_point(three, three_design):
    """stability_map of ATMD i among several: ρ(A + B·G·V) with ATMD i at the grid's (Ga, ga) and
    every other ATMD at its gains; without the others' gains it is refused in one line."""
    from pcatmd_control.design.stability import stability_map

    model = three.complete_model()
    gains = tuple(three_design.gains)
    smap = stability_map(model, 2.0 * gains[2].Ga, 2.0 * gains[2].ga, 3, 2, gains, atmd=2)
    assert smap.rho.shape == (2, 3)
    for r, g in enumerate(smap.ga):
        for c, G_a in enumerate(smap.Ga):
            at = (*gains[:2], PhaseGains(float(G_a), float(g)))
            want = model.spectral_radius(model.closed_loop(at))
            assert smap.rho[r, c] == pytest.approx(want, rel=1e-9), (r, c)
    with pytest.raises(ConfigError, match="every ATMD's"):
        stability_map(model, 1.0, 1.0, 3, 2)
