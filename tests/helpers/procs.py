"""/proc walkers (the live members of a process group, the descendants of a process) and a
command run until SIGINT interrupts it."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any


def _stat(pid: str) -> list[str] | None:
    """Fields of /proc/PID/stat after the command name (state first), None if gone."""
    try:
        return (Path("/proc") / pid / "stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def group_members(pgid: int) -> list[int]:
    """PIDs of every live (not zombie) process in process group ``pgid``."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and (f := _stat(d.name)) is not None and int(f[2]) == pgid and f[0] not in "ZX":
            out.append(int(d.name))
    return out


def descendants(pid: int) -> list[int]:
    """PIDs of the live descendants of ``pid`` (children, their children, ...)."""
    parent: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and (f := _stat(d.name)) is not None and f[0] not in "ZX":
            parent[int(d.name)] = int(f[1])
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        kids = [c for c, pp in parent.items() if pp == p]
        out += kids
        todo += kids
    return out


def interrupted_command(argv: list[str], env: dict[str, str], cwd: Any, started: Callable[[str], bool],
                        wait_s: float, before_sigint: Callable[[Any, list[str]], None] | None = None
                        ) -> tuple[int, list[str]]:
    """Run ``argv``, read its stderr until a line satisfies ``started`` (at most ``wait_s``), call
    ``before_sigint(proc, lines so far)`` if given, send SIGINT, and return (exit code, every
    stderr line). The process is killed if it outlives the test's checks."""
    import signal
    import subprocess
    import threading

    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=cwd)
    seen = threading.Event()
    err_lines: list[str] = []

    def read_err() -> None:
        for line in proc.stderr:
            err_lines.append(line.rstrip("\n"))
            if started(line):
                seen.set()

    reader = threading.Thread(target=read_err, daemon=True)
    reader.start()
    try:
        assert seen.wait(wait_s), f"{argv[3]} never reached the point to interrupt: {err_lines}"
        if before_sigint is not None:
            before_sigint(proc, err_lines)
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    reader.join(10)
    return rc, err_lines


def run_while_progressing(argv: list[str], *, cwd: Any, env: dict[str, str], idle_s: float, what: str,
                          out_dir: Path) -> tuple[int, str, str]:
    """Run ``argv`` to its end as long as it makes progress: fail (AssertionError naming ``what``)
    only when its stderr grew by nothing for ``idle_s`` (s) -- a bound on a hang, not on the
    whole command, whose length follows the machine's load (CPU-bound start-up, runs, plots).
    stdout and stderr go to files in ``out_dir`` (no pipe to fill); returns (exit code, stdout,
    stderr). The command is stopped (SIGTERM, then SIGKILL) if it is left running."""
    import subprocess

    from helpers.wait import wait_until

    out_path, err_path = out_dir / f"{what}.stdout", out_dir / f"{what}.stderr"
    with out_path.open("w") as out, err_path.open("w") as err:
        proc = subprocess.Popen(argv, cwd=cwd, env=env, stdout=out, stderr=err)
        try:
            size = 0
            while proc.poll() is None:
                wait_until(lambda n=size: proc.poll() is not None or err_path.stat().st_size > n, idle_s,
                           f"{what}: nothing new on its stderr ({err_path})")
                size = err_path.stat().st_size
        finally:
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(60)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
    return proc.returncode, out_path.read_text(), err_path.read_text()
