"""One comparison of a PCA-ATMD against every baseline over one set of records: what ``pcatmd
baselines`` prints and ``pcatmd study tall`` collects (docs/baselines.md, docs/tall_building.md).

Rows: the passive baselines (:mod:`pcatmd_sim.plant.passive_baselines`), then, unless passive only,
the PCA-ATMD, the full-state LQR and the decentralised local-sensor output feedback at equal peak
motor force and at equal RMS command, and the H2-matched LQR
(:mod:`pcatmd_sim.plant.active_baselines`); every row with what it exceeds of the config's limits
(:func:`pcatmd_sim.plant.passive_baselines.limit_violations`) and the paired tests.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from pcatmd_control.config.specimen import Specimen


def baseline_report(specimen: Specimen, config: Path, records: Sequence[tuple[str, Any]],
                    gains_spec: str | None = None, passive_only: bool = False,
                    tradeoff_dir: Path | None = None, tradeoff_title: str | None = None,
                    progress: Callable[[str], None] | None = None, few_tradeoff: bool = False,
                    design_psd: float | None = None) -> dict[str, Any]:
    """``{"rows", "paired", "tradeoff"}`` for ``records`` (``(name, ground motion)``); with
    ``tradeoff_dir`` the trade-off curves are written there as ``tradeoff.csv`` / ``tradeoff.png``
    (or ``<title>.csv`` / ``<title>.png`` given ``tradeoff_title``) and their points returned
    (``few_tradeoff``: a few points per family, :data:`pcatmd_sim.plant.tradeoff.FEW`).
    ``design_psd``: the design excitation (one-sided PSD, m²/s³) the passive optima's stroke limit
    is imposed under instead of the config's (records at a design level)."""
    from pcatmd_sim.plant.offline import loop_states, simulate
    from pcatmd_sim.plant.passive_baselines import (
        FULL_RUNS,
        VARIANTS,
        RecordRuns,
        limit_violations,
        paired_differences,
        passive_baselines,
        uncontrolled,
    )
    from pcatmd_sim.plant.workers import default_workers, simulation_work_s

    say = progress or (lambda _line: None)
    gains = matched_K = None
    if not passive_only:
        from pcatmd_sim.plant.run_inputs import resolve_gains, resolve_lqr

        gains, _src = resolve_gains(specimen, gains_spec, config)
        matched_K, _ = resolve_lqr(specimen, gains)
    # Records × baseline families on every core where it pays (one process per core, one BLAS
    # thread each, only figures sent back): the same jobs and the same numbers as one process.
    work = simulation_work_s(sum(_samples(xg) for _, xg in records), loop_states(specimen),
                             1 + len(VARIANTS) if passive_only else FULL_RUNS)
    workers = default_workers(len(records), work)
    say(f"tuning {specimen.system.n_atmds} device(s) on the H2 cost")
    with RecordRuns(specimen, records, workers) as runs:
        if runs.workers > 1:
            say(f"{len(records)} records on {runs.workers} processes")
        rows = passive_baselines(specimen, runs, say, design_psd)
        if gains is not None:
            from pcatmd_sim.plant.active_baselines import active_rows

            rows += active_rows(specimen, gains, runs, matched_K, say)
    points: list[dict[str, Any]] = []
    if gains is not None and tradeoff_dir is not None:
        from pcatmd_sim.plant.tradeoff import plot, tradeoff_points, write_csv

        unc = uncontrolled(specimen, records, simulate)
        q_ref = {r["variant"]: r["q_scale"] for r in rows if "q_scale" in r}
        points = tradeoff_points(specimen, gains, records, simulate, unc, q_ref["lqr_equal_peak"],
                                 say, q_ref["sof_equal_peak"], few_tradeoff)
        tradeoff_dir.mkdir(parents=True, exist_ok=True)
        stem = tradeoff_title or "tradeoff"
        for path in (write_csv(points, tradeoff_dir / f"{stem}.csv"),
                     plot(points, tradeoff_dir / f"{stem}.png", specimen.name)):
            say(f"wrote {path} ({len(points)} points)")
    limits = specimen.design.response_limits
    for r in rows:
        r["exceeds"] = limit_violations(r, limits)
    return {"rows": rows, "paired": paired_differences(rows), "tradeoff": points}


def _samples(motion: Any) -> int:
    """Samples of one record (a ground motion or its array of m/s²)."""
    return int(getattr(motion, "accel", motion).size)
