"""A node process goes with its parent: no node outlives the launcher or the ``ros2 run`` wrapper
that started it.

Linux ``prctl(PR_SET_PDEATHSIG, SIGTERM)`` asks the kernel to send SIGTERM when the parent dies;
the node's own SIGTERM handler (``nodes.spin.StopOnSignal``) then ends it cleanly, so a recorder
still closes its bag. The setting survives ``execve``, and it refers to the parent *thread* that
forked the child: a launcher must start its children from a thread that outlives them.

There is a race the kernel does not cover: a parent that died before the child called prctl.
The check for it compares ``getppid()`` with the PID the parent announced in
``PCATMD_PARENT_PID`` (the launcher sets it); without that variable (a hand-written ``ros2 run``)
the parent at the time of the call is watched. ``PCATMD_PARENT_WATCH=0`` turns the watch off (a
node meant to outlive its shell, e.g. under ``nohup``). Where prctl is missing (not Linux) a daemon
thread polls ``getppid()`` every 0.5 s instead.

Also a launcher shim: ``python -m pcatmd_control.nodes.parent_watch [--wrapper] -- CMD ...`` sets
the parent-death signal, checks the race, and ``exec``s CMD in the same process (same PID, same
process group). With ``--wrapper`` (CMD is ``ros2 run``, which starts the node as *its* child and
forwards no signal, REFERENCE §5) the wrapper's own PID is handed down in ``PCATMD_PARENT_PID``,
so the node watches the wrapper and the wrapper watches the launcher.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time

#: prctl option number (linux/prctl.h).
PR_SET_PDEATHSIG = 1
#: PID of the process whose death must end this one (set by the launcher, or by the shim).
PARENT_ENV = "PCATMD_PARENT_PID"
#: "0" turns the watch off.
WATCH_ENV = "PCATMD_PARENT_WATCH"
#: Poll period of the fallback thread (s).
POLL_S = 0.5


def set_parent_death_signal(sig: int = signal.SIGTERM) -> bool:
    """``prctl(PR_SET_PDEATHSIG, sig)``; False where the call does not exist or fails."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _expected_parent() -> int:
    text = os.environ.get(PARENT_ENV, "")
    return int(text) if text.isdigit() else os.getppid()


def _poll_parent(parent: int, sig: int) -> None:
    while os.getppid() == parent:
        time.sleep(POLL_S)
    os.kill(os.getpid(), sig)


def watch_parent(sig: int = signal.SIGTERM) -> int | None:
    """Have ``sig`` sent to this process when its parent dies (now, if it already has).

    Returns the PID watched, or None when the watch is turned off. Call it after the process's
    own handler for ``sig`` is installed, so the signal ends the node cleanly.
    """
    if os.environ.get(WATCH_ENV, "1") == "0":
        return None
    parent = _expected_parent()
    if not set_parent_death_signal(sig):
        threading.Thread(target=_poll_parent, args=(parent, sig), name="parent_watch", daemon=True).start()
    if os.getppid() != parent:  # the parent died before the prctl call: nobody will signal us
        os.kill(os.getpid(), sig)
    return parent


def main(argv: list[str] | None = None) -> int:
    """The launcher's exec shim (see the module docstring)."""
    args = list(sys.argv[1:] if argv is None else argv)
    wrapper = bool(args) and args[0] == "--wrapper"
    if wrapper:
        args = args[1:]
    if args[:1] == ["--"]:
        args = args[1:]
    if not args:
        print("usage: python -m pcatmd_control.nodes.parent_watch [--wrapper] -- CMD ...", file=sys.stderr)
        return 2
    set_parent_death_signal(signal.SIGTERM)
    if os.getppid() != _expected_parent():
        return 143  # the launcher is already gone: do not start an orphan
    env = dict(os.environ)
    if wrapper:
        env[PARENT_ENV] = str(os.getpid())  # exec keeps the PID: the node will watch the wrapper
    try:
        os.execvpe(args[0], args, env)
    except OSError as err:
        print(f"parent_watch: cannot run {args[0]}: {err}", file=sys.stderr)
        return 127
    return 0  # not reached


if __name__ == "__main__":
    sys.exit(main())
