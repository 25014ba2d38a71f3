"""Did a run fail? One line per failure, naming what and when (s from the run's first sample).

A run fails when an interlock fired (:mod:`pcatmd_control.law.interlock`), a slider hit its end stop
(:mod:`pcatmd_sim.plant.end_stop`), the stroke, the motor's whole force, the slider's velocity
or the motor's power went beyond an ATMD's limits (``specimen.atmd.limits``, or
``specimen.atmds.<name>.limits`` per ATMD), or the loop went unstable (a non-finite response).
``simulate``, ``experiment`` and ``analyze`` then exit with :data:`RUN_FAILED_EXIT` (the campaign marks the
case), unless ``--allow-limit-violations`` (studies) keeps the exit status 0. Pure.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

#: Exit status of a command whose run failed (2 = bad input, 3 = run aborted).
RUN_FAILED_EXIT = 4

#: The option that keeps the exit status 0 on a failed run.
ALLOW_OPTION = "--allow-limit-violations"


def _first(t: np.ndarray, mask: np.ndarray) -> float | None:
    idx = np.flatnonzero(mask)
    return None if idx.size == 0 else float(t[idx[0]])


def _at(t: float | None) -> str:
    return "" if t is None or not math.isfinite(t) else f" at t={t:.3f} s"


def run_failures(label: str, t: np.ndarray, stroke: np.ndarray | None, motor: np.ndarray | None,
                 limits: Any, trips: Iterable[Mapping[str, Any]] = (),
                 impacts: Iterable[Mapping[str, Any]] = (), names: tuple[str, ...] | None = None,
                 signals: Iterable[np.ndarray] = (), rel_velocity: np.ndarray | None = None) -> list[str]:
    """Failure lines of one run (``label`` is e.g. ``"el_centro pca_atmd"``).

    Args:
        t: sample times (s from the run's first sample).
        stroke: (n,) or (n, m) strokes (m); motor: the same shape of motor forces (N), NaN where
            not known.
        limits: :class:`pcatmd_control.config.specimen.SpecimenLimits` (all ATMDs), one per ATMD, or None.
        trips: ``{"reason": str, "t_s": float | None, "atmd": name | None}`` per interlock trip.
        impacts: ``{"impacts": int, "t_s": float | None, "speed_m_per_s": float, "atmd": ...}``.
        signals: further response arrays (m/s², m) that must stay finite.
        rel_velocity: the sliders' velocities relative to their floors (m/s), the shape of
            ``stroke``: checked against ``velocity_m_s``, and with ``motor`` the motor power
            ``|F·ṡ|`` (W) against ``power_w``.
    """
    out: list[str] = []
    t = np.asarray(t, dtype=float)
    for tr in trips:
        who = f" ({tr['atmd']})" if tr.get("atmd") else ""
        out.append(f"{label}: interlock tripped{who}{_at(tr.get('t_s'))}: {tr.get('reason')}")
    for im in impacts:
        if im.get("impacts"):
            who = f" ({im['atmd']})" if im.get("atmd") else ""
            speed = float(im.get("speed_m_per_s") or 0.0)
            fast = f", up to {speed:.3f} m/s" if speed else ""
            out.append(f"{label}: slider hit its end stop{who}{_at(im.get('t_s'))} "
                       f"({im['impacts']} impact(s){fast})")
    for x in (*signals, stroke, motor):
        if x is None:
            continue
        a = np.asarray(x, dtype=float)
        bad = np.isinf(a) if x is motor else ~np.isfinite(a)
        if bad.ndim > 1:
            bad = bad.any(axis=1)
        if bad.any():
            when = _at(_first(t, bad)) or " the start"
            out.append(f"{label}: loop unstable: non-finite response from{when}")
            return out
    vel = None if rel_velocity is None else np.asarray(rel_velocity, dtype=float)
    power = None if vel is None or motor is None else np.asarray(motor, dtype=float) * vel
    checks = (("stroke", stroke, "stroke_m", 100.0, "cm", ".2f"),
              ("motor force", motor, "motor_force_n", 1.0, "N", ".2f"),
              ("velocity", vel, "velocity_m_s", 1.0, "m/s", ".3f"),
              ("motor power", power, "power_w", 1.0, "W", ".1f"))
    for what, x, key, scale, unit, spec in checks:
        if x is None:
            continue
        a = np.abs(np.asarray(x, dtype=float))
        a2 = a if a.ndim > 1 else a[:, None]
        per = column_limits(limits, a2.shape[1])
        for i in range(a2.shape[1]):
            limit = getattr(per[i], key, None)
            if limit is None:
                continue
            # Rounding of the clamp (a motor force exactly at the limit) is not a violation.
            over = np.nan_to_num(a2[:, i], nan=0.0) > float(limit) * (1 + 1e-9)
            if over.any():
                who = f" ({names[i]})" if names and a2.shape[1] > 1 else ""
                peak = float(np.nanmax(a2[:, i]))
                where = limit_key(names[i] if names and a2.shape[1] > 1 else None, key)
                out.append(f"{label}: {what}{who} {peak * scale:{spec}} {unit} beyond the specimen's limit "
                           f"{float(limit) * scale:{spec}} {unit} ({where}), first{_at(_first(t, over))}")
    return out


def column_limits(limits: Any, m: int) -> tuple[Any, ...]:
    """One limits object per ATMD column: ``limits`` is one
    :class:`pcatmd_control.config.specimen.SpecimenLimits` for all, one per ATMD (a sequence), or None."""
    if isinstance(limits, list | tuple):
        if len(limits) != m:
            raise ValueError(f"limits: expected one per ATMD ({m}), got {len(limits)}")
        return tuple(limits)
    return (limits,) * m


def limit_key(name: str | None, key: str) -> str:
    """The config key of a limit: ``specimen.atmd.limits.<key>`` (one ATMD) or
    ``specimen.atmds.<name>.limits.<key>`` (the list form)."""
    return f"specimen.atmds.{name}.limits.{key}" if name else f"specimen.atmd.limits.{key}"


def interlock_trips(status: Mapping[str, Any] | Iterable[Mapping[str, Any]] | None,
                    names: tuple[str, ...] | None = None) -> list[dict[str, Any]]:
    """Trips from :meth:`Interlock.status` dicts (one, or one per ATMD)."""
    if status is None:
        return []
    items = [status] if isinstance(status, Mapping) else list(status)
    out = []
    for i, st in enumerate(items):
        if st.get("interlock_trips"):
            t = st.get("interlock_trip_t_s")
            out.append({"reason": st.get("interlock_reason"),
                        "t_s": t if isinstance(t, int | float) else None,
                        "atmd": names[i] if names and len(items) > 1 else None})
    return out


def end_stop_impacts(summary: Mapping[str, Any] | None, dt: float,
                     names: tuple[str, ...] | None = None) -> list[dict[str, Any]]:
    """Impacts from :meth:`EndStop.summary` (or the plant's result meta, same keys)."""
    if not summary:
        return []
    counts = summary.get("end_stop_impacts") or []
    counts = counts if isinstance(counts, list | tuple) else [counts]
    speeds = summary.get("end_stop_max_impact_speed_m_per_s") or [0.0] * len(counts)
    firsts = summary.get("end_stop_first_impact_k") or [None] * len(counts)
    speeds = speeds if isinstance(speeds, list | tuple) else [speeds]
    firsts = firsts if isinstance(firsts, list | tuple) else [firsts]
    out = []
    for i, n in enumerate(counts):
        if n:
            k = firsts[i] if i < len(firsts) else None
            out.append({"impacts": int(n), "t_s": None if k is None else k * dt,
                        "speed_m_per_s": speeds[i] if i < len(speeds) else 0.0,
                        "atmd": names[i] if names and len(counts) > 1 else None})
    return out


def failed_exit(failures: list[str], allow: bool, stream: Any = None) -> int:
    """Print each failure as one line (stderr) and return the command's exit status:
    :data:`~pcatmd_sim.plant.failures.RUN_FAILED_EXIT` when a run failed, 0 with ``allow``
    (``--allow-limit-violations``) or without failures."""
    stream = stream or sys.stderr
    for line in dict.fromkeys(failures):
        print(f"run failed: {line}", file=stream)
    if not failures:
        return 0
    if allow:
        print(f"  ({ALLOW_OPTION}: exit status 0 all the same)", file=stream)
        return 0
    return RUN_FAILED_EXIT
