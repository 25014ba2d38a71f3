"""``pcatmd simulate`` -- offline time histories of the four cases under a record, in the layout
of the paper's Table 5, with PNG plots and an optional JSON array.

    pcatmd simulate --record el_centro --pga-gal 65 [--gains FILE|paper] [--noise-seed N | --no-noise]
                    [--noise-std X] [--force-limit N] [--config FILE] [--plots] [--out DIR] [--json]
    pcatmd simulate --record all        # the paper's seven Table 4 cases at their PGAs

Defaults: gains from ``pcatmd_control.design.gain_design.design_phase_gains`` on the specimen (what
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
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from pcatmd_control.config.specimen import Specimen, default_config_path, is_paper_specimen, load_specimen
from pcatmd_control.errors import PcatmdError

from pcatmd_sim.cli.options import add_allow_limit_violations, check_noise_seed, check_output_dir
from pcatmd_sim.plant.failures import failed_exit
from pcatmd_sim.plant.metrics import (
    CRITERIA_DOC,
    mass_ratio_warning,
    reference_floor,
)
from pcatmd_sim.plant.offline import CASES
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
    FORCE_DOC,
    assess,
    format_per_floor_table,
    format_table,
    record_failures,
    record_json,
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
    # Plots only when asked: matplotlib made up two thirds of `--record all`.
    plots = p.add_mutually_exclusive_group()
    plots.add_argument("--plots", action="store_true", help="write PNG plots (off unless asked or --out)")
    plots.add_argument("--no-plots", action="store_true", help="no PNG plots, even with --out")
    p.add_argument("--duration", type=float, default=0.0,
                   help="simulate only the first S seconds of each record (s, > 0; 0 = the whole record, "
                        "the default); a shorter run is flagged as not comparable with Table 5, as in "
                        "`pcatmd experiment --duration`")
    p.add_argument("--json", action="store_true", help="print a JSON array (one object per record)")
    add_offline_options(p)
    p.add_argument("--per-floor", action="store_true",
                   help="every floor and every ATMD in the output (always so for a config with several "
                        "ATMDs, specimen.atmds)")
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


def add_offline_options(p: argparse.ArgumentParser) -> None:
    """What only the offline plant does: a failed unit, the modal view, saturation on request (the
    ROS plant's motors always saturate at their limits, :mod:`pcatmd_sim.plant.shaking_table`)."""
    p.add_argument("--fail-unit", default=None, metavar="NAME",
                   help="ATMD NAME's controller has failed: its u = 0 (the passive TMD its interlock trips "
                        "to, the motor keeping the virtual spring and damper), the others as designed; "
                        "the table then shows the cost (pcatmd_sim.plant.atmd_units)")
    p.add_argument("--locked", action="store_true",
                   help="with --fail-unit: the failed unit's slider is locked to its floor instead (md rides "
                        "on the floor), the building then has the other units only")
    p.add_argument("--modal", action="store_true",
                   help="with several ATMDs: the RMS of each of the first 3 modes' coordinates, controlled / "
                        "uncontrolled (spillover into a mode no unit is tuned to)")
    p.add_argument("--saturate", action="store_true",
                   help="the motors saturate: in every controlled case the plant clips each motor's whole "
                        "force u + kd·stroke + cd·v_rel at that ATMD's motor_force_n (specimen.atmd.limits "
                        "or specimen.atmds.<name>.limits); u cmd stays the command, motor is what was "
                        "applied. Default: the plant is linear and a run beyond a limit is marked ! "
                        "(exit 4)")


def mass_ratio_text(specimen: Specimen) -> str:
    """Every ATMD's mass ratio on the paper's definition (Table 2's 3.54 %: md over the modal mass
    of its target mode normalised to 1 at its floor,
    :func:`pcatmd_control.design.placement.paper_mass_ratio`)."""
    from pcatmd_control.design.placement import paper_mass_ratio

    b = specimen.system.building
    parts = [f"{e.name} {100 * paper_mass_ratio(b, e.atmd.floor, e.atmd.slider_mass, e.target_mode):.2f} % "
             f"(mode {e.target_mode})" for e in specimen.entries]
    return ("mass ratio (the paper's definition: md over the modal mass of its mode, shape 1 at its floor): "
            + ", ".join(parts))


def saturation_limits(args: argparse.Namespace, specimen: Specimen) -> tuple[float, ...] | None:
    """Each ATMD's motor force limit (N) with ``--saturate``, None without; one line naming the key
    when an ATMD has no motor force limit to saturate at."""
    if not getattr(args, "saturate", False):
        return None
    out = []
    for name, lim in zip(specimen.names, specimen.atmd_limits, strict=True):
        if lim.motor_force_n is None:
            key = (f"specimen.atmds.{name}.limits.motor_force_n" if specimen.list_form
                   else "specimen.atmd.limits.motor_force_n")
            raise PcatmdError(f"--saturate: the config gives no motor force limit to saturate at ({key})")
        out.append(float(lim.motor_force_n))
    return tuple(out)


def saturation_lines(res: dict[str, Any], names: tuple[str, ...],
                     limits: tuple[float, ...] | None) -> list[str]:
    """What ``--saturate`` did to each controlled case: samples at which the plant applied less
    than the command (per ATMD), and the labels of the two forces."""
    if limits is None:
        return []
    lines = []
    for case, r in res.items():
        applied = getattr(r, "applied_force", None)
        if applied is None:
            continue
        cmd = np.asarray(r.force, dtype=float).reshape(len(r.t), -1)
        app = np.asarray(applied, dtype=float).reshape(len(r.t), -1)
        counts = [int(np.sum(np.abs(app[:, i] - cmd[:, i]) > 1e-9 * max(1.0, limits[i])))
                  for i in range(cmd.shape[1])]
        if any(counts):
            shown = ", ".join(f"{n}: {c}" for n, c in zip(names, counts, strict=True))
            lines.append(f"{case}: motor saturated (--saturate) in {shown} samples: u cmd = commanded, "
                         "motor = applied whole force, clipped at the motor's limit")
    return lines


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
    saturation_limits(args, specimen)  # before any work: a --saturate with nothing to saturate at
    if args.locked and args.fail_unit is None:
        raise PcatmdError("--locked: goes with --fail-unit NAME (the unit whose slider is locked)")
    if args.fail_unit is not None:
        from pcatmd_sim.plant.atmd_units import failed_gains

        failed_gains(specimen.atmd_gains or (None,) * specimen.n_atmds, specimen.names, args.fail_unit)
        if args.locked and specimen.n_atmds < 2:
            raise PcatmdError(f"--locked: {args.fail_unit!r} is the only ATMD; locked, it is the "
                              "uncontrolled case")
    if specimen.list_form or args.per_floor or args.fail_unit or args.modal:
        return run_per_floor(args, specimen, config)
    if args.out or args.plots:  # checked before any work, even when no plot will use it
        check_output_dir(args.out or Path("out") / "simulate")
    from pcatmd_sim.plant.offline import blas_threads_for, loop_states

    # Every matrix of this command (gain and LQR design, the closed loops) is small: on one BLAS
    # thread the command takes half the CPU time, the other half being OpenBLAS threads spinning
    # (docs/simulate.md). Large buildings keep every thread.
    with blas_threads_for(loop_states(specimen)):
        return _run(args, config, specimen)


def clamp_lines(res: dict) -> list[str]:
    """The interlock's counts of a record's PCA-ATMD run, for the lines under the table."""
    locks = getattr(res.get("pca_atmd"), "interlock", None) or ({},)
    lock = locks[0]
    n = lock.get("clamped_samples") or 0
    if not n:
        return []
    return [f"pca_atmd: {n} samples clamped to keep the motor's whole force within "
            f"{lock.get('force_limit_n'):g} N (interlock)"]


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


def simulate_records(args: argparse.Namespace, specimen: Specimen, records: list, gains: Any, K: Any,
                     seed: int | None, progress: Any = None) -> list[tuple[dict, dict]]:
    """:func:`pcatmd_sim.plant.per_floor.simulate_records` with the command's options (both views
    of ``simulate``)."""
    from pcatmd_sim.plant.per_floor import simulate_records as run_records

    return run_records(specimen, records, gains, K, seed, args.noise_std, args.force_limit,
                       not args.no_interlock, saturation_limits(args, specimen), progress)


def load_records(args: argparse.Namespace, specimen: Specimen) -> list[tuple[object, float]]:
    """(ground motion as played, whole record's duration in s) per ``--record``: scaled to its PGA
    first, then cut to the first ``--duration`` seconds (at least 2 samples), as `experiment`
    plays it."""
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
    all_gains, gains_src = resolve_gains(specimen, args.gains, config)
    check_stable(specimen, all_gains)
    K, lqr_src = resolve_lqr(specimen, all_gains)
    (gains,) = all_gains
    seed = None if args.no_noise else args.noise_seed
    floor = reference_floor(args.noise_std if seed is not None else None)
    log = sys.stderr
    print(f"gains: Ga = {gains.Ga:.4f} N·s/m, ga = {gains.ga:.4f} s ({gains_src}); LQR: {lqr_src}", file=log)
    note = gains_note(specimen, args.gains, config)
    if note:
        print(f"  {note}", file=log)
    print(f"noise: {'off' if seed is None else f'seed {seed}, σ = {args.noise_std:.4f} m/s²'}", file=log)
    print(mass_ratio_text(specimen), file=log)

    rows, objs, assessments = [], [], []
    failures: list[str] = []
    paper = is_paper_specimen(specimen)
    all_plots: list[str] = []
    progress = None
    if len(names) > 1:
        from pcatmd_sim.progress import Progress

        progress = Progress(len(names), "simulate")
    saturate = saturation_limits(args, specimen)
    done = simulate_records(args, specimen, records, gains, K, seed, progress)
    for gm, (res, metrics) in zip(records, done, strict=True):
        name = gm.name
        failures += record_failures(gm, res, specimen)
        oversized = mass_ratio_warning(specimen.system)
        assessment = assess(metrics, specimen.limits, gm.accel.size * specimen.dt, record_s[id(gm)], floor,
                            clamp_lines(res) + saturation_lines(res, specimen.names, saturate)
                            + ([oversized] if oversized else []))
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
            # One ATMD (the Table 5 view): its interlock's status.
            "interlock": finite_or_null(res["pca_atmd"].interlock[0])
            if "pca_atmd" in res and res["pca_atmd"].interlock else None,
            "end_stop": finite_or_null(res["pca_atmd"].end_stop) if "pca_atmd" in res else None,
            "failures": record_failures(gm, res, specimen),
            "saturation": None if saturate is None else {
                "motor_force_limit_N": list(saturate),
                "force_definitions": "peak_command_force_N: what the controller commanded; "
                                     "peak_motor_force_N: the whole force the plant applied (clipped)"},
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


def run_per_floor(args: argparse.Namespace, specimen: Specimen, config: Path) -> int:
    """``simulate`` with every floor and every ATMD in the output (a list-form config, or
    ``--per-floor``): the same runs and metrics as the Table 5 view
    (:func:`pcatmd_sim.plant.table5.simulate_record`), shown per floor and per ATMD
    (:meth:`~pcatmd_sim.plant.metrics.CaseMetrics.per_floor`); on one BLAS thread (tens of
    states: :mod:`pcatmd_control.model.blas`)."""
    from pcatmd_control.model.blas import one_blas_thread

    with one_blas_thread():
        return _run_per_floor(args, specimen, config)


def _run_per_floor(args: argparse.Namespace, specimen: Specimen, config: Path) -> int:
    from pcatmd_sim.cli.options import check_output_dir

    if args.out or getattr(args, "plots", False):  # before any work, as the one-ATMD command
        check_output_dir(args.out or Path("out") / "simulate")
    ms = specimen
    loaded = load_records(args, ms)
    records = [gm for gm, _ in loaded]
    for gm, record_s in loaded:
        if gm.accel.size * ms.dt < record_s:
            print(f"pcatmd simulate: warning: {gm.name}: played {gm.accel.size * ms.dt:.3f} s of "
                  f"{record_s:.3f} s (--duration): not comparable with Table 5", file=sys.stderr)
    gains, gains_src = resolve_gains(ms, args.gains, config)
    if getattr(args, "fail_unit", None):
        from pcatmd_sim.plant.atmd_units import failed_gains, with_unit_locked

        if args.locked:
            ms, gains = with_unit_locked(ms, gains, args.fail_unit)
            gains_src += f"; {args.fail_unit} failed: its slider locked to its floor (--fail-unit --locked)"
        else:
            gains = failed_gains(gains, ms.names, args.fail_unit)
            gains_src += f"; {args.fail_unit} failed: its u = 0 (--fail-unit)"
    check_stable(ms, gains)
    K, lqr_src = resolve_lqr(ms, gains)
    seed = None if args.no_noise else args.noise_seed
    log = sys.stderr
    shown = ", ".join(f"{n}: Ga = {g.Ga:.6g} N·s/m, ga = {g.ga:.4f} s" for n, g in zip(ms.names, gains,
                                                                                         strict=True))
    print(f"gains ({gains_src}): {shown}; LQR: {lqr_src}", file=log)
    noise_txt = "off" if seed is None else f"seed {seed} (+i for ATMD i), σ = {args.noise_std:.4f} m/s²"
    print(f"noise: {noise_txt}", file=log)
    print(mass_ratio_text(ms), file=log)
    want_plots = (getattr(args, "plots", False) or bool(args.out)) and not getattr(args, "no_plots", False)
    objs: list[dict[str, Any]] = []
    all_plots: list[str] = []
    progress = None
    if len(records) > 1:
        from pcatmd_sim.progress import Progress

        progress = Progress(len(records), "simulate")
    from pcatmd_sim.plant.failures import end_stop_impacts, interlock_trips, run_failures

    per_atmd = ms.atmd_limits
    saturate = saturation_limits(args, ms)
    failures: list[str] = []
    # The same runs as the Table 5 view (each ATMD its own interlock with its own limits, what its
    # phase_controller_node runs; the motor force from what the plant applied).
    results = simulate_records(args, ms, records, gains, K, seed, progress)
    for gm, (res, case_metrics) in zip(records, results, strict=True):
        for case, r in res.items():
            if case in ("passive", "pca_atmd"):  # the LQR case is a reference no node runs
                failures += run_failures(f"{gm.name} {case}", r.t, r.stroke, r.motor_force, per_atmd,
                                         interlock_trips(r.interlock or None, ms.names),
                                         end_stop_impacts(r.end_stop, r.dt, ms.names), ms.names,
                                         signals=(r.roof_abs_accel,), rel_velocity=r.rel_velocity)
        metrics = {c: m.per_floor() for c, m in case_metrics.items()}
        # A saturated run: peak_force_N stays the command, the applied u beside it.
        for c, r in res.items():
            if metrics.get(c) and r.applied_force is not None:
                for i, a in enumerate(metrics[c]["atmds"]):
                    a["peak_applied_force_N"] = float(np.max(np.abs(r.applied_force[:, i])))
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
        obj["limit_violations"], obj["warnings"] = atmd_limit_check(ms, obj)
        obj["warnings"] += saturation_lines(res, ms.names, saturate)
        obj["saturation"] = None if saturate is None else {"motor_force_limit_N": list(saturate)}
        if getattr(args, "modal", False):
            from pcatmd_sim.plant.atmd_units import modal_rms_ratio

            unc = res["uncontrolled"]
            obj["modal_rms_ratio"] = {c: modal_rms_ratio(r, unc, ms.system.building)
                                      for c, r in res.items() if c != "uncontrolled"}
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
        print(format_per_floor_table(objs, CASES))
        for obj in objs:
            for c, ratios in (obj.get("modal_rms_ratio") or {}).items():
                shown = ", ".join(f"mode {k + 1} {v:.3f}" for k, v in enumerate(ratios))
                print(f"  modal RMS / uncontrolled ({obj['record']}, {c}): {shown}")
            for w in obj["warnings"]:
                print(f"  warning ({obj['record']}): {w}")
        if all_plots:
            print("\nplots written:")
            print("\n".join(f"  {p}" for p in all_plots))
    return failed_exit(failures, args.allow_limit_violations)


def atmd_limit_check(ms: Specimen, obj: dict[str, Any]) -> tuple[list[dict[str, Any]], list[str]]:
    """(violations, warning lines) of every ATMD of one record's object against its own limits
    (:func:`pcatmd_sim.plant.table5.per_atmd_limit_check`)."""
    from pcatmd_sim.plant.table5 import per_atmd_limit_check

    return per_atmd_limit_check(obj, ms.atmd_limits, ms.list_form)


def _applied(r: Any) -> np.ndarray:
    """The force the plant applied per ATMD (N): the saturated one when the run saturated
    (``applied_force``), else the command itself."""
    return r.force if r.applied_force is None else r.applied_force


def _plot_record(args: argparse.Namespace, ms: Specimen, gm: Any, res: dict[str, Any],
                 n_records: int) -> list[Path]:
    """The per-floor plots (:func:`pcatmd_sim.plots.simulation.plot_per_floor`) of one record,
    where the Table 5 view puts its plots (``--out DIR``: DIR, or DIR/<record> for several records; default
    out/simulate/<record>)."""
    from pcatmd_sim.plots.simulation import plot_per_floor

    out = Path(args.out) / gm.name if args.out and n_records > 1 else Path(
        args.out or Path("out") / "simulate" / gm.name)
    title = f"{ms.n_atmds} ATMD(s), {gm.name} at {gm.pga_gal:.1f} gal" + (
        f" (substitute for {gm.substitute_for})" if gm.substitute_for else "")
    return plot_per_floor(res, ms.names, out, title, ms.system.atmds, "force", "the simulator")

