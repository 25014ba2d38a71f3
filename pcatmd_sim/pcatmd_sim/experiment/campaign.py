"""A campaign: for each (record, PGA) an uncontrolled and a controlled run, one bag per run, then
the report (table txt/csv/json + plots) from the bags -- resumable.

Layout under ``campaign_dir``::

    campaign.json                      settings + the list of cases (a resume must match it)
    <record>/<case>/                   the bag of one run (rosbag2 directory)
    <record>/<case>.run.json           what run_one returned; written only after the bag is done
    <record>/<case>.incomplete-<utc>/  a bag left by an interrupted run, moved aside on resume
    report.txt, report.csv, report.json, plots/   the campaign report (from the bags only)

A run counts as finished when its bag has metadata.yaml (closed cleanly) *and* its ``.run.json``
exists; anything else found at the bag path is moved aside and the run is done again.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from pcatmd_control.errors import PcatmdError

from pcatmd_sim.progress import Progress

RUN_CASES = ("uncontrolled", "pca_atmd")


def _utc_stamp() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%SZ")


def run_finished(bag_path: Path) -> bool:
    """True when the run at ``bag_path`` finished: bag closed cleanly and its result recorded."""
    marker = bag_path.with_name(bag_path.name + ".run.json")
    return (bag_path / "metadata.yaml").is_file() and marker.is_file()


def _move_aside(bag_path: Path) -> Path | None:
    if not bag_path.exists():
        return None
    target = bag_path.with_name(f"{bag_path.name}.incomplete-{_utc_stamp()}")
    n = 1
    while target.exists():
        target = bag_path.with_name(f"{bag_path.name}.incomplete-{_utc_stamp()}-{n}")
        n += 1
    bag_path.rename(target)
    return target


def _check_cases(cases: Sequence[tuple[str, float]]) -> list[tuple[str, float]]:
    out = []
    for i, item in enumerate(cases):
        try:
            key, pga = item
            pga = float(pga)
        except (TypeError, ValueError):
            raise PcatmdError(f"cases[{i}]: expected (record_key, pga_gal), got {item!r}") from None
        if not (isinstance(key, str) and key and "/" not in key):
            raise PcatmdError(f"cases[{i}]: record key must be a non-empty name, got {key!r}")
        if not (pga > 0 and pga < float("inf")):
            raise PcatmdError(f"cases[{i}]: pga_gal must be > 0 gal, got {pga!r}")
        out.append((key, pga))
    keys = [k for k, _ in out]
    if len(set(keys)) != len(keys):
        raise PcatmdError("cases: each record may appear once per campaign (bags are <record>/<case>/)")
    return out


def run_campaign(campaign_dir: str | Path | argparse.Namespace, cases: Sequence[tuple[str, float]] = (),
                 run_one: Callable[[dict], dict] | None = None, progress: bool = True, *,
                 settings: dict[str, Any] | None = None, controlled_case: str = "pca_atmd") -> Path:
    """Run (or resume) a campaign; returns the path of ``report.txt``.

    (Called with an argparse Namespace -- ``run_campaign(args, run_one=...)`` -- it runs
    :func:`run_campaign_from_args` and returns its exit code.)

    Args:
        cases: (record_key, pga_gal) pairs, e.g. the paper's Table 4.
        run_one: runs one experiment and writes its bag at ``spec['bag_path']`` (must not exist);
            ``spec`` = settings + record, pga_gal, case, bag_path. Returns a JSON-able dict.
        settings: the same for every run (gains, noise_seed, clock, actuator, ...); stored in
            campaign.json, and a resume with different settings or cases is refused.
        controlled_case: ``pca_atmd`` (default) or ``passive``.
    """
    if isinstance(campaign_dir, argparse.Namespace):  # `pcatmd experiment --record all`
        return run_campaign_from_args(campaign_dir, run_one if run_one is not None else cases)
    if controlled_case not in ("pca_atmd", "passive"):
        raise PcatmdError(f"controlled_case: must be pca_atmd or passive, got {controlled_case!r}")
    root = Path(campaign_dir)
    checked = _check_cases(cases)
    settings = dict(settings or {})
    manifest = {"cases": [[k, p] for k, p in checked], "settings": settings,
                "controlled_case": controlled_case}
    root.mkdir(parents=True, exist_ok=True)
    mpath = root / "campaign.json"
    if mpath.is_file():
        try:
            old = json.loads(mpath.read_text(encoding="utf-8"))
        except json.JSONDecodeError as err:
            raise PcatmdError(f"{mpath}: not valid JSON ({err})") from None
        if {k: old.get(k) for k in manifest} != json.loads(json.dumps(manifest)):
            raise PcatmdError(f"{root}: a campaign with other cases or settings was started here "
                              f"(see {mpath}); use another directory")
    else:
        mpath.write_text(json.dumps({**manifest, "started_at": _utc_stamp()}, indent=2), encoding="utf-8")

    runs = [(key, pga, case) for key, pga in checked for case in ("uncontrolled", controlled_case)]
    bar = Progress(len(runs), "campaign") if progress else None
    try:
        for key, pga, case in runs:
            bag_path = root / key / case
            if run_finished(bag_path):
                if bar:
                    bar.advance(f"{key} {case} (done before)")
                continue
            _move_aside(bag_path)
            bag_path.parent.mkdir(parents=True, exist_ok=True)
            spec = {**settings, "record": key, "pga_gal": pga, "case": case, "bag_path": str(bag_path),
                    "bag": str(bag_path), "campaign": root.name}
            result = run_one(spec)
            if not (bag_path / "metadata.yaml").is_file():
                raise PcatmdError(f"{bag_path}: run_one returned but left no finished bag (no metadata.yaml)")
            marker = bag_path.with_name(bag_path.name + ".run.json")
            marker.write_text(json.dumps(_jsonable(result), indent=2), encoding="utf-8")
            if bar:
                bar.advance(f"{key} {case}")
    finally:
        if bar:
            bar.__exit__()
    return write_report(root)


def _jsonable(value: Any) -> Any:
    """What of run_one's result can go into JSON (numbers, strings, dicts, lists); arrays and
    objects (e.g. an offline.Response) are left out -- the bag is the record of the run."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items() if _keep(v)}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value if _keep(v)]
    if hasattr(value, "item") and getattr(value, "ndim", 1) == 0:
        return value.item()
    return value


def _keep(value: Any) -> bool:
    if isinstance(value, float) and not math.isfinite(value):
        return False
    return value is None or isinstance(value, str | int | float | bool | dict | list | tuple) or (
        hasattr(value, "item") and getattr(value, "ndim", 1) == 0)


def run_campaign_from_args(args: argparse.Namespace, run_one: Callable[[dict], dict]) -> int:
    """``pcatmd experiment --record all``: the paper's seven cases (Table 4 PGAs, or ``--pga-gal``
    for all) under ``--out`` (default ``bags/<YYYYmmdd-HHMMSS>_campaign``); prints the report."""
    import time

    from pcatmd_control.config.specimen import default_config_path, load_specimen

    from pcatmd_sim.ground_motions import PAPER_CASES

    config = str(getattr(args, "config", None) or default_config_path())
    specimen = load_specimen(config)

    gains_json, gains_src = _campaign_gains(specimen, getattr(args, "gains", None))
    pga = getattr(args, "pga_gal", None)
    cases = [(c.key, pga if pga is not None else c.pga_gal) for c in PAPER_CASES]
    seed = None if getattr(args, "no_noise", False) else getattr(args, "noise_seed", None)
    settings = {
        "gains": gains_json, "noise_seed": seed,
        "noise_std": getattr(args, "noise_std", None), "clock": getattr(args, "clock", "lockstep"),
        "actuator": str(getattr(args, "actuator", "force")).replace("-", "_"),
        "friction": bool(getattr(args, "friction", False)),
        "quantize": bool(getattr(args, "quantize", False)),
        "force_limit_n": getattr(args, "force_limit", None), "duration_s": getattr(args, "duration", 0.0),
        "config": config, "launch": getattr(args, "launch", None),
        "namespace": getattr(args, "namespace", None),
    }
    if gains_src is not None:  # several ATMDs: one pair each, and where they came from
        settings["gains_source"] = gains_src
    # JSON has no inf: "inf" (no clamp, asked explicitly) is kept as text, run_one reads it back.
    settings = {k: ("inf" if k == "force_limit_n" and v == math.inf else
                    None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in settings.items()}
    default_out = Path("bags") / f"{time.strftime('%Y%m%d-%H%M%S')}_campaign"
    out = Path(args.out) if getattr(args, "out", None) else default_out
    report = run_campaign(out, cases, run_one, progress=True, settings=settings)
    if getattr(args, "json", False):
        print(json.dumps(json.loads((out / "report.json").read_text(encoding="utf-8"))["records"], indent=2))
    else:
        print(report.read_text(encoding="utf-8"), end="")
        print(f"campaign report: {report}, {out / 'report.csv'}, {out / 'report.json'}; "
              f"plots in {out / 'plots'}")
        print(f"bags: {out}/<record>/<case>/")
    from pcatmd_sim.plant.failures import failed_exit

    records = json.loads((out / "report.json").read_text(encoding="utf-8"))["records"]
    return failed_exit([f for r in records for f in r.get("failures") or []],
                       bool(getattr(args, "allow_limit_violations", False)))


def _campaign_gains(specimen: Any, spec: str | None) -> tuple[Any, str | None]:
    """The gains of every run of the campaign, resolved as ``simulate --config`` resolves them
    (``designed``: the one design entry point, all ATMDs at once): a list-form config's one
    ``{name, Ga, ga}`` per ATMD (one node set per ATMD each run), refused in one line when their
    sampled-data loop is not stable -- before the first run -- and where they came from; the
    one-ATMD form's ``{Ga, ga}`` (N·s/m, s; its controller checks them) and None."""
    from pcatmd_sim.plant.run_inputs import check_stable, resolve_gains

    gains, src = resolve_gains(specimen, spec)
    if not specimen.list_form:
        (g,) = gains
        return {"Ga": float(g.Ga), "ga": float(g.ga)}, None
    check_stable(specimen, gains)
    return [{"name": n, "Ga": float(g.Ga), "ga": float(g.ga)}
            for n, g in zip(specimen.names, gains, strict=True)], src


def write_report(root: str | Path) -> Path:
    """The campaign report from the bags under ``root``: report.txt/.csv/.json and plots/."""
    from pcatmd_sim.bags.analysis import analyze_paths, format_csv, format_table
    from pcatmd_sim.plots.analysis import plot_evaluation, plot_summary

    root = Path(root)
    evaluations, problems = analyze_paths([root])
    if not evaluations:
        raise PcatmdError(problems[-1] if problems else f"{root}: no runs to report")
    plots_dir = root / "plots"
    objs = []
    for ev in evaluations:
        name = f"{ev.record}_{ev.pga_gal:g}gal"
        obj = ev.as_json()
        obj["plots"] = [str(p) for p in plot_evaluation(ev, plots_dir / name)]
        objs.append(obj)
    summary = plot_summary(evaluations, plots_dir)
    text = format_table(evaluations)
    per_floor = [ev for ev in evaluations if ev.per_floor]
    # The per-floor view: the table holds no warning column, and a run partly on the passive fallback
    # (or short of samples) must not pass unsaid -- the lines `pcatmd analyze` prints under it.
    warned = [f"  warning ({ev.record}): {w}" for ev in per_floor for w in ev.warnings]
    if warned:
        text += "\n\nWarnings:\n" + "\n".join(warned)
    failed = [f"  {f}" for ev in evaluations for f in ev.failures]
    if failed:
        # The cases that failed (an interlock fired, a limit exceeded, the loop unstable): their
        # figures stay in the table, marked here.
        text += "\n\nFailed runs:\n" + "\n".join(failed)
    if problems:
        text += "\n\nProblems:\n" + "\n".join(f"  {p}" for p in problems)
    (root / "report.txt").write_text(text + "\n", encoding="utf-8")
    (root / "report.csv").write_text(format_csv(evaluations), encoding="utf-8")
    report: dict[str, Any] = {"records": objs, "problems": problems,
                              "summary_plot": str(summary) if summary else None}
    if per_floor:
        from pcatmd_sim.plant.table5 import averages

        # The figures of the table's "average over N records" block (the roof's and the worst
        # floor's RL1/RL2 means, the largest stroke and force), per case.
        report["averages"] = averages([o for o, ev in zip(objs, evaluations, strict=True) if ev.per_floor],
                                      ("uncontrolled", "passive", "pca_atmd"))
    (root / "report.json").write_text(json.dumps(report, indent=2), encoding="utf-8")
    return root / "report.txt"
