"""``pcatmd simulate`` -- offline time histories of the four cases under a record, in the layout
of the paper's Table 5, with PNG plots and an optional JSON array.

    pcatmd simulate --record el_centro --pga-gal 65 [--gains FILE|paper] [--noise-seed N | --no-noise]
                    [--noise-std X] [--force-limit N] [--config FILE] [--plots] [--out DIR] [--json]
    pcatmd simulate --record all        # the paper's seven Table 4 cases at their PGAs

Defaults: gains from ``pcatmd_control.gain_design.design_phase_gains`` on the specimen (what
``pcatmd design`` produces); accelerometer noise ON with seed 0 and σ = 0.1/3 m/s² (a lab run has
noise, REFERENCE §1); PGA = the Table 4 value for a paper case, else the record unscaled.

Every option is checked before any work (``--out`` included); the gains that ran and where they
came from are printed (stderr) and carried in the JSON (``gains.source``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from pcatmd_control.errors import PcatmdError
from pcatmd_control.multi_specimen import MultiSpecimen
from pcatmd_control.specimen import Specimen, default_config_path, is_paper_specimen, load_specimen

from pcatmd_sim.cli.options import add_allow_limit_violations, check_noise_seed, check_output_dir
from pcatmd_sim.plant.metrics import CRITERIA_DOC, mass_ratio_warning, reference_floor
from pcatmd_sim.plant.run_inputs import (
    GAINS_HELP,
    check_stable,
    gains_note,
    load_input,
    resolve_gains,
    resolve_lqr,
)
from pcatmd_sim.plant.sensor_noise import DEFAULT_NOISE_STD, MAX_NOISE_STD
from pcatmd_sim.plant.table5 import (
    assess,
    format_table,
    record_failures,
    record_json,
    simulate_record,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "simulate", help="offline time-history simulation (uncontrolled / passive / PCA-ATMD / LQR)"
    )
    add_run_options(p)
    p.add_argument("--config", default=None,
                   help="specimen parameter file (default config/paper_specimen.yaml)")
    p.add_argument("--out", default=None,
                   help="plot directory (implies --plots; default out/simulate/<record>/)")
    # Plots only when asked: matplotlib made up two thirds of `--record all` (issue 12).
    plots = p.add_mutually_exclusive_group()
    plots.add_argument("--plots", action="store_true", help="write PNG plots (off unless asked or --out)")
    plots.add_argument("--no-plots", action="store_true", help="no PNG plots, even with --out")
    p.add_argument("--duration", type=float, default=0.0,
                   help="simulate only the first S seconds of each record (s, > 0; 0 = the whole record, "
                        "the default); a shorter run is flagged as not comparable with Table 5, as in "
                        "`pcatmd experiment --duration`")
    p.add_argument("--json", action="store_true", help="print a JSON array (one object per record)")
    p.add_argument("--per-floor", action="store_true",
                   help="every floor and every ATMD in the output (always so for a config with several "
                        "ATMDs, specimen.atmds; pcatmd_sim.cli.simulate_multi)")
    p.set_defaults(func=run)


#: Largest --pga-gal (1e12 gal): far beyond any record, and small enough that every response
#: stays a finite float (1e308 overflowed to inf in the states).
MAX_PGA_GAL = 1e12
#: Largest --duration (s): 1e6 s is 11 days of record; a larger number means "all of it" anyway.
MAX_DURATION_S = 1e6


def add_run_options(p: argparse.ArgumentParser) -> None:
    """The options `simulate` and `experiment` share (record, PGA, gains, noise, force limit)."""
    p.add_argument("--record", default="el_centro",
                   help="record name (see `pcatmd records`) or 'all' for the paper's seven cases")
    p.add_argument("--pga-gal", type=float, default=None,
                   help="scale the record to this PGA (gal); default: Table 4's PGA for a paper case")
    p.add_argument("--gains", default=None, metavar="designed|paper|config|FILE", help=GAINS_HELP)
    noise = p.add_mutually_exclusive_group()
    noise.add_argument("--noise-seed", type=int, default=0,
                       help="accelerometer noise seed, a whole number >= 0 (default 0)")
    noise.add_argument("--no-noise", action="store_true", help="noise-free accelerometer")
    p.add_argument("--noise-std", type=float, default=DEFAULT_NOISE_STD,
                   help=f"accelerometer noise σ (m/s², 0 .. {MAX_NOISE_STD:g}; "
                        f"default {DEFAULT_NOISE_STD:.4f})")
    p.add_argument("--force-limit", type=float, default=None,
                   help="clamp of the PCA-ATMD's command so that |u| and the motor's whole force "
                        "|u + kd·stroke + cd·v_rel| stay within it (N, > 0; default the specimen's "
                        "specimen.atmd.limits.motor_force_n; inf = no clamp)")
    p.add_argument("--no-interlock", action="store_true",
                   help="no stroke interlock, divergence detector or deadline guard (studies; the "
                        "force clamp stays, see --force-limit)")
    add_allow_limit_violations(p)


# --- command ------------------------------------------------------------------------------
def check_run_options(args: argparse.Namespace) -> None:
    """The options `simulate` and `experiment` share: one line naming the bad one."""
    if args.pga_gal is not None and not (math.isfinite(args.pga_gal) and 0 < args.pga_gal <= MAX_PGA_GAL):
        raise PcatmdError(f"--pga-gal: must be a positive number of gal up to {MAX_PGA_GAL:g}, "
                          f"got {args.pga_gal}")
    if not (math.isfinite(args.noise_std) and 0 <= args.noise_std <= MAX_NOISE_STD):
        # The plant node's range too: `experiment` used to start the graph and fail in the node.
        raise PcatmdError(f"--noise-std: must be in [0, {MAX_NOISE_STD:g}] m/s², got {args.noise_std}")
    if args.force_limit is not None and not args.force_limit > 0:
        raise PcatmdError(f"--force-limit: must be > 0 N (inf = no clamp), got {args.force_limit}")
    if not args.no_noise:
        check_noise_seed(args.noise_seed)


def run(args: argparse.Namespace) -> int:
    check_run_options(args)
    if not (math.isfinite(args.duration) and 0 <= args.duration <= MAX_DURATION_S):
        raise PcatmdError(f"--duration: must be a number of seconds in 0..{MAX_DURATION_S:g} (0 = the whole "
                          f"record), got {args.duration}")
    config = Path(args.config or default_config_path())
    specimen = load_specimen(config)
    if isinstance(specimen, MultiSpecimen) or args.per_floor:
        from pcatmd_sim.cli.simulate_multi import run_multi

        return run_multi(args, specimen, config)
    if args.out or args.plots:  # checked before any work, even when no plot will use it
        check_output_dir(args.out or Path("out") / "simulate")
    from pcatmd_sim.plant.offline import blas_threads_for, loop_states

    # Every matrix of this command (gain and LQR design, the closed loops) is small: on one BLAS
    # thread the command takes half the CPU time, the other half being OpenBLAS threads spinning
    # (issue 12; docs/simulate.md). Large buildings keep every thread.
    with blas_threads_for(loop_states(specimen)):
        return _run(args, config, specimen)


def clamp_lines(res: dict) -> list[str]:
    """The interlock's counts of a record's PCA-ATMD run, for the lines under the table."""
    lock = getattr(res.get("pca_atmd"), "interlock", None) or {}
    n = lock.get("clamped_samples") or 0
    if not n:
        return []
    return [f"pca_atmd: {n} samples clamped to keep the motor's whole force within "
            f"{lock.get('force_limit_n'):g} N (interlock)"]


def failed_exit(failures: list[str], allow: bool, stream=None) -> int:
    """Print each failure as one line (stderr) and return the command's exit status:
    :data:`~pcatmd_sim.plant.failures.RUN_FAILED_EXIT` when a run failed, 0 with ``allow``
    (``--allow-limit-violations``) or without failures."""
    from pcatmd_sim.plant.failures import ALLOW_OPTION, RUN_FAILED_EXIT

    stream = stream or sys.stderr
    for line in dict.fromkeys(failures):
        print(f"run failed: {line}", file=stream)
    if not failures:
        return 0
    if allow:
        print(f"  ({ALLOW_OPTION}: exit status 0 all the same)", file=stream)
        return 0
    return RUN_FAILED_EXIT


def record_names(args: argparse.Namespace) -> list[tuple[str, float | None]]:
    """(record key, PGA in gal or None = Table 4's / unscaled) of ``--record`` and ``--pga-gal``;
    ``--record all`` = the paper's seven cases (``--pga-gal`` then scales all of them)."""
    if args.record != "all":
        return [(args.record, args.pga_gal)]
    from pcatmd_sim.ground_motions import PAPER_CASES

    if args.pga_gal is not None:
        return [(c.key, args.pga_gal) for c in PAPER_CASES]
    return [(c.key, c.pga_gal) for c in PAPER_CASES]


def finite_or_null(value: object) -> object:
    """``value`` with every non-finite float (an unset bound: ``inf``) as None, so the JSON output
    stays JSON (``Infinity`` is not)."""
    if isinstance(value, dict):
        return {k: finite_or_null(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_or_null(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def simulate_record_job(job: tuple) -> tuple[dict, dict]:
    """:func:`pcatmd_sim.plant.table5.simulate_record` of one ``(specimen, record, gains, K,
    noise seed, noise std, force limit, interlock on)`` (a job of
    :func:`pcatmd_sim.plant.workers.process_map`)."""
    return simulate_record(*job)


def load_records(args: argparse.Namespace, specimen: Specimen) -> list[tuple[object, float]]:
    """(ground motion as played, whole record's duration in s) per ``--record``: scaled to its PGA
    first, then cut to the first ``--duration`` seconds (at least 2 samples), as `experiment`
    plays it."""
    from dataclasses import replace

    out = []
    for name, pga in record_names(args):
        gm = load_input(specimen, name, pga)
        record_s = gm.accel.size * specimen.dt
        if args.duration:
            played = min(gm.accel.size, max(2, round(args.duration / specimen.dt)))
            gm = replace(gm, accel=gm.accel[:played])
        out.append((gm, record_s))
    return out


def _run(args: argparse.Namespace, config: Path, specimen: Specimen) -> int:
    names = record_names(args)
    # Every input is checked (records found, PGAs valid, gains file read) before any long work.
    loaded = load_records(args, specimen)
    records = [gm for gm, _ in loaded]
    record_s = {id(gm): s for gm, s in loaded}
    gains, gains_src = resolve_gains(specimen, args.gains, config)
    check_stable(specimen, gains)
    K, lqr_src = resolve_lqr(specimen, gains, (str(config.resolve()), config.stat().st_mtime, gains))
    seed = None if args.no_noise else args.noise_seed
    floor = reference_floor(args.noise_std if seed is not None else None)
    log = sys.stderr
    print(f"gains: Ga = {gains.Ga:.4f} N·s/m, ga = {gains.ga:.4f} s ({gains_src}); LQR: {lqr_src}", file=log)
    note = gains_note(specimen, args.gains, config)
    if note:
        print(f"  {note}", file=log)
    print(f"noise: {'off' if seed is None else f'seed {seed}, σ = {args.noise_std:.4f} m/s²'}", file=log)

    rows, objs, assessments = [], [], []
    failures: list[str] = []
    paper = is_paper_specimen(specimen)
    all_plots: list[str] = []
    progress = None
    if len(names) > 1:
        from pcatmd_sim.cli.progress import Progress

        progress = Progress(len(names), "simulate")
    from pcatmd_sim.plant.offline import loop_states
    from pcatmd_sim.plant.workers import default_workers, process_map, simulation_work_s

    # A suite of records on a large building is worth every core (one process each, one BLAS
    # thread each); the paper's seven records on its 16-state model are not (a second process
    # costs more than it saves).
    jobs = [(specimen, gm, gains, K, seed, args.noise_std, args.force_limit, not args.no_interlock)
            for gm in records]
    work = simulation_work_s(sum(gm.accel.size for gm in records), loop_states(specimen), 4)
    workers = default_workers(len(jobs), work)
    if workers > 1:
        print(f"simulate: {len(jobs)} records on {workers} processes", file=log)
    done = process_map(simulate_record_job, jobs, workers,
                       on_result=(lambda k: progress.advance(records[k - 1].name if workers == 1 else ""))
                       if progress else None)
    for gm, (res, metrics) in zip(records, done, strict=True):
        name = gm.name
        failures += record_failures(gm, res, specimen)
        oversized = mass_ratio_warning(specimen.system)
        assessment = assess(metrics, specimen.limits, gm.accel.size * specimen.dt, record_s[id(gm)], floor,
                            clamp_lines(res) + ([oversized] if oversized else []))
        plots: list[str] = []
        if (args.plots or args.out) and not args.no_plots:
            from pcatmd_sim.plots.simulation import plot_responses

            out = Path(args.out) / name if args.out and len(names) > 1 else Path(
                args.out or Path("out") / "simulate" / name)
            title = f"{name} at {gm.pga_gal:.1f} gal" + (
                f" (substitute for {gm.substitute_for})" if gm.substitute_for else "")
            plots = [str(p) for p in plot_responses(res, out, title)]
        rows.append((gm, metrics))
        assessments.append(assessment)
        objs.append(record_json(gm, metrics, {
            "gains": {"Ga": gains.Ga, "ga": gains.ga, "source": gains_src},
            "lqr_design": lqr_src,
            "noise": {"seed": seed, "std": args.noise_std if seed is not None else 0.0},
            "criteria_definitions": CRITERIA_DOC,
            "plots": plots,
            "interlock": finite_or_null(res["pca_atmd"].interlock) if "pca_atmd" in res else None,
            "end_stop": finite_or_null(res["pca_atmd"].end_stop) if "pca_atmd" in res else None,
            "failures": record_failures(gm, res, specimen),
        }, assessment, paper))
        all_plots += plots
    if progress:
        progress.__exit__()
    if args.json:
        print(json.dumps(objs, indent=2))
    else:
        print(format_table(rows, assessments, paper=paper))
        if all_plots:
            print("\nplots written:")
            print("\n".join(f"  {p}" for p in all_plots))
    return failed_exit(failures, args.allow_limit_violations)
