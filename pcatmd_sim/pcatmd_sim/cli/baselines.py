"""``pcatmd baselines [--config C] [--record all|NAME] [--pga-gal G] [--json]`` -- the passive
baselines a PCA-ATMD result is compared with: the same devices passive, configured, tuned by
Warburton's closed form and by the numerical optimum of the design's H2 cost, and a passive TMD of
the slider mass only, both H2 optima also within the config's stroke limit
(:mod:`pcatmd_sim.plant.passive_baselines`), then the PCA-ATMD beside the full-state LQR and the
decentralised local-sensor output feedback at equal effort (:mod:`pcatmd_sim.plant.active_baselines`;
docs/baselines.md). Exit 1 when a reported row exceeds ``design.response_limits`` on some record
(stroke, or an active row's motor force u + kd·s + cd·ṡ; marked ``!``).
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
                   help="also sweep each family (passive ζ, PCA-ATMD ga, LQR q, local-sensor feedback q) "
                        "and write tradeoff.csv and tradeoff.png into DIR")
    p.add_argument("--json", action="store_true", help="print the rows as JSON (per record figures included)")
    from pcatmd_sim.cli.options import add_allow_limit_violations

    add_allow_limit_violations(p)
    p.set_defaults(func=run)


#: Rows whose device is not the specimen's motor-driven ATMD (a passive TMD with a real spring and
#: dashpot): their stroke is checked, their spring force is not a motor's.
NO_MOTOR = ("md_only",)


def limit_failures(rows: list[dict], specimen) -> tuple[set[str], list[str]]:
    """(labels of the rows beyond a limit, one line per row, record and quantity) of every row's
    per-record peak stroke (m) and peak device force (N, the motor's whole force u + kd·s + cd·ṡ)
    against the ATMDs' limits (``specimen.atmd.limits`` / ``specimen.atmds.<name>.limits``). The
    rows carry the largest peak over the ATMDs, so it is held against the tightest ATMD's limit."""
    limits = specimen.atmd_limits
    tight = {k: min((getattr(x, k) for x in limits if getattr(x, k) is not None), default=None)
             for k in ("stroke_m", "motor_force_n")}
    flagged: set[str] = set()
    lines: list[str] = []
    for r in rows:
        checks = [("peak_stroke_m", "stroke_m", "peak stroke", 100.0, "cm")]
        if r.get("variant") not in NO_MOTOR:
            checks.append(("peak_device_force_n", "motor_force_n", "peak motor force", 1.0, "N"))
        for name, per in (r.get("records") or {}).items():
            for key, lim_key, what, scale, unit in checks:
                limit = tight[lim_key]
                value = per.get(key)
                if limit is None or value is None or not value > limit * (1 + 1e-9):
                    continue
                flagged.add(r["label"])
                lines.append(f"{r['label']} ({name}): {what} {value * scale:.4g} {unit} beyond the ATMDs' "
                             f"limit {limit * scale:.4g} {unit} (limits.{lim_key})")
    return flagged, lines


def run(args: argparse.Namespace) -> int:
    from pcatmd_control.config.specimen import default_config_path, load_specimen
    from pcatmd_control.errors import PcatmdError

    from pcatmd_sim.cli.simulate import MAX_PGA_GAL
    from pcatmd_sim.ground_motions import PAPER_CASES
    from pcatmd_sim.plant.passive_baselines import format_pairs, format_table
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
    g0 = None
    if args.suite is not None:
        from pcatmd_sim.ground_motions.suite import design_level_suite

        t1 = 1.0 / float(specimen.system.with_atmds_locked().natural_frequencies_hz()[0])
        print(f"pcatmd baselines: {args.suite} suite, each component scaled to Sa({t1:.3f} s) = "
              f"{args.sa_g:g} g ...", file=sys.stderr, flush=True)
        records = [(gm.name, gm) for gm in design_level_suite(t1, args.sa_g, specimen.dt, args.suite)]
        names = [n for n, _ in records]
        from pcatmd_sim.ground_motions.suite import design_psd

        # The passive optima's stroke limit at the suite's level, not the config's G0.
        g0 = design_psd([gm for _, gm in records], specimen.dt, 1.0 / t1)
        print(f"pcatmd baselines: the suite's median strong-motion PSD near mode 1, G0 = {g0:.3g} m²/s³ "
              "(the stroke limit's design excitation)", file=sys.stderr, flush=True)
    else:
        names = [c.key for c in PAPER_CASES] if args.record == "all" else [args.record]
        records = [(n, load_input(specimen, n, args.pga_gal)) for n in names]

    def progress(line: str) -> None:
        print(f"pcatmd baselines: {line}", file=sys.stderr, flush=True)

    from pcatmd_control.design.progress import reporting_unless_active

    from pcatmd_sim.plant.baseline_report import baseline_report

    # Records × families on every core (pcatmd_sim.plant.workers); each search step and passive
    # record a progress line once the work has run 2 s (at most one a second); Ctrl-C ends the
    # workers and the command with one line (exit 130).
    with reporting_unless_active("pcatmd baselines"):
        report = baseline_report(specimen, config, records, args.gains, args.passive_only,
                                 None if args.tradeoff is None else Path(args.tradeoff), progress=progress,
                                 design_psd=g0)
    rows, pairs = report["rows"], report["paired"]
    over = [r for r in rows if r["exceeds"]]
    # Two checks, one exit: the design's limits (design.response_limits: each row's "exceeds",
    # marked "! " before its label) and the hardware's (the ATMDs' limits: " !" after the row).
    flagged, failures = limit_failures(rows, specimen)
    failures += [f"{r['label']}: {'; '.join(r['exceeds'])} (design.response_limits)" for r in over]
    if args.json:
        print(json.dumps({"rows": rows, "paired": pairs, "limit_violations": failures}, indent=1))
    else:
        shown = ", ".join(names) if len(names) <= 10 else f"{', '.join(names[:3])}, ... ({args.suite})"
        table = format_table(rows).splitlines()
        # "!" ends the row of a baseline beyond a limit (the lines under the table say where).
        print("\n".join(ln + " !" if any(ln.startswith(f"| {lab} |") for lab in flagged) else ln
                        for ln in table))
        if flagged:
            print("  ! beyond the ATMDs' stroke or motor force limit (run failed, see below)")
        print(f"\n{len(records)} record(s): {shown}. RL = 1 - controlled/uncontrolled (sliders "
              "locked) of the absolute acceleration; device force = u + kd·s + cd·ṡ (passive: its spring and "
              "dashpot; active: what the motor delivers). Linear, noise-free, no clamp: the LQR sees "
              "every state, the local-sensor feedback each unit's floor acceleration, stroke and stroke "
              "velocity. β = std of ln(1 - RL/100) (of ln of a peak) over the records.")
        print(format_pairs(pairs))
    from pcatmd_sim.plant.failures import failed_exit

    return failed_exit(failures, args.allow_limit_violations)
