"""One run per namespace and per clock on a host, even when two start at the same moment.

The graph check (:mod:`.graph_check`) sees another run only once discovery has brought its nodes
in, which takes 0.01-3 s: two runs started 0.3 s apart both found the namespace free and joined
each other's graph. So before the graph is looked at, a run takes an exclusive ``flock`` on one
lock file per ROS domain and namespace, and a lock-step run (the one that publishes ``/clock``,
which every node of the domain with ``use_sim_time`` follows, whatever its namespace) one more
per domain. ``flock`` is atomic and the kernel drops it when the holding process ends, SIGKILL
included, so there is no stale claim to clean up. The lock file names its holder (PID and
command line) for the refusal's one line.

The files live in ``$PCATMD_LOCK_DIR`` (default ``<tmp>/pcatmd-claims``): one directory per host,
since DDS on loopback joins only the processes of one host. Runs on other hosts of a
``--network subnet`` graph are seen by the graph check alone (a ``/clock`` publisher there is
refused by :func:`.graph_check.ensure_clock_free`).

A claim is re-entrant inside one process (the cases of one experiment, the records of a
campaign follow each other in one namespace) and held until the last :meth:`RunClaim.release`.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import sys
import tempfile
from pathlib import Path

from pcatmd_sim.experiment.errors import ClockInUseError, NamespaceInUseError

#: lock path -> [open file descriptor, holders in this process]
_HELD: dict[Path, list[int]] = {}


def lock_dir() -> Path:
    """Directory of the claim files (``$PCATMD_LOCK_DIR``, default ``<tmp>/pcatmd-claims``)."""
    return Path(os.environ.get("PCATMD_LOCK_DIR") or Path(tempfile.gettempdir()) / "pcatmd-claims")


def domain_id() -> int:
    """The ROS domain this process's participants join (``ROS_DOMAIN_ID``, default 0)."""
    try:
        return int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
    except ValueError:
        return 0


def _namespace_file(domain: int, namespace: str) -> Path:
    ns = namespace.strip("/").replace("/", ".") or "_root"
    return lock_dir() / f"domain{domain}.ns.{ns}.lock"


def _clock_file(domain: int) -> Path:
    return lock_dir() / f"domain{domain}.clock.lock"


def _holder(path: Path) -> str:
    try:
        text = path.read_text(errors="replace").strip()
    except OSError:
        text = ""
    return text or "a run starting now"


def _try_lock(path: Path) -> bool:
    """Take ``path`` (re-entrant in this process); False if another process holds it."""
    if path in _HELD:
        _HELD[path][1] += 1
        return True
    if not path.parent.is_dir():
        path.parent.mkdir(parents=True, exist_ok=True)
        # Shared by every user of the host, like /tmp (sticky: each removes only its own files).
        with contextlib.suppress(OSError):
            path.parent.chmod(0o1777)
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        writable = True
    except PermissionError:  # another user's file: flock needs no write access
        fd = os.open(path, os.O_RDONLY)
        writable = False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return False
    if writable:
        cmd = " ".join(os.path.basename(a) if i == 0 else a for i, a in enumerate(sys.argv[:6]))
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()} ({cmd})\n".encode())
        with contextlib.suppress(OSError):
            os.fchmod(fd, 0o666)  # the next holder may be another user
    _HELD[path] = [fd, 1]
    return True


def _unlock(path: Path) -> None:
    held = _HELD.get(path)
    if held is None:
        return
    held[1] -= 1
    if held[1] <= 0:
        del _HELD[path]
        try:
            os.ftruncate(held[0], 0)  # the file stays (unlinking it would race a new claimant)
        except OSError:
            pass  # opened read-only (another user's file)
        finally:
            os.close(held[0])  # releases the flock


class RunClaim:
    """This process's claim on a namespace (and, lock-step, on the domain's ``/clock``)."""

    def __init__(self, paths: list[Path]) -> None:
        self.paths = paths

    def release(self) -> None:
        paths, self.paths = self.paths, []
        for p in paths:
            _unlock(p)


def claim_run(namespace: str | None, clock: str) -> RunClaim:
    """Claim ``namespace`` (None: a fresh one nobody else can name, not claimed) and, when
    ``clock`` is ``lockstep``, the domain's ``/clock``; raise :class:`NamespaceInUseError` or
    :class:`ClockInUseError` (one line each) if another process on this host holds either."""
    domain = domain_id()
    taken: list[Path] = []
    try:
        if namespace is not None:
            path = _namespace_file(domain, namespace)
            if not _try_lock(path):
                holder = f"another run ({_holder(path)}, ROS_DOMAIN_ID {domain})"
                raise NamespaceInUseError(namespace, [holder])
            taken.append(path)
        if clock == "lockstep":
            path = _clock_file(domain)
            if not _try_lock(path):
                raise ClockInUseError(domain, f"another lock-step run ({_holder(path)})")
            taken.append(path)
    except BaseException:
        RunClaim(taken).release()
        raise
    return RunClaim(taken)
