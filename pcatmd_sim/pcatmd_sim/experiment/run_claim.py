"""One run per namespace and per clock on a host, even when two start at the same moment.

The graph check (:mod:`.graph_check`) sees another run only once discovery has brought its nodes
in, which takes 0.01-3 s: two runs started 0.3 s apart both found the namespace free and joined
each other's graph. So before the graph is looked at, a run takes an exclusive ``flock`` on one
lock file per ROS domain and namespace, and a lock-step run (the one that publishes ``/clock``,
which every node of the domain with ``use_sim_time`` follows, whatever its namespace) one more
per domain. ``flock`` is atomic and the kernel drops it when the holding process ends, SIGKILL
included, so a file left behind claims nothing. The lock file names its holder (PID and
command line) for the refusal's one line, and is removed when its claim ends. A process killed
while holding one leaves it, unlocked: it claims nothing, and the first claim of every later
process removes such leftovers (:func:`sweep_leftovers`), so the directory does not grow with
every killed run.

The files live in ``$PCATMD_LOCK_DIR`` (default ``<tmp>/pcatmd-claims``): one directory per host,
since DDS on loopback joins only the processes of one host. Runs on other hosts of a
``--network subnet`` graph are seen by the graph check alone (a ``/clock`` publisher there is
refused by :func:`.graph_check.ensure_clock_free`).

A claim is re-entrant inside one process (the cases of one experiment, the records of a
campaign follow each other in one namespace) and held until the last :meth:`RunClaim.release`.
"""

from __future__ import annotations

import atexit
import contextlib
import fcntl
import os
import sys
import tempfile
from pathlib import Path

from pcatmd_sim.experiment.errors import ClockInUseError, NamespaceInUseError

#: lock path -> [open file descriptor, holders in this process, PID that took it]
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


def _is_current(fd: int, path: Path) -> bool:
    """Whether ``fd`` is the file at ``path`` now (a holder removes its file when it lets go: a
    claimant that opened the file just before and got the lock right after holds a removed file,
    which claims nothing)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return False
    own = os.fstat(fd)
    return (own.st_dev, own.st_ino) == (st.st_dev, st.st_ino)


def _try_lock(path: Path) -> bool:
    """Take ``path`` (re-entrant in this process); False if another process holds it.

    Race-free with removal: the file is locked, then checked to be the one at ``path`` still (else
    opened again); the holder removes it while it still holds the lock (:func:`_unlock`)."""
    if path in _HELD:
        _HELD[path][1] += 1
        return True
    if not path.parent.is_dir():
        path.parent.mkdir(parents=True, exist_ok=True)
        # Shared by every user of the host, like /tmp (sticky: each removes only its own files).
        with contextlib.suppress(OSError):
            path.parent.chmod(0o1777)
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
            writable = True
        except PermissionError:  # another user's file: flock needs no write access
            try:
                fd = os.open(path, os.O_RDONLY)
            except FileNotFoundError:  # removed by its holder in between: create it
                continue
            writable = False
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            return False
        if _is_current(fd, path):
            break
        os.close(fd)  # its holder removed it after we opened it: take the file at path now
    if writable:
        cmd = " ".join(os.path.basename(a) if i == 0 else a for i, a in enumerate(sys.argv[:6]))
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()} ({cmd})\n".encode())
        with contextlib.suppress(OSError):
            os.fchmod(fd, 0o666)  # the next holder may be another user
    _HELD[path] = [fd, 1, os.getpid()]
    return True


def _unlock(path: Path) -> None:
    """Let go of ``path`` (the last holder in this process): remove the file while still holding
    its lock, then close it (which releases the flock). A claimant that opened it before is
    turned away by :func:`_is_current`; another user's file (a sticky directory keeps it) is
    emptied instead."""
    held = _HELD.get(path)
    if held is None:
        return
    held[1] -= 1
    if held[1] <= 0:
        del _HELD[path]
        try:
            if _is_current(held[0], path):
                try:
                    os.unlink(path)
                except PermissionError:
                    os.ftruncate(held[0], 0)
        except OSError:
            pass  # opened read-only (another user's file): it stays, empty or not
        finally:
            os.close(held[0])  # releases the flock


@atexit.register
def _release_all() -> None:
    """A process that ends with claims still held (no :meth:`RunClaim.release`) removes their
    files too; only one killed outright leaves its files behind (unlocked: they claim nothing)."""
    for path, held in list(_HELD.items()):
        if held[2] != os.getpid():
            continue  # a forked child's copy: the claim is its parent's
        held[1] = 1
        _unlock(path)


class RunClaim:
    """This process's claim on a namespace (and, lock-step, on the domain's ``/clock``)."""

    def __init__(self, paths: list[Path]) -> None:
        self.paths = paths

    def release(self) -> None:
        paths, self.paths = self.paths, []
        for p in paths:
            _unlock(p)


_SWEPT = False


def sweep_leftovers() -> int:
    """Remove the claim files of :func:`lock_dir` that no process holds (killed holders' files);
    returns how many. Each is taken as a claimant would (:func:`_try_lock`: locked, then checked
    to be the file at its path) and removed while locked, so a live claim is never touched and a
    claimant racing the sweep gets the file at the path afterwards. Files of another user stay."""
    removed = 0
    try:
        paths = sorted(lock_dir().glob("domain*.lock"))
    except OSError:
        return 0
    for path in paths:
        if path in _HELD:
            continue
        try:
            fd = os.open(path, os.O_RDWR)
        except OSError:  # gone already, or another user's
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue  # held: a live claim
        try:
            if _is_current(fd, path):
                os.unlink(path)
                removed += 1
        except OSError:
            pass
        finally:
            os.close(fd)
    return removed


def _sweep_once() -> None:
    global _SWEPT
    if not _SWEPT:
        _SWEPT = True
        sweep_leftovers()


def claim_run(namespace: str | None, clock: str) -> RunClaim:
    """Claim ``namespace`` (None: a fresh one nobody else can name, not claimed) and, when
    ``clock`` is ``lockstep``, the domain's ``/clock``; raise :class:`NamespaceInUseError` or
    :class:`ClockInUseError` (one line each) if another process on this host holds either."""
    _sweep_once()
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


def _holder_pid(path: Path) -> int | None:
    """The PID a claim file names (``pid N (...)``), None when it names none."""
    head = _holder(path).split()
    return int(head[1]) if len(head) > 1 and head[0] == "pid" and head[1].isdigit() else None


def _ancestors() -> set[int]:
    """PIDs of this process's parent, its parent, ... (from /proc; empty where there is none)."""
    out: set[int] = set()
    pid = os.getppid()
    while pid > 1 and pid not in out:
        out.add(pid)
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            break
        pid = int(stat.rpartition(")")[2].split()[1])  # field 4, after the command in parentheses
    return out


def claim_clock() -> RunClaim:
    """The domain's ``/clock`` for a lock-step plant process, however it was started.

    Free: taken here, held until :meth:`RunClaim.release` or the process ends. Held by this
    process (a composed run) or by one of its ancestors (the launcher that started this plant,
    through ``ros2 run`` or a launch prefix): that run's own claim, nothing more is taken.
    Held by any other process (a second plant started by hand): :class:`ClockInUseError`."""
    _sweep_once()
    domain = domain_id()
    path = _clock_file(domain)
    if _try_lock(path):
        return RunClaim([path])
    pid = _holder_pid(path)
    if pid is not None and pid in _ancestors():
        return RunClaim([])
    raise ClockInUseError(domain, f"another lock-step plant ({_holder(path)})", "-p clock:=realtime")

