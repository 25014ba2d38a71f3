"""Helpers that build valid payloads (events, run metadata) with the bookkeeping filled in."""

from __future__ import annotations

import datetime as _dt
import math
import platform
import uuid
from typing import Any

from .schema import encode


def utc_now() -> str:
    """ISO-8601 UTC time with milliseconds, e.g. ``2026-12-13T19:20:00.123Z``."""
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def new_run_id(prefix: str = "run") -> str:
    """A unique run id: ``<prefix>-<utc yyyymmddThhmmss>-<8 hex>``."""
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%S")
    return f"{prefix}-{stamp}-{uuid.uuid4().hex[:8]}"


def _version(dist: str) -> str | None:
    # importlib.metadata is imported here, not at the top: every node process and command imports
    # this package, and importlib.metadata (email, zipfile, ...) costs 12-25 ms to import.
    from importlib import metadata as _md

    try:
        return _md.version(dist)
    except _md.PackageNotFoundError:
        return None


def software_versions() -> dict[str, str | None]:
    """Versions of python and the packages a run depends on (None where not installed)."""
    rclpy = _version("ros-jazzy-rclpy") or _version("rclpy")
    return {
        "python": platform.python_version(),
        "pcatmd": _version("pcatmd_sim") or _version("pcatmd-sim"),
        "rclpy": rclpy,
        "rosbags": _version("rosbags"),
    }


def event(event_name: str, run_id: str, *, reason: str | None = None, sim_time_s: float | None = None,
          source: str | None = None, details: dict | None = None) -> str:
    """Encoded experiment event (``run_started``, ``run_finished``, ``run_aborted`` + reason, ...)."""
    payload: dict[str, Any] = {"event": event_name, "run_id": run_id, "time": utc_now()}
    for key, value in (("reason", reason), ("sim_time_s", sim_time_s), ("source", source),
                       ("details", details)):
        if value is not None:
            payload[key] = value
    return encode(payload, "experiment_event")


def applied_gains(node: str, Ga: float, ga: float, force_limit_n: float, from_stamp_ns: int, reason: str,
                  commands_before: int = 0) -> str:
    """Encoded ``applied_gains``: the gains (Ga N·s/m, ga s; Eq. 12) and force limit (N; inf is
    written as null = no limit) ``node`` computes its commands with from the sample stamped
    ``from_stamp_ns`` (ns) on; ``reason`` is ``start`` or ``parameter_set``."""
    return encode({"node": node, "Ga": float(Ga), "ga": float(ga),
                   "force_limit_n": float(force_limit_n) if math.isfinite(force_limit_n) else None,
                   "from_stamp_ns": int(from_stamp_ns), "commands_before": int(commands_before),
                   "reason": reason, "time": utc_now()}, "applied_gains")


def run_metadata(*, run_id: str, specimen_name: str, specimen_parameters: dict, record_key: str,
                 substitute_for: str | None, provenance: dict | None, pga_gal: float, case: str,
                 gains: dict | None, filter_sos: list | None, clock: str, actuator: str,
                 noise: dict | None, dt_s: float | None = None, duration_s: float | None = None,
                 campaign: str | None = None, started_at: str | None = None,
                 experiment_id: str | None = None, played_duration_s: float | None = None,
                 friction: dict | None = None, quantize: dict | None = None,
                 force_limit_n: float | None = None, gains_source: str | None = None,
                 specimen_limits: dict | None = None, launch: str | None = None,
                 namespace: str | None = None, atmds: list | None = None,
                 preflight: dict | None = None) -> dict:
    """A validated run-metadata dict (encode it with ``encode(md, 'run_metadata')``): what ran.

    ``pga_gal`` in gal (cm/s²); ``dt_s``, ``duration_s`` (the whole record) and
    ``played_duration_s`` (what was played) in s; ``gains`` = the gains the controller ran
    {Ga (N·s/m), ga (s)}, None when no controller ran, with ``gains_source``; ``friction`` =
    {coulomb_n, viscous_n_s_per_m, smoothing_m_per_s} or None (off); ``quantize`` =
    {resolution_m} or None (off); ``force_limit_n`` (N) or None; ``experiment_id``: shared by the
    runs of one experiment (the analysis pairs runs by it), None when unknown. ``atmds``: with
    several ATMDs, one ``{name, floor, namespace, gains, filter}`` per ATMD (``namespace`` = the
    ATMD's topic namespace relative to the run's, e.g. ``atmd_floor8``); not written for one ATMD.
    ``preflight``: a real-time run's pre-flight (``p50_s``, ``p99_s`` round trip in s against
    ``dt_s`` and ``fraction``, ``ok``, ``line``, ...; pcatmd_sim.experiment.preflight); not written
    when none ran.
    """
    md = {
        "schema": "pcatmd/run_metadata", "version": 2, "run_id": run_id, "experiment_id": experiment_id,
        "campaign": campaign,
        "specimen": {"name": specimen_name, "parameters": specimen_parameters},
        "specimen_limits": specimen_limits,
        "record": {"key": record_key, "substitute_for": substitute_for, "provenance": provenance,
                   "duration_s": duration_s},
        "pga_gal": pga_gal, "case": case, "gains": gains, "gains_source": gains_source,
        "filter": None if filter_sos is None else {"sos": [list(map(float, s)) for s in filter_sos]},
        "clock": clock, "actuator": actuator, "friction": friction, "quantize": quantize,
        "force_limit_n": force_limit_n, "dt_s": dt_s, "played_duration_s": played_duration_s,
        "noise": noise, "launch": launch, "namespace": namespace,
        "software": software_versions(), "started_at": started_at or utc_now(),
    }
    if atmds is not None:
        md["atmds"] = atmds
    if preflight is not None:
        md["preflight"] = preflight
    encode(md)  # validates
    return md
