"""``pcatmd benchmark delay``: what the delay margin costs, RL2 on the paper's seven records.

Three gain sets designed in this run for the specimen (``config/paper_specimen.yaml``): the robust
default (its ``design.robustness``, with ``command_delay_samples`` D, default 2), the baseline --
the same robust design without the delay margin (D = 0, the default before it) -- and the
``--nominal`` optimum. Each runs the seven records of ``./pcatmd simulate --record all`` (Table 4's
PGA, accelerometer noise seed 0, offline simulator, sampled-data loop); printed per record: RL1 and
RL2 (%) and the ratio RL2 / RL2 of the baseline (higher is better), and per gain set the delay
margin (samples, ms: the sampled loop stays stable with the command held that many extra samples,
:mod:`pcatmd_control.law.command_delay`). Deterministic: ``repeats`` does not apply (one run), and
``quick`` runs El Centro only.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from pcatmd_control.config.specimen import default_config_path, load_specimen
from pcatmd_control.design.gain_design import design_phase_gains
from pcatmd_control.law.command_delay import delay_margin_report

from pcatmd_sim.bench import stats
from pcatmd_sim.ground_motions import PAPER_CASES, load_record
from pcatmd_sim.plant.metrics import building_weight, record_metrics, reference_floor
from pcatmd_sim.plant.offline import simulate_all
from pcatmd_sim.plant.sensor_noise import DEFAULT_NOISE_STD, accelerometer_noise


def run_benchmark(print_fn: Callable[..., None] = print, quick: bool = False, repeats: int = 3) -> dict:
    """RL1 / RL2 per record and gain set, RL2 ratios against the design without the delay margin."""
    before = stats.machine_state()
    specimen = load_specimen(default_config_path())
    D = specimen.design.robustness.command_delay_samples
    no_delay = dataclasses.replace(specimen, design=dataclasses.replace(
        specimen.design, robustness=dataclasses.replace(specimen.design.robustness, command_delay_samples=0)))
    robust = design_phase_gains(specimen)
    sets = {"robust default": robust.gains, "no delay margin (baseline)": design_phase_gains(no_delay).gains,
            "nominal": robust.nominal.gains}
    model = specimen.complete_model()
    weight = building_weight(specimen)
    floor = reference_floor(DEFAULT_NOISE_STD)  # as `pcatmd simulate` with its default noise
    margins = {name: delay_margin_report(model, g, 10) for name, g in sets.items()}
    for name, g in sets.items():
        m = margins[name]
        unit = "sample" if m["samples"] == 1 else "samples"
        print_fn(f"  {name:28s} Ga {g.Ga:8.2f}, ga {g.ga:.4f}: delay margin {m['samples']} {unit} "
                 f"({m['ms']:g} ms)")
    cases = PAPER_CASES[:1] if quick else PAPER_CASES
    rows = []
    print_fn(f"  {'record':10s} " + "".join(f"{n[:14]:>16s}" for n in sets) + "   RL2 ratio vs baseline")
    for case in cases:
        gm = load_record(case.key, case.pga_gal, specimen.dt)
        noise = accelerometer_noise(gm.accel.size, DEFAULT_NOISE_STD, 0)
        rl = {}
        for name, g in sets.items():
            res = simulate_all(specimen, gm, g, None, noise, cases=("uncontrolled", "pca_atmd"))
            met = record_metrics(res, weight, floor)["pca_atmd"]
            rl[name] = (float(met.RL1_pct), float(met.RL2_pct))
        base = rl["no delay margin (baseline)"][1]
        ratios = {name: v[1] / base for name, v in rl.items()}
        rows.append({"record": case.key, "RL1_pct": {k: v[0] for k, v in rl.items()},
                     "RL2_pct": {k: v[1] for k, v in rl.items()}, "RL2_ratio": ratios})
        print_fn(f"  {case.key:10s} " + "".join(f"{v[0]:7.1f} /{v[1]:6.1f} " for v in rl.values())
                 + "   " + ", ".join(f"{r:.4f}" for r in ratios.values()))
    mean = {k: float(np.mean([r["RL2_pct"][k] for r in rows])) for k in sets}
    mean_rl1 = {k: float(np.mean([r["RL1_pct"][k] for r in rows])) for k in sets}
    base = mean["no delay margin (baseline)"]
    print_fn(f"  {'average':10s} " + "".join(f"{mean_rl1[k]:7.1f} /{mean[k]:6.1f} " for k in sets)
             + "   " + ", ".join(f"{mean[k] / base:.4f}" for k in sets))
    print_fn(f"  (RL1 / RL2 %; ratio = RL2 / RL2 of the design without the delay margin, higher is better; "
             f"required delay margin D = {D} samples)")
    return {
        "about": "RL1/RL2 (%) on the paper's seven records (Table 4 PGA, noise seed 0, offline simulator) of "
                 "the robust default, the same design without the delay margin (baseline) and --nominal; "
                 "RL2_ratio = RL2 / RL2 of the baseline (higher_is_better); deterministic, one run",
        "higher_is_better": True,
        "required_delay_samples": D,
        "gains": {k: {"Ga": g.Ga, "ga": g.ga} for k, g in sets.items()},
        "delay_margin": margins,
        "records": rows,
        "average_RL1_pct": mean_rl1,
        "average_RL2_pct": mean,
        "average_RL2_ratio": {k: mean[k] / base for k in sets},
        "machine_before": before,
        "machine_after": stats.machine_state(),
    }
