"""Strict reader for PEER NGA ``.AT2`` acceleration files.

Layout (PEER NGA-West2; older NGA files differ only in spacing and commas)::

    PEER NGA STRONG MOTION DATABASE RECORD
    Imperial Valley-02, 5/19/1940, El Centro Array #9, 180
    ACCELERATION TIME SERIES IN UNITS OF G
    NPTS=   5372, DT=   .0100 SEC,
       .9984852E-03   .9991426E-03 ...   (free-format values, usually 5 a line)

The 4th line carries the point count and the sampling interval. Variants seen in the wild
(``NPTS= 1000, DT= .0200 SEC`` without trailing comma, ``DT=0.005 SEC, NPTS=8000``,
``5372   0.0100   NPTS, DT``) are accepted. Everything that would otherwise give a silently wrong
record — fewer or more values than NPTS, non-numeric values, a missing, zero or negative DT, a
missing NPTS — is refused with a one-line :class:`RecordError` naming the file and the problem.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pcatmd_control.config.input_files import read_text
from pcatmd_control.errors import PcatmdError

from .records import G, RecordError

_NUM = r"([-+]?(?:\d+\.?\d*|\.\d+)(?:[eEdD][-+]?\d+)?)"
_NPTS_RE = re.compile(r"NPTS\s*[=:]?\s*" + _NUM, re.IGNORECASE)
_DT_RE = re.compile(r"DT\s*[=:]?\s*" + _NUM, re.IGNORECASE)
# old PEER style: "5372   .0100   NPTS, DT"
_BARE_RE = re.compile(r"^\s*" + _NUM + r"[\s,]+" + _NUM + r"\s+NPTS\s*,\s*DT", re.IGNORECASE)
_UNITS_RE = re.compile(r"UNITS\s+OF\s+([A-Z/0-9*^.\-]+)", re.IGNORECASE)

#: unit name in the 3rd header line -> factor to m/s²
_UNIT_FACTORS = {
    "G": G, "CM/S/S": 0.01, "CM/S2": 0.01, "CM/SEC2": 0.01, "GAL": 0.01, "M/S/S": 1.0, "M/S2": 1.0,
}


@dataclass(frozen=True)
class At2Record:
    """Contents of one AT2 file, values as stored (not yet converted)."""

    path: Path
    title: str  # line 2: event, date, station, component
    units: str  # as written in line 3, upper case ("G")
    npts: int
    dt: float  # s
    values: np.ndarray  # in `units`

    @property
    def accel_si(self) -> np.ndarray:
        """The acceleration in m/s²."""
        return self.values * _UNIT_FACTORS[self.units]


def _number(text: str, what: str, name: str) -> float:
    try:
        return float(text.replace("D", "E").replace("d", "e"))
    except ValueError:
        raise RecordError(f"{name}: {what} {text!r} is not a number") from None


def parse_header(line: str, name: str) -> tuple[int, float]:
    """(NPTS, DT in s) from the 4th header line; RecordError if either is missing or invalid."""
    m_bare = _BARE_RE.search(line)
    if m_bare:
        npts_text, dt_text = m_bare.group(1), m_bare.group(2)
    else:
        m_n, m_d = _NPTS_RE.search(line), _DT_RE.search(line)
        if not m_n:
            raise RecordError(f"{name}: header line 4 has no NPTS (got {line.strip()!r})")
        if not m_d:
            raise RecordError(f"{name}: header line 4 has no DT (got {line.strip()!r})")
        npts_text, dt_text = m_n.group(1), m_d.group(1)
    npts_f = _number(npts_text, "NPTS", name)
    if npts_f != int(npts_f) or npts_f < 2:
        raise RecordError(f"{name}: NPTS must be an integer >= 2, got {npts_text}")
    dt = _number(dt_text, "DT", name)
    if not (np.isfinite(dt) and dt > 0):
        raise RecordError(f"{name}: DT must be a positive number of seconds, got {dt_text}")
    return int(npts_f), dt


def read_at2(path: str | Path) -> At2Record:
    """Read and validate a PEER AT2 file.

    Raises:
        RecordError: file missing/unreadable, fewer than 4 header lines, unknown units, bad
            NPTS/DT, a non-numeric or non-finite value, or a value count different from NPTS.
    """
    path = Path(path)
    name = path.name
    try:  # the shared reader: a regular file only, size-capped (a FIFO would block, /dev/zero fill memory)
        text = read_text(path, "AT2 file", encoding="latin-1")
    except PcatmdError as err:
        raise RecordError(str(err)) from None
    lines = text.splitlines()
    if len(lines) < 4:
        raise RecordError(f"{name}: not a PEER AT2 file (fewer than 4 header lines)")
    m_u = _UNITS_RE.search(lines[2])
    units = m_u.group(1).upper().rstrip(".") if m_u else ""
    if units not in _UNIT_FACTORS:
        raise RecordError(
            f"{name}: header line 3 must say 'UNITS OF G' (or CM/S/S, M/S/S), got {lines[2].strip()!r}"
        )
    npts, dt = parse_header(lines[3], name)
    tokens = " ".join(lines[4:]).replace(",", " ").split()
    try:
        values = np.array([float(tok.replace("D", "E").replace("d", "e")) for tok in tokens], dtype=float)
    except ValueError:
        bad, line_no = _first_bad_token(lines)
        raise RecordError(f"{name}: non-numeric value {bad!r} on line {line_no}") from None
    if not np.all(np.isfinite(values)):
        k = int(np.flatnonzero(~np.isfinite(values))[0])
        raise RecordError(f"{name}: value #{k + 1} is not finite ({values[k]})")
    held = f"header says NPTS={npts} but the file holds {values.size} values"
    if values.size < npts:
        raise RecordError(f"{name}: truncated: {held}")
    if values.size > npts:
        raise RecordError(f"{name}: wrong NPTS: {held}")
    return At2Record(path=path, title=lines[1].strip(), units=units, npts=npts, dt=dt, values=values)


def _first_bad_token(lines: list[str]) -> tuple[str, int]:
    for i, line in enumerate(lines[4:], start=5):
        for tok in line.replace(",", " ").split():
            try:
                float(tok.replace("D", "E").replace("d", "e"))
            except ValueError:
                return tok, i
    return "?", 0  # pragma: no cover - only called after a float() failure
