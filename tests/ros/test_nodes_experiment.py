"""`pcatmd experiment`: the user's way in, end to end through the node processes, and how the
launcher builds node commands."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers.paths import REPO
from helpers.procs import descendants
from helpers.wait import wait_until
from pcatmd_control.complete_model import PAPER_GAINS
from pcatmd_sim.experiment import launcher as launcher_mod
from pcatmd_sim.plant.metrics import building_weight, record_metrics
from pcatmd_sim.plant.offline import simulate


def _env() -> dict[str, str]:
    env = dict(os.environ)
    src = [str(REPO / s) for s in ("pcatmd_msgs_json", "pcatmd_control", "pcatmd_sim")]
    env["PYTHONPATH"] = os.pathsep.join([*src, *filter(None, [env.get("PYTHONPATH")])])
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return env


def _pcatmd(*args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pcatmd_sim.cli", *args], cwd=REPO, env=_env(),
                          capture_output=True, text=True, timeout=timeout)


def test_experiment_json_equals_the_offline_metrics_and_writes_bags(specimen, tmp_path):
    out = tmp_path / "bags"
    p = _pcatmd("experiment", "--record", "el_centro", "--pga-gal", "65", "--gains", "paper", "--no-noise",
                "--duration", "3", "--launch", "modules", "--json", "--out", str(out))
    assert p.returncode == 0, p.stderr[-2000:]
    obj = json.loads(p.stdout)[0]
    assert obj["record"] == "el_centro" and obj["pga_gal"] == pytest.approx(65.0)
    from pcatmd_sim.ground_motions import load_record

    xg = load_record("el_centro", pga_gal=65, dt=specimen.dt).accel[:600]
    ref = record_metrics({c: simulate(specimen, xg, c, PAPER_GAINS) for c in ("uncontrolled", "pca_atmd")},
                         building_weight(specimen))
    for case in ("uncontrolled", "pca_atmd"):
        for key in ("peak_abs_accel", "rms_abs_accel", "RL1_pct", "RL2_pct", "peak_stroke_m",
                    "peak_command_force_N"):
            assert obj[case][key] == pytest.approx(getattr(ref[case], key), rel=1e-9, abs=1e-12), (case, key)
    assert obj["runs"]["pca_atmd"]["passive_fallback_samples"] == 0
    if launcher_mod.recorder_available():
        for case in ("uncontrolled", "pca_atmd"):
            bag = Path(obj["bags"][case])
            assert bag == out / case and (bag / "metadata.yaml").is_file()


@pytest.mark.parametrize("args, field", [
    (["--cases", "uncontrolled,bogus"], "--cases"),
    (["--pga-gal", "-3"], "--pga-gal"),
    (["--duration", "nan"], "--duration"),
])
def test_bad_options_are_one_line_errors(args, field):
    p = _pcatmd("experiment", "--record", "el_centro", *args, timeout=60)
    assert p.returncode == 2
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and field in lines[0] and "Traceback" not in p.stderr


def test_launcher_uses_ros2_run_when_the_cli_is_on_path(paper_config, tmp_path, ros2_cli):
    la = launcher_mod.Launcher(paper_config, "/pcatmd_cmd_test", "installed", tmp_path)
    spec = launcher_mod.NodeSpec("pcatmd_control", "filter_node", {"stale_timeout_s": 1.0})
    cmd = la.command(spec)
    assert cmd[:4] == [ros2_cli, "run", "pcatmd_control", "filter_node"]
    assert cmd[4:7] == ["--ros-args", "--params-file", str(Path(paper_config).resolve())]


def test_launcher_runs_the_installed_executable_without_ros2(paper_config, tmp_path):
    la = launcher_mod.Launcher(paper_config, "/pcatmd_cmd_test", "installed", tmp_path, ros2=False)
    spec = launcher_mod.NodeSpec("pcatmd_control", "filter_node", {"stale_timeout_s": 1.0})
    from ament_index_python.packages import get_package_prefix

    prefix = get_package_prefix("pcatmd_control")
    cmd = la.command(spec)
    assert cmd[:2] == [sys.executable, str(Path(prefix) / "lib" / "pcatmd_control" / "filter_node")]
    assert "__ns:=/pcatmd_cmd_test" in cmd
    run_params = tmp_path / "filter_node.params.yaml"
    assert "stale_timeout_s: 1.0" in run_params.read_text()
    mods = launcher_mod.Launcher(paper_config, "/x", "modules", tmp_path).command(spec)
    assert mods[:3] == [sys.executable, "-m", "pcatmd_control.nodes.filter_node"]
    np.testing.assert_equal(launcher_mod.wait_list("uncontrolled", "force", False, 3), [])


def test_ctrl_c_stops_every_node_process(tmp_path):
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) mid-run: the command
    returns 130 within its deadlines and leaves no node process behind."""
    import signal

    (tmp_path / "tmp").mkdir()
    proc = subprocess.Popen([sys.executable, "-m", "pcatmd_sim.cli", "experiment", "--record", "el_centro",
                             "--gains", "paper", "--no-noise", "--duration", "40", "--launch", "modules",
                             "--cases", "pca_atmd", "--out", str(tmp_path / "bags")],
                            cwd=REPO, env=dict(_env(), TMPDIR=str(tmp_path / "tmp")), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True)
    try:
        # Mid-run: the plant has started playing (its log, in the run's scratch directory).
        plant_logs = lambda: (tmp_path / "tmp").glob("pcatmd_run_*/plant_node.log")  # noqa: E731
        started = lambda: any("graph connected" in p.read_text(errors="replace") for p in plant_logs())  # noqa: E731
        kids = wait_until(lambda: started() and len(k := descendants(proc.pid)) >= 3 and k, 90,
                          "the run started with its node processes", alive=[proc])
        os.killpg(proc.pid, signal.SIGINT)
        rc = proc.wait(timeout=40)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
    err = proc.stderr.read().decode()
    assert rc == 130, err[-1500:]
    assert "interrupted" in err and "Traceback" not in err
    assert not [k for k in kids if Path(f"/proc/{k}").exists()], "orphaned node processes"


def test_the_readme_shows_what_the_first_command_prints(tmp_path):
    """The README's block is the first command's real output (stderr, then stdout), only the wall
    times, loop rates, experiment id and date-time replaced. After a change of the default gains
    or of the output: `.venv/bin/python scripts/readme_first_output.py` rewrites the block."""
    import importlib.util

    script = REPO / "scripts" / "readme_first_output.py"
    spec = importlib.util.spec_from_file_location("readme_first_output", script)
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    shown = tool.readme_block((REPO / "README.md").read_text(encoding="utf-8"))
    printed = tool.run_first_command(tmp_path)
    assert printed == shown, "README's first-command block is stale: run scripts/readme_first_output.py"


def test_an_uncontrolled_only_experiment_reports_its_peaks_and_bag(tmp_path):
    """--cases uncontrolled records its bag and prints its peaks; no pairing error after the run."""
    p = _pcatmd("experiment", "--cases", "uncontrolled", "--duration", "1", "--gains", "paper",
                "--launch", "composed", "--out", str(tmp_path / "u"))
    assert p.returncode == 0, p.stderr[-2000:]
    assert "has no controlled partner" not in p.stdout + p.stderr
    assert f"bags: {tmp_path / 'u' / 'uncontrolled'}" in p.stdout and "uncontrolled only" in p.stdout
