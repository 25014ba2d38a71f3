"""``pcatmd baselines [--config C] [--record all|NAME] [--pga-gal G] [--json]`` -- the passive
baselines a PCA-ATMD result is compared with: the same devices passive, configured, tuned by
Warburton's closed form and by the numerical optimum of the design's H2 cost, and a passive TMD of
the slider mass only (:mod:`pcatmd_sim.plant.passive_baselines`; docs/baselines.md).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("baselines", help="passive baselines tuned as well as the method: table")
    p.add_argument("--config", default=None,
                   help="specimen parameter file, one ATMD or several (default config/paper_specimen.yaml)")
    p.add_argument("--record", default="all",
                   help="a bundled record, or 'all': the seven records at the paper's scalings (default)")
    p.add_argument("--pga-gal", type=float, default=None,
                   help="scale the record to this PGA (gal; default: the paper's scaling); one record only")
    p.add_argument("--suite", default=None, choices=("farfield", "nearfield_pulse", "nearfield_no_pulse"),
                   help="instead of --record: every component of a FEMA P695 set, each scaled to --sa-g")
    p.add_argument("--sa-g", type=float, default=None,
                   help="with --suite: the design level, 5%%-damped Sa at the building's first period (g)")
    p.add_argument("--passive-only", action="store_true",
                   help="only the passive baselines (skip the PCA-ATMD and the equal-effort LQRs)")
    p.add_argument("--gains", default=None,
                   help="the PCA-ATMD's gains: designed (default), paper, config or FILE (as simulate)")
    p.add_argument("--tradeoff", default=None, metavar="DIR",
                   help="also sweep each family (passive ζ, PCA-ATMD Ga, LQR q) and write tradeoff.csv and "
                        "tradeoff.png into DIR")
    p.add_argument("--json", action="store_true", help="print the rows as JSON (per record figures included)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pcatmd_control.config.specimen import default_config_path, load_specimen
    from pcatmd_control.errors import PcatmdError

    from pcatmd_sim.cli.simulate import MAX_PGA_GAL
    from pcatmd_sim.ground_motions import PAPER_CASES
    from pcatmd_sim.plant.offline import simulate_atmds
    from pcatmd_sim.plant.passive_baselines import (
        format_pairs,
        format_table,
        paired_differences,
        passive_baselines,
        uncontrolled,
    )
    from pcatmd_sim.plant.run_inputs import load_input

    if args.pga_gal is not None and not (math.isfinite(args.pga_gal) and 0 < args.pga_gal <= MAX_PGA_GAL):
        raise PcatmdError(f"--pga-gal: must be a positive number of gal up to {MAX_PGA_GAL:g}, "
                          f"got {args.pga_gal}")
    if args.record == "all" and args.pga_gal is not None:
        raise PcatmdError("--pga-gal: scales one record; with --record all each record has the "
                          "paper's scaling")
    if (args.suite is None) != (args.sa_g is None):
        raise PcatmdError("--suite and --sa-g go together: a suite is run at a stated design level "
                          "(e.g. --suite farfield --sa-g 0.3)")
    if args.sa_g is not None and not (math.isfinite(args.sa_g) and 0 < args.sa_g <= 10):
        raise PcatmdError(f"--sa-g: must be a number of g in (0, 10], got {args.sa_g}")
    if args.tradeoff is not None:
        if args.passive_only:
            raise PcatmdError("--tradeoff: sweeps the active families too; drop --passive-only")
        from pcatmd_control.config.output_dir import check_output_dir

        check_output_dir(args.tradeoff, "--tradeoff")
    config = Path(args.config or default_config_path())
    specimen = load_specimen(config)
    if args.suite is not None:
        from pcatmd_sim.ground_motions.suite import design_level_suite

        t1 = 1.0 / float(specimen.system.with_atmds_locked().natural_frequencies_hz()[0])
        print(f"pcatmd baselines: {args.suite} suite, each component scaled to Sa({t1:.3f} s) = "
              f"{args.sa_g:g} g ...", file=sys.stderr, flush=True)
        records = [(gm.name, gm) for gm in design_level_suite(t1, args.sa_g, specimen.dt, args.suite)]
        names = [n for n, _ in records]
    else:
        names = [c.key for c in PAPER_CASES] if args.record == "all" else [args.record]
        records = [(n, load_input(specimen, n, args.pga_gal)) for n in names]

    def progress(line: str) -> None:
        print(f"pcatmd baselines: {line}", file=sys.stderr, flush=True)

    progress(f"tuning {specimen.system.n_atmds} device(s) on the H2 cost")
    unc = uncontrolled(specimen, records, simulate_atmds)
    rows = passive_baselines(specimen, records, simulate_atmds, unc, progress)
    if not args.passive_only:
        from pcatmd_sim.plant.active_baselines import active_rows
        from pcatmd_sim.plant.run_inputs import resolve_gains, resolve_lqr

        gains, _src = resolve_gains(specimen, args.gains, config)
        matched_K, _ = resolve_lqr(specimen, gains)
        rows += active_rows(specimen, gains, records, simulate_atmds, unc, matched_K, progress)
        if args.tradeoff is not None:
            from pcatmd_sim.plant.tradeoff import plot, tradeoff_points, write_csv

            q_ref = next(r["q_scale"] for r in rows if r["variant"] == "lqr_equal_peak")
            points = tradeoff_points(specimen, gains, records, simulate_atmds, unc, q_ref, progress)
            out = Path(args.tradeoff)
            out.mkdir(parents=True, exist_ok=True)
            for path in (write_csv(points, out / "tradeoff.csv"),
                         plot(points, out / "tradeoff.png", specimen.name)):
                progress(f"wrote {path} ({len(points)} points)")
    pairs = paired_differences(rows)
    if args.json:
        print(json.dumps({"rows": rows, "paired": pairs}, indent=1))
    else:
        shown = ", ".join(names) if len(names) <= 10 else f"{', '.join(names[:3])}, ... ({args.suite})"
        print(format_table(rows))
        print(f"\n{len(records)} record(s): {shown}. RL = 1 - controlled/uncontrolled (sliders "
              "locked) of the absolute acceleration; device force = u + kd·s + cd·ṡ (passive: its spring and "
              "dashpot; active: what the motor delivers). Linear, noise-free, no clamp: the LQR sees "
              "every state.")
        print(format_pairs(pairs))
    return 0
