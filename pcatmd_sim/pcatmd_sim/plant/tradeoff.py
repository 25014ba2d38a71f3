"""Trade-off curves: what each controller family buys for its effort over the same records.

Each family is one parameter swept, every point run on every record by the offline simulator:
- passive TMD (same device): every device's damping ratio scaled around its H2 optimum, the
  frequencies held at the optimum;
- PCA-ATMD: the acceleration-feedback gain ga scaled (Ga held) around the designed gains (Ga
  alone moves little: the velocity loop tracks the reference either way); the robust design keeps
  the loop stable for ga × [0, 1.25];
- full-state LQR: the weight scale q of Sec. 4.5's structure weight;
- decentralised local-sensor output feedback (:mod:`pcatmd_sim.plant.local_feedback`): the same
  weight scale q, each design warm-started from the previous one.
A point's figures are the mean over the records of roof and worst-floor RL1/RL2 (%), the peak
inter-storey drift and peak roof displacement over their uncontrolled values (Sadek et al. 1997's
quantities), against the largest peak motor force (N) and stroke (m) of any record and device.
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from pcatmd_control.config.specimen import Specimen
from pcatmd_control.design.lqr import lqr_gain
from pcatmd_control.design.passive_tuning import Tuning, energy_weight, optimal_passive, tuned_system
from pcatmd_control.errors import PcatmdError
from pcatmd_control.model.complete_model import PhaseGains

from pcatmd_sim.plant.passive_baselines import record_row, reference_of

#: Scales of each family's parameter around its reference point (1 = the reference).
PASSIVE_ZETA_SCALES = (0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 5.0)
PCA_GA_SCALES = (0.1, 0.25, 0.5, 0.75, 1.0, 1.1, 1.25)
LQR_LOG_Q_STEPS = (-3.0, -2.0, -1.5, -1.0, -0.5, 0.0, 0.5, 1.0)
#: A sweep of a few points per family (the reference and one either side): a quick check's.
FEW = {"passive": (0.5, 1.0, 2.0), "pca": (0.5, 1.0), "lqr": (-1.0, 0.0)}

COLUMNS = ("family", "parameter", "value", "roof_rl1_pct", "roof_rl2_pct", "worst_floor_rl1_pct",
           "worst_floor_rl2_pct", "drift_ratio", "roof_disp_ratio", "peak_motor_force_n", "peak_stroke_m")


def _point(family: str, parameter: str, value: float, specimen: Specimen, resp: dict[str, Any],
           unc: dict[str, Any]) -> dict[str, Any]:
    per = [record_row(resp[n], reference_of(unc[n]), specimen.system) for n in resp]
    drift = [float(np.max(np.abs(resp[n].drift)) / np.max(np.abs(unc[n].drift))) for n in resp]
    roof = [float(np.max(np.abs(resp[n].floor_disp[:, -1])) / np.max(np.abs(unc[n].floor_disp[:, -1])))
            for n in resp]
    out = {"family": family, "parameter": parameter, "value": float(value)}
    for k in ("roof_rl1_pct", "roof_rl2_pct", "worst_floor_rl1_pct", "worst_floor_rl2_pct"):
        out[k] = float(np.mean([p[k] for p in per]))
    out["drift_ratio"] = float(np.mean(drift))
    out["roof_disp_ratio"] = float(np.mean(roof))
    out["peak_motor_force_n"] = max(p["peak_device_force_n"] for p in per)
    out["peak_stroke_m"] = max(p["peak_stroke_m"] for p in per)
    return out


def tradeoff_points(specimen: Specimen, gains: Sequence[PhaseGains], records: Sequence[tuple[str, Any]],
                    simulate: Callable[..., Any], unc: dict[str, Any], lqr_reference_q: float,
                    progress: Callable[[str], None] | None = None, sof_reference_q: float | None = None,
                    few: bool = False) -> list[dict[str, Any]]:
    """Every family's points (module docstring) against the uncontrolled ``unc``
    (:func:`pcatmd_sim.plant.passive_baselines.uncontrolled`); ``lqr_reference_q`` centres the
    LQR sweep, ``sof_reference_q`` the local-sensor feedback's (None: that family is left out);
    ``few``: the :data:`FEW` points only."""
    say = progress or (lambda _line: None)
    zetas = FEW["passive"] if few else PASSIVE_ZETA_SCALES
    gas = FEW["pca"] if few else PCA_GA_SCALES
    log_qs = FEW["lqr"] if few else LQR_LOG_Q_STEPS
    points = []
    opt = optimal_passive(specimen.system, energy_weight(specimen.system, specimen.design.structure_weight))
    say(f"passive: {len(zetas)} damping ratios")
    for s in zetas:
        system = tuned_system(specimen.system,
                              [Tuning(t.frequency_hz, t.damping_ratio * s) for t in opt.tunings])
        spec = replace(specimen, system=system)
        resp = {n: simulate(spec, xg, "passive") for n, xg in records}
        points.append(_point("passive TMD (same device)", "zeta / H2-optimal zeta", s, spec, resp, unc))
    say(f"PCA-ATMD: {len(gas)} acceleration-feedback gains")
    for s in gas:
        g = [PhaseGains(x.Ga, x.ga * s) for x in gains]
        try:
            resp = {n: simulate(specimen, xg, "pca_atmd", gains=g) for n, xg in records}
        except PcatmdError:
            continue  # unstable at this scale: not a point of the curve
        if not all(np.all(np.isfinite(r.roof_abs_accel)) for r in resp.values()):
            continue
        points.append(_point("PCA-ATMD", "ga / designed ga", s, specimen, resp, unc))
    say(f"LQR: {len(log_qs)} weights")
    sm = specimen.structure_model()
    for step in log_qs:
        q = lqr_reference_q * 10.0**step
        try:
            K = lqr_gain(specimen, q, sm)
        except PcatmdError:
            continue
        resp = {n: simulate(specimen, xg, "lqr", lqr_gain=K) for n, xg in records}
        points.append(_point("LQR full state", "q_scale", q, specimen, resp, unc))
    if sof_reference_q is not None:
        from pcatmd_sim.plant.active_baselines import sof_family

        say(f"local-sensor output feedback: {len(log_qs)} weights")
        gain_at, _ = sof_family(specimen)
        for step in log_qs:
            q = sof_reference_q * 10.0**step
            try:
                K = gain_at(float(np.log10(q)))
            except PcatmdError:
                continue
            resp = {n: simulate(specimen, xg, "lqr", lqr_gain=K) for n, xg in records}
            points.append(_point("local-sensor output feedback", "q_scale", q, specimen, resp, unc))
    return points


def write_csv(points: Sequence[dict[str, Any]], path: Path) -> Path:
    """The points as CSV, one row each, :data:`COLUMNS` in order."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        for p in points:
            w.writerow({k: p[k] for k in COLUMNS})
    return path


def plot(points: Sequence[dict[str, Any]], path: Path, title: str) -> Path:
    """Roof RL2 and the drift ratio against the peak motor force and the peak stroke, one line per
    family (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 7), layout="constrained")
    families = list(dict.fromkeys(p["family"] for p in points))
    for fam in families:
        ps = [p for p in points if p["family"] == fam]
        ys = (("roof_rl2_pct", "roof RL2 (%), mean over records"),
              ("drift_ratio", "peak drift / uncontrolled, mean"))
        xs_keys = (("peak_motor_force_n", "largest peak motor force (kN)", 1e-3),
                   ("peak_stroke_m", "largest peak stroke (cm)", 100.0))
        for row, (ykey, ylabel) in enumerate(ys):
            for col, (xkey, xlabel, scale) in enumerate(xs_keys):
                ax = axes[row][col]
                xs = sorted(ps, key=lambda p: p[xkey])
                ax.plot([p[xkey] * scale for p in xs], [p[ykey] for p in xs], marker="o", ms=3, label=fam)
                ref = [p for p in ps if p["value"] == 1.0 and p["parameter"] != "q_scale"]
                if ref:
                    ax.plot(ref[0][xkey] * scale, ref[0][ykey], "k*", ms=9)
                ax.set_xlabel(xlabel)
                ax.set_ylabel(ylabel)
                ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle(f"{title} (star: H2-optimal passive / designed PCA-ATMD)", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
