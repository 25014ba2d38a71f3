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

from pcatmd_sim.plant.metrics import CRITERIA_DOC, NO_LIMITS_MULTI, building_weight, reference_floor
from pcatmd_sim.plant.multi_metrics import format_multi_table, multi_record_metrics
from pcatmd_sim.plant.multi_offline import (
    CASES,
    multi_closed_loop,
    multi_closed_loops,
    multi_noise,
    simulate_multi_all,
)
from pcatmd_sim.plant.run_inputs import load_input
from pcatmd_sim.plant.table5 import FORCE_DOC


def resolve_multi_gains(specimen: MultiSpecimen, spec: str | None) -> tuple[tuple[PhaseGains, ...], str]:
    """(one pair per ATMD, where they came from) for ``--gains`` (module docstring)."""
    m = specimen.n_atmds
    if spec is None or spec == "designed":
        if m == 1:
            from pcatmd_control.gain_design import design_phase_gains

            return (design_phase_gains(specimen).gains,), "designed (pcatmd_control.gain_design)"
        from pcatmd_control.decentralised_design import design_decentralised_gains

        # Said first: 3 ATMDs take about a second, 10 took more than 5 minutes without a word.
        print(f"pcatmd: designing the gains of the {m} ATMDs at once (decentralised; about a second "
              "for 3, minutes for 10; --gains FILE skips it) ...", file=sys.stderr, flush=True)
        d = design_decentralised_gains(specimen)
        return d.gains, f"designed, decentralised, all {m} at once ({d.decided_by})"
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

    d = centralised_lqr(specimen, gains)
    out = (np.atleast_2d(d.K), f"centralised full-state LQR driving all {specimen.n_atmds} ATMDs "
                               f"(H2 of roof accel. matched to the PCA-ATMDs, q_scale {d.q_scale:.3g})")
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


def run_multi(args: argparse.Namespace, specimen: Specimen, config: Path) -> int:
    """The ``simulate`` command for :class:`MultiSpecimen` (module docstring), on one BLAS thread
    (tens of states: :mod:`pcatmd_control.blas`)."""
    from pcatmd_control.blas import one_blas_thread

    with one_blas_thread():
        return _run_multi(args, specimen, config)


def _run_multi(args: argparse.Namespace, specimen: Specimen, config: Path) -> int:
    from pcatmd_sim.cli.options import check_output_dir
    from pcatmd_sim.cli.simulate import record_names

    if args.out or getattr(args, "plots", False):  # before any work, as the one-ATMD command
        check_output_dir(args.out or Path("out") / "simulate")
    ms = as_multi(specimen)
    records = [load_input(ms, name, pga) for name, pga in record_names(args)]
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

    # Each ATMD its own interlock (what its phase_controller_node runs); the list form gives no
    # limits, so only the divergence detector and an explicit --force-limit act.
    locks = [InterlockSettings.for_atmd(a, ms.limits, args.force_limit) for a in ms.system.atmds]
    if args.no_interlock:
        from dataclasses import replace

        locks = [replace(x, stroke_trip_m=math.inf, command_bound_n=math.inf, accel_bound_m_s2=math.inf)
                 for x in locks]
    failures: list[str] = []
    for gm in records:
        noise = multi_noise(gm.accel.size, ms.n_atmds, args.noise_std, seed)
        res = simulate_multi_all(ms, gm, gains, K, noise, math.inf, CASES, loops, locks,
                                 getattr(ms.limits, "stroke_m", None))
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
            "warnings": [NO_LIMITS_MULTI],
        })
        objs.append(obj)
        if progress:
            progress.advance(gm.name)
    if progress:
        progress.__exit__()
    if args.json:
        print(json.dumps(objs, indent=2))
    else:
        print(f"{ms.name}: {ms.n_atmds} ATMD(s) on floor(s) {', '.join(str(f) for f in ms.floors)}")
        print(format_multi_table(objs, CASES))
        print(f"  warning: {NO_LIMITS_MULTI}")
        if all_plots:
            print("\nplots written:")
            print("\n".join(f"  {p}" for p in all_plots))
    return failed_exit(failures, args.allow_limit_violations)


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

