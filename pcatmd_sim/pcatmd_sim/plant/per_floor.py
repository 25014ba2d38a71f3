"""A record suite through :func:`pcatmd_sim.plant.table5.simulate_record`, on every core where it
pays: what ``pcatmd simulate`` runs in either view (the Table 5 view and ``--per-floor``/list form)
and what the tall-building comparison (:mod:`pcatmd_sim.plant.tall_comparison`) averages
(pure: no rclpy)."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any, TextIO

from pcatmd_control.config.specimen import Specimen
from pcatmd_control.model.complete_model import PhaseGains

from pcatmd_sim.plant.offline import CASES, loop_states
from pcatmd_sim.plant.table5 import simulate_record_job
from pcatmd_sim.plant.workers import default_workers, process_map, simulation_work_s


def simulate_records(specimen: Specimen, records: Sequence[Any], gains: Sequence[PhaseGains] | None, K: Any,
                     seed: int | None, noise_std: float, force_limit: float | None = None,
                     interlock: bool = True, saturate: Sequence[float] | None = None, progress: Any = None,
                     log: TextIO | None = None) -> list[tuple[dict, dict]]:
    """(responses by case, metrics by case) per record (ground motions of the specimen's ``dt``,
    m/s²), in record order, every ATMD at ``gains`` (Ga in N·s/m, ga in s) and the centralised
    LQR ``K``: accelerometer noise of ``noise_std`` (m/s²) with ``seed`` (ATMD i seed + i; None:
    no noise), each ATMD's interlock (``force_limit`` in N; ``interlock`` False keeps the clamp
    only), ``saturate`` the motors' limits (N) or None. A suite of records on a large building is
    worth every core (one process each, one BLAS thread each, :mod:`pcatmd_sim.plant.workers`,
    said on ``log``); the paper's seven records on its 16-state model are not (a second process
    costs more than it saves). ``progress`` (a :class:`pcatmd_sim.progress.Progress`) advances once
    per record."""
    jobs = [(specimen, gm, gains, K, seed, noise_std, force_limit, interlock, saturate) for gm in records]
    work = simulation_work_s(sum(gm.accel.size for gm in records), loop_states(specimen), len(CASES))
    workers = default_workers(len(jobs), work)
    if workers > 1:
        print(f"simulate: {len(jobs)} records on {workers} processes", file=log or sys.stderr)
    return process_map(simulate_record_job, jobs, workers,
                       on_result=(lambda k: progress.advance(records[k - 1].name if workers == 1 else ""))
                       if progress else None)
