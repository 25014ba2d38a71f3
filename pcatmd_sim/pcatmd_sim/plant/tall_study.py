"""``pcatmd study tall``: every table and figure of the tall-building section, from scratch.

On the bundled Sadek et al. (1997) 10-storey building with one PCA-ATMD (``config/sadek_10storey.yaml``)
and with three of the same total moving mass (``config/sadek_10storey_3atmd.yaml``), over two sets
of records:

- ``paper``: the seven records of ``--record all`` at the paper's laboratory scalings (35-150 gal);
- ``farfield``: every component of the FEMA P695 far-field set (22 records × 2), each scaled to the
  design level Sa(T1) = :data:`SUITE_SA_G` g at the building's first period (sliders locked)
  (:mod:`pcatmd_sim.ground_motions.suite`);

it runs :func:`pcatmd_sim.plant.baseline_report.baseline_report` (every passive baseline, the
PCA-ATMD, the full-state LQR and the decentralised local-sensor feedback at equal peak motor force
and equal RMS command, the H2-matched LQR; medians, β, paired tests, limit marks), pairs 3 ATMDs
against 1 per controller, draws the trade-off curves (paper set) and the suite's per-record roof
RL2 per controller, and, on a full study, the README's tall-comparison rows
(:mod:`pcatmd_sim.plant.tall_comparison`). It writes into ``out``: ``tall_building.md`` (the page,
made only from the JSON by :func:`render`), ``tall_building.json`` (every number) and
``img/tall_*.png`` / ``img/tall_tradeoff_*.csv``.

A reduced study (``records``: the first N of each set; a few trade-off points per family) has the
same structure, for a quick check.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from pcatmd_sim.marked_block import MarkedBlock

#: The configs of the study, by name: one ATMD, three ATMDs (repo-relative).
CONFIGS = {"1atmd": "config/sadek_10storey.yaml", "3atmd": "config/sadek_10storey_3atmd.yaml"}
#: The FEMA P695 set and the design level of the suite (5 %-damped Sa at T1, g).
SUITE_SET = "farfield"
SUITE_SA_G = 0.3
#: Controllers paired 3 ATMDs against 1 (row variants present in both).
ONE_VS_THREE = ("pca_atmd", "h2_optimal", "md_only", "md_only_limited", "sof_equal_peak", "lqr_equal_peak")
#: Tolerance the published numbers are held to against a fresh study's JSON (percentage points of
#: RL; relative for strokes and forces): the study is deterministic up to BLAS kernels' last bits
#: and the optimisers' stopping points.
TOLERANCE_POINTS = 0.05
TOLERANCE_REL = 2e-3


def record_sets(specimen: Any, n_records: int | None) -> dict[str, list[tuple[str, Any]]]:
    """``{"paper": [...], "farfield": [...]}``: (name, ground motion) of each set, the first
    ``n_records`` of each when given."""
    from pcatmd_sim.ground_motions import PAPER_CASES
    from pcatmd_sim.ground_motions.suite import design_level_suite
    from pcatmd_sim.plant.run_inputs import load_input

    names = [c.key for c in PAPER_CASES][:n_records]
    paper = [(n, load_input(specimen, n, None)) for n in names]
    t1 = 1.0 / float(specimen.system.with_atmds_locked().natural_frequencies_hz()[0])
    suite = design_level_suite(t1, SUITE_SA_G, specimen.dt, SUITE_SET)[:n_records]
    return {"paper": paper, SUITE_SET: [(gm.name, gm) for gm in suite]}


def run_study(root: Path, out: Path, n_records: int | None = None,
              progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The study (module docstring) with configs under ``root``, written into ``out``; returns the
    JSON it wrote."""
    from pcatmd_control.config.specimen import load_specimen

    from pcatmd_sim.plant.baseline_report import baseline_report
    from pcatmd_sim.plant.passive_baselines import paired

    say = progress or (lambda _line: None)
    img = out / "img"
    img.mkdir(parents=True, exist_ok=True)
    data: dict[str, Any] = {"study": "tall", "reduced": n_records is not None, "records_per_set": n_records,
                            "suite": {"set": SUITE_SET, "sa_g": SUITE_SA_G}, "configs": {}, "sets": {},
                            "one_vs_three": {}, "files": []}
    for key, rel in CONFIGS.items():
        config = root / rel
        specimen = load_specimen(config)
        limits = specimen.design.response_limits
        t1 = 1.0 / float(specimen.system.with_atmds_locked().natural_frequencies_hz()[0])
        data["configs"][key] = {"path": rel, "name": specimen.name, "n_atmds": specimen.n_atmds,
                                "floors": [a.floor for a in specimen.system.atmds], "t1_s": t1,
                                "limits": None if limits is None else limits.as_dict()}
        for set_name, records in record_sets(specimen, n_records).items():
            say(f"{key}, {set_name}: {len(records)} record(s)")

            def step(line: str, key: str = key, set_name: str = set_name) -> None:
                say(f"{key}, {set_name}: {line}")

            tradeoff = img if set_name == "paper" else None
            g0 = None
            if set_name == SUITE_SET:
                from pcatmd_sim.ground_motions.suite import design_psd

                # The stroke limit at the suite's level, not the config's laboratory-level G0.
                g0 = design_psd([gm for _, gm in records], specimen.dt, 1.0 / t1)
                data["configs"][key]["suite_design_psd_m2_s3"] = g0
            rep = baseline_report(specimen, config, records, tradeoff_dir=tradeoff,
                                  tradeoff_title=f"tall_tradeoff_{key}", progress=step,
                                  few_tradeoff=n_records is not None, design_psd=g0)
            if tradeoff is not None:
                data["files"] += [f"img/tall_tradeoff_{key}.png", f"img/tall_tradeoff_{key}.csv"]
            rep.pop("tradeoff")
            data["sets"].setdefault(set_name, {})[key] = rep
    for set_name, by in data["sets"].items():
        one = {r["variant"]: r for r in by["1atmd"]["rows"]}
        three = {r["variant"]: r for r in by["3atmd"]["rows"]}
        data["one_vs_three"][set_name] = [
            paired(three[v]["records"], one[v]["records"], f"{v}, 3 ATMDs", f"{v}, 1 ATMD")
            for v in ONE_VS_THREE if v in one and v in three]
    say("suite figure")
    data["files"].append(str(suite_figure(data, img / "tall_suite_roof_rl2.png").relative_to(out)))
    if n_records is None:
        from pcatmd_sim.plant.tall_comparison import TALL_CONFIGS, comparison_rows, run_config

        say("the README's tall-comparison rows (pcatmd simulate --record all --per-floor)")
        data["readme_table"] = comparison_rows({c: run_config(root / c) for c in TALL_CONFIGS})
    else:
        data["readme_table"] = None
    (out / "tall_building.json").write_text(json.dumps(data, indent=1) + "\n")
    (out / "tall_building.md").write_text(render(data))
    data["files"] += ["tall_building.json", "tall_building.md"]
    return data


def suite_figure(data: Mapping[str, Any], path: Path) -> Path:
    """Per-record roof RL2 of every controller on the suite, 1 and 3 ATMDs side by side (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by = data["sets"][SUITE_SET]
    fig, axes = plt.subplots(1, len(by), figsize=(12, 5.5), layout="constrained", sharey=True)
    for ax, (key, rep) in zip(axes, by.items(), strict=True):
        rows = rep["rows"]
        vals = [[r["records"][n]["roof_rl2_pct"] for n in r["records"]] for r in rows]
        labels = [("! " if r["exceeds"] else "") + r["label"] for r in rows]
        ax.boxplot(vals, orientation="horizontal", tick_labels=labels)
        ax.set_title(f"{data['configs'][key]['n_atmds']} ATMD(s): {len(vals[0])} records at "
                     f"Sa(T1) = {SUITE_SA_G:g} g", fontsize=9)
        ax.set_xlabel("roof RL2 (%) per record")
        ax.tick_params(axis="y", labelsize=7)
        ax.grid(alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _set_title(set_name: str, n: int, data: Mapping[str, Any]) -> str:
    if set_name == "paper":
        return f"The paper's seven records at laboratory scalings ({n} record(s))"
    return (f"FEMA P695 far-field set, every component at Sa(T1) = {data['suite']['sa_g']:g} g "
            f"({n} record(s))")


#: The baselines the summary names the PCA-ATMD against.
SUMMARY_AGAINST = ("md_only_limited", "sof_equal_peak", "lqr_equal_peak")


def summary_lines(data: Mapping[str, Any]) -> list[str]:
    """The page's summary, sentences made from the JSON's numbers: per set and config the
    PCA-ATMD's roof RL2 (median, β) beside the best row and the paired verdicts of
    :data:`SUMMARY_AGAINST`, then 3 ATMDs against 1."""
    out = []
    for set_name, by in data["sets"].items():
        n = len(next(iter(by.values()))["rows"][0]["records"])
        what = "the seven records at the paper's scalings" if set_name == "paper" else (
            f"the far-field suite at Sa(T1) = {data['suite']['sa_g']:g} g")
        for key, rep in by.items():
            rows = {r["variant"]: r for r in rep["rows"]}
            if "pca_atmd" not in rows:
                continue
            st = rows["pca_atmd"]["stats"]["roof_rl2_pct"]
            best = max(rep["rows"], key=lambda r: r["stats"]["roof_rl2_pct"]["median"])
            verdicts = []
            for p in rep["paired"]:
                if p["better"] == "pca_atmd" and p["than"] in SUMMARY_AGAINST:
                    pv = "" if p["wilcoxon_p"] is None else f", p = {p['wilcoxon_p']:.2g}"
                    shown = p["wilcoxon_p"] is not None and p["wilcoxon_p"] < 0.05
                    verdicts.append(f"{p['mean_difference']:+.1f} points against {rows[p['than']]['label']}"
                                    f"{pv} ({'' if shown else 'not '}larger than the scatter)")
            mark = " (over a limit: !)" if rows["pca_atmd"]["exceeds"] else ""
            out.append(f"- {what}, {data['configs'][key]['n_atmds']} ATMD(s), {n} record(s): PCA-ATMD roof "
                       f"RL2 median {st['median']:.1f} % (β {_b(st)}){mark}; largest median "
                       f"{best['stats']['roof_rl2_pct']['median']:.1f} % ({best['label']}); "
                       + "; ".join(verdicts) + ".")
        for p in data["one_vs_three"].get(set_name, []):
            if p["better"].startswith("pca_atmd"):
                out.append(f"- {what}: 3 PCA-ATMDs against 1 of the same total mass: "
                           f"{p['mean_difference']:+.2f} points of roof RL2 on average, better on "
                           f"{p['records_better']} of {p['records']}: {p['verdict']}.")
    return out


def _b(stat: Mapping[str, Any]) -> str:
    return "—" if stat.get("beta") is None else f"{stat['beta']:.2f}"


def render(data: Mapping[str, Any]) -> str:
    """The page docs/tall_building.md, made from the study's JSON alone."""
    from pcatmd_sim.plant.passive_baselines import format_pairs, format_table

    out = ["# The tall building: PCA-ATMDs against fair baselines",
           "",
           "<!-- Generated by `./pcatmd study tall` from docs/tall_building.json; do not edit by hand: "
           "rerun the command. -->",
           "",
           "Every number on this page comes from `./pcatmd study tall` (`pcatmd_sim/plant/tall_study.py`), "
           "which writes it, `docs/tall_building.json` and `docs/img/tall_*` from scratch; "
           "`tests/cli/test_study.py` holds this page and the README's tall table to the JSON. "
           "The baselines are those of `pcatmd baselines` (docs/baselines.md). Rows are linear and "
           "noise-free: the LQR sees every state, the local-sensor feedback each unit's floor "
           "acceleration, stroke and stroke velocity. RL = 1 − controlled/uncontrolled (sliders "
           "locked) of the absolute acceleration; β = standard deviation of ln(1 − RL/100) over the "
           "records (of ln of a peak for strokes), FEMA P695's record-to-record dispersion; motor "
           "force = u + kd·s + cd·ṡ. `!` marks a row that exceeds the config's limits "
           "(`design.response_limits`: stroke, and an active row's motor force) on some record.",
           ""]
    if data.get("reduced"):
        out += [f"**Reduced study: {data['records_per_set']} record(s) per set; not the published "
                "numbers.**", ""]
    for c in data["configs"].values():
        lim = c["limits"] or {}
        suite_g0 = ("" if c.get("suite_design_psd_m2_s3") is None else
                    f" (on the suite the passive optima's stroke limit is imposed under its median "
                    f"strong-motion G0 {c['suite_design_psd_m2_s3']:.3g} m²/s³)")
        out.append(f"- `{c['path']}`: {c['n_atmds']} ATMD(s) on floor(s) "
                   f"{', '.join(str(f) for f in c['floors'])}, T1 = {c['t1_s']:.3f} s (sliders locked); "
                   f"limits: stroke {lim.get('stroke_peak_m')} m, force {lim.get('force_peak_n')} N, "
                   f"peak factor {lim.get('peak_factor')}, design excitation G0 "
                   f"{lim.get('ground_psd_m2_s3')} m²/s³" + suite_g0)
    out += ["", "## Summary", "", *summary_lines(data), ""]
    for set_name, by in data["sets"].items():
        n = len(next(iter(by.values()))["rows"][0]["records"])
        out += [f"## {_set_title(set_name, n, data)}", ""]
        for key, rep in by.items():
            out += [f"### {data['configs'][key]['n_atmds']} ATMD(s)", "", format_table(rep["rows"]), ""]
            over = [r for r in rep["rows"] if r["exceeds"]]
            out += [f"- ! {r['label']}: {'; '.join(r['exceeds'])}" for r in over]
            if over:
                out.append("")
            out += ["Paired over the records (roof RL2, Wilcoxon signed-rank):", "", "```",
                    format_pairs(rep["paired"]), "```", ""]
        out += ["### 3 ATMDs against 1 (same total moving mass, same records)", "", "```",
                format_pairs(data["one_vs_three"][set_name]), "```", ""]
    out += ["## Figures", ""]
    for f in data["files"]:
        if f.endswith(".png"):
            out += [f"![{Path(f).stem}]({f})", ""]
    csvs = [f for f in data["files"] if f.endswith(".csv")]
    if csvs:
        out += ["Trade-off points (every family, every point): " + ", ".join(f"`docs/{f}`" for f in csvs), ""]
    if data.get("readme_table"):
        from pcatmd_sim.plant.tall_comparison import gains_lines, markdown_table

        out += ["## The README's tall-building table", "",
                "`pcatmd simulate --config config/sadek_10storey*.yaml --record all --per-floor --json` "
                "(designed gains, accelerometer noise seed 0), the configured passive tuning:", "",
                markdown_table(data["readme_table"]), "", gains_lines(data["readme_table"]), ""]
    return "\n".join(out).rstrip() + "\n"


def flat_numbers(data: Mapping[str, Any]) -> dict[str, float]:
    """Every published figure of the JSON by a path name (stats of every row of every set and
    config, the README rows' averages): what the test holds a fresh study to."""
    out: dict[str, float] = {}
    for set_name, by in data["sets"].items():
        for key, rep in by.items():
            for r in rep["rows"]:
                for fig, st in r["stats"].items():
                    for k in ("mean", "median"):
                        out[f"{set_name}/{key}/{r['variant']}/{fig}/{k}"] = st[k]
    for r in data.get("readme_table") or ():
        for fig in ("RL1_pct", "RL2_pct", "worst_floor_RL1_pct", "worst_floor_RL2_pct", "max_peak_stroke_m"):
            out[f"readme/{r['n_atmds']}/{r['case']}/{fig}"] = r[fig]
    return out


def close_enough(name: str, a: float, b: float) -> bool:
    """``a`` and ``b`` within :data:`TOLERANCE_POINTS` (an RL in %) or :data:`TOLERANCE_REL`."""
    if "pct" in name:
        return abs(a - b) <= TOLERANCE_POINTS
    return abs(a - b) <= TOLERANCE_REL * max(abs(a), abs(b), 1e-12)


def limits_exceeded(data: Mapping[str, Any]) -> list[str]:
    """``set/config: label`` of every row marked ``!``."""
    return [f"{s}/{k}: {r['label']}" for s, by in data["sets"].items() for k, rep in by.items()
            for r in rep["rows"] if r["exceeds"]]


def check_published(data: Mapping[str, Any], published: Mapping[str, Any]) -> list[str]:
    """The figures of ``published`` (the committed JSON) that a fresh study ``data`` does not
    reproduce within the tolerance, one line each (empty: all do)."""
    got, want = flat_numbers(data), flat_numbers(published)
    bad = [f"{n}: published {want[n]:.6g}, study {got.get(n, float('nan')):.6g}" for n in want
           if n not in got or not close_enough(n, want[n], got[n])]
    return bad + [f"{n}: not published" for n in got if n not in want]


#: The README's tall-building block: between these markers, :func:`readme_table` of the JSON.
README_BLOCK = MarkedBlock("<!-- tall-baselines:begin (pcatmd study tall writes it) -->",
                           "<!-- tall-baselines:end -->")


def readme_table(data: Mapping[str, Any]) -> str:
    """The README's tall-building table: one ATMD, every controller of the study, roof RL2 median
    and β over the paper's seven records and over the FEMA P695 suite, and the peak stroke (m)
    and motor force (kN) averaged over the seven records; ``!`` where a row exceeds a limit."""
    paper = {r["variant"]: r for r in data["sets"]["paper"]["1atmd"]["rows"]}
    suite = {r["variant"]: r for r in data["sets"][SUITE_SET]["1atmd"]["rows"]}
    sa = data["suite"]["sa_g"]
    lines = [f"| controller (1 ATMD) | roof RL2 %, 7 records: median (β) | roof RL2 %, {SUITE_SET} at "
             f"Sa(T1) = {sa:g} g: median (β) | peak stroke m | peak motor force kN |",
             "|---|---:|---:|---:|---:|"]
    for key, r in paper.items():
        st, su = r["stats"], suite.get(key, {}).get("stats")
        mark = " !" if r.get("exceeds") or (suite.get(key) or {}).get("exceeds") else ""
        far = f"{su['roof_rl2_pct']['median']:.1f} ({su['roof_rl2_pct']['beta']:.2f})" if su else "–"
        rl2 = st["roof_rl2_pct"]
        lines.append(f"| {r['label']}{mark} | {rl2['median']:.1f} ({rl2['beta']:.2f}) | {far} | "
                     f"{st['peak_stroke_m']['mean']:.2f} | {st['peak_device_force_n']['mean'] / 1e3:.0f} |")
    return "\n".join(lines)


def readme_block(readme: str) -> str:
    """The README's tall-building table as it stands (between the markers of
    :data:`README_BLOCK`, markers excluded, stripped)."""
    return README_BLOCK.read(readme).strip()


def write_readme_block(readme_path: Path, data: Mapping[str, Any]) -> bool:
    """Put :func:`readme_table` between the README's markers; False (nothing written) where the
    README has none."""
    text = readme_path.read_text(encoding="utf-8")
    if not README_BLOCK.found(text):
        return False
    readme_path.write_text(README_BLOCK.replace(text, readme_table(data)), encoding="utf-8")
    return True
