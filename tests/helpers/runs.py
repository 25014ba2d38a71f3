"""One case through ``run_one`` (what ``pcatmd experiment`` calls) in a process session of its
own, its processes marked so a test finds them wherever they were re-parented to."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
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


@contextlib.contextmanager
def killed_on_exit(proc: subprocess.Popen) -> Iterator[subprocess.Popen]:
    """``proc`` (a driver of :func:`start_driver`), SIGKILLed with its session if it still runs
    when the block ends (a failed wait), so a test leaves no run behind."""
    try:
        yield proc
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


@contextlib.contextmanager
def recorder_stopped(marker: str) -> Iterator[int]:
    """The run's recorder group (:func:`recorder_group`) SIGSTOPped for the block and continued
    after it, whatever happened inside (a launcher may have stopped it meanwhile)."""
    from pcatmd_sim.experiment.processes import describe, marked_processes

    group = recorder_group(marker)
    assert group is not None, describe(marked_processes(marker))
    os.killpg(group, signal.SIGSTOP)
    try:
        yield group
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(group, signal.SIGCONT)


def driver_result(proc: subprocess.Popen, log: Path, timeout_s: float) -> tuple[dict, str]:
    """The driver's JSON line once it has ended (code 0 asserted) and its stderr log."""
    out, _ = proc.communicate(timeout=timeout_s)
    err = log.read_text(errors="replace")
    assert proc.returncode == 0, err[-3000:]
    return json.loads(out), err


class RunStarted(Exception):  # noqa: N818 - an event, not an error: the run would start here
    """``run_one`` was reached: the command passed every check it makes before the node graph;
    ``args[0]`` is the spec it would have run."""


def stop_at_run_one(monkeypatch) -> list[dict]:
    """Replace ``pcatmd_sim.cli.experiment.run_one`` (what starts the node graph): each call
    appends its spec to the list returned and raises :class:`RunStarted`, so a test sees what
    would have run without starting any node."""
    import pcatmd_sim.cli.experiment as exp

    seen: list[dict] = []

    def stand_in(spec: dict) -> None:
        seen.append(spec)
        raise RunStarted(spec)

    monkeypatch.setattr(exp, "run_one", stand_in)
    return seen
