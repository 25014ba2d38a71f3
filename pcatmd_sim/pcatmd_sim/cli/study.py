"""``pcatmd study tall [--out DIR] [--records N]`` -- regenerate every table and figure of the
tall-building section from scratch (:mod:`pcatmd_sim.plant.tall_study`; docs/tall_building.md):
the page, its JSON and its figures into DIR (default docs/; with the default the README's
tall-building table too), progress on stderr. Exit 4 (a run failed, as ``simulate``) when a
reported row exceeds the configs' limits (marked ``!`` on the page), after writing everything.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("study", help="regenerate a section's tables and figures from scratch")
    p.add_argument("name", choices=("tall",), help="the study: tall (the 10-storey building, 1 and 3 ATMDs)")
    p.add_argument("--out", default=None,
                   help="directory for tall_building.md, tall_building.json and img/ "
                        "(default: the repo's docs/)")
    p.add_argument("--records", type=int, default=None, metavar="N",
                   help="a reduced study: the first N records of each set (a quick check, not the "
                        "published numbers)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import os
    import time

    from pcatmd_control.config.output_dir import check_output_dir
    from pcatmd_control.errors import PcatmdError

    from pcatmd_sim.plant.failures import RUN_FAILED_EXIT
    from pcatmd_sim.plant.tall_study import CONFIGS, limits_exceeded, run_study, write_readme_block

    root = Path(os.environ.get("PCATMD_ROOT") or Path.cwd())
    missing = [c for c in CONFIGS.values() if not (root / c).is_file()]
    if missing:
        raise PcatmdError(f"study tall: {root / missing[0]} not found; run from the repo "
                          "(or set PCATMD_ROOT)")
    if args.records is not None and not 1 <= args.records <= 44:
        raise PcatmdError(f"--records: must be an integer in [1, 44], got {args.records}")
    out = Path(args.out) if args.out is not None else root / "docs"
    check_output_dir(out, "--out")
    start = time.monotonic()

    def progress(line: str) -> None:
        print(f"pcatmd study tall: [{time.monotonic() - start:6.0f} s] {line}", file=sys.stderr, flush=True)

    data = run_study(root, out, args.records, progress)
    for f in data["files"]:
        print(out / f)
    if args.out is None and args.records is None and write_readme_block(root / "README.md", data):
        print(root / "README.md")
    over = limits_exceeded(data)
    if over:
        print(f"pcatmd study tall: {len(over)} row(s) exceed the configs' limits (marked !): "
              f"{over[0]}{' ...' if len(over) > 1 else ''}", file=sys.stderr)
        return RUN_FAILED_EXIT
    return 0
