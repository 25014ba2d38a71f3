"""``pcatmd benchmark interlock``: the interlocks in real time under load -- deadline misses,
interlock trips and peak stroke at 0, 2 and 4 busy loops beside the run, each against the bare
rclpy chain (:mod:`pcatmd_sim.bench.bare_chain`) measured in the same invocation under the same
busy loops.

Project side: the PCA-ATMD loop as ``pcatmd experiment --clock realtime`` runs it
(:func:`~pcatmd_sim.experiment.single_run.run_one`, one process per node, recorder on, El Centro at
65 gal, noise seed 0, the default gains), read back from its bag
(:func:`~pcatmd_sim.experiment.interlock_faults.bag_summary`). Baseline: the bare chain of the same
hops, QoS and executor (real time, its sink recording). The bare chain has no plant: its deadline
misses are the baseline of the project's; trips and peak stroke have the project's own unloaded
run (0 busy loops) as theirs. Runs alternate project / bare chain, so load that drifts hits both.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pcatmd_control.config.specimen import default_config_path, load_specimen

from pcatmd_sim.bench import stats

BUSY = (0, 2, 4)


def _project(seconds: float, tmp: Path, i: int, mode: str) -> dict[str, Any]:
    from pcatmd_sim.experiment.interlock_faults import bag_summary
    from pcatmd_sim.experiment.single_run import run_one
    from pcatmd_sim.ground_motions import load_record
    from pcatmd_sim.plant.run_inputs import resolve_gains

    spec = load_specimen(default_config_path())
    (gains,), src = resolve_gains(spec, None)
    gm = load_record("el_centro", pga_gal=65.0, dt=spec.dt)
    bag = tmp / f"run{i}"
    res = run_one({"ground_motion": gm, "record": gm.name, "case": "pca_atmd", "gains": gains,
                   "gains_source": src, "noise_seed": 0, "clock": "realtime", "bag": str(bag),
                   "duration_s": seconds, "config": str(default_config_path()),
                   "launch": "modules" if mode == "modules" else "installed"})
    b = bag_summary(bag, spec.limits)
    shutil.rmtree(bag, ignore_errors=True)
    return {"deadline_misses": int(res["meta"].get("deadline_misses", 0)), "trips": len(b["trips"]),
            "trip_kinds": [t["kind"] for t in b["trips"]], "trip_t_s": b["trip_t_s"],
            "peak_stroke_m": b["peak_stroke_m"],
            "within_limits": b["within_limits"]}


def run_benchmark(print_fn: Callable[..., None] = print, quick: bool = False, repeats: int = 3,
                  mode: str = "modules", executor: str = "events", realtime_s: float | None = None
                  ) -> dict[str, Any]:
    """Measure and print; returns every figure (JSON-ready)."""
    from pcatmd_sim.bench.ros import bare_chain_run
    from pcatmd_sim.experiment.interlock_faults import busy_loops

    repeats = max(stats.MIN_REPEATS, repeats)
    seconds = realtime_s or (1.0 if quick else 5.0)
    n = round(seconds / 0.005)
    tmp = Path(tempfile.mkdtemp(prefix="pcatmd_bench_interlock_"))
    out: dict[str, Any] = {"about": __doc__.split("\n\n")[0], "machine_before": stats.machine_state(),
                           "repeats": repeats, "realtime_seconds": seconds, "busy_loops": {}}
    print_fn(f"interlock benchmark: real time, {seconds:g} s per run, {repeats} repeats, alternating "
             f"project / bare chain; {stats.load_text(out['machine_before'])}")
    ref: dict[str, list] = {}
    try:
        for busy in BUSY:
            p_runs, b_runs = [], []
            with busy_loops(busy, seconds=3600):
                for r in range(repeats):
                    p_runs.append(_project(seconds, tmp, busy * 100 + r, mode))
                    b_runs.append(bare_chain_run("process", True, "realtime", n, tmp, executor))
            if busy == 0:
                ref = {"trips": [x["trips"] for x in p_runs], "peak": [x["peak_stroke_m"] for x in p_runs]}
            entry = {
                "deadline_misses": stats.compare_counts([x["deadline_misses"] for x in p_runs],
                                                        [x["deadline_misses"] for x in b_runs], n,
                                                        f"  {busy} busy loops: deadline misses per run",
                                                        "bare chain"),
                "interlock_trips": {"project": [x["trips"] for x in p_runs], "unloaded": ref["trips"],
                                    "kinds": [x["trip_kinds"] for x in p_runs],
                                    "first_trip_t_s": [x["trip_t_s"] for x in p_runs]},
                "peak_stroke": stats.compare([x["peak_stroke_m"] for x in p_runs], ref["peak"], "m", False,
                                             f"  {busy} busy loops: peak stroke", "0 busy loops"),
                "within_limits": [x["within_limits"] for x in p_runs],
            }
            print_fn(stats.line(entry["deadline_misses"]))
            at = ", ".join("-" if t is None else f"{t:.2f} s" for t in (x["trip_t_s"] for x in p_runs))
            print_fn(f"  {busy} busy loops: interlock trips per run {entry['interlock_trips']['project']} "
                     f"(kinds {entry['interlock_trips']['kinds']}, first at {at}; unloaded {ref['trips']})")
            print_fn(stats.line(entry["peak_stroke"]))
            print_fn(f"  {busy} busy loops: bag within the specimen's limits: {entry['within_limits']}")
            out["busy_loops"][str(busy)] = entry
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    out["machine_after"] = stats.machine_state()
    print_fn(f"machine after: {stats.load_text(out['machine_after'])}")
    return out
