"""The composed launch says to the user what the per-process launch says: the in-process nodes'
console lines (rcutils ``[INFO] [time] [node]: ...``) go to the run's log file, as a node
process's console goes to its own log file, while the CLI's own lines still reach the user."""

from __future__ import annotations

import os
import re
import sys
import uuid

import pytest
from helpers.paths import REPO, sources_first_on_pythonpath
from helpers.procs import run_while_progressing
from pcatmd_sim.experiment.console import node_console_to

#: An rcutils console line: ``[SEVERITY] [stamp] [logger]: message``.
ROS_LOG_LINE = re.compile(r"^\[(DEBUG|INFO|WARN|ERROR|FATAL)\] \[[0-9.]+\] \[")


@pytest.mark.ros
def test_node_log_lines_inside_the_block_go_to_the_log_file_and_python_lines_to_the_user(capfd, tmp_path):
    import rclpy

    tag = uuid.uuid4().hex
    log = tmp_path / "composed.log"
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node(f"console_{tag[:8]}", context=context)
        with node_console_to(log):
            node.get_logger().info(f"node line {tag}")
            print(f"cli line {tag}", file=sys.stderr, flush=True)
        node.get_logger().info(f"after {tag}")
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    err = capfd.readouterr().err
    assert f"cli line {tag}" in err
    assert f"node line {tag}" not in err
    assert f"after {tag}" in err  # descriptor 2 is the user's again after the block
    text = log.read_text()
    assert f"node line {tag}" in text and f"cli line {tag}" not in text


def test_the_block_restores_descriptor_2_when_its_body_raises(tmp_path):
    before = os.fstat(2)
    stream = sys.stderr
    with pytest.raises(RuntimeError), node_console_to(tmp_path / "x.log"):
        raise RuntimeError("inside")
    after = os.fstat(2)
    assert (after.st_dev, after.st_ino) == (before.st_dev, before.st_ino)
    assert sys.stderr is stream


@pytest.mark.ros
def test_experiment_launch_composed_prints_no_node_log_lines(tmp_path):
    env = sources_first_on_pythonpath(dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"))
    # Start-up, the two cases, the analysis and its plots are CPU work whose length follows the load
    # (211 s in all beside 4 busy loops at load 20, the longest gap between two stderr lines
    # 115 s: the plots): the deadline bounds a hang, a stretch without a new line.
    rc, _out, err = run_while_progressing(
        [sys.executable, "-m", "pcatmd_sim.cli", "experiment", "--record", "el_centro",
         "--pga-gal", "65", "--gains", "paper", "--no-noise", "--duration", "0.5",
         "--launch", "composed", "--json", "--out", str(tmp_path / "bags"),
         "--namespace", f"/cc_{uuid.uuid4().hex[:8]}"],
        cwd=REPO, env=env, idle_s=240, what="experiment", out_dir=tmp_path)
    assert rc == 0, err[-2000:]
    lines = err.splitlines()
    assert [ln for ln in lines if ROS_LOG_LINE.match(ln)] == []
    # what the per-process launch says: the gains, then one line per case
    assert lines[0].startswith("gains: ")
    for case in ("uncontrolled", "pca_atmd"):
        assert sum(ln.startswith(f"  {case}: 100 samples in ") for ln in lines) == 1, err
