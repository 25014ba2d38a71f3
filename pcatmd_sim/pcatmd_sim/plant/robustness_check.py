"""The simulations of the Monte Carlo robustness check of a gain design (``pcatmd design
--check-robustness N``), for any number of ATMDs.

``N`` models are drawn uniformly from the specimen's error set (``design.robustness``,
:mod:`pcatmd_control.design.robustness`); the design command counts, per gain set (one ``(Ga, ga)``
per ATMD: designed, nominal optimum, the paper's for one ATMD), the models whose paper-model loop
``A + B·G·V`` is Schur-stable, and :func:`atmds_model_responses` runs the offline simulator
(:mod:`pcatmd_sim.plant.offline`, the sampled-data loop) on the stable ones for the roof RL1 and
RL2 and the worst floor's RL1 (Eqs. 19-20), each against that model's own uncontrolled response
(sliders locked). Pure (no rclpy); imported only when the option is given.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pcatmd_control.config.specimen import Specimen

from pcatmd_sim.plant.metrics import rl1, rl2
from pcatmd_sim.plant.workers import process_map


def _atmds_chunk(args: tuple) -> dict[str, dict[str, list[float]]]:
    """Roof and worst-floor RL1/RL2 (%) of each gain set on each model of a chunk (the stable
    models only; a job of :func:`pcatmd_sim.plant.workers.process_map`)."""
    from pcatmd_sim.plant.offline import simulate

    specimen, gains, jobs, xg, noise = args
    out: dict[str, dict[str, list[float]]] = {k: {"RL1": [], "RL2": [], "worst_floor_RL1": []} for k in gains}
    for pert, stable in jobs:
        spec = pert.apply(specimen)
        unc = simulate(spec, xg, "uncontrolled")
        for name, g in gains.items():
            if not stable[name]:
                continue
            r = simulate(spec, xg, "pca_atmd", g, noise=noise)
            out[name]["RL1"].append(rl1(r.roof_abs_accel, unc.roof_abs_accel))
            out[name]["RL2"].append(rl2(r.roof_abs_accel, unc.roof_abs_accel))
            out[name]["worst_floor_RL1"].append(min(rl1(r.floor_abs_accel[:, f], unc.floor_abs_accel[:, f])
                                                    for f in range(r.floor_abs_accel.shape[1])))
    return out


def atmds_model_responses(specimen: Specimen, gains: dict[str, Any], perturbations: list[Any],
                          stable: dict[str, list[bool]], xg: np.ndarray, noise: np.ndarray,
                          workers: int | None = None) -> dict[str, dict[str, list[float]]]:
    """The simulations of the Monte Carlo (``pcatmd design --check-robustness N``, any number of
    ATMDs): per gain set (one ``(Ga, ga)`` per ATMD) the roof RL1, RL2 and the worst
    floor's RL1 (%) on every model whose loop is stable (``stable[name][j]``), each against that
    model's own uncontrolled response, in model order.

    Models go to :func:`pcatmd_sim.plant.workers.process_map` in interleaved chunks (four per
    worker, so a slow model does not leave a core idle), each worker on one BLAS thread;
    ``workers`` default :func:`pcatmd_sim.plant.workers.default_workers` (one process when the
    work is too short to pay for a second). Progress: one ``report`` per chunk done
    (:mod:`pcatmd_control.design.progress`, printed inside a command's progress block)."""
    from pcatmd_control.design.progress import report

    from pcatmd_sim.plant.offline import loop_states
    from pcatmd_sim.plant.workers import default_workers, simulation_work_s

    jobs = [(pert, {name: bool(stable[name][j]) for name in gains}) for j, pert in enumerate(perturbations)]
    if not jobs:
        return {k: {"RL1": [], "RL2": [], "worst_floor_RL1": []} for k in gains}
    n_states = loop_states(specimen)
    if workers is None:
        runs = len(jobs) * (1 + len(gains))  # each model's uncontrolled run and one per gain set
        workers = default_workers(len(jobs), simulation_work_s(xg.size, n_states, runs))
    n_chunks = 1 if workers <= 1 else min(len(jobs), 4 * workers)
    # Interleaved, then put back in model order: chunk c holds models c, c + n_chunks, ...
    chunks = [jobs[c::n_chunks] for c in range(n_chunks)]
    models_done = [0]

    def done(k: int) -> None:
        models_done[0] = sum(len(chunks[i]) for i in range(k))
        report("Monte Carlo (simulations)", models_done[0], unit="model")

    parts = process_map(_atmds_chunk, [(specimen, gains, c, xg, noise) for c in chunks], workers,
                        on_result=done)
    out: dict[str, dict[str, list[float]]] = {k: {"RL1": [], "RL2": [], "worst_floor_RL1": []} for k in gains}
    for name in gains:
        # Model j is in chunk j % n_chunks at position j // n_chunks; only stable models have rows.
        rows = [iter(list(zip(*(p[name][key] for key in ("RL1", "RL2", "worst_floor_RL1")), strict=True)))
                for p in parts]
        for j, (_pert, st) in enumerate(jobs):
            if st[name]:
                rl1_j, rl2_j, worst_j = next(rows[j % n_chunks])
                out[name]["RL1"].append(rl1_j)
                out[name]["RL2"].append(rl2_j)
                out[name]["worst_floor_RL1"].append(worst_j)
    return out
