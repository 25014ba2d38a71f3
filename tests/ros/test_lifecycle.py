"""No process outlives its run, whatever ends it (issue 8, point 1): a normal end, Ctrl-C (SIGINT
to the launcher's process group, as a terminal sends it), SIGTERM to the launcher, SIGKILL of the
launcher; with the real ``ros2`` on PATH (``ros2 run`` wrappers) and without it; one process per
node and composed. Every process a run starts carries the test's marker in its environment, so
what is left is found wherever it was re-parented to. The bag is closed (metadata.yaml) in every
case, and opens in rosbags' AnyReader."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import pytest
from helpers.bags import durable_messages
from helpers.paths import REPO, sources_first_on_pythonpath
from helpers.wait import wait_until
from pcatmd_sim.experiment.processes import RUN_MARKER_ENV, describe, marked_processes

#: The launcher under test: one PCA-ATMD case through run_one (what `pcatmd experiment` calls).
DRIVER = r"""
import json, sys
from pcatmd_sim.experiment.single_run import run_one
try:
    r = run_one(json.loads(sys.argv[1]))
except KeyboardInterrupt as err:
    from pcatmd_sim.experiment.stop_signals import exit_code
    print(f"interrupted: {err}", file=sys.stderr, flush=True)
    sys.exit(exit_code(err))
print(json.dumps({"bag": r["bag"], "samples": r["meta"]["samples"]}), flush=True)
"""


def path_without_ros2() -> str:
    """PATH with every directory that holds a ``ros2`` executable taken out."""
    dirs = os.environ.get("PATH", "").split(os.pathsep)
    return os.pathsep.join(d for d in dirs if d and not os.access(os.path.join(d, "ros2"), os.X_OK))


def run_env(tmp_path: Path, marker: str, with_ros2: bool) -> dict[str, str]:
    env = dict(os.environ)
    sources_first_on_pythonpath(env)
    env[RUN_MARKER_ENV] = marker
    env["TMPDIR"] = str(tmp_path / "tmp")  # the launcher's scratch directories land here
    (tmp_path / "tmp").mkdir(exist_ok=True)
    if not with_ros2:
        env["PATH"] = path_without_ros2()
    return env


def assert_nothing_left(marker: str, timeout_s: float = 15.0) -> None:
    """Every process of the run gone (within a deadline: a node takes ~0.3 s to shut down)."""
    with contextlib.suppress(AssertionError):
        wait_until(lambda: not marked_processes(marker), timeout_s, "the run's processes gone")
    left = marked_processes(marker)
    assert not left, f"processes of the run left behind: {describe(left)}"


def assert_bag_closed(bag: Path) -> int:
    """The bag has metadata.yaml and opens in rosbags' AnyReader; returns its message count."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    assert (bag / "metadata.yaml").is_file(), f"{bag}: not closed (no metadata.yaml): {os.listdir(bag)}"
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        return sum(1 for _ in reader.messages())


def running(tmp_path: Path, driver_log: Path) -> bool:
    """The plant has started playing the record (its log line, in its own log, in the composed
    process's log or in the driver's)."""
    logs = [driver_log, *(tmp_path / "tmp").glob("pcatmd_run_*/plant_node.log"),
            *(tmp_path / "tmp").glob("pcatmd_run_*/composed.log")]
    return any("graph connected" in p.read_text(errors="replace") for p in logs if p.is_file())


STOPS = ("normal_end", "ctrl_c", "sigterm", "sigkill")
#: The default run's case of each stop kind; between them every shape and both PATHs come twice.
#: The other twelve of the 4 x 2 x 2 matrix are marked `full` (CI, --full).
DEFAULT_CASES = {("normal_end", True, "per_process"), ("ctrl_c", False, "composed"),
                 ("sigterm", True, "composed"), ("sigkill", False, "per_process")}
MATRIX = [pytest.param(stop, with_ros2, shape,
                       id=f"{stop}-{'ros2_on_path' if with_ros2 else 'no_ros2'}-{shape}",
                       marks=() if (stop, with_ros2, shape) in DEFAULT_CASES else pytest.mark.full)
          for stop in STOPS for with_ros2 in (True, False) for shape in ("per_process", "composed")]


@pytest.mark.parametrize(("stop", "with_ros2", "shape"), MATRIX)
def test_no_process_outlives_its_run_and_the_bag_is_closed(stop, with_ros2, shape, tmp_path, request):
    if with_ros2:
        request.getfixturevalue("ros2_cli")  # skips when the ROS 2 command line is not installed
    marker = f"test-{uuid.uuid4().hex[:10]}"
    bag = tmp_path / "bag"
    normal = stop == "normal_end"
    spec = {"record": "el_centro", "pga_gal": 65.0, "case": "pca_atmd", "noise_seed": None,
            "clock": "lockstep" if normal else "realtime", "duration_s": 1.0 if normal else 60.0,
            "bag": str(bag), "launch": "installed" if shape == "per_process" else "composed"}
    log = tmp_path / "driver.log"
    with log.open("wb") as fh:
        proc = subprocess.Popen([sys.executable, "-c", DRIVER, json.dumps(spec)], cwd=REPO,
                                env=run_env(tmp_path, marker, with_ros2), stdout=subprocess.PIPE, stderr=fh,
                                start_new_session=True)
    try:
        if not normal:
            wait_until(lambda: running(tmp_path, log), 90, "the run started", alive=[proc])
            if with_ros2 and shape == "per_process":
                cmdlines = [Path(f"/proc/{p}/cmdline").read_bytes() for p in marked_processes(marker)]
                assert sum(b"\0run\0" in c for c in cmdlines) == 4, "expected 4 `ros2 run` wrappers"
            # the stop lands mid-run, once the recorder has flushed samples to disk
            wait_until(lambda: durable_messages(bag) > 0, 60, "samples flushed to the bag", alive=[proc])
            if stop == "ctrl_c":
                os.killpg(proc.pid, signal.SIGINT)
            else:
                proc.send_signal(signal.SIGTERM if stop == "sigterm" else signal.SIGKILL)
        out, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    err = log.read_text(errors="replace")
    expected_rc = {"normal_end": 0, "ctrl_c": 130, "sigterm": 143, "sigkill": -signal.SIGKILL}[stop]
    assert proc.returncode == expected_rc, err[-2000:]
    assert "Traceback" not in err, err[-2000:]
    assert_nothing_left(marker)
    assert assert_bag_closed(bag) > 0
    scratch = list((tmp_path / "tmp").glob("pcatmd_run_*"))
    if normal:
        assert json.loads(out)["samples"] == 200
        assert scratch == [], "the scratch directory of a successful run is removed"
    elif stop in ("ctrl_c", "sigterm"):
        assert len(scratch) == 1 and f"kept in {scratch[0]}" in err  # kept, and named


def test_a_failed_run_keeps_its_scratch_directory_and_names_it(paper_config, tmp_path, monkeypatch):
    import numpy as np
    from pcatmd_sim.experiment.launcher import LaunchError, run_graph

    monkeypatch.setenv("TMPDIR", str(tmp_path))
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)  # re-read TMPDIR
    with pytest.raises(LaunchError, match="plant_node: exit code 2") as info:
        run_graph(params_file=paper_config, ground_accel=np.zeros(50), case="uncontrolled", mode="modules",
                  plant_params={"startup_timeout_s": -1.0})
    (scratch,) = tmp_path.glob("pcatmd_run_*")
    assert f"kept in {scratch}" in str(info.value)
    assert "startup_timeout_s" in (scratch / "plant_node.log").read_text()


def test_a_node_goes_with_its_parent_even_when_the_parent_is_sigkilled(tmp_path):
    """The parent-death signal (nodes/parent_watch.py) alone, without the launcher: a plain parent
    starts a node process and is SIGKILLed once the node is up; the node gets SIGTERM and ends."""
    marker = f"test-{uuid.uuid4().hex[:10]}"
    parent = r"""
import os, subprocess, sys, time
env = dict(os.environ, PCATMD_PARENT_PID=str(os.getpid()))
log = open(sys.argv[1], "wb")
p = subprocess.Popen([sys.executable, "-m", "pcatmd_control.nodes.filter_node"], stderr=log, env=env)
print(p.pid, flush=True)
time.sleep(600)
"""
    proc = subprocess.Popen([sys.executable, "-c", parent, str(tmp_path / "node.log")],
                            env=run_env(tmp_path, marker, with_ros2=False), stdout=subprocess.PIPE, text=True)
    node_pid = int(proc.stdout.readline())
    wait_until(lambda: _has_socket(node_pid), 60, "the node started", alive=[proc])
    proc.kill()
    proc.wait()
    assert_nothing_left(marker)


def _has_socket(pid: int) -> bool:
    """The node is past rclpy.init (DDS opened its sockets), so past its parent watch too."""
    try:
        fds = os.listdir(f"/proc/{pid}/fd")
        return any(os.readlink(f"/proc/{pid}/fd/{fd}").startswith("socket:") for fd in fds)
    except OSError:
        return False
