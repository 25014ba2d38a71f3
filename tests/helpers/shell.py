"""A bash script run as a terminal runs it: in a session of its own (one process group), its
output in a log; and the hand-written ``ros2 run`` script of docs/nodes.md."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
from pathlib import Path

from helpers.paths import REPO
from helpers.procs import group_members
from helpers.wait import wait_until


def shell_env(**extra: str) -> dict[str, str]:
    """This process's environment, DDS on loopback, Python unbuffered, plus ``extra``."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    env.update(extra)
    return env


class Group:
    """A bash script in its own session (one process group, as a terminal runs it)."""

    def __init__(self, script: str, log: Path, **env: str) -> None:
        self.log = log
        self._out = open(log, "wb")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(["bash", "-c", script], cwd=REPO, env=shell_env(**env), stdout=self._out,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     start_new_session=True)

    def members(self) -> list[int]:
        """PIDs of every live process in the group (the script, ros2 run wrappers, nodes)."""
        return group_members(self.proc.pid)

    def text(self) -> str:
        self._out.flush()
        return self.log.read_text(errors="replace")

    def wait_for(self, pattern: str, timeout: float) -> None:
        wait_until(lambda: re.search(pattern, self.text()), timeout, f"{pattern!r} logged", alive=[self.proc])

    def stop(self) -> None:
        """SIGINT, then SIGTERM, then SIGKILL to the whole group, each with a deadline."""
        for sig, wait in ((signal.SIGINT, 10.0), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            if not self.members():
                break
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                break
            with contextlib.suppress(AssertionError):
                wait_until(lambda: not self.members(), wait, f"the group gone after signal {sig}")
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=5)
        self._out.close()


def docs_script() -> str:
    """The code block after the ``pcatmd:manual-run`` marker in docs/nodes.md."""
    text = (REPO / "docs" / "nodes.md").read_text()
    m = re.search(r"<!-- pcatmd:manual-run[^>]*-->\s*```bash\n(.*?)```", text, re.S)
    assert m, "docs/nodes.md: no ```bash block after the pcatmd:manual-run marker"
    return m.group(1)


#: What ros2cli prints when its own fixed 5 s wait for a node's parameter services ran out (a
#: loaded machine): nothing was done, so the same command is safe to repeat.
SERVICE_TIMEOUT = "Wait for service timed out"


def ros2_param(ros2: str, *args: str, attempts: int = 6, alive=None,
               timeout_s: float = 60.0) -> subprocess.CompletedProcess:
    """``ros2 param ARGS``, repeated (at most ``attempts`` times, while ``alive()`` holds) as long
    as ros2cli gave up its own 5 s wait for the node's parameter services."""
    for _ in range(attempts):
        r = subprocess.run([ros2, "param", *args], cwd=REPO, env=shell_env(), capture_output=True, text=True,
                           timeout=timeout_s)
        if SERVICE_TIMEOUT not in r.stdout + r.stderr or (alive is not None and not alive()):
            return r
    return r
