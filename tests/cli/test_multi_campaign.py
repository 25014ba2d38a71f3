"""The campaign, plots and composed kill with several ATMDs (issue 11): what used to be refused in
one line for list-form configs.

Pinned here: ``experiment --record all`` on the 3-ATMD config runs the campaign (one real bag per
record and case, lock-step ROS 2 nodes, composed), its report and ``--json`` equal the offline
multi simulator that ``simulate --config <it> --record all`` runs (same gains resolution, noise
and metrics; 1e-9 relative, every floor and every ATMD), the averages over the records included;
``simulate`` and ``analyze`` draw the N-ATMD plots. Short records (2 s) keep the CI time low; the
record list is cut to two of the seven (the campaign reads it from ``PAPER_CASES``)."""

from __future__ import annotations

import json
import math
import uuid
from pathlib import Path

import numpy as np
import pytest
from helpers.paths import REPO

CONFIG = REPO / "config" / "sadek_10storey_3atmd.yaml"
N = 400  # 2 s: both records' uncontrolled roof exceeds the noise band (RL is computed)
NOISE_STD = 0.01  # seeded noise on, its 3σ band (0.03 m/s²) below both roofs' peaks


def _ns() -> str:
    return f"/pcatmd_mcamp_{uuid.uuid4().hex[:8]}"


def _max_rel(a, b, path: str, worst: list[float]) -> None:
    """``a`` equals ``b`` (nested JSON) to 1e-9 relative; the largest relative difference -> worst."""
    if isinstance(b, dict):
        assert set(b) <= set(a), (path, sorted(set(b) - set(a)))
        for k in b:
            _max_rel(a[k], b[k], f"{path}.{k}", worst)
    elif isinstance(b, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _max_rel(x, y, f"{path}[{i}]", worst)
    elif isinstance(b, float) and not isinstance(b, bool):
        rel = abs(a - b) / max(abs(b), 1e-12)
        worst.append(rel)
        assert a == pytest.approx(b, rel=1e-9, abs=1e-12), path
    else:
        assert a == b, path


@pytest.fixture(scope="module")
def two_records():
    from pcatmd_sim import ground_motions

    keep = tuple(c for c in ground_motions.PAPER_CASES if c.key in ("el_centro", "hwa048"))
    assert len(keep) == 2
    return keep


@pytest.fixture(scope="module")
def campaign(two_records, three_atmd_design, tmp_path_factory):
    """``pcatmd experiment --config <3 ATMDs> --record all --json`` (composed, 2 s per record);
    after the session's design (``three_atmd_design``), whose gains it reads from the cache."""
    import contextlib

    from pcatmd_sim.cli.main import main

    from pcatmd_sim import ground_motions

    out = tmp_path_factory.mktemp("multi_campaign") / "camp"
    mp = pytest.MonkeyPatch()
    mp.setattr(ground_motions, "PAPER_CASES", two_records)
    # Real files: the launcher hands its stderr's descriptor to the recorder process.
    so, se = out.parent / "stdout.txt", out.parent / "stderr.txt"
    try:
        with so.open("w") as stdout, se.open("w") as stderr, contextlib.redirect_stdout(stdout), \
                contextlib.redirect_stderr(stderr):
            code = main(["experiment", "--config", str(CONFIG), "--record", "all",
                         "--duration", str(N * 0.005), "--launch", "composed",
                         "--noise-std", str(NOISE_STD), "--noise-seed", "3",
                         "--namespace", _ns(), "--out", str(out), "--json"])
    finally:
        mp.undo()
    assert code == 0, se.read_text()[-3000:]
    return {"out": out, "json": json.loads(so.read_text()), "stderr": se.read_text()}


@pytest.fixture(scope="module")
def offline(two_records, three_atmd_design):
    """What ``simulate --config <3 ATMDs> --record all --json`` computes, on the same 2 s of each
    record (simulate: gains resolved as there, noise seed + i per ATMD, the metrics of the per-floor view)."""
    from helpers.bags import as_a_bag_gives_it
    from pcatmd_control.config.specimen import load_specimen
    from pcatmd_sim.plant.metrics import building_weight, reference_floor
    from pcatmd_sim.plant.offline import atmds_noise, simulate_all
    from pcatmd_sim.plant.run_inputs import load_input
    from pcatmd_sim.plant.table5 import per_floor_record_metrics

    ms = load_specimen(CONFIG)
    gains = three_atmd_design.gains  # what resolve_gains(ms, None) designs (test_multi_atmd)
    objs = []
    for c in two_records:
        gm = load_input(ms, c.key, c.pga_gal)
        xg = gm.accel[:N]
        res = simulate_all(ms, xg, gains, None, atmds_noise(N, 3, NOISE_STD, 3), math.inf,
                           ("uncontrolled", "pca_atmd"))
        res = as_a_bag_gives_it(res, ms.system.atmds)
        met = per_floor_record_metrics(res, building_weight(ms), ms.names, ms.system.atmds,
                                   reference_floor(NOISE_STD))
        objs.append({"record": gm.name, "pga_gal": float(gm.pga_gal), **met})
    return {"objs": objs, "gains": gains, "ms": ms}


def test_record_all_on_three_atmds_runs_the_campaign_equal_to_the_offline_simulator(campaign, offline):
    from pcatmd_sim.plant.table5 import averages

    got = campaign["json"]
    assert [o["record"] for o in got] == ["el_centro", "hwa048"]
    worst: list[float] = []
    for obj, want in zip(got, offline["objs"], strict=True):
        assert obj["pga_gal"] == want["pga_gal"]
        for case in ("uncontrolled", "pca_atmd"):
            _max_rel(obj[case], want[case], f"{obj['record']}.{case}", worst)
        assert obj["pca_atmd"]["RL1_pct"] is not None  # the roofs exceed the noise band: RL computed
        assert len(obj["pca_atmd"]["floors"]) == 10
        assert [a["floor"] for a in obj["pca_atmd"]["atmds"]] == [10, 9, 8]
        # Each controlled run's gains are the designed ones, per ATMD (never hard-coded here).
        assert [(g["Ga"], g["ga"]) for g in obj["atmd_gains"]] == [(g.Ga, g.ga) for g in offline["gains"]]
        assert obj["experiment_id"] == "campaign/camp"
        ran = json.loads((campaign["out"] / obj["record"] / "pca_atmd.run.json").read_text())
        assert [a["passive_fallback_samples"] for a in ran["meta"]["atmds"]] == [0, 0, 0]
    print(f"campaign vs offline: largest relative difference {max(worst):.2e} over {len(worst)} figures")
    # The averages over the records (report.json; the table's block) are the offline ones.
    report = json.loads((campaign["out"] / "report.json").read_text())
    want_avg = averages(offline["objs"], ("uncontrolled", "pca_atmd"))
    assert set(report["averages"]) == set(want_avg) == {"uncontrolled", "pca_atmd"}
    _max_rel(report["averages"], want_avg, "averages", worst)
    text = (campaign["out"] / "report.txt").read_text()
    assert "average over 2 records" in text and "floor9:" in text
    # One bag per record and case, each finished (metadata.yaml) with its run record beside it.
    for rec in ("el_centro", "hwa048"):
        for case in ("uncontrolled", "pca_atmd"):
            assert (campaign["out"] / rec / case / "metadata.yaml").is_file()
            assert (campaign["out"] / rec / f"{case}.run.json").is_file()
    # Progress: a line per run, as the one-ATMD campaign's.
    lines = [ln for ln in campaign["stderr"].splitlines() if ln.startswith("campaign [")]
    assert [ln.split("] ")[1].split(" (")[0] for ln in lines] == [
        "1/4 el_centro uncontrolled", "2/4 el_centro pca_atmd", "3/4 hwa048 uncontrolled",
        "4/4 hwa048 pca_atmd"]


def test_campaign_report_draws_the_n_atmd_plots_from_the_bags(campaign):
    from PIL import Image

    for obj in campaign["json"]:
        names = sorted(Path(p).name for p in obj["plots"])
        assert names == ["atmd_floor10.png", "atmd_floor8.png", "atmd_floor9.png", "floor_profile.png"], names
        for p in obj["plots"]:
            with Image.open(p) as im:
                assert im.size[0] > 500 and im.size[1] > 300
    assert Path(json.loads((campaign["out"] / "report.json").read_text())["summary_plot"]).is_file()


def test_bag_plots_label_commanded_applied_and_motor_force(campaign, offline):
    """The per-ATMD force panel from bags: the commanded u_i (force_command), the force the plant
    applied (joint_states, = u_i here: no fallback, no limit) and the motor's, each labelled."""
    import matplotlib

    matplotlib.use("Agg")
    from pcatmd_sim.bags.analysis import analyze_paths
    from pcatmd_sim.plots import simulation as multi

    evaluations, problems = analyze_paths([campaign["out"] / "el_centro"])
    assert problems == [] and len(evaluations) == 1
    run = evaluations[0].runs["pca_atmd"].response
    # applied (shifted to [t_k, t_k+1)) is the command where both are known: the plant applied u.
    both = np.isfinite(run.applied_force[:-1])
    assert both.all()
    np.testing.assert_allclose(run.applied_force[:-1], run.force[:-1], rtol=0, atol=1e-9)
    assert np.max(np.abs(run.force), axis=0)[1:].min() > 10.0  # floors 9 and 8 push
    ev = evaluations[0]
    md = ev.runs["pca_atmd"].metadata
    for i, name in enumerate(offline["ms"].names):
        fig = multi.atmd_figure({c: r.response for c, r in ev.runs.items()}, i, name, "t",
                                offline["ms"].system.atmds, md["actuator"], "the plant (atmd/joint_states)")
        labels = [ln.get_label() for ax in fig.axes for ln in ax.lines]
        matplotlib.pyplot.close(fig)
        assert labels == ["PCA-ATMDs (decentralised)", "PCA-ATMD: commanded u (Eq. 12)",
                          "PCA-ATMD: applied by the plant (atmd/joint_states)",
                          "PCA-ATMD: motor delivered (applied + k_d·stroke + c_d·v_rel)"], labels


def test_simulate_plots_on_a_multi_config(tmp_path, capsys):
    """``simulate --out`` on a list-form config: the N-ATMD plots, listed in the JSON."""
    from pcatmd_sim.cli.main import main

    # hwa048: the shortest of the seven records (about 20 s).
    assert main(["simulate", "--config", str(CONFIG), "--record", "hwa048", "--out", str(tmp_path),
                 "--no-noise", "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)[0]
    want = ["atmd_floor10.png", "atmd_floor8.png", "atmd_floor9.png", "floor_profile.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == want
    assert sorted(Path(p).name for p in obj["plots"]) == want


def test_record_all_with_kill_controller_is_one_line(capsys):
    from pcatmd_sim.cli.main import main

    code = main(["experiment", "--config", str(CONFIG), "--record", "all", "--kill-controller", "floor9@1",
                 "--namespace", _ns()])
    assert code == 2
    err = capsys.readouterr().err
    assert "--kill-controller: one record at a time" in err and "Traceback" not in err
