"""``--out`` checked before any work: every command that writes a directory calls
:func:`check_output_dir` first, so an unwritable path is one line, not a traceback after the work
(here, below pcatmd_sim, so that ``pcatmd design`` uses it too)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from pcatmd_control.errors import ConfigError, PcatmdError


def check_output_dir(path: str | Path, option: str = "--out") -> Path:
    """``path`` can be made a directory and written into; nothing is created.

    An existing file, a path under a file, a missing or unwritable parent (``/proc/x``) is refused
    with one line. The check writes (and removes) a probe file in the nearest existing directory,
    so it holds for root and read-only file systems alike, where ``os.access`` says yes.
    """
    p = Path(path)
    if str(path) == "":
        raise PcatmdError(f"{option}: must not be empty")
    if p.exists() and not p.is_dir():
        raise PcatmdError(f"{option}: {p} exists and is not a directory")
    existing = p
    while not existing.exists():
        if existing.parent == existing:
            break
        existing = existing.parent
    if existing.exists() and not existing.is_dir():
        raise PcatmdError(f"{option}: cannot create {p}: {existing} is a file, not a directory")
    try:
        fd, probe = tempfile.mkstemp(prefix=".pcatmd-write-check-", dir=existing)
    except OSError as err:
        raise PcatmdError(f"{option}: cannot write to {p} ({existing}: {err.strerror or err})") from None
    os.close(fd)
    os.unlink(probe)
    return p


def prepare_output_dir(out: Path) -> None:
    """Create ``--out`` before any work, so a bad path costs nothing (``pcatmd design``, one or
    several ATMDs)."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out: {out} exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"--out: cannot create {out} ({err.strerror})") from None
