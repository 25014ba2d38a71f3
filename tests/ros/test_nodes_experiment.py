"""`pcatmd experiment`: the user's way in, end to end through the node processes, and how the
launcher builds node commands."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest
from conftest import run_pcatmd as _run
from helpers.paths import REPO, sources_first_on_pythonpath
from helpers.procs import descendants
from helpers.wait import wait_until
from pcatmd_control.model.complete_model import PAPER_GAINS
from pcatmd_sim.experiment import launcher as launcher_mod
from pcatmd_sim.plant.metrics import building_weight, record_metrics
from pcatmd_sim.plant.offline import simulate


def _env() -> dict[str, str]:
    env = dict(os.environ)
    sources_first_on_pythonpath(env)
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


# The whole first command (every case over El Centro): the default run's experiments above are
# the same code path on a shorter run; the README's block is held to this one in CI (`full`).
@pytest.mark.full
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


def test_environment_of_the_installed_entry_point():
    from pcatmd_sim.cli.environment import prepare_environment

    env: dict[str, str] = {"PATH": "/usr/bin:/bin", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    prepare_environment(env)
    assert env["AMENT_PREFIX_PATH"].split(os.pathsep)[0] == sys.prefix
    assert env["PATH"].split(os.pathsep)[0] == str(Path(sys.executable).parent)
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"  # loopback, whatever the shell says
    assert 51 <= int(env["ROS_DOMAIN_ID"]) <= 100 and env["RMW_IMPLEMENTATION"] == "rmw_fastrtps_cpp"
    # The nodes' Fast DDS profile for this process and its children too (topics over UDP).
    profile = Path(env["FASTRTPS_DEFAULT_PROFILES_FILE"])
    assert profile.name == "fastdds_discovery.xml" and "<defaultUnicastLocatorList>" in profile.read_text()
    kept = {"PATH": "/x", "ROS_DOMAIN_ID": "63", "AMENT_PREFIX_PATH": sys.prefix,
            "FASTRTPS_DEFAULT_PROFILES_FILE": "/mine.xml"}
    prepare_environment(kept)
    assert kept["ROS_DOMAIN_ID"] == "63" and kept["AMENT_PREFIX_PATH"] == sys.prefix
    assert kept["FASTRTPS_DEFAULT_PROFILES_FILE"] == "/mine.xml"  # the user's profile is kept


def _node_pids(marker: str) -> list[int]:
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if marker in cmd and "pytest" not in cmd:
                pids.append(int(d.name))
    return pids


@pytest.mark.ros
def test_installed_entry_point_runs_an_experiment_without_the_wrapper(tmp_path):
    """`.venv/bin/pcatmd experiment` with a bare environment (no AMENT_PREFIX_PATH, no venv on
    PATH, no ROS variables): the entry point sets what it needs and the run completes."""
    exe = Path(sys.executable).parent / "pcatmd"
    if not exe.is_file():
        pytest.skip("pcatmd is not installed in this interpreter's bin/")
    ns = f"/entry_{uuid.uuid4().hex[:8]}"
    env = {"HOME": os.environ.get("HOME", "/root"), "PATH": "/usr/bin:/bin",
           "ROS_DOMAIN_ID": os.environ.get("ROS_DOMAIN_ID", "13")}
    try:
        p = subprocess.run([str(exe), "experiment", "--duration", "0.3", "--gains", "paper", "--no-noise",
                            "--launch", "installed", "--namespace", ns, "--out", str(tmp_path / "bags")],
                           cwd=tmp_path, env=env, capture_output=True, text=True, timeout=240)
    finally:
        # Issue 8 (not this test's subject): node processes started through `ros2 run` may outlive
        # the command; they carry this run's unique namespace, so only they are stopped here.
        for sig in (signal.SIGINT, signal.SIGKILL):
            for pid in _node_pids(ns):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, sig)
            with contextlib.suppress(AssertionError):
                wait_until(lambda: not _node_pids(ns), 10, "the run's node processes gone")
    assert p.returncode == 0, p.stderr[-2000:]
    assert "Traceback" not in p.stderr and "AMENT_PREFIX_PATH" not in p.stderr
    assert "ours (from experiment bags)" in p.stdout
    assert (tmp_path / "bags" / "uncontrolled").is_dir() and (tmp_path / "bags" / "pca_atmd").is_dir()


def test_experiment_help_documents_every_option():
    rc, out, _ = _run("experiment", "--help")
    assert rc == 0
    from pcatmd_sim.cli.main import build_parser

    parser = build_parser(["experiment"])
    sub = next(a for a in parser._actions if a.dest == "command").choices["experiment"]
    for action in sub._actions:
        assert action.help, f"{action.option_strings} has no help text"
    assert "--clock" in out and "lockstep (default)" in out and "servo-velocity" in out


@pytest.fixture(scope="module")
def servo_experiment(tmp_path_factory):
    """One short servo-velocity experiment with friction and quantisation, all three cases,
    composed (the recorder that lost the end of a run under load there now takes every sample:
    tests/ros/test_recorder_drain.py)."""
    out = tmp_path_factory.mktemp("servo") / "bags"
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    p = subprocess.run([sys.executable, "-m", "pcatmd_sim.cli", "experiment", "--duration", "2",
                        "--actuator", "servo-velocity", "--friction", "--quantize", "--launch", "composed",
                        "--cases", "uncontrolled,passive,pca_atmd", "--namespace",
                        f"/servo_{uuid.uuid4().hex[:6]}", "--out", str(out), "--json"],
                       cwd=REPO, env=env, capture_output=True, text=True, timeout=400)
    assert p.returncode == 0, p.stderr[-3000:]
    return out, json.loads(p.stdout)[0], p.stderr


@pytest.mark.ros
def test_experiment_json_and_analyze_agree_on_both_forces(servo_experiment):
    out, obj, _ = servo_experiment
    _, text, _ = _run("analyze", str(out), "--json")
    again = json.loads(text)[0]
    for case in ("uncontrolled", "passive", "pca_atmd"):
        for key in ("peak_command_force_N", "peak_motor_force_N", "peak_stroke_m", "RL1_pct", "RL2_pct"):
            assert obj[case][key] == again[case][key], (case, key)
    assert obj["passive"]["peak_command_force_N"] == 0.0 < obj["passive"]["peak_motor_force_N"]
    assert obj["pca_atmd"]["peak_motor_force_N"] != obj["pca_atmd"]["peak_command_force_N"]
    for key in ("criteria_definitions", "lqr_design", "plots", "force_definitions", "warnings",
                "limit_violations", "experiment_id"):
        assert key in obj, key
    assert obj["lqr_design"] is None and obj["plots"] and all(Path(p).is_file() for p in obj["plots"])
    # every sample reached the bag (a bag short of what the plant played would say so too)
    assert any("played 2.000 s of the record's 53.72 s" in w for w in obj["warnings"]), obj["warnings"]
    assert not [w for w in obj["warnings"] if "the bag holds" in w], obj["warnings"]


@pytest.mark.ros
def test_run_metadata_records_what_ran(servo_experiment):
    from pcatmd_sim.bags.reader import load_bag, run_metadata_text

    out, obj, _ = servo_experiment
    mds = {c: json.loads(run_metadata_text(load_bag(out / c)))
           for c in ("uncontrolled", "passive", "pca_atmd")}
    assert len({m["experiment_id"] for m in mds.values()}) == 1
    pca = mds["pca_atmd"]
    assert pca["version"] == 2 and pca["played_duration_s"] == pytest.approx(2.0)
    assert pca["record"]["duration_s"] == pytest.approx(53.72)
    assert pca["friction"] == {"coulomb_n": 2.0, "viscous_n_s_per_m": 5.0, "smoothing_m_per_s": 0.001}
    assert pca["quantize"]["resolution_m"] == pytest.approx(40e-3 / 131072)
    assert pca["gains"] == {"Ga": obj["gains"]["Ga"], "ga": obj["gains"]["ga"]}  # what ran ...
    assert pca["gains_source"].startswith("designed")
    # ... not the config's gains: block
    assert not [k for k in pca["specimen"]["parameters"] if not k.startswith("specimen.")]
    assert mds["uncontrolled"]["gains"] is None and mds["passive"]["gains"] is None
    assert mds["uncontrolled"]["actuator"] == "force"  # a locked slider runs no servo loop
