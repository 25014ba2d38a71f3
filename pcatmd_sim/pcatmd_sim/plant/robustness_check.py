"""Monte Carlo robustness check of a gain design (``pcatmd design --check-robustness N``).

``N`` models are drawn uniformly from the specimen's error set (``design.robustness``,
:mod:`pcatmd_control.design.robustness`); for each gain set (designed, paper) the check counts the
models whose paper-model loop ``A + B·G·V`` is Schur-stable and, on the stable ones, runs the
offline simulator (:mod:`pcatmd_sim.plant.offline`, the sampled-data loop) on a record --
El Centro at 65 gal by default -- for RL1 and RL2 (Eqs. 19-20) against that model's own
uncontrolled response (slider locked). Pure (no rclpy).

The design command (pcatmd_control) imports this module only when the option is given and
pcatmd_sim is installed: the dependency direction stays ``pcatmd_sim -> pcatmd_control``.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np
from pcatmd_control.config.specimen import Specimen
from pcatmd_control.design.robustness import draw_models, stability_fractions
from pcatmd_control.model.complete_model import PhaseGains

from pcatmd_sim.plant.metrics import rl1, rl2
from pcatmd_sim.plant.offline import closed_loop, run_loop
from pcatmd_sim.plant.run_inputs import load_input
from pcatmd_sim.plant.sensor_noise import DEFAULT_NOISE_STD, accelerometer_noise
from pcatmd_sim.plant.workers import process_map


def _spread(values: list[float]) -> dict[str, float] | None:
    if not values:
        return None
    a = np.asarray(values)
    return {"min": float(a.min()), "median": float(np.median(a)), "max": float(a.max())}


def _rls(spec: Specimen, g: PhaseGains, xg: np.ndarray, noise: np.ndarray,
         unc: np.ndarray) -> tuple[float, float] | None:
    """(RL1, RL2) % of the sampled-data loop, or None when that loop diverges."""
    loop = closed_loop(spec, "pca_atmd", g)
    if not np.max(np.abs(np.linalg.eigvals(loop.A))) < 1.0:
        return None
    roof = run_loop(loop, xg, noise, spec.dt).roof_abs_accel
    return rl1(roof, unc), rl2(roof, unc)


def _simulate_chunk(args: tuple) -> dict[str, dict[str, Any]]:
    """RL1/RL2 of each gain set on each model of a chunk (the stable ones)."""
    specimen, gains, jobs, xg, noise = args
    zeros = np.zeros(xg.size)
    out: dict[str, dict[str, Any]] = {k: {"RL1": [], "RL2": [], "unstable": 0} for k in gains}
    for pert, stable in jobs:
        spec = pert.apply(specimen)
        unc = run_loop(closed_loop(spec, "uncontrolled"), xg, zeros, spec.dt).roof_abs_accel
        for name, g in gains.items():
            if not stable[name]:
                continue
            r = _rls(spec, g, xg, noise, unc)
            if r is None:
                out[name]["unstable"] += 1
                continue
            out[name]["RL1"].append(r[0])
            out[name]["RL2"].append(r[1])
    return out


def monte_carlo(
    specimen: Specimen,
    gains: dict[str, PhaseGains],
    n: int,
    seed: int = 1,
    record: str = "el_centro",
    pga_gal: float = 65.0,
    noise_seed: int | None = 0,
    noise_std: float = DEFAULT_NOISE_STD,
    workers: int | None = None,
) -> dict[str, Any]:
    """Stable fraction and RL1/RL2 spread per gain set over ``n`` drawn models.

    The simulations run in ``workers`` processes (default: up to 2, the cores here), each with
    single-threaded BLAS: on a loaded 2-core machine, OpenBLAS threads spinning over the
    simulator's mid-size products made one process 12x slower than with one thread.

    Noise: the same seeded accelerometer noise as ``pcatmd simulate``'s default (seed 0,
    σ = 0.1/3 m/s²), so the nominal model's RL1/RL2 equal that command's El Centro row.
    """
    t0 = time.perf_counter()
    stack = draw_models(specimen, n, seed)
    stab = stability_fractions(specimen, stack, gains)
    gm = load_input(specimen, record, pga_gal)
    xg = np.asarray(gm.accel, dtype=float)
    noise = accelerometer_noise(xg.size, noise_std, noise_seed)
    zeros = np.zeros(xg.size)
    jobs = []
    for i, pert in enumerate(stack.perturbations):
        stable = {name: bool(stab[name]["spectral_radius"][i] < 1.0) for name in gains}
        jobs.append((pert, stable))
    per: dict[str, dict[str, list[float]]] = {k: {"RL1": [], "RL2": []} for k in gains}
    sampled_unstable = dict.fromkeys(gains, 0)
    n_workers = max(1, min(workers or os.cpu_count() or 1, 2, len(jobs)))
    chunks = [jobs[k::n_workers * 4] for k in range(n_workers * 4)] if n_workers > 1 else [jobs]
    args = [(specimen, gains, c, xg, noise) for c in chunks if c]

    def done(k: int) -> None:  # a progress line per chunk (printed inside a command's block)
        from pcatmd_control.design.progress import report

        report("Monte Carlo (simulations)", sum(len(a[2]) for a in args[:k]), unit="model")

    for part in process_map(_simulate_chunk, args, n_workers, on_result=done):
        for name in gains:
            per[name]["RL1"] += part[name]["RL1"]
            per[name]["RL2"] += part[name]["RL2"]
            sampled_unstable[name] += part[name]["unstable"]
    unc_nom = run_loop(closed_loop(specimen, "uncontrolled"), xg, zeros, specimen.dt).roof_abs_accel
    nominal = {}
    for name, g in gains.items():
        r = _rls(specimen, g, xg, noise, unc_nom)
        nominal[name] = None if r is None else {"RL1_pct": r[0], "RL2_pct": r[1]}
    out: dict[str, Any] = {
        "n_models": n,
        "seed": seed,
        "record": gm.name,
        "pga_gal": float(gm.pga_gal),
        "noise": {"seed": noise_seed, "std": noise_std if noise_seed is not None else 0.0},
        "draws": "uniform in the error set (each parameter independently within its ± range)",
        "workers": n_workers,
    }
    for name, g in gains.items():
        s = stab[name]
        out[name] = {
            "gains": {"Ga": g.Ga, "ga": g.ga},
            "stable_fraction": s["stable_fraction"],
            "stable_count": s["stable_count"],
            "sampled_loop_unstable": sampled_unstable[name],
            "worst_spectral_radius": s["worst_spectral_radius"],
            "worst_model": s["worst_model"],
            "RL1_pct": _spread(per[name]["RL1"]),
            "RL2_pct": _spread(per[name]["RL2"]),
            "nominal_model": nominal[name],
        }
    out["elapsed_s"] = time.perf_counter() - t0
    return out


def _atmds_chunk(args: tuple) -> dict[str, dict[str, list[float]]]:
    """Roof and worst-floor RL1/RL2 (%) of each gain set on each model of a chunk, several ATMDs
    (the stable models only; a job of :func:`pcatmd_sim.plant.workers.process_map`)."""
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
    """The simulations of the N-ATMD Monte Carlo (``pcatmd design --check-robustness N`` on a
    list-form config): per gain set (one ``(Ga, ga)`` per ATMD) the roof RL1, RL2 and the worst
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
