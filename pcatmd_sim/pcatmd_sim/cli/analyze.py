"""``pcatmd analyze PATH [PATH ...] [--csv | --json] [--out DIR]`` -- experiment bags -> Table 5.

Each PATH is a bag directory or a folder searched recursively for bags. Every controlled run is
paired with the uncontrolled run of the same experiment, record and PGA (the run metadata in the
bag); ``--pair-by-record`` pairs across experiments (with a warning), and two candidates for one
pair are refused. A bag that cannot be used (empty, damaged beyond recovery, foreign topics, no
partner) is one line on stderr; the rest is still analysed. Nothing usable at all -> exit 2 with
that line. ``--out`` is checked before any bag is read.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pcatmd_control.errors import PcatmdError

from pcatmd_sim.cli.options import add_allow_limit_violations, check_output_dir
from pcatmd_sim.text import shown_path


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("analyze", help="post-process experiment bags into RL1/RL2 tables and plots")
    p.add_argument("paths", nargs="+", metavar="PATH", help="bag directories, or folders holding bags")
    fmt = p.add_mutually_exclusive_group()
    fmt.add_argument("--csv", action="store_true", help="print CSV (one line per record and case)")
    fmt.add_argument("--json", action="store_true",
                     help="print JSON (the fields of `pcatmd simulate --json`)")
    p.add_argument("--out", metavar="DIR", help="write PNG plots to DIR/<record>/ (and rl_summary.png)")
    p.add_argument("--pair-by-record", action="store_true",
                   help="pair runs by record and PGA across experiments (default: only runs of one "
                        "experiment, by the experiment id in their run metadata)")
    add_allow_limit_violations(p)
    p.set_defaults(func=run)


def report(paths: list[str | Path], out: str | Path | None = None, fmt: str = "text",
           stream=None, err_stream=None, pair_by_record: bool = False) -> tuple[list, list[str]]:
    """Analyse ``paths``, print the table/CSV/JSON to ``stream`` and problems to ``err_stream``."""
    from pcatmd_sim.bags.analysis import analyze_paths, format_csv, format_table

    stream = stream or sys.stdout
    err_stream = err_stream or sys.stderr
    if out is not None:
        check_output_dir(out)
    evaluations, problems = analyze_paths(list(paths), pair_by_record)
    # Each problem is one line; with nothing to analyse the last one is the command's error line.
    shown = problems if evaluations else problems[:-1]
    for line in shown:
        print(f"pcatmd analyze: {line}", file=err_stream)
    if not evaluations:
        raise PcatmdError(problems[-1] if problems else "no controlled/uncontrolled pair of runs found")
    plots: dict[str, list[str]] = {}
    if out is not None:
        from pcatmd_sim.plots.analysis import plot_evaluation, plot_summary

        # Several ATMDs: the per-floor profile and each ATMD's stroke and forces
        # (pcatmd_sim.plots.simulation.plot_per_floor), one ATMD: the paper's figures.
        for ev in evaluations:
            name = f"{ev.record}_{ev.pga_gal:g}gal"
            plots[name] = [str(p) for p in plot_evaluation(ev, Path(out) / name)]
            ev.plots = plots[name]
        if len(evaluations) > 1:
            summary = plot_summary(evaluations, out)
            plots["summary"] = [str(summary)]
    if fmt == "json":
        objs = []
        for ev in evaluations:
            obj = ev.as_json()
            obj["plots"] = plots.get(f"{ev.record}_{ev.pga_gal:g}gal", [])
            objs.append(obj)
        print(json.dumps(objs, indent=2), file=stream)
    elif fmt == "csv":
        print(format_csv(evaluations), end="", file=stream)
        # The CSV has no place for them, and a short run or a stroke beyond the specimen's limit
        # must not pass unsaid: the same warnings as the table's, on stderr (stdout stays CSV).
        for ev in evaluations:
            lines = ev.assessment.lines() if ev.assessment is not None else []
            for w in dict.fromkeys([*lines, *ev.warnings]):
                print(f"pcatmd analyze: warning ({ev.record}): {w}", file=err_stream)
    else:
        print(format_table(evaluations), file=stream)
        for ev in evaluations:
            for w in ev.warnings:
                print(f"  warning ({ev.record}): {w}", file=stream)
            if ev.experiment_id:
                print(f"  experiment ({ev.record}): {ev.experiment_id}", file=stream)
            pf = next((r.metadata.get("preflight") for r in ev.runs.values() if r.metadata.get("preflight")),
                      None)
            if pf:  # a real-time run's pre-flight (docs/realtime.md): what its loop measured first
                print(f"  real-time {pf.get('line', '')} ({ev.record})", file=stream)
            ran = [(c, r.metadata.get("gains"), r.metadata.get("gains_source")) for c, r in ev.runs.items()]
            ran = [(c, g, s) for c, g, s in ran if isinstance(g, dict) and "Ga" in g and "ga" in g]
            if ran:
                print(f"  gains ({ev.record}): " + "; ".join(
                    f"{c} Ga = {g['Ga']:.4f} N·s/m, ga = {g['ga']:.4f} s" + (f" ({s})" if s else "")
                    for c, g, s in ran), file=stream)
            bags = ", ".join(f"{c}={shown_path(r.path)}" for c, r in ev.runs.items())
            print(f"  bags ({ev.record}): {bags}", file=stream)
        for name, ps in plots.items():
            print(f"  plots ({name}): " + ", ".join(shown_path(p) for p in ps), file=stream)
    return evaluations, problems


def failure_exit(evaluations: list, allow: bool) -> int:
    """Each failure of the analysed runs as one line on stderr; the exit status (0 when none, or
    with ``allow``)."""
    from pcatmd_sim.plant.failures import failed_exit

    return failed_exit([f for ev in evaluations for f in ev.failures], allow)


def run(args: argparse.Namespace) -> int:
    fmt = "json" if args.json else "csv" if args.csv else "text"
    evaluations, problems = report(args.paths, args.out, fmt, pair_by_record=args.pair_by_record)
    failed = failure_exit(evaluations, args.allow_limit_violations)
    return failed or (1 if problems else 0)
