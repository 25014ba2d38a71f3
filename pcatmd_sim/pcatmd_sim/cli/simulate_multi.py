"""``pcatmd simulate`` on a config with several ATMDs (the list form ``specimen.atmds``), or on
any config with ``--per-floor``: the four cases of :mod:`pcatmd_sim.plant.multi_offline`, with
every floor and every ATMD in the JSON (:mod:`pcatmd_sim.plant.multi_metrics`).

Gains (``--gains``): ``designed`` (default) -- for one ATMD the one-ATMD design of
:func:`pcatmd_control.gain_design.design_phase_gains` (what ``simulate`` runs without
``--per-floor``), for several the decentralised design of all gains at once
(:func:`pcatmd_control.decentralised_design.design_decentralised_gains`); ``config`` -- the
config's ``gains.<name>`` blocks; ``paper`` -- one ATMD only; FILE -- ``gains: {<name>: {Ga, ga}}``
(what ``pcatmd design`` writes). The LQR baseline is centralised: full state, every ATMD driven,
H2-matched to the PCA-ATMDs (:func:`pcatmd_control.decentralised_design.centralised_lqr`).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
from pcatmd_control.complete_model import PAPER_GAINS, PhaseGains
from pcatmd_control.errors import PcatmdError, UnstableError
from pcatmd_control.multi_specimen import MultiSpecimen, as_multi, load_atmd_gains
from pcatmd_control.specimen import Specimen

from pcatmd_sim.plant.metrics import (
    CRITERIA_DOC,
    NO_LIMITS,
    NO_LIMITS_MULTI,
    building_weight,
    limits_missing,
    mass_ratio_warning,
    reference_floor,
)
from pcatmd_sim.plant.multi_metrics import format_multi_table, multi_record_metrics
from pcatmd_sim.plant.multi_offline import (
    CASES,
    multi_closed_loop,
    multi_closed_loops,
    multi_noise,
    simulate_multi_all,
)
from pcatmd_sim.plant.table5 import FORCE_DOC


def resolve_multi_gains(specimen: MultiSpecimen, spec: str | None) -> tuple[tuple[PhaseGains, ...], str]:
    """(one pair per ATMD, where they came from) for ``--gains`` (module docstring)."""
    m = specimen.n_atmds
    if spec is None or spec == "designed":
        # Designed once per specimen and code (pcatmd_control.design_cache, keyed as the one-ATMD
        # design): a second run of the same config reads the gains back.
        from pcatmd_control.design_cache import designed_gains

        def check(gs: tuple[PhaseGains, ...]) -> None:
            try:
                check_multi_stable(specimen, gs)
            except UnstableError as err:
                raise ValueError(str(err)) from None

        decided: list[str] = []

        def design() -> tuple[PhaseGains, ...]:
            if m == 1:
                from pcatmd_control.gain_design import design_phase_gains

                return (design_phase_gains(specimen).gains,)
            from pcatmd_control.decentralised_design import design_decentralised_gains

            print(f"pcatmd: designing the gains of the {m} ATMDs at once (decentralised; --gains FILE "
                  "skips it) ...", file=sys.stderr, flush=True)
            d = design_decentralised_gains(specimen)
            decided.append(d.decided_by)
            return d.gains

        gains, cached_in = designed_gains(specimen, design, check=check,
                                          kind="phase_gains" if m == 1 else "decentralised_gains")
        src = ("designed (pcatmd_control.gain_design)" if m == 1
               else f"designed, decentralised, all {m} at once")
        if cached_in is not None:
            return gains, f"{src}, read from the design cache {cached_in}"
        return gains, f"{src} ({decided[0]})" if decided else src
    if spec == "paper":
        if m != 1:
            raise PcatmdError(f"--gains paper: the paper's gains are for one ATMD, this config has {m} "
                              "(use designed, config or a gains file)")
        return (PAPER_GAINS,), "paper (Sec. 4.5)"
    if spec == "config":
        if specimen.atmd_gains is None:
            raise PcatmdError("--gains config: the config has no gains: block (gains: {<name>: {Ga, ga}})")
        return specimen.atmd_gains, "the gains: block of the config"
    path = Path(spec)
    if not path.is_file():
        raise PcatmdError(f"--gains: no such gains file: {spec} (or use designed, config)")
    return load_atmd_gains(path, specimen.names), f"file {spec}"


_LQR_CACHE: dict[tuple, tuple[np.ndarray, str]] = {}


def resolve_centralised_lqr(specimen: MultiSpecimen, gains: tuple[PhaseGains, ...],
                            key: tuple | None = None) -> tuple[np.ndarray, str]:
    """K (m × n_s) of the centralised LQR, H2-matched to ``gains`` (kept per ``key``)."""
    if key is not None and key in _LQR_CACHE:
        return _LQR_CACHE[key]
    from pcatmd_control.decentralised_design import centralised_lqr
    from pcatmd_control.design_cache import matched_lqr_gain

    def compute() -> tuple[np.ndarray, float]:
        d = centralised_lqr(specimen, gains)
        return np.atleast_2d(d.K), float(d.q_scale)

    n_s = specimen.structure_model().n_states
    (K, q_scale), cached_in = matched_lqr_gain(specimen, gains, (specimen.n_atmds, n_s), compute,
                                               kind="centralised_lqr")
    where = "" if cached_in is None else f", read from the design cache {cached_in}"
    out = (np.atleast_2d(K), f"centralised full-state LQR driving all {specimen.n_atmds} ATMDs "
                             f"(H2 of roof accel. matched to the PCA-ATMDs, q_scale {q_scale:.3g}{where})")
    if key is not None:
        _LQR_CACHE[key] = out
    return out


def check_multi_stable(specimen: Specimen, gains: tuple[PhaseGains, ...]) -> None:
    """Refuse gains whose sampled-data loop (what runs) is not Schur-stable."""
    A = multi_closed_loop(specimen, "pca_atmd", gains).A
    rho = float(np.max(np.abs(np.linalg.eigvals(A))))
    if not rho < 1.0:
        shown = ", ".join(f"({g.Ga:g}, {g.ga:g})" for g in gains)
        raise UnstableError(f"gains: (Ga, ga) = {shown} make the sampled-data loop unstable "
                            f"(spectral radius {rho:.6f} >= 1)")


def simulate_multi_job(job: tuple) -> dict[str, Any]:
    """The four cases of one record: ``(specimen, record, gains, K, noise std, noise seed, force
    limit, closed loops, interlock settings per ATMD, end stop (m) or None)`` (a job of
    :func:`pcatmd_sim.plant.workers.process_map`)."""
    ms, gm, gains, K, noise_std, seed, force_limit, loops, locks, stop = job
    noise = multi_noise(gm.accel.size, ms.n_atmds, noise_std, seed)
    return simulate_multi_all(ms, gm, gains, K, noise, force_limit, CASES, loops, locks, stop)


def run_multi(args: argparse.Namespace, specimen: Specimen, config: Path) -> int:
    """The ``simulate`` command for :class:`MultiSpecimen` (module docstring), on one BLAS thread
    (tens of states: :mod:`pcatmd_control.blas`)."""
    from pcatmd_control.blas import one_blas_thread

    with one_blas_thread():
        return _run_multi(args, specimen, config)


def _run_multi(args: argparse.Namespace, specimen: Specimen, config: Path) -> int:
    from pcatmd_sim.cli.options import check_output_dir
    from pcatmd_sim.cli.simulate import load_records

    if args.out or getattr(args, "plots", False):  # before any work, as the one-ATMD command
        check_output_dir(args.out or Path("out") / "simulate")
    ms = as_multi(specimen)
    loaded = load_records(args, ms)
    records = [gm for gm, _ in loaded]
    for gm, record_s in loaded:
        if gm.accel.size * ms.dt < record_s:
            print(f"pcatmd simulate: warning: {gm.name}: played {gm.accel.size * ms.dt:.3f} s of "
                  f"{record_s:.3f} s (--duration): not comparable with Table 5", file=sys.stderr)
    gains, gains_src = resolve_multi_gains(ms, args.gains)
    check_multi_stable(ms, gains)
    K, lqr_src = resolve_centralised_lqr(
        ms, gains, (str(config.resolve()), config.stat().st_mtime, gains))
    seed = None if args.no_noise else args.noise_seed
    log = sys.stderr
    shown = ", ".join(f"{n}: Ga = {g.Ga:.6g} N·s/m, ga = {g.ga:.4f} s" for n, g in zip(ms.names, gains,
                                                                                         strict=True))
    print(f"gains ({gains_src}): {shown}; LQR: {lqr_src}", file=log)
    noise_txt = "off" if seed is None else f"seed {seed} (+i for ATMD i), σ = {args.noise_std:.4f} m/s²"
    print(f"noise: {noise_txt}", file=log)
    want_plots = (getattr(args, "plots", False) or bool(args.out)) and not getattr(args, "no_plots", False)
    floor = reference_floor(args.noise_std if seed is not None else None)
    loops = multi_closed_loops(ms, gains, K, CASES)
    weight = building_weight(ms)
    objs: list[dict[str, Any]] = []
    all_plots: list[str] = []
    progress = None
    if len(records) > 1:
        from pcatmd_sim.cli.progress import Progress

        progress = Progress(len(records), "simulate")
    from pcatmd_control.interlock import InterlockSettings

    from pcatmd_sim.cli.simulate import failed_exit
    from pcatmd_sim.plant.failures import end_stop_impacts, interlock_trips, run_failures
    from pcatmd_sim.plant.workers import default_workers, process_map, simulation_work_s

    # Each ATMD its own interlock (what its phase_controller_node runs); the list form gives no
    # limits, so only the divergence detector and an explicit --force-limit act.
    locks = [InterlockSettings.for_atmd(a, ms.limits, args.force_limit) for a in ms.system.atmds]
    if args.no_interlock:
        from dataclasses import replace

        locks = [replace(x, stroke_trip_m=math.inf, command_bound_n=math.inf, accel_bound_m_s2=math.inf)
                 for x in locks]
    failures: list[str] = []
    # A record suite on a large building runs on every core (pcatmd_sim.plant.workers).
    stop = getattr(ms.limits, "stroke_m", None)
    jobs = [(ms, gm, gains, K, args.noise_std, seed, math.inf, loops, locks, stop) for gm in records]
    n_states = max(lp.A.shape[0] for lp in loops.values())
    workers = default_workers(len(jobs), simulation_work_s(sum(gm.accel.size for gm in records), n_states,
                                                           len(CASES)))
    if workers > 1:
        print(f"simulate: {len(jobs)} records on {workers} processes", file=log)
    results = process_map(simulate_multi_job, jobs, workers,
                          on_result=(lambda k: progress.advance(records[k - 1].name if workers == 1 else ""))
                          if progress else None)
    for gm, res in zip(records, results, strict=True):
        for case, r in res.items():
            if case in ("passive", "pca_atmd"):  # the LQR case is a reference no node runs
                failures += run_failures(f"{gm.name} {case}", r.t, r.stroke, None, ms.limits,
                                         interlock_trips(r.interlock or None, ms.names),
                                         end_stop_impacts(r.end_stop, r.dt, ms.names), ms.names,
                                         signals=(r.roof_abs_accel,))
        metrics = multi_record_metrics(res, weight, ms.names, ms.system.atmds, floor)
        plots: list[str] = []
        if want_plots:
            plots = [str(p) for p in _plot_record(args, ms, gm, res, len(records))]
            all_plots += plots
        obj: dict[str, Any] = {"record": gm.name, "pga_gal": float(gm.pga_gal),
                               "substitute_for": gm.substitute_for}
        obj.update({case: metrics.get(case) for case in CASES})
        obj.update({
            "atmd_gains": [{"name": e.name, "floor": int(e.atmd.floor), "target_mode": int(e.target_mode),
                            "Ga": g.Ga, "ga": g.ga} for e, g in zip(ms.entries, gains, strict=True)],
            "gains_source": gains_src,
            "lqr_design": lqr_src,
            "noise": {"seed": seed, "std": args.noise_std if seed is not None else 0.0,
                      "per_atmd_seed": "seed + i"},
            "criteria_definitions": CRITERIA_DOC,
            "force_definitions": {**FORCE_DOC,
                                  "atmds[].peak_force_N": "peak |u_i|, ATMD i's commanded force",
                                  "atmds[].peak_motor_force_N": "peak force ATMD i's motor delivers "
                                  "(u_i plus its virtual spring and damper)"},
            "plots": plots,
        })
        obj["limit_violations"], obj["warnings"] = multi_limit_check(ms, obj)
        oversized = mass_ratio_warning(ms.system)
        if oversized:
            obj["warnings"].append(oversized)
        objs.append(obj)
    if progress:
        progress.__exit__()
    if args.json:
        print(json.dumps(objs, indent=2))
    else:
        print(f"{ms.name}: {ms.n_atmds} ATMD(s) on floor(s) {', '.join(str(f) for f in ms.floors)}")
        print(format_multi_table(objs, CASES))
        for obj in objs:
            for w in obj["warnings"]:
                print(f"  warning ({obj['record']}): {w}")
        if all_plots:
            print("\nplots written:")
            print("\n".join(f"  {p}" for p in all_plots))
    return failed_exit(failures, args.allow_limit_violations)


def multi_limit_check(ms: MultiSpecimen, obj: dict[str, Any]) -> tuple[list[dict[str, Any]], list[str]]:
    """(violations, warning lines) of every ATMD's peak stroke (m) and motor force (N) against the
    specimen's limits (``specimen.atmd.limits``; the list form gives none, and says so)."""
    limits = getattr(ms, "limits", None)
    if limits_missing(limits):
        return [], [NO_LIMITS_MULTI if ms.n_atmds > 1 or limits is None else NO_LIMITS]
    out: list[dict[str, Any]] = []
    lines: list[str] = []
    for case in ("passive", "pca_atmd", "lqr"):
        for a in (obj.get(case) or {}).get("atmds", []):
            checks = (("stroke", a["peak_stroke_m"], limits.stroke_m, "m", 100, "cm", "stroke_m"),
                      ("motor_force", a["peak_motor_force_N"], limits.motor_force_n, "N", 1, "N",
                       "motor_force_n"))
            for quantity, value, limit, unit, scale, shown, key in checks:
                if value is not None and limit is not None and value > limit:
                    out.append({"case": case, "atmd": a["name"], "quantity": quantity, "peak": float(value),
                                "limit": float(limit), "unit": unit})
                    lines.append(f"{case} ({a['name']}): peak {quantity.replace('_', ' ')} "
                                 f"{value * scale:.4g} {shown} exceeds the specimen's limit "
                                 f"{limit * scale:.4g} {shown} (specimen.atmd.limits.{key})")
    return out, lines


def _plot_record(args: argparse.Namespace, ms: MultiSpecimen, gm: Any, res: dict[str, Any],
                 n_records: int) -> list[Path]:
    """The plots of :mod:`pcatmd_sim.plots.multi` for one record, where the one-ATMD ``simulate``
    puts its plots (``--out DIR``: DIR, or DIR/<record> for several records; default
    out/simulate/<record>)."""
    from pcatmd_sim.plots.multi import plot_multi

    out = Path(args.out) / gm.name if args.out and n_records > 1 else Path(
        args.out or Path("out") / "simulate" / gm.name)
    title = f"{ms.n_atmds} ATMD(s), {gm.name} at {gm.pga_gal:.1f} gal" + (
        f" (substitute for {gm.substitute_for})" if gm.substitute_for else "")
    return plot_multi(res, ms.names, out, title, ms.system.atmds, "force", "the simulator")

