"""Every floor and every ATMD of a record suite: the four cases of each record simulated by the
offline N-ATMD loop (:func:`pcatmd_sim.plant.offline.simulate_atmds_all`), what
``pcatmd simulate --per-floor`` and a list-form ``simulate`` print and what the tall-building
comparison (:mod:`pcatmd_sim.plant.tall_comparison`) averages (pure: no rclpy)."""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import replace
from typing import Any, TextIO

from pcatmd_control.config.specimen import Specimen
from pcatmd_control.law.interlock import InterlockSettings
from pcatmd_control.model.complete_model import PhaseGains

from pcatmd_sim.plant.offline import CASES, atmds_noise, closed_loops, simulate_atmds_all
from pcatmd_sim.plant.workers import default_workers, process_map, simulation_work_s


def simulate_atmds_job(job: tuple) -> dict[str, Any]:
    """The four cases of one record: ``(specimen, record, gains, K, noise std, noise seed, force
    limit, closed loops, interlock settings per ATMD, end stop (m) or None)`` (a job of
    :func:`pcatmd_sim.plant.workers.process_map`)."""
    ms, gm, gains, K, noise_std, seed, force_limit, loops, locks, stop = job
    noise = atmds_noise(gm.accel.size, ms.n_atmds, noise_std, seed)
    return simulate_atmds_all(ms, gm, gains, K, noise, force_limit, CASES, loops, locks, stop)


def per_floor_results(specimen: Specimen, records: Sequence[Any], gains: Sequence[PhaseGains], K: Any,
                      noise_std: float, seed: int | None, force_limit: float | None = None,
                      interlock: bool = True, progress: Any = None,
                      log: TextIO | None = None) -> list[dict[str, Any]]:
    """Per record (ground motions of the specimen's ``dt``, accelerations in m/s²) the cases of
    :data:`~pcatmd_sim.plant.offline.CASES` with every ATMD at ``gains`` (Ga in N·s/m, ga in s)
    and the centralised LQR ``K``: accelerometer noise of ``noise_std`` (m/s²) with ``seed``
    (ATMD i seed + i; None: no noise). Each ATMD runs its own interlock (what its
    phase_controller_node runs, ``force_limit`` in N); ``interlock=False`` keeps only the
    divergence detector. A suite on a large building runs on every core
    (:mod:`pcatmd_sim.plant.workers`), said on ``log``; ``progress`` (a
    :class:`pcatmd_sim.progress.Progress`) advances once per record."""
    ms = specimen
    loops = closed_loops(ms, gains, K, CASES)
    locks = [InterlockSettings.for_atmd(a, ms.limits, force_limit) for a in ms.system.atmds]
    if not interlock:
        locks = [replace(x, stroke_trip_m=math.inf, command_bound_n=math.inf, accel_bound_m_s2=math.inf)
                 for x in locks]
    stop = getattr(ms.limits, "stroke_m", None)
    jobs = [(ms, gm, gains, K, noise_std, seed, math.inf, loops, locks, stop) for gm in records]
    n_states = max(lp.A.shape[0] for lp in loops.values())
    workers = default_workers(len(jobs), simulation_work_s(sum(gm.accel.size for gm in records), n_states,
                                                           len(CASES)))
    if workers > 1:
        print(f"simulate: {len(jobs)} records on {workers} processes", file=log or sys.stderr)
    return process_map(simulate_atmds_job, jobs, workers,
                       on_result=(lambda k: progress.advance(records[k - 1].name if workers == 1 else ""))
                       if progress else None)
