"""The ``per-atmd`` launch shape: each ATMD's filter and controller (and predictor) in one
process on one executor, still separate nodes; the plant (and recorder) their own processes.
The loop it runs is the same loop: lock-step equals the offline simulator."""

from __future__ import annotations

import uuid

import numpy as np
import pytest
import yaml
from helpers.paths import sources_first_on_pythonpath

sources_first_on_pythonpath()

from pcatmd_control.model.complete_model import PAPER_GAINS  # noqa: E402
from pcatmd_sim.experiment.launcher import NODE_SET, GraphRun, Launcher, NodeSpec  # noqa: E402
from pcatmd_sim.experiment.preflight import decide, node_processes  # noqa: E402
from pcatmd_sim.plant import offline  # noqa: E402


def _ns() -> str:
    return f"/pcatmd_set_{uuid.uuid4().hex[:8]}"


def test_a_node_set_gets_one_params_section_per_node_and_its_own_options(paper_config, tmp_path):
    la = Launcher(paper_config, "/x", "modules", tmp_path)
    spec = NodeSpec("pcatmd_control", NODE_SET, {"filter_node": {"clock": "lockstep"},
                                                 "phase_controller_node": {"gains.Ga": 400.0}},
                    "atmd_a", per_node=True, args=("--with-predictor",))
    cmd = la.command(spec)
    assert cmd[:4] == [cmd[0], "-m", "pcatmd_control.nodes.atmd_node_set", "--with-predictor"]
    assert cmd[4] == "--ros-args" and cmd[-1] == "__ns:=/x/atmd_a"
    written = yaml.safe_load((tmp_path / "atmd_a.atmd_node_set.params.yaml").read_text())
    # each node refuses parameters it does not know: its own section each
    assert written == {"/**/filter_node": {"ros__parameters": {"clock": "lockstep"}},
                       "/**/phase_controller_node": {"ros__parameters": {"gains.Ga": 400.0}}}


def test_the_per_atmd_shape_counts_one_process_per_atmd_and_is_named_in_a_refusal():
    assert node_processes("per-atmd", 1, "force", False) == 2
    assert node_processes("per-atmd", 3, "servo-velocity", True) == 1 + 3 + 1
    per_node = decide(0.003, 0.009, 0.005, launch="installed", processes=3)
    assert "--launch composed" in per_node.line and "--launch per-atmd" in per_node.line
    per_atmd = decide(0.003, 0.009, 0.005, launch="per-atmd", processes=2)
    assert "--launch composed" in per_atmd.line and "--launch per-atmd" not in per_atmd.line


@pytest.mark.ros
def test_per_atmd_graph_runs_the_filter_and_controller_in_one_process_and_equals_offline(
        paper_config, specimen, tmp_path):
    from pcatmd_sim.ground_motions import load_record

    xg = load_record("el_centro", pga_gal=65, dt=specimen.dt).accel[:600]
    run = GraphRun(params_file=paper_config, ground_accel=xg, case="pca_atmd",
                   gains=(PAPER_GAINS.Ga, PAPER_GAINS.ga), namespace=_ns(), mode="modules",
                   run_dir=tmp_path, node_sets=True)
    ok = False
    try:
        assert set(run.specs) == {NODE_SET, "plant_node"}  # two processes: the set and the plant
        run.start()
        run.wait()
        r = run.finish()
        ok = True
    finally:
        run.close(ok)
    assert r["exit_codes"] == {NODE_SET: 0, "plant_node": 0}  # the set ended by itself on run_finished
    ref = offline.simulate(specimen, xg, "pca_atmd", PAPER_GAINS)
    assert r["meta"]["passive_fallback_samples"] == 0 and r["controlled"].all()
    for got, want, what in ((r["floor_abs_accel"][:, -1], ref.roof_abs_accel, "roof acceleration"),
                            (r["command"], ref.force[:, 0], "force")):
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * np.max(np.abs(want)), err_msg=what)
