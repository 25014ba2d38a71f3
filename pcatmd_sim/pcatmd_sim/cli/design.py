"""``pcatmd design``: design the PCA-ATMD gains for a specimen and report on them.

By default the gains are *robust*: J minimised subject to the margins of the config's
``design.robustness`` (Ga stable when scaled over [0, k_Ga], ga over [0, k_ga], every model of
the error set stable); ``--nominal`` gives the unconstrained optimum. Writes
``DIR/gains.yaml`` (a ROS 2 ``--params-file``), ``DIR/report.txt`` and PNG plots (FRFs, ATMD
phase, stability sweeps, the 2-D stability map, filter Bode). ``--json`` prints one JSON object.
``--check-robustness N`` adds a Monte Carlo check over N drawn models (their simulations:
:mod:`pcatmd_sim.plant.robustness_check`, imported only then).

A config that lists its ATMDs (``specimen.atmds``, any number) takes the same command: every
ATMD's ``(Ga, ga)`` at once with the decentralised structure
(:func:`pcatmd_control.design.decentralised_design.design_decentralised_gains`; each ATMD's filter
is the config's, or designed by the loader for its target mode), robust by default, ``--nominal``
the unconstrained optimum, the response limits of ``design.response_limits`` constraints of both;
then the centralised H2-matched LQR baseline, each ATMD's stable ranges, ``--check-robustness N``
(stable fractions and roof/worst-floor RL1/RL2 on El Centro at 65 gal), ``DIR/gains.yaml``
(``gains: {<name>: {Ga, ga}}``, read by ``simulate --gains`` and the list-form loader),
``DIR/report.txt`` and the plots with one panel or line per ATMD. The steps every specimen shares
(arguments, ``--out``, the stability margin, BLAS threads, progress, plots, report and JSON
output) are this module's one path; the design and its report are the paper's one-ATMD phase
design (Sec. 4.5, with the paper's gains beside it) or the decentralised one.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from pcatmd_control.config.output_dir import check_output_dir, prepare_output_dir
from pcatmd_control.config.specimen import (
    Specimen,
    atmd_gains_parameter_file_text,
    default_config_path,
    gains_parameter_file_text,
    is_paper_specimen,
    load_specimen,
)
from pcatmd_control.design.decentralised_design import (
    DecentralisedDesign,
    centralised_lqr,
    design_decentralised_gains,
    robustness_report,
)
from pcatmd_control.design.gain_design import NEUTRAL_GAINS, PhaseDesign, design_phase_gains
from pcatmd_control.design.lqr import matched_lqr
from pcatmd_control.design.output_feedback import Margin
from pcatmd_control.design.progress import report as report_progress
from pcatmd_control.design.progress import stage
from pcatmd_control.design.robustness import (
    check_models,
    draw_models,
    error_set_description,
    gains_robustness,
    stability_fractions,
)
from pcatmd_control.design.stability import (
    MAX_PCT,
    StabilityMap,
    plot_resolution,
    stability_map,
    stable_ranges,
)
from pcatmd_control.errors import ConfigError
from pcatmd_control.law.command_delay import delay_margin_lines, delay_margin_section
from pcatmd_control.model.blas import one_blas_thread
from pcatmd_control.model.complete_model import PAPER_GAINS, PhaseGains
from pcatmd_control.model.frequency_response import (
    CASE_LABELS,
    LoopCase,
    all_cases,
    atmd_phase_deg,
    h2_norm,
    lqr_case,
    passive_case,
    pca_case,
    response_table,
    uncontrolled_case,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("design", help="design the PCA-ATMD gains (direct output feedback) and report")
    p.add_argument("--config", type=Path, default=None,
                   help="specimen parameter file (default: config/paper_specimen.yaml)")
    p.add_argument("--out", type=Path, default=Path("design_out"),
                   help="output directory for gains.yaml, report.txt and the PNGs (default: design_out)")
    p.add_argument("--json", action="store_true", help="print one JSON object with the results on stdout")
    p.add_argument("--start", choices=("neutral", "paper"), default="neutral",
                   help="starting gains: neutral (Ga=10, ga=1) or the paper's (Ga=420.7233, ga=0.9026)")
    p.add_argument("--max-spectral-radius", type=float, default=None,
                   help="largest closed-loop spectral radius allowed (default: from the config)")
    p.add_argument("--min-damping-ratio", type=float, default=None,
                   help="smallest closed-loop damping ratio allowed (default: from the config)")
    p.add_argument("--nominal", action="store_true",
                   help="the unconstrained optimum of J (no robustness margins: the optimum of J alone)")
    p.add_argument("--check-robustness", type=int, default=0, metavar="N",
                   help="Monte Carlo: draw N models from the error set, report the stable fraction with the "
                        "designed and the paper's gains and RL1/RL2 on El Centro at 65 gal")
    p.add_argument("--seed", type=int, default=1,
                   help="seed of the --check-robustness draws (default 1; the design's own check set uses "
                        "design.robustness.seed)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--design-filter", action="store_true",
                   help="replace the config's filter by one designed for the building's modes "
                        "(pcatmd_control.filter.filter_design, docs/filter_design.md) and design the "
                        "gains with it; "
                        "the report and the JSON (filter_design) say what was designed")
    p.set_defaults(func=run)


def _progress(msg: str) -> None:
    print(f"pcatmd design: {msg}", file=sys.stderr, flush=True)


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _gains_dict(g: PhaseGains) -> dict[str, float]:
    return {"Ga": g.Ga, "ga": g.ga}


def _robustness_section(specimen: Any, design: PhaseDesign, stack: Any, paper_ok: bool) -> dict[str, Any]:
    """``robustness`` of the JSON: the designed gains' margins at the top level, the
    nominal optimum's and the paper's beside them, the constraints and the error set."""
    spec = specimen.design.robustness
    mine = gains_robustness(specimen, design.gains, stack)
    nominal = design.nominal or design
    sections: dict[str, Any] = {
        "design": "robust" if design.robust else "nominal",
        "gains": _gains_dict(design.gains),
        "cost_J": design.cost_J,
        **mine,
        "cost_of_robustness_pct": design.cost_of_robustness_pct,
        "required": {"Ga_scale": spec.Ga_scale, "ga_scale": spec.ga_scale,
                     "Ga_up_db": 20 * math.log10(spec.Ga_scale), "ga_up_db": 20 * math.log10(spec.ga_scale),
                     "command_delay_samples": spec.command_delay_samples},
        "active_constraints": list(design.active),
        "constraints": [{"name": c.name, "value": c.value, "limit": c.limit, "active": c.active}
                        for c in design.constraints],
        "decided_by": design.margin_reason,
        "nominal_optimum": {"gains": _gains_dict(nominal.gains), "cost_J": nominal.cost_J,
                            "margin_reason": nominal.margin_reason,
                            **(mine if nominal is design
                               else gains_robustness(specimen, nominal.gains, stack))},
        "paper_gains": {"gains": _gains_dict(PAPER_GAINS), "stable": paper_ok,
                        "cost_J": _finite(design.cost_J_paper_gains),
                        **gains_robustness(specimen, PAPER_GAINS, stack)},
        "error_set": error_set_description(specimen, spec, stack),
    }
    return sections


def _map_section(smap: StabilityMap, points: dict[str, PhaseGains]) -> dict[str, Any]:
    return {**smap.as_dict(), "points": {k: _gains_dict(v) for k, v in points.items()}}


def _monte_carlo(specimen: Any, gains: dict[str, PhaseGains], n: int, seed: int) -> dict[str, Any]:
    """The ``--check-robustness`` result: stability and RL1/RL2 from the offline simulator
    (:func:`pcatmd_sim.plant.robustness_check.monte_carlo`, imported only when asked for)."""
    from pcatmd_sim.plant.robustness_check import monte_carlo

    return monte_carlo(specimen, gains, n, seed)


def _limits_section(specimen: Any, G: np.ndarray, margin: Margin) -> dict[str, Any] | None:
    """``response_limits`` of the JSON: the config's limits and, per limit, the RMS at the designed
    gains under the design excitation and the peak it implies (None without the section)."""
    lim = specimen.design.response_limits
    if lim is None:
        return None
    from pcatmd_control.design.gain_design import design_problem

    problem = design_problem(specimen, margin=margin)
    rows = [{"name": o.name, "rms": float(r), "rms_limit": o.limit, "peak": float(r) * lim.peak_factor,
             "peak_limit": o.limit * lim.peak_factor}
            for o, r in zip(problem.output_limits, problem.output_rms(G), strict=True)]
    return {**lim.as_dict(), "designed": rows}


def margin_from_args(args: argparse.Namespace, specimen: Any) -> tuple[Margin, float, float]:
    """(the stability margin, its ρ_max, its ζ_min): ``--max-spectral-radius`` and
    ``--min-damping-ratio`` where given, else the config's ``design`` block; one line if bad."""
    d = specimen.design
    rho_max = d.max_spectral_radius if args.max_spectral_radius is None else args.max_spectral_radius
    zeta_min = d.min_damping_ratio if args.min_damping_ratio is None else args.min_damping_ratio
    for name, v in (("--max-spectral-radius", rho_max), ("--min-damping-ratio", zeta_min)):
        if not math.isfinite(v):
            raise ConfigError(f"{name}: must be a finite number, got {v}")
    try:
        return Margin(rho_max, zeta_min, specimen.dt), rho_max, zeta_min
    except ConfigError as err:
        # Name the option when the bad value came from it (else the config's design key).
        msg = str(err)
        for opt, key in (("--max-spectral-radius", "max_spectral_radius"),
                         ("--min-damping-ratio", "min_damping_ratio")):
            if getattr(args, key) is not None and msg.startswith(f"{key}: "):
                raise ConfigError(f"{opt}: {msg.removeprefix(key + ': ')}") from None
        raise ConfigError(f"stability margin: {err}") from None


def run(args: argparse.Namespace) -> int:
    """The ``design`` command: on one BLAS thread (matrices of tens to a few hundred states,
    :mod:`pcatmd_control.model.blas`), with progress lines of the optimisers on stderr
    (:mod:`pcatmd_control.design.progress`)."""
    from pcatmd_control.design.progress import reporting

    with one_blas_thread(), reporting("pcatmd design"):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    t_start = time.perf_counter()
    if args.check_robustness < 0 or args.check_robustness > 1_000_000:
        raise ConfigError("--check-robustness: expected a number of models in 0..1000000, "
                          f"got {args.check_robustness}")
    if args.seed < 0:
        raise ConfigError(f"--seed: must be a non-negative integer, got {args.seed}")
    out: Path = args.out
    prepare_output_dir(out)
    config = args.config or default_config_path()
    specimen = load_specimen(config)
    check_output_dir(args.out)  # before any work: an unwritable --out is one line, not a late traceback
    filter_design = None
    if getattr(args, "design_filter", False):
        if specimen.list_form:
            raise ConfigError("--design-filter: a config that lists its ATMDs designs each ATMD's filter "
                              "itself: leave filter.sos out of an ATMD's block (specimen.atmds.<name>)")
        from pcatmd_control.config.filter_config import specimen_with_designed_filter

        _progress("designing the filter for the building's modes ...")
        specimen, filter_design = specimen_with_designed_filter(specimen)
    if specimen.list_form:  # several ATMDs: all gains at once, decentralised
        return _run_atmds(args, specimen, Path(config))
    margin, rho_max, zeta_min = margin_from_args(args, specimen)
    start = PAPER_GAINS if args.start == "paper" else NEUTRAL_GAINS

    building = specimen.system.building
    freqs = building.natural_frequencies_hz()
    part = building.modal_participation_pct()

    kind = "nominal (unconstrained)" if args.nominal else "robust"
    _progress(f"designing {kind} gains from the {args.start} start ...")
    t = time.perf_counter()
    with stage(f"{kind} design"):
        design = design_phase_gains(specimen, start, margin, robust=not args.nominal)
    t_design = time.perf_counter() - t
    gains = design.gains
    paper_ok = design.paper_gains_stable

    model = specimen.complete_model()
    t = time.perf_counter()
    _progress(f"J = {design.cost_J:.8g} after {design.iterations} iterations ({t_design:.1f} s); "
              "stable ranges, robustness check and stability map ...")
    n_states = model.A.shape[0]
    n_curve = plot_resolution(n_states, 241, 61)
    ranges = {"designed_gains": stable_ranges(model, gains, n_curve)}
    if paper_ok:
        ranges["paper_gains"] = stable_ranges(model, PAPER_GAINS, n_curve)
    stack = design.check_set if design.check_set is not None else check_models(specimen)
    robustness = _robustness_section(specimen, design, stack, paper_ok)
    nominal = design.nominal or design
    delay = delay_margin_section(model, {
        "designed": gains, "nominal_optimum": nominal.gains,
        "paper_gains": PAPER_GAINS if paper_ok and is_paper_specimen(specimen) else None,
    }, specimen.design.robustness.command_delay_samples)
    points = {"paper": PAPER_GAINS, "nominal_optimum": nominal.gains, "designed": gains}
    rs = specimen.design.robustness
    # Wide enough to show the Ga and ga boundaries past every point and the robustness segments.
    Ga_top = 1.4 * max(rs.Ga_scale * gains.Ga, nominal.gains.Ga, PAPER_GAINS.Ga)
    ga_top = 2.0 * max(rs.ga_scale * gains.ga, nominal.gains.ga, PAPER_GAINS.ga)
    smap = stability_map(model, Ga_top, ga_top, plot_resolution(n_states, 81, 21, 2),
                         plot_resolution(n_states, 61, 16, 2))
    t_sweep = time.perf_counter() - t

    t = time.perf_counter()
    _progress("LQR matched to the PCA-ATMD's H2 norm, FRFs and peaks ...")
    lqr = matched_lqr(specimen, gains)
    cases = all_cases(specimen, gains, lqr.K)
    table_cases = dict(cases)
    if paper_ok:
        table_cases["pca_paper_gains"] = pca_case(specimen, PAPER_GAINS)
    table = response_table(table_cases)
    f1 = float(freqs[0])
    phase = float(atmd_phase_deg(cases["pca"], np.array([f1]))[0])
    phase_paper = None
    if paper_ok:
        phase_paper = float(atmd_phase_deg(table_cases["pca_paper_gains"], np.array([f1]))[0])
    t_frf = time.perf_counter() - t

    mc = None
    t_mc = 0.0
    if args.check_robustness:
        n = args.check_robustness
        _progress(f"Monte Carlo over {n} models drawn from the error set (seed {args.seed}) ...")
        t = time.perf_counter()
        mc = _monte_carlo(specimen, {"designed": gains, "paper": PAPER_GAINS}, n, args.seed)
        t_mc = time.perf_counter() - t

    paper_note = (f"J at the paper's gains {design.cost_J_paper_gains:.8g}" if paper_ok
                  else "the paper's gains are unstable on this specimen")
    comment = (f"PCA-ATMD gains designed by `pcatmd design` ({kind}) for {specimen.name}\n"
               f"J = {design.cost_J:.8g} ({paper_note}); {design.margin_reason}")
    (out / "gains.yaml").write_text(gains_parameter_file_text(gains, comment))

    plots: list[str] = []
    t_plot = 0.0
    if not args.no_plots:
        t = time.perf_counter()
        _progress(f"writing plots to {out}/ ...")
        from pcatmd_sim.plots import design as dp

        plots += [p.name for p in dp.plot_frfs(cases, out)]
        plots.append(dp.plot_atmd_phase(cases, out, f1).name)
        plots += [p.name for p in dp.plot_stability(ranges["designed_gains"], out, "designed gains")]
        plots.append(dp.plot_stability_map(smap, points, out, (rs.Ga_scale, rs.ga_scale)).name)
        plots.append(dp.plot_filter_bode(specimen.filter, specimen.dt, out).name)
        t_plot = time.perf_counter() - t
    elapsed = time.perf_counter() - t_start

    result: dict[str, Any] = {
        "specimen": specimen.name,
        "config": str(config),
        "natural_frequencies_hz": [float(x) for x in freqs],
        "modal_participation_pct": [float(x) for x in part],
        "design": robustness["design"],
        "gains": _gains_dict(gains),
        "paper_gains": _gains_dict(PAPER_GAINS),
        "paper_gains_stable": paper_ok,
        "start": args.start,
        "cost_J": design.cost_J,
        "cost_J_paper_gains": _finite(design.cost_J_paper_gains),
        "cost_J_nominal_optimum": nominal.cost_J,
        "spectral_radius": design.spectral_radius,
        "margin": {"max_spectral_radius": rho_max, "min_damping_ratio": zeta_min},
        "margin_active": design.margin_active,
        "margin_reason": design.margin_reason,
        "relative_gradient": design.rel_grad,
        "iterations": design.iterations,
        "design_time_s": t_design,
        "optimiser_time_s": design.elapsed_s,
        "robustness": robustness,
        "delay_margin": delay,
        "stable_range_pct": {
            k: {g: [_finite(x) for x in r.as_list()] for g, r in v.items()} for k, v in ranges.items()
        },
        "stability_map": _map_section(smap, points),
        "h2_norms": {k: {"roof_disp": v["h2_disp"], "roof_abs_acc": v["h2_acc"]} for k, v in table.items()},
        "frf_peaks": {k: {"roof_disp": v["peak_disp"], "roof_disp_hz": v["peak_disp_hz"],
                          "roof_abs_acc": v["peak_acc"], "roof_abs_acc_hz": v["peak_acc_hz"]}
                      for k, v in table.items()},
        "lqr": {"q_scale": lqr.q_scale, "h2_roof_abs_acc": lqr.h2, "matched_to": lqr.h2_target},
        "atmd_phase_first_mode_deg": phase,
        "atmd_phase_first_mode_deg_paper_gains": phase_paper,
        "out_dir": str(out),
        "files": ["gains.yaml", "report.txt", *plots],
        "elapsed_s": elapsed,
    }
    if not paper_ok:
        result["stable_range_pct"]["paper_gains"] = None
    if mc is not None:
        result["monte_carlo"] = mc
    if filter_design is not None:
        result["filter_design"] = filter_design.as_dict()
    limits = _limits_section(specimen, design.G, margin)
    if limits is not None:  # design.response_limits (none on the paper's specimen: JSON unchanged)
        result["response_limits"] = limits
    b, a = specimen.filter.transfer_function()
    if limits is not None:
        report_limits = [f"response limits (design.response_limits; white ground acceleration G0 = "
                         f"{limits['ground_psd_m2_s3']:g} m²/s³, peak factor {limits['peak_factor']:g}):"]
        report_limits += [f"  {x['name']:<18} RMS {x['rms']:.4g} -> peak {x['peak']:.4g} "
                          f"(limit {x['peak_limit']:.4g})" for x in limits["designed"]]
    report = _report_text(result, table, b, a,
                          {"design": t_design, "sweeps+robustness+map": t_sweep, "lqr+frf": t_frf,
                           "monte carlo": t_mc, "plots": t_plot})
    if limits is not None:
        report = report.replace("\nstable ranges", "\n" + "\n".join(report_limits) + "\n\nstable ranges", 1)
    if filter_design is not None:
        # The gains above were designed with this filter (the config's was replaced).
        report = "\n".join(["filter (--design-filter; the config's filter replaced):",
                            *(f"  {line}" for line in filter_design.report_lines()), "", report])
    (out / "report.txt").write_text(report)
    if args.json:
        print(json.dumps(result))
    else:
        print(report)
    return 0


def _range(v: list | None) -> str:
    if v is None or v[0] is None:
        return "unstable"
    hi = "inf" if v[1] is None else f"{v[1]:.1f}"
    return f"{v[0]:.1f}..{hi}"


def _db_text(x: float | None, none: str) -> str:
    return none if x is None else f"{x:+.2f}"


def _cell_range(m: dict[str, Any]) -> str:
    return _range(m["stable_range_pct"]) if m["stable"] else "unstable"


def _cell_db(m: dict[str, Any]) -> str:
    return f"{_db_text(m['down'], '-inf')} / {_db_text(m['up'], '>+80')}" if m["stable"] else "-"


def _robustness_lines(r: dict[str, Any]) -> list[str]:
    """The designed gains' margins beside the nominal optimum's and the paper's."""
    rb = r["robustness"]
    cols = [rb, rb["nominal_optimum"], rb["paper_gains"]]
    req, es = rb["required"], rb["error_set"]

    def worst(c: dict[str, Any]) -> str:
        return f"{c['worst_case_spectral_radius']['value']:.6f}" if c["worst_case_spectral_radius"] else "-"

    def zeta(c: dict[str, Any]) -> str:
        z = c["min_damping_ratio"]
        if not z:
            return "-"
        return f"{z['value']:.5f}" if z["over_stable_models"] == z["models"] else "some unstable"

    def frac(c: dict[str, Any]) -> str:
        return "-" if c["stable_fraction"] is None else f"{100 * c['stable_fraction']:.1f} %"

    rows: list[tuple[str, Any]] = [
        ("Ga, ga", lambda c: f"{c['gains']['Ga']:.1f}, {c['gains']['ga']:.4f}"),
        ("Ga stable range (% of the point)", lambda c: _cell_range(c["gain_margin_db"]["Ga"])),
        ("Ga gain margin down / up (dB)", lambda c: _cell_db(c["gain_margin_db"]["Ga"])),
        ("ga stable range (% of the point)", lambda c: _cell_range(c["gain_margin_db"]["ga"])),
        ("ga gain margin down / up (dB)", lambda c: _cell_db(c["gain_margin_db"]["ga"])),
        ("worst spectral radius (check set)", worst),
        ("min damping ratio (check set)", zeta),
        ("models of the check set stable", frac),
        ("J", lambda c: "unstable" if c.get("cost_J") is None else f"{c['cost_J']:.7f}"),
    ]
    lines = [
        f"robustness ({rb['design']} design; required: Ga x [0, {req['Ga_scale']:g}] = "
        f"{req['Ga_up_db']:+.2f} dB, ga x [0, {req['ga_scale']:g}] = {req['ga_up_db']:+.2f} dB, "
        f"every model of the error set stable, the command held 0..{req['command_delay_samples']} "
        "extra samples)",
    ]
    # Columns at least 16 wide and always a space apart: "217401.0, 5.3719" (the tall building's
    # gains) filled 16 and ran into the next column.
    width = max(16, *(len(cell(c)) + 2 for _, cell in rows for c in cols))
    heads = ("designed", "nominal opt.", "paper gains")
    lines.append(f"  {'':34s}" + "".join(f"{h:>{width}s}" for h in heads))
    lines += [f"  {label:34s}" + "".join(f"{cell(c):>{width}s}" for c in cols) for label, cell in rows]
    lines += [
        f"  cost of robustness: J {rb['cost_of_robustness_pct']:+.4f} % against the nominal optimum",
        f"  decided by: {rb['decided_by']}",
    ]
    w = rb["worst_case_spectral_radius"]
    if w and w["value"] >= 1.0 - 1e-6:
        # "met with room" is about the radius asked for; a worst model on the unit circle has none.
        lines.append(f"  warning: the check set's worst spectral radius is {w['value']:.7f}, on the unit "
                     "circle: that model is at best marginally stable, with no stability margin (the "
                     "spectral-radius limit allows it: keep --max-spectral-radius / "
                     "design.max_spectral_radius below 1)")
    for name, c in zip(("designed", "nominal opt.", "paper gains"), cols, strict=True):
        if c["worst_case_spectral_radius"]:
            lines.append(f"  worst model ({name}): {c['worst_case_spectral_radius']['model']}")
    lines.append(
        f"  error set: k ±{es['storey_stiffness_pct']:g} % per storey, "
        f"m ±{es['floor_mass_pct']:g} % per floor, "
        f"ATMD kd ±{es['atmd_stiffness_pct']:g} %, cd ±{es['atmd_damping_pct']:g} %, "
        f"mass ±{es['atmd_mass_pct']:g} %")
    lines.append(f"    checked on {es['models_checked']} models: {es['corners_checked']} corners"
                 f"{' (all)' if es['all_corners'] else ' (random)'} + {es['random_samples']} random, "
                 f"seed {es['seed']}")
    if not r["paper_gains_stable"]:
        lines.append("  the paper's gains (Ga = 420.7233, ga = 0.9026) are UNSTABLE on this specimen")
    return lines


def _monte_carlo_lines(mc: dict[str, Any]) -> list[str]:
    lines = ["", f"Monte Carlo check: {mc['n_models']} models drawn uniformly from the error set "
                 f"(seed {mc['seed']})"]
    if "simulation" in mc:
        lines.append(f"  RL1/RL2: {mc['simulation']}")
    else:
        lines.append(f"  RL1/RL2 on {mc['record']} at {mc['pga_gal']:g} gal over the stable models (offline "
                     f"simulator, sampled-data loop, noise seed {mc['noise']['seed']})")
    for name in ("designed", "paper"):
        m = mc[name]
        lines.append(f"  {name + ' gains':15s} stable {100 * m['stable_fraction']:.1f} % "
                     f"({m['stable_count']}/{mc['n_models']}); worst spectral radius "
                     f"{m['worst_spectral_radius']:.6f}")
        for key in ("RL1_pct", "RL2_pct"):
            v = m.get(key)
            if not v:
                continue
            nominal = m.get("nominal_model")
            tail = f" (nominal model {nominal[key]:.1f})" if nominal else ""
            lines.append(f"    {key[:3]} %: min {v['min']:.1f}, median {v['median']:.1f}, "
                         f"max {v['max']:.1f}{tail}")
    lines.append(f"  time: {mc['elapsed_s']:.1f} s")
    return lines


def _report_text(r: dict[str, Any], table: dict[str, dict[str, float]], b: np.ndarray, a: np.ndarray,
                 timing: dict[str, float]) -> str:
    fmt = lambda xs, f="{:.4f}": ", ".join(f.format(x) for x in xs)  # noqa: E731
    J_paper = (f"{r['cost_J_paper_gains']:.10g}" if r["cost_J_paper_gains"] is not None
               else "- (the paper's gains are unstable on this specimen)")
    lines = [
        f"PCA-ATMD design -- {r['specimen']}",
        f"config: {r['config']}",
        "",
        f"natural frequencies (Hz): {fmt(r['natural_frequencies_hz'])}",
        f"modal mass participation (%): {fmt(r['modal_participation_pct'], '{:.2f}')}",
        f"filter (direct form it implies): b = [{fmt(b, '{:.7e}')}]",
        f"                                 a = [{fmt(a, '{:.8f}')}]",
        "",
        f"designed gains ({r['design']}, start: {r['start']}): Ga = {r['gains']['Ga']:.4f} N·s/m, "
        f"ga = {r['gains']['ga']:.6f} s",
        f"paper gains:                    Ga = {r['paper_gains']['Ga']:.4f} N·s/m, "
        f"ga = {r['paper_gains']['ga']:.6f} s",
        f"J at designed gains = {r['cost_J']:.10g}; J at paper gains = {J_paper}; "
        f"J at the nominal optimum = {r['cost_J_nominal_optimum']:.10g}",
        f"spectral radius of A+BGV = {r['spectral_radius']:.7f}; "
        f"relative gradient {r['relative_gradient']:.2e}; "
        f"{r['iterations']} iterations",
        f"margin (max spectral radius {r['margin']['max_spectral_radius']}, min damping ratio "
        f"{r['margin']['min_damping_ratio']}): {'ACTIVE' if r['margin_active'] else 'not active'}",
        f"  {r['margin_reason']}",
        "",
        *_robustness_lines(r),
        "",
        *delay_margin_lines(r["delay_margin"]),
        "",
        "stable ranges (% of the point, other gain fixed):",
    ]
    for k, v in r["stable_range_pct"].items():
        if v is None:
            lines.append(f"  {k:15s} unstable at the point itself")
            continue
        # None: stable up to where the sweep stops (stability.MAX_PCT), not "inf" -- the
        # robustness table's exact ranges can end above it (e.g. 4996.8 %).
        rg = lambda x: f">{MAX_PCT:g}" if x is None else f"{x:.1f}"  # noqa: E731
        lines.append(f"  {k:15s} Ga: {rg(v['Ga'][0])} .. {rg(v['Ga'][1])} %   "
                     f"ga: {rg(v['ga'][0])} .. {rg(v['ga'][1])} %")
    paper_phase = r["atmd_phase_first_mode_deg_paper_gains"]
    lines += [
        "",
        f"ATMD phase (stroke vs floor) at {r['natural_frequencies_hz'][0]:.3f} Hz: "
        f"{r['atmd_phase_first_mode_deg']:.1f} deg "
        f"(paper gains: {'unstable' if paper_phase is None else f'{paper_phase:.1f} deg'})",
        "",
        # Per m/s² of ground acceleration: displacement in s² (m per m/s²), acceleration as a ratio.
        "ground acceleration -> roof   H2 disp (s²)  H2 abs acc   "
        "peak |disp| s² (at Hz)  peak |abs acc| (at Hz)",
    ]
    lq = r["lqr"]
    matched = abs(lq["h2_roof_abs_acc"] - lq["matched_to"]) <= 1e-3 * abs(lq["matched_to"])
    labels = dict(CASE_LABELS, pca=f"PCA-ATMD ({r['design']})", pca_paper_gains="PCA-ATMD (paper gains)")
    if not matched:
        labels["lqr"] = "LQR ATMD (not H2-matched)"
    for k, v in table.items():
        lines.append(
            f"  {labels.get(k, k):28s} {v['h2_disp']:.5f}      {v['h2_acc']:.4f}      "
            f"{v['peak_disp']:.4f} ({v['peak_disp_hz']:.3f})    {v['peak_acc']:.3f} ({v['peak_acc_hz']:.3f})"
        )
    lines.append(
        f"  LQR weight scale q = {lq['q_scale']:.5g} (H2 of roof abs. acceleration matched to the "
        "designed PCA-ATMD's)" if matched else
        f"  warning: LQR weight scale q = {lq['q_scale']:.5g}, the end of its range 1e-6..1e8: the LQR "
        f"is not H2-matched (H2 of roof abs. acceleration {lq['h2_roof_abs_acc']:.4f} against the "
        f"PCA-ATMD's {lq['matched_to']:.4f})")
    if "monte_carlo" in r:
        lines += _monte_carlo_lines(r["monte_carlo"])
    lines += [
        "",
        "timing (s): " + ", ".join(f"{k} {v:.3f}" for k, v in timing.items())
        + f"; total {r['elapsed_s']:.2f}",
        f"files: {', '.join(r['files'])}",
    ]
    return "\n".join(lines) + "\n"


# Several ATMDs (a config that lists them): the decentralised design and its report.

def _gains_list(names: tuple[str, ...], gains: tuple[PhaseGains, ...]) -> list[dict[str, Any]]:
    return [{"name": n, "Ga": g.Ga, "ga": g.ga} for n, g in zip(names, gains, strict=True)]


def _atmds_limits_section(specimen: Specimen, design: DecentralisedDesign) -> dict[str, Any] | None:
    """``response_limits`` of the JSON: the config's limits and, per limit, the RMS under the
    design excitation and the peak it implies (RMS · peak factor), designed and nominal."""
    lim = specimen.design.response_limits
    if lim is None:
        return None

    def rows(rms: tuple[tuple[str, float, float], ...]) -> list[dict[str, Any]]:
        return [{"name": n, "rms": r, "rms_limit": lv, "peak": r * lim.peak_factor,
                 "peak_limit": lv * lim.peak_factor} for n, r, lv in rms]

    return {**lim.as_dict(), "designed": rows(design.response_rms),
            "nominal_optimum": rows(design.nominal_response_rms)}


def _atmd_phase_cases(specimen: Specimen, cases: dict[str, LoopCase], i: int) -> dict[str, LoopCase]:
    """The cases with ATMD ``i``'s stroke and floor as the phase outputs (Fig. 12 for that ATMD)."""
    sm = specimen.structure_model()
    stroke, floor = sm.stroke_row(i), sm.displacement_row(specimen.system.atmds[i].floor)
    out = {}
    for k, c in cases.items():
        if c.C_stroke is None:
            continue
        pad = np.zeros(c.A.shape[0] - stroke.size)
        out[k] = replace(c, C_stroke=np.concatenate([stroke, pad]), C_floor=np.concatenate([floor, pad]))
    return out


def _atmds_monte_carlo(specimen: Specimen, gains: dict[str, tuple[PhaseGains, ...]], n: int,
                       seed: int, record: str = "el_centro", pga_gal: float = 65.0) -> dict[str, Any]:
    """``--check-robustness N`` for several ATMDs: N models drawn uniformly from the error set
    (:func:`pcatmd_control.design.robustness.draw_models`), per gain set the fraction with a Schur-stable
    loop and the worst spectral radius; with pcatmd_sim installed also roof and worst-floor RL1/RL2
    on ``record`` at ``pga_gal`` over the stable models (its offline N-ATMD simulator, the
    sampled-data loop, accelerometer noise seed 0 as ``pcatmd simulate``), each against that
    model's own uncontrolled response."""

    t = time.perf_counter()
    stack = draw_models(specimen, n, seed)
    stab = stability_fractions(specimen, stack, gains)  # type: ignore[arg-type]
    out: dict[str, Any] = {"n_models": n, "seed": seed}
    for name, st in stab.items():
        out[name] = {k: v for k, v in st.items() if k != "spectral_radius"}
    from pcatmd_sim.plant.offline import atmds_noise
    from pcatmd_sim.plant.robustness_check import atmds_model_responses
    from pcatmd_sim.plant.run_inputs import load_input
    from pcatmd_sim.plant.sensor_noise import DEFAULT_NOISE_STD

    xg = np.asarray(load_input(specimen, record, pga_gal).accel, dtype=float)
    noise = atmds_noise(xg.size, specimen.n_atmds, DEFAULT_NOISE_STD, 0)
    # The simulations on every core (processes, one BLAS thread each; pcatmd_sim.plant.workers).
    stable = {name: [bool(r < 1.0) for r in stab[name]["spectral_radius"]] for name in gains}
    per = atmds_model_responses(specimen, gains, list(stack.perturbations), stable, xg, noise)

    def spread(v: list[float]) -> dict[str, float] | None:
        if not v:
            return None
        return {"min": float(np.min(v)), "median": float(np.median(v)), "max": float(np.max(v))}

    for name in gains:
        out[name].update({f"{k}_pct": spread(v) for k, v in per[name].items()})
    out.update({"record": record, "pga_gal": pga_gal, "noise": {"seed": 0, "std": DEFAULT_NOISE_STD},
                "elapsed_s": time.perf_counter() - t})
    return out


def _ranges_dict(r: Any) -> list[float | None]:
    return [None if not np.isfinite(x) else float(x) for x in r.as_list()]


def _run_atmds(args: argparse.Namespace, specimen: Specimen, config: Path) -> int:
    t_start = time.perf_counter()
    margin, rho_max, zeta_min = margin_from_args(args, specimen)
    if args.start != "neutral":
        raise ConfigError("--start: only 'neutral' for several ATMDs (the paper's gains are for one)")
    out: Path = args.out
    prepare_output_dir(out)
    kind = "nominal" if args.nominal else "robust"
    _progress(f"{specimen.n_atmds} ATMDs, all gains at once (decentralised, {kind}) ...")
    with stage(f"decentralised search ({kind}, {specimen.n_atmds} ATMDs)"):
        design = design_decentralised_gains(specimen, margin, robust=not args.nominal)
    _progress(f"J = {design.cost_J:.8g} ({design.elapsed_s:.1f} s); centralised LQR matched to "
              "the PCA-ATMDs' H2 norm ...")
    t = time.perf_counter()
    lqr = centralised_lqr(specimen, design.gains)
    t_lqr = time.perf_counter() - t
    sm = specimen.structure_model()
    cases = {"uncontrolled": uncontrolled_case(specimen), "passive": passive_case(specimen, sm),
             "pca": pca_case(specimen, design.gains),  # type: ignore[arg-type]
             "lqr": lqr_case(specimen, lqr.K, sm)}
    h2 = {k: h2_norm(c, "acc") for k, c in cases.items()}
    model = specimen.complete_model()
    t = time.perf_counter()
    _progress(f"stable ranges of the {specimen.n_atmds} ATMDs ...")
    ranges = []
    for i in range(specimen.n_atmds):
        ranges.append(stable_ranges(model, design.gains, 121, atmd=i))
        report_progress("stable ranges", i + 1, unit="ATMD")
    t_ranges = time.perf_counter() - t
    nominal_rob = (design.robustness if not design.robust or design.nominal_gains == design.gains
                   else robustness_report(specimen, design.nominal_gains, design.check_set))
    mc = None
    if args.check_robustness:
        n = args.check_robustness
        _progress(f"Monte Carlo over {n} models drawn from the error set (seed {args.seed}) ...")
        sets = {"designed": design.gains}
        if design.nominal_gains != design.gains:
            sets["nominal_optimum"] = design.nominal_gains
        mc = _atmds_monte_carlo(specimen, sets, n, args.seed)
    comment = (f"PCA-ATMD gains designed by `pcatmd design` ({kind}) for {specimen.name}\n"
               f"decentralised, all {specimen.n_atmds} at once: J = {design.cost_J:.8g} "
               f"(passive {design.cost_J_passive:.8g}); {design.decided_by}")
    (out / "gains.yaml").write_text(atmd_gains_parameter_file_text(specimen.names, design.gains, comment))
    plots: list[str] = []
    t = time.perf_counter()
    if not args.no_plots:
        plots = _atmds_plots(specimen, design, cases, ranges, out)
    t_plots = time.perf_counter() - t
    building = specimen.system.building
    rs = specimen.design.robustness
    result: dict[str, Any] = {
        "specimen": specimen.name,
        "config": str(config),
        "design": kind,
        "natural_frequencies_hz": [float(x) for x in building.natural_frequencies_hz()],
        "modal_participation_pct": [float(x) for x in building.modal_participation_pct()],
        "atmds": [{"name": e.name, "floor": int(e.atmd.floor), "target_mode": int(e.target_mode),
                   "filter_designed": bool(e.filter_designed),
                   "filter_sos": e.filter.sos.reshape(-1).tolist(),
                   "Ga": g.Ga, "ga": g.ga, "velocity_loop_fraction": f,
                   "stable_range_pct": {k: _ranges_dict(v) for k, v in r.items()}}
                  for e, g, f, r in zip(specimen.entries, design.gains, design.velocity_loop_fraction, ranges,
                                        strict=True)],
        "structure": "decentralised (block-diagonal G: u_i sees only its own floor and stroke)",
        "cost_J": design.cost_J,
        "cost_J_passive": design.cost_J_passive,
        "cost_J_nominal_optimum": design.cost_J_nominal,
        "cost_of_robustness_pct": design.cost_of_robustness_pct,
        "spectral_radius": design.spectral_radius,
        "min_damping_ratio": design.min_damping_ratio,
        "margin": {"max_spectral_radius": rho_max, "min_damping_ratio": zeta_min},
        "decided_by": design.decided_by,
        "active_constraints": list(design.active),
        "constraints": [{"name": c.name, "value": c.value, "limit": c.limit, "active": c.active}
                        for c in design.constraints],
        "response_limits": _atmds_limits_section(specimen, design),
        "robustness": design.robustness,
        "required": {"Ga_scale": rs.Ga_scale, "ga_scale": rs.ga_scale,
                     "command_delay_samples": rs.command_delay_samples},
        "delay_margin": delay_margin_section(model, {"designed": design.gains,
                                                     "nominal_optimum": design.nominal_gains},
                                             rs.command_delay_samples),
        "nominal_optimum": {"gains": _gains_list(specimen.names, design.nominal_gains),
                            "cost_J": design.cost_J_nominal, "decided_by": design.nominal_decided_by,
                            "robustness": nominal_rob},
        "iterations": design.iterations,
        "evaluations": design.evaluations,
        "design_time_s": design.elapsed_s,
        "lqr": {"structure": "centralised full state, every ATMD", "q_scale": lqr.q_scale,
                "h2_roof_abs_acc": lqr.h2, "matched_to": lqr.h2_target, "time_s": t_lqr},
        "h2_roof_abs_acc": h2,
        "out_dir": str(out),
        "files": ["gains.yaml", "report.txt", *plots],
        "timing_s": {"design": design.elapsed_s, "lqr": t_lqr, "stable_ranges": t_ranges, "plots": t_plots,
                     "monte_carlo": 0.0 if mc is None else mc["elapsed_s"]},
    }
    if mc is not None:
        result["monte_carlo"] = mc
    result["elapsed_s"] = time.perf_counter() - t_start
    report = _atmds_report(result)
    (out / "report.txt").write_text(report)
    print(json.dumps(result) if args.json else report)
    return 0


def _atmds_plots(specimen: Specimen, design: DecentralisedDesign, cases: dict[str, LoopCase],
           ranges: list[dict[str, Any]], out: Path) -> list[str]:
    """The design plots for several ATMDs: the roof FRFs, and one figure per kind with one panel
    (or line) per ATMD: its phase, its stability sweeps, its stability map (its own (Ga, ga), the
    others at theirs) and its filter's Bode plot."""
    from pcatmd_sim.plots import design as dp

    _progress(f"writing plots to {out}/ ...")
    files = [p.name for p in dp.plot_frfs(cases, out)]
    model = specimen.complete_model()
    f1 = float(specimen.system.building.natural_frequencies_hz()[0])
    rs = specimen.design.robustness
    labels = [f"{e.name} (floor {e.atmd.floor})" for e in specimen.entries]
    phases = [(lb, _atmd_phase_cases(specimen, cases, i)) for i, lb in enumerate(labels)]
    files.append(dp.plot_atmd_phases(phases, out, f1).name)
    files.append(dp.plot_stability_atmds(ranges, labels, out).name)
    smaps = [stability_map(model, 1.4 * max(rs.Ga_scale * g.Ga, gn.Ga), 2.0 * max(rs.ga_scale * g.ga, gn.ga),
                           31, 25, design.gains, atmd=i)
             for i, (g, gn) in enumerate(zip(design.gains, design.nominal_gains, strict=True))]
    points = [{"nominal_optimum": gn, "designed": g} for g, gn in zip(design.gains, design.nominal_gains,
                                                                     strict=True)]
    files.append(dp.plot_stability_maps(smaps, points, labels, out, (rs.Ga_scale, rs.ga_scale)).name)
    files.append(dp.plot_filter_bodes(list(specimen.filters), labels, specimen.dt, out).name)
    return files


def _atmds_report(r: dict[str, Any]) -> str:
    lines = [f"PCA-ATMD design (decentralised, {len(r['atmds'])} ATMDs at once, {r['design']}) -- "
             f"{r['specimen']}",
             f"config: {r['config']}", "",
             "natural frequencies (Hz): " + ", ".join(f"{x:.4f}" for x in r["natural_frequencies_hz"]), ""]
    for a in r["atmds"]:
        sr = a["stable_range_pct"]
        lines.append(f"  {a['name']:<10} floor {a['floor']:>2}  mode {a['target_mode']}  "
                     f"Ga = {a['Ga']:.6g} N·s/m"
                     f"  ga = {a['ga']:.5g} s  Ga·Δt/(md+mi) = {a['velocity_loop_fraction']:.3g}"
                     f"  filter {'designed' if a['filter_designed'] else 'from the config'}")
        lines.append(f"  {'':<10} stable ranges (% of the point, the other gains fixed): "
                     f"Ga {_range_text(sr['Ga'])}, ga {_range_text(sr['ga'])}")
    lines += ["", f"J = {r['cost_J']:.10g} (passive, u = 0: {r['cost_J_passive']:.10g}; nominal optimum "
              f"{r['cost_J_nominal_optimum']:.10g}, cost of robustness "
              f"{r['cost_of_robustness_pct']:+.4f} %); spectral radius {r['spectral_radius']:.7f}, "
              f"smallest damping ratio {r['min_damping_ratio']:.4g}",
              f"  {r['decided_by']}"]
    lim = r["response_limits"]
    if lim is not None:
        lines.append(f"response limits (design.response_limits; white ground acceleration G0 = "
                     f"{lim['ground_psd_m2_s3']:g} m²/s³, peak factor {lim['peak_factor']:g}):")
        for row in lim["designed"]:
            unit = ("m" if row["name"].startswith("stroke") else
                    "m/s" if row["name"].startswith("velocity") else "N")
            lines.append(f"  {row['name']:<18} RMS {row['rms']:.4g} {unit} -> peak {row['peak']:.4g} {unit} "
                         f"(limit {row['peak_limit']:.4g} {unit})")
    lines += [f"robust margins (design.robustness, {'imposed' if r['design'] == 'robust' else 'checked'}): "
              + _robust_line(r["robustness"])]
    nom = r["nominal_optimum"]
    if r["design"] == "robust":
        lines.append("  nominal optimum: " + "; ".join(f"{g['name']} Ga {g['Ga']:.6g}, ga {g['ga']:.5g}"
                                                       for g in nom["gains"])
                     + " -- " + _robust_line(nom["robustness"]))
    lines += delay_margin_lines(r["delay_margin"])
    lines.append(f"  {r['iterations']} iterations, {r['evaluations']} evaluations, "
                 f"{r['design_time_s']:.2f} s")
    lines += ["", "H2 norm ground -> roof absolute acceleration: " + ", ".join(
                  f"{k} {v:.4f}" for k, v in r["h2_roof_abs_acc"].items()),
              f"  centralised LQR weight scale q = {r['lqr']['q_scale']:.5g} (matched to the PCA-ATMDs')"]
    mc = r.get("monte_carlo")
    if mc is not None:
        lines += ["", f"Monte Carlo check: {mc['n_models']} models drawn uniformly from the error set "
                      f"(seed {mc['seed']})"]
        if "simulation" in mc:
            lines.append(f"  RL1/RL2: {mc['simulation']}")
        else:
            lines.append(f"  RL1/RL2 on {mc['record']} at {mc['pga_gal']:g} gal over the stable models "
                         "(offline N-ATMD simulator, sampled-data loop, noise seed 0)")
        for name in ("designed", "nominal_optimum"):
            if name not in mc:
                continue
            m = mc[name]
            lines.append(f"  {name:16s} stable {100 * m['stable_fraction']:.1f} % ({m['stable_count']}/"
                         f"{mc['n_models']}); worst spectral radius {m['worst_spectral_radius']:.6f}")
            for key in ("RL1_pct", "RL2_pct", "worst_floor_RL1_pct"):
                v = m.get(key)
                if v:
                    lines.append(f"    {key[:-4]} %: min {v['min']:.1f}, median {v['median']:.1f}, "
                                 f"max {v['max']:.1f}")
    lines += ["", "timing (s): " + ", ".join(f"{k} {v:.2f}" for k, v in r["timing_s"].items())
              + f"; total {r['elapsed_s']:.2f}", f"files: {', '.join(r['files'])}"]
    return "\n".join(lines) + "\n"


def _range_text(v: list[float | None]) -> str:
    if v[0] is None:
        return "unstable"
    return f"{v[0]:.1f}..{'inf' if v[1] is None else f'{v[1]:.1f}'}"


def _robust_line(rob: dict[str, Any] | None) -> str:
    if rob is None:
        return "not checked"
    bad = [x["name"] for x in rob["gain_scaling"] if not x["stable"]]
    cs = rob["check_set"]
    parts = ["all gain scalings stable" if not bad else f"unstable when scaled: {', '.join(bad)}"]
    if cs["models"]:
        parts.append(f"{cs['models']} error-set models, worst spectral radius "
                     f"{cs['worst_spectral_radius']:.6f} "
                     f"({'within' if cs['within_limit'] else 'OVER'} the limit {cs['limit']})")
    cd = rob.get("command_delay")
    if cd is not None:
        parts.append(f"command held 0..{cd['samples_required']} samples: spectral radius "
                     f"{max(cd['spectral_radius_by_delay']):.6f} "
                     f"({'within' if cd['within_limit'] else 'OVER'} the limit {cd['limit']})")
    return ("ALL HELD: " if rob["all_held"] else "NOT ALL HELD: ") + "; ".join(parts)
