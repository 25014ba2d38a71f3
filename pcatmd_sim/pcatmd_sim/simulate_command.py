"""``pcatmd simulate`` -- offline time histories of the four cases under a record, in the layout
of the paper's Table 5, with PNG plots and an optional JSON array.

    pcatmd simulate --record el_centro --pga-gal 65 [--gains FILE|paper] [--noise-seed N | --no-noise]
                    [--noise-std X] [--force-limit N] [--config FILE] [--out DIR] [--no-plots] [--json]
    pcatmd simulate --record all        # the paper's seven Table 4 cases at their PGAs

Defaults: gains from ``pcatmd_control.gain_design.design_phase_gains`` on the specimen (what
``pcatmd design`` produces); accelerometer noise ON with seed 0 and σ = 0.1/3 m/s² (a lab run has
noise, REFERENCE §1); PGA = the Table 4 value for a paper case, else the record unscaled.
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
from pcatmd_control.specimen import Specimen, default_config_path, load_gains, load_specimen

from .metrics import CRITERIA_DOC, CaseMetrics, building_weight, record_metrics
from .offline import CASES, closed_loop, simulate_all
from .paper_results import TABLE5_AVERAGE_RL1_PCT, TABLE5_AVERAGE_RL2_PCT, paper_row
from .sensor_noise import DEFAULT_NOISE_STD, accelerometer_noise

CASE_KEYS = ("peak_abs_accel", "rms_abs_accel", "RL1_pct", "RL2_pct", "peak_stroke_m", "peak_force_N",
             "peak_drift_m")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "simulate", help="offline time-history simulation (uncontrolled / passive / PCA-ATMD / LQR)"
    )
    add_run_options(p)
    p.add_argument("--config", default=None,
                   help="specimen parameter file (default config/paper_specimen.yaml)")
    p.add_argument("--out", default=None, help="plot directory (default out/simulate/<record>/)")
    p.add_argument("--no-plots", action="store_true", help="do not write PNG plots")
    p.add_argument("--json", action="store_true", help="print a JSON array (one object per record)")
    p.set_defaults(func=run)


def add_run_options(p: argparse.ArgumentParser) -> None:
    """The options `simulate` and `experiment` share (record, PGA, gains, noise, force limit)."""
    p.add_argument("--record", default="el_centro",
                   help="record name (see `pcatmd records`) or 'all' for the paper's seven cases")
    p.add_argument("--pga-gal", type=float, default=None,
                   help="scale the record to this PGA (gal); default: Table 4's PGA for a paper case")
    p.add_argument("--gains", default=None,
                   help="'paper' (Ga 420.7233, ga 0.9026) or a parameter file with gains: {Ga, ga}; "
                        "default: designed for the specimen")
    noise = p.add_mutually_exclusive_group()
    noise.add_argument("--noise-seed", type=int, default=0, help="accelerometer noise seed (default 0)")
    noise.add_argument("--no-noise", action="store_true", help="noise-free accelerometer")
    p.add_argument("--noise-std", type=float, default=DEFAULT_NOISE_STD,
                   help=f"accelerometer noise σ (m/s², default {DEFAULT_NOISE_STD:.4f})")
    p.add_argument("--force-limit", type=float, default=math.inf, help="PCA-ATMD force limit |u| (N)")


# --- inputs -------------------------------------------------------------------------------
def resolve_gains(specimen: Specimen, spec: str | None) -> tuple[PhaseGains, str]:
    """(gains, where they came from)."""
    if spec is None:
        from pcatmd_control.gain_design import design_phase_gains

        return design_phase_gains(specimen).gains, "designed (pcatmd_control.gain_design)"
    if spec == "paper":
        return PAPER_GAINS, "paper (Sec. 4.5)"
    path = Path(spec)
    if not path.is_file():
        raise PcatmdError(f"--gains: no such gains file: {spec}")
    return load_gains(path), f"file {spec}"


_LQR_CACHE: dict[tuple, tuple[np.ndarray, str]] = {}


def resolve_lqr(specimen: Specimen, gains: PhaseGains, key: tuple | None = None) -> tuple[np.ndarray, str]:
    """K of the LQR baseline (u = -K z_s): ``pcatmd_control.lqr.matched_lqr`` when present,
    otherwise a plain discrete LQR with Sec. 4.5's Q (structure) and R (stand-in).

    The matched design takes seconds (a bisection on H2 norms), so it is kept per ``key``
    (config file, its mtime, the gains) for repeated runs in one process."""
    if key is not None and key in _LQR_CACHE:
        return _LQR_CACHE[key]
    out = _resolve_lqr(specimen, gains)
    if key is not None:
        _LQR_CACHE[key] = out
    return out


def _resolve_lqr(specimen: Specimen, gains: PhaseGains) -> tuple[np.ndarray, str]:
    try:
        from pcatmd_control.lqr import matched_lqr

        design = matched_lqr(specimen, gains)
    except ModuleNotFoundError as err:  # the LQR module (or one it needs) is not in this build
        return _plain_lqr(specimen), f"plain DLQR, Sec. 4.5 Q and R ({err.name} not available)"
    return np.atleast_2d(design.K), (
        f"matched_lqr (H2 of roof accel. matched to the PCA-ATMD, q_scale {design.q_scale:.3g})"
    )


def _plain_lqr(specimen: Specimen) -> np.ndarray:
    from pcatmd_control.gain_design import structure_weight_matrix
    from scipy.linalg import solve_discrete_are

    model = specimen.complete_model()
    ns = model.structure.n_states
    d = model.structure.discrete
    Q = structure_weight_matrix(specimen, model)[:ns, :ns]
    R = np.array([[specimen.design.control_weight_R]])
    P = solve_discrete_are(d.Ad, d.Bd, Q, R)
    return np.linalg.solve(R + d.Bd.T @ P @ d.Bd, d.Bd.T @ P @ d.Ad)


def _check_stable(specimen: Specimen, gains: PhaseGains) -> None:
    A = closed_loop(specimen, "pca_atmd", gains).A
    rho = float(np.max(np.abs(np.linalg.eigvals(A))))
    if not rho < 1.0:
        raise UnstableError(
            f"gains: Ga={gains.Ga:g}, ga={gains.ga:g} make the sampled-data loop unstable "
            f"(spectral radius {rho:.6f} >= 1)"
        )


# --- one record ---------------------------------------------------------------------------
def load_input(specimen: Specimen, name: str, pga_gal: float | None) -> Any:
    """The record at the controller's Δt, scaled to ``pga_gal`` (default: Table 4's PGA for a
    paper case, else unscaled)."""
    from .ground_motions import PAPER_CASES, load_record

    if pga_gal is None:
        pga_gal = next((c.pga_gal for c in PAPER_CASES if c.key == name), None)
    return load_record(name, pga_gal=pga_gal, dt=specimen.dt)


def simulate_record(
    specimen: Specimen,
    gm: Any,
    gains: PhaseGains,
    lqr_gain: np.ndarray,
    noise_seed: int | None,
    noise_std: float,
    force_limit: float = math.inf,
) -> tuple[dict, dict[str, CaseMetrics]]:
    """(responses by case, metrics by case) for one loaded record."""
    noise = accelerometer_noise(gm.accel.size, noise_std, noise_seed)
    res = simulate_all(specimen, gm, gains, lqr_gain, noise, force_limit)
    return res, record_metrics(res, building_weight(specimen))


def record_json(gm: Any, metrics: dict[str, CaseMetrics], extra: dict) -> dict:
    """The JSON object of one record (SI units)."""
    obj: dict[str, Any] = {
        "record": gm.name,
        "pga_gal": float(gm.pga_gal),
        "substitute_for": gm.substitute_for,
    }
    for case in CASES:
        m = metrics.get(case)
        if m is None:
            obj[case] = None
            continue
        obj[case] = {k: float(getattr(m, k)) for k in CASE_KEYS}
        obj[case]["criteria"] = {k: float(v) for k, v in m.criteria.items()}
    row = paper_row(gm.name)
    obj["paper_table5"] = None if row is None else {
        "uncontrolled_peak_abs_accel": row.uncontrolled_peak, "pca_atmd_peak_abs_accel": row.pca_peak,
        "peak_stroke_m": row.stroke_cm / 100.0, "RL1_pct": row.RL1_pct, "RL2_pct": row.RL2_pct,
    }
    obj.update(extra)
    return obj


# --- table --------------------------------------------------------------------------------
def _fmt(x: float | None, spec: str) -> str:
    return "—" if x is None else format(x, spec)


def format_table(rows: list[tuple[Any, dict[str, CaseMetrics]]]) -> str:
    """Table 5's layout (ours beside the paper's), then the passive and LQR baselines."""
    lines = [
        "Roof absolute acceleration: ours (offline simulation) | paper Table 5 (experiment)",
        f"{'record':<13}{'PGA':>6} | {'w/o ctrl':>8} {'PCA peak':>8} {'stroke':>7} {'RL1':>6} {'RL2':>6} |"
        f" {'w/o ctrl':>8} {'PCA peak':>8} {'stroke':>7} {'RL1':>6} {'RL2':>6}",
        f"{'':<13}{'gal':>6} | {'m/s²':>8} {'m/s²':>8} {'cm':>7} {'%':>6} {'%':>6} |"
        f" {'m/s²':>8} {'m/s²':>8} {'cm':>7} {'%':>6} {'%':>6}",
    ]
    rl1s, rl2s, notes = [], [], []
    for gm, m in rows:
        unc, pca = m["uncontrolled"], m["pca_atmd"]
        p = paper_row(gm.name)
        mark = "*" if gm.substitute_for else ""
        if gm.substitute_for:
            notes.append(f"  * {gm.name}: substitute for {gm.substitute_for}")
        rl1s.append(pca.RL1_pct)
        rl2s.append(pca.RL2_pct)
        lines.append(
            f"{gm.name + mark:<13}{gm.pga_gal:>6.1f} | {unc.peak_abs_accel:>8.3f} {pca.peak_abs_accel:>8.3f} "
            f"{pca.peak_stroke_m * 100:>7.2f} {pca.RL1_pct:>6.1f} {pca.RL2_pct:>6.1f} |"
            f" {_fmt(p and p.uncontrolled_peak, '>8.3f')} {_fmt(p and p.pca_peak, '>8.3f')}"
            f" {_fmt(p and p.stroke_cm, '>7.2f')} {_fmt(p and p.RL1_pct, '>6.1f')}"
            f" {_fmt(p and p.RL2_pct, '>6.1f')}"
        )
    if len(rows) > 1:
        lines.append(
            f"{'average':<13}{'':>6} | {'':>8} {'':>8} {'':>7} {np.mean(rl1s):>6.1f} {np.mean(rl2s):>6.1f} |"
            f" {'':>8} {'':>8} {'':>7} {TABLE5_AVERAGE_RL1_PCT:>6.1f} {TABLE5_AVERAGE_RL2_PCT:>6.1f}"
        )
    lines.append("")
    lines.append("Baselines and the PCA-ATMD's force/drift (ours; RL against the same uncontrolled run)")
    lines.append(
        f"{'record':<13}{'case':<13}{'peak':>7} {'rms':>7} {'RL1':>6} {'RL2':>6} {'stroke':>7} "
        f"{'force':>7} {'drift':>7} {'J1':>5} {'J2':>5} {'J4':>6}"
    )
    lines.append(
        f"{'':<13}{'':<13}{'m/s²':>7} {'m/s²':>7} {'%':>6} {'%':>6} {'cm':>7} {'N':>7} {'mm':>7}"
    )
    for gm, m in rows:
        for case in ("uncontrolled", "passive", "pca_atmd", "lqr"):
            if case not in m:
                continue
            c = m[case]
            lines.append(
                f"{gm.name:<13}{case:<13}{c.peak_abs_accel:>7.3f} {c.rms_abs_accel:>7.3f} {c.RL1_pct:>6.1f} "
                f"{c.RL2_pct:>6.1f} {c.peak_stroke_m * 100:>7.2f} {c.peak_force_N:>7.1f} "
                f"{c.peak_drift_m * 1000:>7.2f} {c.criteria['J1']:>5.2f} {c.criteria['J2']:>5.2f} "
                f"{c.criteria['J4']:>6.3f}"
            )
    return "\n".join(lines + (["", *notes] if notes else []))


# --- command ------------------------------------------------------------------------------
def check_run_options(args: argparse.Namespace) -> None:
    """The options `simulate` and `experiment` share: one line naming the bad one."""
    if args.pga_gal is not None and not (math.isfinite(args.pga_gal) and args.pga_gal > 0):
        raise PcatmdError(f"--pga-gal: must be a positive number of gal, got {args.pga_gal}")
    if not (math.isfinite(args.noise_std) and args.noise_std >= 0):
        raise PcatmdError(f"--noise-std: must be >= 0 m/s², got {args.noise_std}")
    if not args.force_limit > 0:
        raise PcatmdError(f"--force-limit: must be > 0 N, got {args.force_limit}")


def run(args: argparse.Namespace) -> int:
    check_run_options(args)
    config = Path(args.config or default_config_path())
    specimen = load_specimen(config)
    if args.record == "all":
        from .ground_motions import PAPER_CASES

        names: list[tuple[str, float | None]] = [(c.key, c.pga_gal) for c in PAPER_CASES]
        if args.pga_gal is not None:
            names = [(k, args.pga_gal) for k, _ in names]
    else:
        names = [(args.record, args.pga_gal)]
    # Every input is checked (records found, PGAs valid, gains file read) before any long work.
    records = [load_input(specimen, name, pga) for name, pga in names]
    gains, gains_src = resolve_gains(specimen, args.gains)
    _check_stable(specimen, gains)
    K, lqr_src = resolve_lqr(specimen, gains, (str(config.resolve()), config.stat().st_mtime, gains))
    seed = None if args.no_noise else args.noise_seed
    log = sys.stderr
    print(f"gains: Ga = {gains.Ga:.4f} N·s/m, ga = {gains.ga:.4f} s ({gains_src}); LQR: {lqr_src}", file=log)
    print(f"noise: {'off' if seed is None else f'seed {seed}, σ = {args.noise_std:.4f} m/s²'}", file=log)

    rows, objs = [], []
    all_plots: list[str] = []
    progress = None
    if len(names) > 1:
        from .progress import Progress

        progress = Progress(len(names), "simulate")
    for gm in records:
        name = gm.name
        res, metrics = simulate_record(specimen, gm, gains, K, seed, args.noise_std, args.force_limit)
        plots: list[str] = []
        if not args.no_plots:
            from .sim_plots import plot_responses

            out = Path(args.out) / name if args.out and len(names) > 1 else Path(
                args.out or Path("out") / "simulate" / name)
            title = f"{name} at {gm.pga_gal:.1f} gal" + (
                f" (substitute for {gm.substitute_for})" if gm.substitute_for else "")
            plots = [str(p) for p in plot_responses(res, out, title)]
        rows.append((gm, metrics))
        objs.append(record_json(gm, metrics, {
            "gains": {"Ga": gains.Ga, "ga": gains.ga, "source": gains_src},
            "lqr_design": lqr_src,
            "noise": {"seed": seed, "std": args.noise_std if seed is not None else 0.0},
            "criteria_definitions": CRITERIA_DOC,
            "plots": plots,
        }))
        all_plots += plots
        if progress:
            progress.advance(name)
    if progress:
        progress.__exit__()
    if args.json:
        print(json.dumps(objs, indent=2))
    else:
        print(format_table(rows))
        if all_plots:
            print("\nplots written:")
            print("\n".join(f"  {p}" for p in all_plots))
    return 0
