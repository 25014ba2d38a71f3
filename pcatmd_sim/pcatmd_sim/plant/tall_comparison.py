"""The tall-building comparison of docs/baselines.md: 1, 2 and 3 PCA-ATMDs of the same
total moving mass on the bundled Sadek et al. (1997) 10-storey building, decentralised PCA-ATMDs
against the same ATMDs passive and a centralised full-state LQR, RL1/RL2 at the roof and at the
worst floor averaged over the seven records of ``--record all``.

Each row is what ``pcatmd simulate --config <config> --record all --per-floor --json`` prints
(defaults: designed gains, accelerometer noise seed 0), computed by the same functions
(:func:`pcatmd_sim.plant.per_floor.simulate_records` and the per-floor metrics), not by running
the command; ``--per-floor`` only matters for the one-ATMD config (a list-form config always
reports every floor), and the roof figures are those of ``pcatmd simulate`` without it.
``python -m pcatmd_sim.plant.tall_comparison`` prints the table.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pcatmd_sim.plant.table5 import averages

#: The three configs, 1, 2 and 3 ATMDs (repo-relative).
TALL_CONFIGS = ("config/sadek_10storey.yaml", "config/sadek_10storey_2atmd.yaml",
                "config/sadek_10storey_3atmd.yaml")
CASE_LABELS = {"passive": "passive TMDs", "pca_atmd": "PCA-ATMD, decentralised",
               "lqr": "LQR, centralised full state"}


def run_config(config: str | Path) -> list[dict[str, Any]]:
    """Per record of ``--record all``, what ``pcatmd simulate --config config --record all
    --per-floor --json`` reports of it and the table needs: ``atmd_gains`` (name, floor,
    target mode, Ga in N·s/m, ga in s) and the per-floor metrics of each case
    (:meth:`pcatmd_sim.plant.metrics.CaseMetrics.per_floor`), with that command's defaults
    (designed gains, accelerometer noise seed 0 at the default σ, interlocks on)."""
    from pcatmd_control.config.specimen import load_specimen

    from pcatmd_sim.ground_motions import PAPER_CASES
    from pcatmd_sim.plant.offline import CASES
    from pcatmd_sim.plant.per_floor import simulate_records
    from pcatmd_sim.plant.run_inputs import check_stable, load_input, resolve_gains, resolve_lqr
    from pcatmd_sim.plant.sensor_noise import DEFAULT_NOISE_STD

    path = Path(config)
    ms = load_specimen(path)
    records = [load_input(ms, c.key, c.pga_gal) for c in PAPER_CASES]
    gains, _ = resolve_gains(ms, None, path)
    check_stable(ms, gains)
    K, _ = resolve_lqr(ms, gains)
    results = simulate_records(ms, records, gains, K, 0, DEFAULT_NOISE_STD)
    atmd_gains = [{"name": e.name, "floor": int(e.atmd.floor), "target_mode": int(e.target_mode),
                   "Ga": g.Ga, "ga": g.ga} for e, g in zip(ms.entries, gains, strict=True)]
    out = []
    for gm, (_res, case_metrics) in zip(records, results, strict=True):
        metrics = {c: m.per_floor() for c, m in case_metrics.items()}
        out.append({"record": gm.name, **{case: metrics.get(case) for case in CASES},
                    "atmd_gains": atmd_gains})
    return out


def comparison_rows(records_by_config: Mapping[str, Sequence[Mapping[str, Any]]]) -> list[dict[str, Any]]:
    """One row per (config, case): the averages of :func:`pcatmd_sim.plant.table5.averages`
    plus the ATMDs' floors and gains."""
    rows = []
    for config, records in records_by_config.items():
        gains = records[0]["atmd_gains"]
        avg = averages(records, tuple(CASE_LABELS))
        for case in CASE_LABELS:
            rows.append({"config": str(config), "n_atmds": len(gains),
                         "floors": [g["floor"] for g in gains], "case": case, **avg[case],
                         "gains": [(g["Ga"], g["ga"]) for g in gains]})
    return rows


def markdown_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The table of docs/baselines.md."""
    lines = ["| ATMDs (floors) | controller | roof RL1 % | roof RL2 % | worst-floor RL1 % | "
             "worst-floor RL2 % | largest stroke m | largest commanded u kN |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        floors = ", ".join(str(f) for f in r["floors"])
        lines.append(
            f"| {r['n_atmds']} ({floors}) | {CASE_LABELS[r['case']]} | {r['RL1_pct']:.1f} | "
            f"{r['RL2_pct']:.1f} | {r['worst_floor_RL1_pct']:.1f} | {r['worst_floor_RL2_pct']:.1f} | "
            f"{r['max_peak_stroke_m']:.2f} | {r['max_peak_force_N'] / 1e3:.0f} |")
    return "\n".join(lines)


def gains_lines(rows: Sequence[Mapping[str, Any]]) -> str:
    """One line per config: the designed (Ga, ga) of each ATMD."""
    out = []
    for r in rows:
        if r["case"] != "pca_atmd":
            continue
        pairs = "; ".join(f"floor {f}: Ga {ga_:.4g} N·s/m, ga {g:.4g} s"
                          for f, (ga_, g) in zip(r["floors"], r["gains"], strict=True))
        out.append(f"- {r['n_atmds']} ATMD(s): {pairs}")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    root = Path(argv[0]) if argv else Path.cwd()
    data = {c: run_config(root / c) for c in TALL_CONFIGS}
    rows = comparison_rows(data)
    print(markdown_table(rows))
    print()
    print(gains_lines(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
