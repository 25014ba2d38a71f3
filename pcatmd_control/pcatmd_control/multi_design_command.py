"""``pcatmd design`` on a config with several ATMDs (the list form ``specimen.atmds``).

Designs every ATMD's ``(Ga, ga)`` at once with the decentralised structure
(:func:`pcatmd_control.design.decentralised_design.design_decentralised_gains`; each ATMD's filter is the
config's, or designed by the loader for its target mode): robust by default (issue 10's margins of
``design.robustness`` imposed per ATMD), ``--nominal`` the unconstrained optimum; the response
limits of ``design.response_limits`` are constraints of both. Then the centralised H2-matched LQR
baseline, each ATMD's stable ranges, ``--check-robustness N`` (N models drawn from the error set:
stable fractions and, with pcatmd_sim installed, RL1/RL2 on El Centro at 65 gal), and writes
``DIR/gains.yaml`` (``gains: {<name>: {Ga, ga}}``, a ROS 2 ``--params-file`` that ``simulate
--gains`` and the list-form loader read), ``DIR/report.txt`` and the plots (``frf_*.png`` of the
roof; ``atmd_phase.png``, ``stability_sweeps.png``, ``stability_map.png``, ``filter_bode.png``
with one panel or line per ATMD); ``--json`` prints one object.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from pcatmd_control.config.output_dir import prepare_output_dir
from pcatmd_control.config.specimen import Specimen, atmd_gains_parameter_file_text
from pcatmd_control.design.decentralised_design import (
    DecentralisedDesign,
    centralised_lqr,
    design_decentralised_gains,
    robustness_report,
)
from pcatmd_control.design.progress import report as report_progress
from pcatmd_control.design.progress import stage as progress_stage
from pcatmd_control.design.stability import stability_map_of_atmd, stable_ranges_of_atmd
from pcatmd_control.law.command_delay import delay_margin_lines, delay_margin_section
from pcatmd_control.model.blas import one_blas_thread
from pcatmd_control.model.complete_model import PhaseGains
from pcatmd_control.model.frequency_response import (
    LoopCase,
    h2_norm,
    lqr_case,
    passive_case,
    pca_case,
    uncontrolled_case,
)

from .errors import ConfigError


def run_multi_design(args: argparse.Namespace, specimen: Specimen, config: Path) -> int:
    """The ``design`` command for several ATMDs (module docstring), on one BLAS thread."""
    with one_blas_thread():
        return _run(args, specimen, config)


def _gains_list(names: tuple[str, ...], gains: tuple[PhaseGains, ...]) -> list[dict[str, Any]]:
    return [{"name": n, "Ga": g.Ga, "ga": g.ga} for n, g in zip(names, gains, strict=True)]


def _limits_section(specimen: Specimen, design: DecentralisedDesign) -> dict[str, Any] | None:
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


def _multi_monte_carlo(specimen: Specimen, gains: dict[str, tuple[PhaseGains, ...]], n: int,
                       seed: int, record: str = "el_centro", pga_gal: float = 65.0) -> dict[str, Any]:
    """``--check-robustness N`` for several ATMDs: N models drawn uniformly from the error set
    (:func:`pcatmd_control.design.robustness.draw_models`), per gain set the fraction with a Schur-stable
    loop and the worst spectral radius; with pcatmd_sim installed also roof and worst-floor RL1/RL2
    on ``record`` at ``pga_gal`` over the stable models (its offline N-ATMD simulator, the
    sampled-data loop, accelerometer noise seed 0 as ``pcatmd simulate``), each against that
    model's own uncontrolled response."""
    from pcatmd_control.design.robustness import draw_models, stability_fractions

    t = time.perf_counter()
    stack = draw_models(specimen, n, seed)
    stab = stability_fractions(specimen, stack, gains)  # type: ignore[arg-type]
    out: dict[str, Any] = {"n_models": n, "seed": seed}
    for name, st in stab.items():
        out[name] = {k: v for k, v in st.items() if k != "spectral_radius"}
    try:
        from pcatmd_sim.plant.metrics import rl1, rl2
        from pcatmd_sim.plant.offline import atmds_noise, simulate_atmds
        from pcatmd_sim.plant.run_inputs import load_input
        from pcatmd_sim.plant.sensor_noise import DEFAULT_NOISE_STD
    except ModuleNotFoundError as err:
        out["simulation"] = f"not available ({err.name} not installed): stability only"
        out["elapsed_s"] = time.perf_counter() - t
        return out
    xg = np.asarray(load_input(specimen, record, pga_gal).accel, dtype=float)
    noise = atmds_noise(xg.size, specimen.n_atmds, DEFAULT_NOISE_STD, 0)
    per: dict[str, dict[str, list[float]]] = {k: {"RL1": [], "RL2": [], "worst_floor_RL1": []} for k in gains}
    for j, pert in enumerate(stack.perturbations):
        spec = pert.apply(specimen)
        unc = simulate_atmds(spec, xg, "uncontrolled")
        for name, g in gains.items():
            if not stab[name]["spectral_radius"][j] < 1.0:
                continue
            r = simulate_atmds(spec, xg, "pca_atmd", g, noise=noise)
            per[name]["RL1"].append(rl1(r.roof_abs_accel, unc.roof_abs_accel))
            per[name]["RL2"].append(rl2(r.roof_abs_accel, unc.roof_abs_accel))
            per[name]["worst_floor_RL1"].append(min(rl1(r.floor_abs_accel[:, f], unc.floor_abs_accel[:, f])
                                                    for f in range(r.floor_abs_accel.shape[1])))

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


def _run(args: argparse.Namespace, specimen: Specimen, config: Path) -> int:
    t_start = time.perf_counter()
    from .design_command import margin_from_args

    margin, rho_max, zeta_min = margin_from_args(args, specimen)
    if args.start != "neutral":
        raise ConfigError("--start: only 'neutral' for several ATMDs (the paper's gains are for one)")
    out: Path = args.out
    prepare_output_dir(out)
    kind = "nominal" if args.nominal else "robust"
    print(f"pcatmd design: {specimen.n_atmds} ATMDs, all gains at once (decentralised, {kind}) ...",
          file=sys.stderr, flush=True)
    with progress_stage(f"decentralised search ({kind}, {specimen.n_atmds} ATMDs)"):
        design = design_decentralised_gains(specimen, margin, robust=not args.nominal)
    print(f"pcatmd design: J = {design.cost_J:.8g} ({design.elapsed_s:.1f} s); centralised LQR matched to "
          "the PCA-ATMDs' H2 norm ...", file=sys.stderr, flush=True)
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
    print(f"pcatmd design: stable ranges of the {specimen.n_atmds} ATMDs ...", file=sys.stderr, flush=True)
    ranges = []
    for i in range(specimen.n_atmds):
        ranges.append(stable_ranges_of_atmd(model, design.gains, i))
        report_progress("stable ranges", i + 1, unit="ATMD")
    t_ranges = time.perf_counter() - t
    nominal_rob = (design.robustness if not design.robust or design.nominal_gains == design.gains
                   else robustness_report(specimen, design.nominal_gains, design.check_set))
    mc = None
    if args.check_robustness:
        n = args.check_robustness
        print(f"pcatmd design: Monte Carlo over {n} models drawn from the error set (seed {args.seed}) ...",
              file=sys.stderr, flush=True)
        sets = {"designed": design.gains}
        if design.nominal_gains != design.gains:
            sets["nominal_optimum"] = design.nominal_gains
        mc = _multi_monte_carlo(specimen, sets, n, args.seed)
    comment = (f"PCA-ATMD gains designed by `pcatmd design` ({kind}) for {specimen.name}\n"
               f"decentralised, all {specimen.n_atmds} at once: J = {design.cost_J:.8g} "
               f"(passive {design.cost_J_passive:.8g}); {design.decided_by}")
    (out / "gains.yaml").write_text(atmd_gains_parameter_file_text(specimen.names, design.gains, comment))
    plots: list[str] = []
    t = time.perf_counter()
    if not args.no_plots:
        plots = _plots(specimen, design, cases, ranges, out)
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
        "response_limits": _limits_section(specimen, design),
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
    report = _report(result)
    (out / "report.txt").write_text(report)
    print(json.dumps(result) if args.json else report)
    return 0


def _plots(specimen: Specimen, design: DecentralisedDesign, cases: dict[str, LoopCase],
           ranges: list[dict[str, Any]], out: Path) -> list[str]:
    """The design plots for several ATMDs: the roof FRFs, and one figure per kind with one panel
    (or line) per ATMD: its phase, its stability sweeps, its stability map (its own (Ga, ga), the
    others at theirs) and its filter's Bode plot."""
    from . import design_plots as dp

    print(f"pcatmd design: writing plots to {out}/ ...", file=sys.stderr, flush=True)
    files = [p.name for p in dp.plot_frfs(cases, out)]
    model = specimen.complete_model()
    f1 = float(specimen.system.building.natural_frequencies_hz()[0])
    rs = specimen.design.robustness
    labels = [f"{e.name} (floor {e.atmd.floor})" for e in specimen.entries]
    phases = [(lb, _atmd_phase_cases(specimen, cases, i)) for i, lb in enumerate(labels)]
    files.append(dp.plot_atmd_phases(phases, out, f1).name)
    files.append(dp.plot_stability_atmds(ranges, labels, out).name)
    smaps = [stability_map_of_atmd(model, design.gains, i, 1.4 * max(rs.Ga_scale * g.Ga, gn.Ga),
                                   2.0 * max(rs.ga_scale * g.ga, gn.ga))
             for i, (g, gn) in enumerate(zip(design.gains, design.nominal_gains, strict=True))]
    points = [{"nominal_optimum": gn, "designed": g} for g, gn in zip(design.gains, design.nominal_gains,
                                                                     strict=True)]
    files.append(dp.plot_stability_maps(smaps, points, labels, out, (rs.Ga_scale, rs.ga_scale)).name)
    files.append(dp.plot_filter_bodes(list(specimen.filters), labels, specimen.dt, out).name)
    return files


def _report(r: dict[str, Any]) -> str:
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
            unit = "m" if row["name"].startswith("stroke") else "N"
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
