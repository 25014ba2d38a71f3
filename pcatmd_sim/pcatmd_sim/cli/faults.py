"""``pcatmd faults [--json] [--out DIR] [--only KEY,...] [--launch installed|modules]`` -- the fault
table: each fault injected into a short real-time run of the node set, and what the system did
(:mod:`pcatmd_sim.experiment.faults`; docs/lifecycle.md). About 90 s here.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    from pcatmd_sim.experiment.faults import ROWS

    p = subparsers.add_parser("faults", help="inject faults into short real-time runs; print the fault table")
    p.add_argument("--json", action="store_true", help="print the rows as JSON (with the measured details)")
    p.add_argument("--out", default=None,
                   help="where the runs' bags and logs go (default: a new temporary directory, kept)")
    p.add_argument("--only", default=None, help=f"comma-separated subset of: {', '.join(ROWS)}")
    p.add_argument("--launch", choices=("installed", "modules"), default="installed",
                   help="installed executables (ros2 run if present; default) or source modules")
    p.add_argument("--config", default=None,
                   help="specimen parameter file (default config/paper_specimen.yaml)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pcatmd_control.errors import PcatmdError

    from pcatmd_sim.experiment.faults import (
        MULTI_CONFIG,
        ROWS,
        check_one_atmd_config,
        format_table,
        run_fault_table,
    )

    # Every option is checked before the temporary directory is made (a refused call leaves none).
    check_one_atmd_config(args.config)
    only = [k.strip() for k in args.only.split(",") if k.strip()] if args.only is not None else None
    if only is not None:
        bad = sorted(set(only) - set(ROWS))
        if bad or not only:
            raise PcatmdError(f"--only: unknown fault {', '.join(bad) or repr(args.only)} "
                              f"(a comma-separated subset of {', '.join(ROWS)})")
    if args.config and only is not None and set(only) == {"atmd_controller_sigkill"}:
        raise PcatmdError(f"--config: the atmd_controller_sigkill row always runs the bundled several-ATMD "
                          f"config config/{MULTI_CONFIG}; --config applies to the other rows only")
    if args.config and (only is None or "atmd_controller_sigkill" in only):
        print(f"pcatmd faults: note: the atmd_controller_sigkill row runs config/{MULTI_CONFIG}, not "
              f"{args.config}", file=sys.stderr)
    if args.out:
        from pcatmd_control.config.output_dir import check_output_dir

        check_output_dir(args.out)
    made = not args.out
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="pcatmd_faults_"))
    t0 = time.monotonic()
    try:
        rows = run_fault_table(out, config=args.config, mode=args.launch, only=only,
                               log=lambda m: print(f"  {m}", file=sys.stderr, flush=True))
    except BaseException:
        if made and out.is_dir() and not any(out.iterdir()):
            out.rmdir()
        raise
    if args.json:
        print(json.dumps([r.as_json() for r in rows], indent=2))
    else:
        print(format_table(rows))
    print(f"fault table: {len(rows)} rows in {time.monotonic() - t0:.0f} s; bags and logs in {out}",
          file=sys.stderr)
    return 0
