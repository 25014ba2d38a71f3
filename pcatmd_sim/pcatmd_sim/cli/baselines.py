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
    p.add_argument("--json", action="store_true", help="print the rows as JSON (per record figures included)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pcatmd_control.errors import PcatmdError
    from pcatmd_control.multi_specimen import as_multi
    from pcatmd_control.specimen import default_config_path, load_specimen

    from pcatmd_sim.cli.simulate import MAX_PGA_GAL
    from pcatmd_sim.ground_motions import PAPER_CASES
    from pcatmd_sim.plant.multi_offline import simulate_multi
    from pcatmd_sim.plant.passive_baselines import format_table, passive_baselines
    from pcatmd_sim.plant.run_inputs import load_input

    if args.pga_gal is not None and not (math.isfinite(args.pga_gal) and 0 < args.pga_gal <= MAX_PGA_GAL):
        raise PcatmdError(f"--pga-gal: must be a positive number of gal up to {MAX_PGA_GAL:g}, "
                          f"got {args.pga_gal}")
    if args.record == "all" and args.pga_gal is not None:
        raise PcatmdError("--pga-gal: scales one record; with --record all each record has the "
                          "paper's scaling")
    specimen = as_multi(load_specimen(Path(args.config or default_config_path())))
    names = [c.key for c in PAPER_CASES] if args.record == "all" else [args.record]
    records = [(n, load_input(specimen, n, args.pga_gal)) for n in names]

    def progress(line: str) -> None:
        print(f"pcatmd baselines: {line}", file=sys.stderr, flush=True)

    progress(f"tuning {specimen.system.n_atmds} device(s) on the H2 cost")
    rows = passive_baselines(specimen, records, simulate_multi, progress)
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        print(format_table(rows))
        print(f"\n{len(records)} record(s): {', '.join(names)}. RL = 1 - controlled/uncontrolled (sliders "
              "locked) of the absolute acceleration; device force = spring + dashpot (kd·s + cd·ṡ).")
    return 0
