"""``pcatmd design``: design the PCA-ATMD gains of every ATMD of a specimen and report on them.

One path for any number of ATMDs (one ATMD is N = 1): the gains come from the one design entry
point, :func:`pcatmd_control.design.gains.design_gains` (the strategy chosen there from the
specimen: the Appendix's direct output feedback on (Ga, ga) for one ATMD, all 2m gains at once with
a block-diagonal G for several). By default the gains are *robust*: J minimised subject to the
margins of the config's ``design.robustness`` (each Ga scaled over [0, k_Ga], each ga over
[0, k_ga], every model of the error set, the command held up to D samples); ``--nominal`` gives the
unconstrained optimum.

Then, per ATMD: its stable ranges (Figs. 13-14), its stability map over its own (Ga, ga), the
others at theirs, its stroke phase at the first mode (Fig. 12), its filter (Fig. 9); for the whole
specimen: the gain margins and error-set figures of the designed gains beside the nominal
optimum's, the delay margin, the response limits, the full-state LQR H2-matched to the PCA-ATMDs
(Sec. 4.6), the H2 norms and FRF peaks (Figs. 10-11) and ``--check-robustness N`` (stable fractions
and roof / worst-floor RL1/RL2 on El Centro at 65 gal over N drawn models). The paper's gains
(Ga = 420.7233 N·s/m, ga = 0.9026 s) are one ATMD's: on a one-ATMD specimen they are an extra row
of every table. Writes ``DIR/gains.yaml`` (a ROS 2 ``--params-file``: ``gains: {Ga, ga}`` for one
ATMD, ``gains: {<name>: {Ga, ga}}`` for several), ``DIR/report.txt`` and the PNG plots (one panel
or line per ATMD); ``--json`` prints one JSON object (per-ATMD rows in ``atmds``; a one-ATMD
specimen's row also under the keys of the one-ATMD form, ``gains``, ``stable_range_pct``, ...).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, replace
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
from pcatmd_control.design.decentralised_design import centralised_lqr, robustness_report
from pcatmd_control.design.gain_design import NEUTRAL_GAINS
from pcatmd_control.design.gains import STRATEGY_TEXT, GainDesign, design_gains
from pcatmd_control.design.output_feedback import Margin
from pcatmd_control.design.progress import report as report_progress
from pcatmd_control.design.progress import stage
from pcatmd_control.design.robustness import (
    ModelStack,
    check_models,
    draw_models,
    error_set_description,
    gains_robustness,
    stability_fractions,
)
from pcatmd_control.design.stability import (
    MAX_PCT,
    StabilityMap,
    StableRange,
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
    atmd_phase_deg,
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


def _gains_list(names: tuple[str, ...], gains: tuple[PhaseGains, ...]) -> list[dict[str, Any]]:
    return [{"name": n, "Ga": g.Ga, "ga": g.ga} for n, g in zip(names, gains, strict=True)]


def _gains_json(names: tuple[str, ...], gains: tuple[PhaseGains, ...]
                ) -> dict[str, float] | list[dict[str, Any]]:
    """One gain set in the JSON: ``{Ga, ga}`` for one ATMD (the one-ATMD form), else one row per ATMD."""
    return _gains_dict(gains[0]) if len(gains) == 1 else _gains_list(names, gains)


def _ranges_dict(r: StableRange) -> list[float | None]:
    return [_finite(x) for x in r.as_list()]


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
    margin, rho_max, zeta_min = margin_from_args(args, specimen)
    n = specimen.n_atmds
    if args.start != "neutral" and n != 1:
        raise ConfigError("--start: only 'neutral' for several ATMDs (the paper's gains are for one)")
    start = PAPER_GAINS if args.start == "paper" else NEUTRAL_GAINS
    kind = "nominal" if args.nominal else "robust"
    how = f"from the {args.start} start" if n == 1 else f"of the {n} ATMDs at once"
    _progress(f"designing {'nominal (unconstrained)' if args.nominal else 'robust'} gains {how} ...")
    t = time.perf_counter()
    with stage(f"{kind} design" + ("" if n == 1 else f" ({n} ATMDs)")):
        design = design_gains(specimen, start, margin, robust=not args.nominal)
    t_design = time.perf_counter() - t
    _progress(f"J = {design.cost_J:.8g} after {design.iterations} iterations ({t_design:.1f} s); "
              "stable ranges, robustness check and stability maps ...")
    t = time.perf_counter()
    sec = _sections(specimen, design)
    t_sweep = time.perf_counter() - t

    t = time.perf_counter()
    _progress("LQR matched to the PCA-ATMDs' H2 norm, FRFs and peaks ...")
    lqr = centralised_lqr(specimen, design.gains)
    t_lqr = time.perf_counter() - t
    sm = specimen.structure_model()
    cases = {"uncontrolled": uncontrolled_case(specimen), "passive": passive_case(specimen, sm),
             "pca": pca_case(specimen, design.gains),  # type: ignore[arg-type]
             "lqr": lqr_case(specimen, lqr.K, sm)}
    table_cases = dict(cases)
    if sec.paper_ok:
        table_cases["pca_paper_gains"] = pca_case(specimen, PAPER_GAINS)
    table = response_table(table_cases)
    f1 = float(specimen.system.building.natural_frequencies_hz()[0])
    phases = [_phase_at(_atmd_phase_cases(specimen, table_cases, i), f1) for i in range(n)]
    t_frf = time.perf_counter() - t

    mc = None
    t_mc = 0.0
    if args.check_robustness:
        m = args.check_robustness
        _progress(f"Monte Carlo over {m} models drawn from the error set (seed {args.seed}) ...")
        t = time.perf_counter()
        sets: dict[str, tuple[PhaseGains, ...]] = {"designed": design.gains}
        if design.nominal_gains != design.gains:
            sets["nominal_optimum"] = design.nominal_gains
        if sec.paper_row:
            sets["paper"] = (PAPER_GAINS,)
        mc = _monte_carlo(specimen, sets, m, args.seed)
        t_mc = time.perf_counter() - t

    _write_gains(specimen, design, kind, out)
    plots: list[str] = []
    t_plot = 0.0
    if not args.no_plots:
        t = time.perf_counter()
        plots = _plots(specimen, design, sec, cases, out)
        t_plot = time.perf_counter() - t

    result = _result(args, specimen, Path(config), design, sec, table, lqr, phases, t_design)
    result.update({"margin": {"max_spectral_radius": rho_max, "min_damping_ratio": zeta_min},
                   "out_dir": str(out), "files": ["gains.yaml", "report.txt", *plots]})
    result["lqr"]["time_s"] = t_lqr
    if mc is not None:
        result["monte_carlo"] = mc
    if filter_design is not None:
        result["filter_design"] = filter_design.as_dict()
    timing = {"design": t_design, "sweeps+robustness+map": t_sweep, "lqr+frf": t_frf,
              "monte carlo": t_mc, "plots": t_plot}
    result["timing_s"] = timing
    result["elapsed_s"] = time.perf_counter() - t_start
    report = _report_text(specimen, result, table)
    if filter_design is not None:
        # The gains above were designed with this filter (the config's was replaced).
        report = "\n".join(["filter (--design-filter; the config's filter replaced):",
                            *(f"  {line}" for line in filter_design.report_lines()), "", report])
    (out / "report.txt").write_text(report)
    print(json.dumps(result) if args.json else report)
    return 0


def _phase_at(cases: dict[str, LoopCase], f1: float) -> dict[str, float]:
    """The ATMD's stroke phase against its floor at ``f1`` (Hz), deg, per case that has a stroke."""
    return {k: float(atmd_phase_deg(c, np.array([f1]))[0]) for k, c in cases.items()}


@dataclass(frozen=True)
class _Sections:
    """What the report, the JSON and the plots share, computed once for any number of ATMDs.

    ``paper_row``: the specimen has one ATMD, so the paper's gains are a row of every table;
    ``paper_ok``: they also give a stable loop there. ``ranges``, ``maps``, ``points``: per ATMD."""

    paper_row: bool
    paper_ok: bool
    ranges: list[dict[str, StableRange]]
    paper_ranges: dict[str, StableRange] | None
    stack: ModelStack
    robustness: dict[str, Any]
    nominal_robustness: dict[str, Any]
    delay: dict[str, Any]
    maps: list[StabilityMap]
    points: list[dict[str, PhaseGains]]


def _sections(specimen: Specimen, design: GainDesign) -> _Sections:
    model = specimen.complete_model()
    n = specimen.n_atmds
    n_states = model.A.shape[0]
    paper_row = n == 1
    paper_ok = paper_row and design.paper_gains_stable
    n_curve = plot_resolution(n_states, 241, 61)
    ranges = []
    for i in range(n):
        ranges.append(stable_ranges(model, design.gains, n_curve, atmd=i))
        report_progress("stable ranges", i + 1, unit="ATMD")
    paper_ranges = stable_ranges(model, PAPER_GAINS, n_curve) if paper_ok else None
    stack = design.check_set if design.check_set is not None else check_models(specimen)
    robustness = {**_robustness_section(specimen, design, stack, paper_row, paper_ok),
                  **robustness_report(specimen, design.gains, stack)}
    nominal_robustness = (robustness if design.nominal_gains == design.gains
                          else robustness_report(specimen, design.nominal_gains, stack))
    delay_sets: dict[str, Any] = {"designed": design.gains, "nominal_optimum": design.nominal_gains}
    if paper_row:
        delay_sets["paper_gains"] = PAPER_GAINS if paper_ok and is_paper_specimen(specimen) else None
    delay = delay_margin_section(model, delay_sets, specimen.design.robustness.command_delay_samples)
    rs = specimen.design.robustness
    maps, points = [], []
    for i, (g, gn) in enumerate(zip(design.gains, design.nominal_gains, strict=True)):
        pts = {"paper": PAPER_GAINS} if paper_row else {}
        pts.update({"nominal_optimum": gn, "designed": g})
        # Wide enough to show the Ga and ga boundaries past every point and the robustness segments.
        Ga_top = 1.4 * max(rs.Ga_scale * g.Ga, *(p.Ga for p in pts.values()))
        ga_top = 2.0 * max(rs.ga_scale * g.ga, *(p.ga for p in pts.values()))
        maps.append(stability_map(model, Ga_top, ga_top, plot_resolution(n_states, 81, 21, 2),
                                  plot_resolution(n_states, 61, 16, 2), design.gains, atmd=i))
        points.append(pts)
    return _Sections(paper_row, paper_ok, ranges, paper_ranges, stack, robustness, nominal_robustness,
                     delay, maps, points)


def _robustness_section(specimen: Specimen, design: GainDesign, stack: ModelStack, paper_row: bool,
                        paper_ok: bool) -> dict[str, Any]:
    """``robustness`` of the JSON: the designed gains' margins at the top level, the nominal
    optimum's (and on a one-ATMD specimen the paper's) beside them, the constraints and the error
    set; :func:`robustness_report`'s verdict is merged in by the caller."""
    spec = specimen.design.robustness
    names = specimen.names
    mine = gains_robustness(specimen, design.gains, stack)
    same = design.nominal_gains == design.gains
    sections: dict[str, Any] = {
        "design": "robust" if design.robust else "nominal",
        "gains": _gains_json(names, design.gains),
        "cost_J": design.cost_J,
        **mine,
        "cost_of_robustness_pct": design.cost_of_robustness_pct,
        "required": {"Ga_scale": spec.Ga_scale, "ga_scale": spec.ga_scale,
                     "Ga_up_db": 20 * math.log10(spec.Ga_scale), "ga_up_db": 20 * math.log10(spec.ga_scale),
                     "command_delay_samples": spec.command_delay_samples},
        "active_constraints": list(design.active),
        "constraints": [{"name": c.name, "value": c.value, "limit": c.limit, "active": c.active}
                        for c in design.constraints],
        "decided_by": design.decided_by,
        "nominal_optimum": {"gains": _gains_json(names, design.nominal_gains),
                            "cost_J": design.cost_J_nominal, "margin_reason": design.nominal_decided_by,
                            **(mine if same else gains_robustness(specimen, design.nominal_gains, stack))},
        "error_set": error_set_description(specimen, spec, stack),
    }
    if paper_row:
        sections["paper_gains"] = {"gains": _gains_dict(PAPER_GAINS), "stable": paper_ok,
                                   "cost_J": _finite(design.cost_J_paper_gains),
                                   **gains_robustness(specimen, PAPER_GAINS, stack)}
    return sections


def _map_section(smap: StabilityMap, points: dict[str, PhaseGains]) -> dict[str, Any]:
    return {**smap.as_dict(), "points": {k: _gains_dict(v) for k, v in points.items()}}


def _limits_section(specimen: Specimen, design: GainDesign) -> dict[str, Any] | None:
    """``response_limits`` of the JSON: the config's limits and, per limit, the RMS under the
    design excitation and the peak it implies (RMS · peak factor), designed and nominal (None
    without the section)."""
    lim = specimen.design.response_limits
    if lim is None:
        return None

    def rows(rms: tuple[tuple[str, float, float], ...]) -> list[dict[str, Any]]:
        return [{"name": n, "rms": r, "rms_limit": lv, "peak": r * lim.peak_factor,
                 "peak_limit": lv * lim.peak_factor} for n, r, lv in rms]

    return {**lim.as_dict(), "designed": rows(design.response_rms),
            "nominal_optimum": rows(design.nominal_response_rms)}


def _write_gains(specimen: Specimen, design: GainDesign, kind: str, out: Path) -> None:
    """``DIR/gains.yaml``: the one-ATMD form ``gains: {Ga, ga}`` for one ATMD, ``gains: {<name>:
    {Ga, ga}}`` for several (both read by the loader and ``simulate --gains``)."""
    if design.paper_gains_stable:
        note = f"J at the paper's gains {design.cost_J_paper_gains:.8g}"
    elif specimen.n_atmds == 1:
        note = "the paper's gains are unstable on this specimen"
    else:
        note = f"passive {design.cost_J_passive:.8g}"
    comment = (f"PCA-ATMD gains designed by `pcatmd design` ({kind}) for {specimen.name}\n"
               f"J = {design.cost_J:.8g} ({note}); {design.decided_by}")
    text = (gains_parameter_file_text(design.gains[0], comment) if not specimen.list_form
            else atmd_gains_parameter_file_text(specimen.names, design.gains, comment))
    (out / "gains.yaml").write_text(text)


def _result(args: argparse.Namespace, specimen: Specimen, config: Path, design: GainDesign, sec: _Sections,
            table: dict[str, dict[str, float]], lqr: Any, phases: list[dict[str, float]],
            t_design: float) -> dict[str, Any]:
    """The JSON object, any number of ATMDs: per-ATMD rows in ``atmds``; for one ATMD its row
    again under the keys of the one-ATMD form (``gains``, ``stable_range_pct``, ``stability_map``,
    ``atmd_phase_first_mode_deg``) with the paper's gains beside it."""
    building = specimen.system.building
    rs = specimen.design.robustness
    atmds = []
    for i, e in enumerate(specimen.entries):
        g = design.gains[i]
        atmds.append({
            "name": e.name, "floor": int(e.atmd.floor), "target_mode": int(e.target_mode),
            "filter_designed": bool(e.filter_designed), "filter_sos": e.filter.sos.reshape(-1).tolist(),
            "Ga": g.Ga, "ga": g.ga, "velocity_loop_fraction": design.velocity_loop_fraction[i],
            "stable_range_pct": {k: _ranges_dict(v) for k, v in sec.ranges[i].items()},
            "atmd_phase_first_mode_deg": phases[i].get("pca"),
            "stability_map": _map_section(sec.maps[i], sec.points[i]),
        })
    result: dict[str, Any] = {
        "specimen": specimen.name,
        "config": str(config),
        "natural_frequencies_hz": [float(x) for x in building.natural_frequencies_hz()],
        "modal_participation_pct": [float(x) for x in building.modal_participation_pct()],
        "design": "robust" if design.robust else "nominal",
        "strategy": design.strategy,
        "structure": STRATEGY_TEXT[design.strategy],
        "start": args.start,
        "atmds": atmds,
        "cost_J": design.cost_J,
        "cost_J_passive": _finite(design.cost_J_passive),
        "cost_J_nominal_optimum": design.cost_J_nominal,
        "cost_of_robustness_pct": design.cost_of_robustness_pct,
        "spectral_radius": design.spectral_radius,
        "min_damping_ratio": design.min_damping_ratio,
        "margin_active": design.margin_active,
        "margin_reason": design.decided_by,
        "decided_by": design.decided_by,
        "active_constraints": list(design.active),
        "constraints": [{"name": c.name, "value": c.value, "limit": c.limit, "active": c.active}
                        for c in design.constraints],
        "relative_gradient": design.relative_gradient,
        "iterations": design.iterations,
        "evaluations": design.evaluations,
        "design_time_s": t_design,
        "optimiser_time_s": design.elapsed_s,
        "robustness": sec.robustness,
        "required": {"Ga_scale": rs.Ga_scale, "ga_scale": rs.ga_scale,
                     "command_delay_samples": rs.command_delay_samples},
        "delay_margin": sec.delay,
        "nominal_optimum": {"gains": _gains_list(specimen.names, design.nominal_gains),
                            "cost_J": design.cost_J_nominal, "decided_by": design.nominal_decided_by,
                            "robustness": sec.nominal_robustness},
        "h2_norms": {k: {"roof_disp": v["h2_disp"], "roof_abs_acc": v["h2_acc"]} for k, v in table.items()},
        "h2_roof_abs_acc": {k: v["h2_acc"] for k, v in table.items()},
        "frf_peaks": {k: {"roof_disp": v["peak_disp"], "roof_disp_hz": v["peak_disp_hz"],
                          "roof_abs_acc": v["peak_acc"], "roof_abs_acc_hz": v["peak_acc_hz"]}
                      for k, v in table.items()},
        "lqr": {"structure": "full state, every ATMD", "q_scale": lqr.q_scale, "h2_roof_abs_acc": lqr.h2,
                "matched_to": lqr.h2_target},
    }
    limits = _limits_section(specimen, design)
    if limits is not None:  # design.response_limits (none on the paper's specimen: JSON unchanged)
        result["response_limits"] = limits
    if sec.paper_row:
        # The one ATMD's row under the one-ATMD form's keys, the paper's gains beside it.
        result.update({
            "gains": _gains_dict(design.gains[0]),
            "paper_gains": _gains_dict(PAPER_GAINS),
            "paper_gains_stable": sec.paper_ok,
            "cost_J_paper_gains": _finite(design.cost_J_paper_gains),
            "stable_range_pct": {
                "designed_gains": atmds[0]["stable_range_pct"],
                "paper_gains": (None if sec.paper_ranges is None
                                else {k: _ranges_dict(v) for k, v in sec.paper_ranges.items()}),
            },
            "stability_map": atmds[0]["stability_map"],
            "atmd_phase_first_mode_deg": phases[0]["pca"],
            "atmd_phase_first_mode_deg_paper_gains": phases[0].get("pca_paper_gains"),
        })
    return result


def _robustness_lines(r: dict[str, Any]) -> list[str]:
    """The designed gains' margins beside the nominal optimum's (and the paper's, one ATMD): one
    block of gain and gain-margin rows per ATMD, then the check set's figures."""
    rb = r["robustness"]
    cols = [rb, rb["nominal_optimum"]]
    heads = ["designed", "nominal opt."]
    if "paper_gains" in rb:
        cols.append(rb["paper_gains"])
        heads.append("paper gains")
    req, es = rb["required"], rb["error_set"]
    n = len(r["atmds"])

    def worst(c: dict[str, Any]) -> str:
        return f"{c['worst_case_spectral_radius']['value']:.6f}" if c["worst_case_spectral_radius"] else "-"

    def zeta(c: dict[str, Any]) -> str:
        z = c["min_damping_ratio"]
        if not z:
            return "-"
        return f"{z['value']:.5f}" if z["over_stable_models"] == z["models"] else "some unstable"

    def frac(c: dict[str, Any]) -> str:
        return "-" if c["stable_fraction"] is None else f"{100 * c['stable_fraction']:.1f} %"

    def pair(c: dict[str, Any], i: int) -> str:
        g = c["gains"] if isinstance(c["gains"], dict) else c["gains"][i]
        return f"{g['Ga']:.1f}, {g['ga']:.4f}"

    def margin(key: str, cell: Any) -> Any:
        return lambda c: cell(c["gain_margin_db"][key])

    rows: list[tuple[str, Any]] = []
    for i in range(n):
        tag = "" if n == 1 else f"[{i + 1}]"
        rows += [
            (f"Ga, ga{tag}", lambda c, i=i: pair(c, i)),
            (f"Ga{tag} stable range (% of the point)", margin(f"Ga{tag}", _cell_range)),
            (f"Ga{tag} gain margin down / up (dB)", margin(f"Ga{tag}", _cell_db)),
            (f"ga{tag} stable range (% of the point)", margin(f"ga{tag}", _cell_range)),
            (f"ga{tag} gain margin down / up (dB)", margin(f"ga{tag}", _cell_db)),
        ]
    rows += [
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
    label_w = max(34, *(len(label) + 1 for label, _ in rows))
    lines.append(f"  {'':{label_w}s}" + "".join(f"{h:>{width}s}" for h in heads))
    lines += [f"  {label:{label_w}s}" + "".join(f"{cell(c):>{width}s}" for c in cols) for label, cell in rows]
    lines += [
        f"  cost of robustness: J {rb['cost_of_robustness_pct']:+.4f} % against the nominal optimum",
        f"  decided by: {rb['decided_by']}",
        f"  margins of design.robustness ({'imposed' if rb['design'] == 'robust' else 'checked'}): "
        + _robust_line(rb),
    ]
    w = rb["worst_case_spectral_radius"]
    if w and w["value"] >= 1.0 - 1e-6:
        # "met with room" is about the radius asked for; a worst model on the unit circle has none.
        lines.append(f"  warning: the check set's worst spectral radius is {w['value']:.7f}, on the unit "
                     "circle: that model is at best marginally stable, with no stability margin (the "
                     "spectral-radius limit allows it: keep --max-spectral-radius / "
                     "design.max_spectral_radius below 1)")
    for name, c in zip(heads, cols, strict=True):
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
    if "paper_gains" in rb and not r["paper_gains_stable"]:
        lines.append("  the paper's gains (Ga = 420.7233, ga = 0.9026) are UNSTABLE on this specimen")
    return lines


def _monte_carlo(specimen: Specimen, gains: dict[str, tuple[PhaseGains, ...]], n: int,
                 seed: int, record: str = "el_centro", pga_gal: float = 65.0) -> dict[str, Any]:
    """``--check-robustness N``: N models drawn uniformly from the error set
    (:func:`pcatmd_control.design.robustness.draw_models`), per gain set (one ``(Ga, ga)`` per
    ATMD) the fraction with a Schur-stable loop and the worst spectral radius, and roof and
    worst-floor RL1/RL2 (Eqs. 19-20) on ``record`` at ``pga_gal`` over the stable models (the
    offline simulator, the sampled-data loop, accelerometer noise seed 0 as ``pcatmd simulate``),
    each against that model's own uncontrolled response."""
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


def _monte_carlo_lines(mc: dict[str, Any]) -> list[str]:
    lines = ["", f"Monte Carlo check: {mc['n_models']} models drawn uniformly from the error set "
                 f"(seed {mc['seed']})",
             f"  RL1/RL2 on {mc['record']} at {mc['pga_gal']:g} gal over the stable models (offline "
             f"simulator, sampled-data loop, noise seed {mc['noise']['seed']})"]
    for name in ("designed", "nominal_optimum", "paper"):
        if name not in mc:
            continue
        m = mc[name]
        label = "paper gains" if name == "paper" else name.replace("_", " ")
        lines.append(f"  {label:15s} stable {100 * m['stable_fraction']:.1f} % "
                     f"({m['stable_count']}/{mc['n_models']}); worst spectral radius "
                     f"{m['worst_spectral_radius']:.6f}")
        for key in ("RL1_pct", "RL2_pct", "worst_floor_RL1_pct"):
            v = m.get(key)
            if v:
                lines.append(f"    {key[:-4]} %: min {v['min']:.1f}, median {v['median']:.1f}, "
                             f"max {v['max']:.1f}")
    lines.append(f"  time: {mc['elapsed_s']:.1f} s")
    return lines


def _report_text(specimen: Specimen, r: dict[str, Any], table: dict[str, dict[str, float]]) -> str:
    fmt = lambda xs, f="{:.4f}": ", ".join(f.format(x) for x in xs)  # noqa: E731
    n = len(r["atmds"])
    lines = [
        f"PCA-ATMD design -- {r['specimen']}",
        f"config: {r['config']}",
        "",
        f"natural frequencies (Hz): {fmt(r['natural_frequencies_hz'])}",
        f"modal mass participation (%): {fmt(r['modal_participation_pct'], '{:.2f}')}",
    ]
    for e in specimen.entries:
        b, a = e.filter.transfer_function()
        label = ("filter (direct form it implies): " if n == 1
                 else f"filter of {e.name} ({'designed' if e.filter_designed else 'from the config'}): ")
        lines += [f"{label}b = [{fmt(b, '{:.7e}')}]", f"{'':{len(label)}s}a = [{fmt(a, '{:.8f}')}]"]
    lines.append("")
    start = f"start: {r['start']}" if n == 1 else r["structure"].split(" (")[0]
    for row in r["atmds"]:
        tag = "" if n == 1 else f" {row['name']} (floor {row['floor']}, mode {row['target_mode']})"
        lines.append(f"designed gains ({r['design']}, {start}){tag}: Ga = {row['Ga']:.4f} N·s/m, "
                     f"ga = {row['ga']:.6f} s; Ga·Δt/(md+mi) = {row['velocity_loop_fraction']:.3g}")
    J_parts = [f"J at designed gains = {r['cost_J']:.10g}"]
    if "paper_gains" in r:
        lines.append(f"paper gains:                    Ga = {r['paper_gains']['Ga']:.4f} N·s/m, "
                     f"ga = {r['paper_gains']['ga']:.6f} s")
        J_parts.append("J at paper gains = " + (
            f"{r['cost_J_paper_gains']:.10g}" if r["cost_J_paper_gains"] is not None
            else "- (the paper's gains are unstable on this specimen)"))
    J_parts.append(f"J at the nominal optimum = {r['cost_J_nominal_optimum']:.10g}")
    if r["cost_J_passive"] is not None:
        J_parts.append(f"passive (u = 0) {r['cost_J_passive']:.10g}")
    effort = (f"relative gradient {r['relative_gradient']:.2e}; " if r["relative_gradient"] is not None
              else "") + f"{r['iterations']} iterations" + (
        f", {r['evaluations']} evaluations" if r["evaluations"] else "")
    lines += [
        "; ".join(J_parts),
        f"spectral radius of A+BGV = {r['spectral_radius']:.7f}; smallest damping ratio "
        f"{r['min_damping_ratio']:.4g}; {effort}",
        f"margin (max spectral radius {r['margin']['max_spectral_radius']}, min damping ratio "
        f"{r['margin']['min_damping_ratio']}): {'ACTIVE' if r['margin_active'] else 'not active'}",
        f"  {r['margin_reason']}",
        "",
        *_robustness_lines(r),
        "",
        *delay_margin_lines(r["delay_margin"]),
        "",
    ]
    lim = r.get("response_limits")
    if lim is not None:
        lines.append(f"response limits (design.response_limits; white ground acceleration G0 = "
                     f"{lim['ground_psd_m2_s3']:g} m²/s³, peak factor {lim['peak_factor']:g}):")
        for row in lim["designed"]:
            unit = ("m" if row["name"].startswith("stroke") else
                    "m/s" if row["name"].startswith("velocity") else "N")
            lines.append(f"  {row['name']:<18} RMS {row['rms']:.4g} {unit} -> peak {row['peak']:.4g} {unit} "
                         f"(limit {row['peak_limit']:.4g} {unit})")
        lines.append("")
    lines.append("stable ranges (% of the point, other gain fixed):")
    # None: stable up to where the sweep stops (stability.MAX_PCT), not "inf" -- the robustness
    # table's exact ranges can end above it (e.g. 4996.8 %).
    rg = lambda x: f">{MAX_PCT:g}" if x is None else f"{x:.1f}"  # noqa: E731
    range_rows = [("designed_gains" if n == 1 else row["name"], row["stable_range_pct"])
                  for row in r["atmds"]]
    if "paper_gains" in r:
        range_rows.append(("paper_gains", r["stable_range_pct"]["paper_gains"]))
    for k, v in range_rows:
        if v is None:
            lines.append(f"  {k:15s} unstable at the point itself")
            continue
        lines.append(f"  {k:15s} Ga: {rg(v['Ga'][0])} .. {rg(v['Ga'][1])} %   "
                     f"ga: {rg(v['ga'][0])} .. {rg(v['ga'][1])} %")
    f1 = r["natural_frequencies_hz"][0]
    lines.append("")
    for row in r["atmds"]:
        tag = "" if n == 1 else f" {row['name']}"
        text = f"ATMD{tag} phase (stroke vs floor) at {f1:.3f} Hz: {row['atmd_phase_first_mode_deg']:.1f} deg"
        if "paper_gains" in r:
            paper_phase = r["atmd_phase_first_mode_deg_paper_gains"]
            text += f" (paper gains: {'unstable' if paper_phase is None else f'{paper_phase:.1f} deg'})"
        lines.append(text)
    lines += [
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
        "timing (s): " + ", ".join(f"{k} {v:.3f}" for k, v in r["timing_s"].items())
        + f"; total {r['elapsed_s']:.2f}",
        f"files: {', '.join(r['files'])}",
    ]
    return "\n".join(lines) + "\n"


def _plots(specimen: Specimen, design: GainDesign, sec: _Sections, cases: dict[str, LoopCase],
           out: Path) -> list[str]:
    """The design plots, one panel (or line) per ATMD: the roof FRFs (Figs. 10-11), each ATMD's
    stroke phase (Fig. 12), its Ga and ga sweeps (Figs. 13-14), its stability map (its own
    (Ga, ga), the others at theirs) and its filter (Fig. 9)."""
    from pcatmd_sim.plots import design as dp

    _progress(f"writing plots to {out}/ ...")
    files = [p.name for p in dp.plot_frfs(cases, out)]
    f1 = float(specimen.system.building.natural_frequencies_hz()[0])
    rs = specimen.design.robustness
    labels = [f"{e.name} (floor {e.atmd.floor})" for e in specimen.entries]
    phases = [(lb, _atmd_phase_cases(specimen, cases, i)) for i, lb in enumerate(labels)]
    files.append(dp.plot_atmd_phases(phases, out, f1).name)
    files += [p.name for p in dp.plot_stability(sec.ranges, labels, out)]
    files.append(dp.plot_stability_maps(sec.maps, sec.points, labels, out, (rs.Ga_scale, rs.ga_scale)).name)
    files.append(dp.plot_filter_bodes(list(specimen.filters), labels, specimen.dt, out).name)
    return files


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
