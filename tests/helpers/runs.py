"""One case through ``run_one`` (what ``pcatmd experiment`` calls) in a process session of its
own, its processes marked so a test finds them wherever they were re-parented to."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from helpers.paths import REPO, sources_first_on_pythonpath

#: The driver: run_one on the JSON spec of argv[1]; its result as one JSON line on stdout.
DRIVER = r"""
import json, sys
from pcatmd_sim.experiment.single_run import run_one
r = run_one(json.loads(sys.argv[1]))
print(json.dumps({"bag": r["bag"], "samples": r["meta"]["samples"],
                  "bag_missing_samples": r.get("bag_missing_samples")}), flush=True)
"""


def start_driver(spec: dict, marker: str, tmp_path: Path) -> tuple[subprocess.Popen, Path]:
    """:data:`DRIVER` on ``spec`` in a session of its own, its processes marked with ``marker``,
    this checkout's sources first on the path; stdout (the JSON line) piped, stderr to the log."""
    from pcatmd_sim.experiment.processes import RUN_MARKER_ENV

    env = sources_first_on_pythonpath(dict(os.environ, **{RUN_MARKER_ENV: marker, "TMPDIR": str(tmp_path)}))
    log = tmp_path / "driver.log"
    with log.open("wb") as fh:
        proc = subprocess.Popen([sys.executable, "-c", DRIVER, json.dumps(spec)], cwd=REPO, env=env,
                                stdout=subprocess.PIPE, stderr=fh, start_new_session=True)
    return proc, log


def recorder_group(marker: str) -> int | None:
    """Process group of the run's bag_recorder_node (with ``ros2 run``, wrapper and node share it)."""
    from pcatmd_sim.experiment.processes import marked_processes

    for pid in marked_processes(marker):
        try:
            if b"bag_recorder_node" in Path(f"/proc/{pid}/cmdline").read_bytes():
                return os.getpgid(pid)
        except OSError:
            continue
    return None
