"""/proc walkers: the live members of a process group, the descendants of a process."""

from __future__ import annotations

from pathlib import Path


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
