"""``pcatmd experiment`` -- run the cases of a record through the ROS 2 node set and report
Table 5's row, measured from the runs.

    pcatmd experiment --record el_centro --pga-gal 65 [--gains FILE|paper] [--noise-seed N | --no-noise]
                      [--clock lockstep|realtime] [--actuator force|servo-velocity]
                      [--cases uncontrolled,pca_atmd[,passive]] [--friction | --no-friction]
                      [--out DIR] [--launch installed|modules|composed|per-atmd] [--json]
    pcatmd experiment --record all     # the paper's seven cases (pcatmd_sim.experiment.campaign)

Each case is one plant run: ``uncontrolled`` (slider locked), ``passive`` (u = 0) and
``pca_atmd`` with filter_node + phase_controller_node (+ velocity_predictor_node in servo-velocity
mode), one process per node (:mod:`pcatmd_sim.experiment.launcher`). When the bag recorder exists, each run
is recorded to ``<out>/<case>`` (default ``--out bags/<YYYYmmdd-HHMMSS>_<record>``). The metrics
come from the plant's measured time histories (:mod:`pcatmd_sim.plant.metrics`), the same fields as
``pcatmd simulate --json``.

:func:`run_one` is the campaign's entry point (docs/nodes.md).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from pcatmd_control.config.specimen import default_config_path, load_specimen
from pcatmd_control.errors import PcatmdError

from pcatmd_sim.cli.analyze import failure_exit
from pcatmd_sim.cli.options import check_namespace, check_output_dir
from pcatmd_sim.experiment.single_run import CASES, LAUNCH_MODES, run_one
from pcatmd_sim.plant.metrics import CRITERIA_DOC, building_weight, record_metrics
from pcatmd_sim.text import shell_quote, shown_path


def _add_choice(p: argparse.ArgumentParser, flag: str, meanings: dict[str, str]) -> None:
    """An option of named choices, the first the default; its help says what each choice means
    (``a (default): ...; b: ...``)."""
    default = next(iter(meanings))
    text = "; ".join(f"{c} (default): {m}" if c == default else f"{c}: {m}" for c, m in meanings.items())
    p.add_argument(flag, choices=tuple(meanings), default=default, help=text)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("experiment",
                              help="run a record through the ROS 2 node set (plant + controller)")
    from pcatmd_sim.cli.simulate import add_run_options

    add_run_options(p)
    _add_choice(p, "--clock", {
        "lockstep": "the plant waits for each command, deterministic, sim time on /clock",
        "realtime": "200 Hz on the wall clock, the latest command applied, deadline misses counted",
    })
    p.add_argument("--no-preflight", action="store_true",
                   help="realtime: skip the pre-flight (a short lock-step run of the same graph shape that "
                        "refuses real time when its round trip's p99 exceeds --preflight-fraction of Δt)")
    p.add_argument("--preflight-fraction", type=float, default=None, metavar="F",
                   help="realtime: the share of the sample period the pre-flight's p99 round trip may take "
                        "(0 < F <= 1; default 0.6)")
    _add_choice(p, "--actuator", {
        "force": "the plant applies the commanded force u",
        "servo-velocity": "velocity_predictor_node turns u into a reference velocity (Eqs. 16-18) that "
                          "the motor's velocity loop tracks (Sec. 4.3)",
    })
    p.add_argument("--cases", default="uncontrolled,pca_atmd",
                   help="comma-separated: uncontrolled, pca_atmd, passive (default uncontrolled,pca_atmd; "
                        "uncontrolled is always run, as the reference)")
    fr = p.add_mutually_exclusive_group()
    fr.add_argument("--friction", dest="friction", action="store_true",
                    help="slider friction on (Coulomb 2 N + viscous 5 N·s/m, an assumption: the paper "
                         "gives none)")
    fr.add_argument("--no-friction", dest="friction", action="store_false",
                    help="slider friction off (default)")
    p.set_defaults(friction=False)
    p.add_argument("--quantize", action="store_true",
                   help="encoder quantisation of stroke and velocity (40 mm lead / 131072 counts)")
    p.add_argument("--out", default=None,
                   help="new directory for the bags, <out>/<case>/ (default "
                        "bags/<YYYYmmdd-HHMMSS>_<record>/; an existing bag there is refused)")
    p.add_argument("--launch", choices=LAUNCH_MODES, default="installed",
                   help="installed executables (ros2 run if present; default), source modules, all "
                        "nodes composed in one process, or per-atmd: each ATMD's filter and controller "
                        "(separate nodes) in one process, the plant its own")
    p.add_argument("--duration", type=float, default=0.0,
                   help="play only the first S seconds (0 = the whole record); a shorter run is flagged "
                        "as not comparable with Table 5")
    p.add_argument("--network", choices=("loopback", "subnet"), default=None,
                   help="where DDS traffic goes: loopback (default; or $PCATMD_NETWORK), or subnet: node "
                        "sets on other computers of the subnet exchange data with the plant (docs/nodes.md)")
    p.add_argument("--launch-prefix", action="append", default=[], metavar="SET=COMMAND",
                   help="start node set SET (atmd_<name>, or plant) behind COMMAND, e.g. "
                        "atmd_floor9='ip netns exec host2' (repeatable; or $PCATMD_LAUNCH_PREFIX)")
    p.add_argument("--namespace", default="/pcatmd",
                   help="topic namespace of the node set (default /pcatmd, the documented contract); "
                        "letters, digits, '_' and '/'")
    p.add_argument("--config", default=None,
                   help="specimen parameter file (default config/paper_specimen.yaml)")
    p.add_argument("--json", action="store_true",
                   help="print a JSON array (one object per record): the fields of `pcatmd simulate --json` "
                        "from the bags, plus the runs' counters")
    p.add_argument("--kill-controller", default=None, metavar="NAME@S",
                   help="several ATMDs only: SIGKILL ATMD NAME's phase controller once it has answered S "
                        "seconds of the record (pca_atmd run; --launch composed: its node leaves the "
                        "executor of the one process); that ATMD runs as a "
                        "passive TMD from then on, the others keep controlling, and the table says what "
                        "it cost against every controller running (offline, same record and noise)")
    p.set_defaults(func=run)


# --- command ------------------------------------------------------------------------------
def _cases(text: str) -> list[str]:
    cases = [c.strip() for c in text.split(",") if c.strip()]
    bad = [c for c in cases if c not in CASES]
    if bad or not cases:
        raise PcatmdError(f"--cases: expected a comma-separated subset of {', '.join(CASES)}, got {text!r}")
    if "uncontrolled" not in cases:
        cases.insert(0, "uncontrolled")  # RL1/RL2 need it as the reference
    return list(dict.fromkeys(cases))


def check_out(out: Path, cases: list[str]) -> None:
    """``--out`` of a single-record experiment: writable, and no bag there already (the recorder
    would refuse to overwrite it only after the graph had waited for it)."""
    check_output_dir(out)
    if out.is_dir() and ((out / "metadata.yaml").is_file() or any(out.glob("*.mcap"))
                         or any(out.glob("*.db3"))):
        raise PcatmdError(f"--out: {out} is itself a bag; give a new directory for the runs' bags")
    for case in cases:
        bag = out / case
        if bag.exists() and (not bag.is_dir() or any(bag.iterdir())):
            raise PcatmdError(f"--out: {bag} exists (a bag of an earlier run?); refusing to overwrite it: "
                              "give a new --out")


def launch_label(mode: str) -> str:
    """``--launch`` as it runs: "installed" starts the nodes through ``ros2 run`` where the ROS 2
    CLI is on PATH, else the same executables directly (pcatmd_sim.experiment.launcher)."""
    if mode != "installed":
        return mode
    import shutil

    if shutil.which("ros2"):
        return "installed (ros2 run)"
    return "installed (lib/<pkg>/ executables; no ros2 CLI)"


def _check_config_keys(config: Path, cases: list[str], actuator: str) -> None:
    """The config's non-specimen keys against every node the runs start (experiment.config_keys)."""
    from pcatmd_sim.experiment.config_keys import check_config_for_nodes
    from pcatmd_sim.experiment.launcher import graph_nodes

    exes = ["plant_node"] + [exe for case in cases
                             for _, exe in graph_nodes(case, actuator.replace("-", "_"), True)]
    check_config_for_nodes(config, exes)


def run(args: argparse.Namespace) -> int:
    from pcatmd_sim.cli.simulate import check_run_options

    check_run_options(args)
    from pcatmd_sim.cli.simulate import MAX_DURATION_S

    if not (math.isfinite(args.duration) and 0 <= args.duration <= MAX_DURATION_S):
        raise PcatmdError(f"--duration: must be a number of seconds in 0..{MAX_DURATION_S:g} (0 = the whole "
                          f"record), got {args.duration}")
    cases = _cases(args.cases)
    check_preflight_options(args)
    if getattr(args, "no_interlock", False):
        raise PcatmdError("--no-interlock: offline only (pcatmd simulate); a node set takes "
                          "-p interlock:=false on its phase_controller_node")
    args.namespace = check_namespace(args.namespace)  # absolute
    kill = _kill_option(getattr(args, "kill_controller", None), args)
    _apply_network_options(args)
    # A run never joins another one: refused before anything starts. The claim (a lock per
    # domain and namespace, and per domain's /clock in lock-step) comes first: two runs started
    # together both see a free graph.
    from pcatmd_sim.experiment.graph_check import ensure_namespace_free
    from pcatmd_sim.experiment.run_claim import claim_run

    claim = claim_run(args.namespace, args.clock)
    try:
        ensure_namespace_free(args.namespace, clock=args.clock)
        return _run_claimed(args, cases, kill)
    finally:
        claim.release()


def _apply_network_options(args: argparse.Namespace) -> None:
    """--network and --launch-prefix into this process's environment, which the graph check, the
    launcher and every node inherit (pcatmd_control.graph.network, launcher.launch_prefixes)."""
    import os

    from pcatmd_control.graph.network import apply_network

    from pcatmd_sim.experiment.launcher import LAUNCH_PREFIX_ENV, launch_prefixes

    apply_network(os.environ, args.network)
    given = list(getattr(args, "launch_prefix", None) or [])
    if given:
        try:
            launch_prefixes(";".join(given))
        except PcatmdError as err:
            raise PcatmdError(str(err).replace(LAUNCH_PREFIX_ENV, "--launch-prefix", 1)) from None
        os.environ[LAUNCH_PREFIX_ENV] = ";".join(given)
    else:
        launch_prefixes()  # a malformed $PCATMD_LAUNCH_PREFIX is said before anything starts


def _run_claimed(args: argparse.Namespace, cases: list[str], kill: Any) -> int:
    """:func:`run` once this process holds the namespace (and /clock), for any number of ATMDs: a
    list-form config (``specimen.atmds``) runs one node set per ATMD (filter, phase controller, +
    velocity predictor in servo-velocity mode), each in its own namespace
    ``<namespace>/atmd_<name>``, against one plant simulating the whole building; gains as
    ``simulate --config`` resolves them. The table and JSON are ``analyze``'s of the bags (the
    per-floor view for a list-form config, plus each ATMD's passive-fallback samples)."""
    from pcatmd_sim.plant.run_inputs import check_stable, gains_note, load_input, resolve_gains

    config = Path(args.config or default_config_path())
    specimen = load_specimen(config)
    listed = specimen.list_form
    if kill is not None and not listed:
        raise PcatmdError(f"--kill-controller: {config} has one ATMD; killing its controller is a fault of "
                          "`pcatmd faults` (the passive fallback); this option is for configs with several")
    if args.record == "all":
        # The campaign: one bag per record and case (a node set per ATMD in every controlled run),
        # the report (averages over the records) from the bags alone.
        if kill is not None:
            raise PcatmdError("--kill-controller: one record at a time (--record KEY), not --record all")
        if importlib.util.find_spec("pcatmd_sim.experiment.campaign") is None:
            raise PcatmdError("--record all: needs pcatmd_sim.experiment.campaign (not in this build)")
        if not listed:
            _check_config_keys(config, cases, args.actuator)
        if args.out:
            check_output_dir(args.out)
        from pcatmd_sim.experiment import campaign

        pf = preflight(args, config, {"launch": args.launch, "actuator": args.actuator,
                                      "force_limit_n": args.force_limit})
        return int(campaign.run_campaign(args, run_one=with_preflight(run_one, pf)))
    if not listed:
        _check_config_keys(config, cases, args.actuator)
    if kill is not None and kill[0] not in specimen.names:
        raise PcatmdError(f"--kill-controller: {kill[0]!r} is not an ATMD of {config} "
                          f"(ATMDs: {', '.join(specimen.names)})")
    if kill is not None and "pca_atmd" not in cases:
        raise PcatmdError("--kill-controller: the pca_atmd case is where a controller runs (--cases)")
    gm = load_input(specimen, args.record, args.pga_gal)
    if kill is not None:
        # Before any run: a kill time at or past the end was found only after both runs (about 2
        # min on the tall building), as "answered 10744 samples, not 12000", logs left in /tmp.
        played = gm.accel.size
        if args.duration:
            played = min(played, max(2, round(args.duration / specimen.dt)))
        if max(1, round(kill[1] / specimen.dt)) >= played:
            dt = specimen.dt
            raise PcatmdError(f"--kill-controller: {kill[1]:g} s is not within the {played * dt:.3f} s "
                              f"the run plays ({gm.name}, {played} samples of {dt:g} s): its controller "
                              "would never be killed")
    out = Path(args.out) if args.out else Path("bags") / f"{time.strftime('%Y%m%d-%H%M%S')}_{gm.name}"
    check_out(out, cases)
    gains, gains_src = resolve_gains(specimen, args.gains, config)
    seed = None if args.no_noise else args.noise_seed
    log = sys.stderr
    if listed:
        check_stable(specimen, gains)
        shown = "; ".join(f"{n}: Ga = {g.Ga:.6g} N·s/m, ga = {g.ga:.4f} s"
                          for n, g in zip(specimen.names, gains, strict=True))
        print(f"{specimen.n_atmds} ATMDs, one node set each in {args.namespace.rstrip('/')}/atmd_<name>; "
              f"gains ({gains_src}): {shown}; clock {args.clock}, actuator {args.actuator}, "
              f"launch {launch_label(args.launch)}", file=log)
        experiment_id, results = _run_cases(args, cases, gm, list(gains), gains_src, seed, out, config,
                                            {"kill_controller": kill} if kill is not None else None)
        return _report_per_floor(args, specimen, results, experiment_id, out, gains, seed, kill)
    from pcatmd_control.design.gain_design import check_gains

    (gains1,) = gains
    check_gains(specimen, gains1)
    print(f"gains: Ga = {gains1.Ga:.4f} N·s/m, ga = {gains1.ga:.4f} s ({gains_src}); clock {args.clock}, "
          f"actuator {args.actuator}, launch {launch_label(args.launch)}", file=log)
    note = gains_note(specimen, args.gains, config)
    if note:
        print(f"  {note}", file=log)
    experiment_id, results = _run_cases(args, cases, gm, gains1, gains_src, seed, out, config)
    return _report_table5(args, specimen, gm, results, experiment_id, out, gains1, gains_src, seed)


def _report_table5(args: argparse.Namespace, specimen: Any, gm: Any, results: dict[str, dict[str, Any]],
                   experiment_id: str, out: Path, gains: Any, gains_src: str, seed: int | None) -> int:
    """The one-ATMD experiment's report: ``analyze``'s Table 5 view of the bags, with the run's
    gains, noise and settings in the JSON."""
    te = results.get("pca_atmd", {}).get("tracking_error_max")
    extra: dict[str, Any] = {
        "gains": {"Ga": gains.Ga, "ga": gains.ga, "source": gains_src},
        "noise": {"seed": seed, "std": args.noise_std if seed is not None else 0.0},
        "clock": args.clock, "actuator": args.actuator.replace("-", "_"), "friction": args.friction,
        "quantize": args.quantize, "experiment_id": experiment_id,
        "lqr_design": None,  # experiments run no LQR case (simulate does)
        "criteria_definitions": CRITERIA_DOC,
        "bags": {c: r["bag"] for c, r in results.items()},
        "runs": {c: r["meta"] for c, r in results.items()},
        "preflight": results.get("uncontrolled", {}).get("preflight"),
    }
    if te is not None:
        extra["velocity_tracking_error_max_m_per_s"] = te
    bags = [r["bag"] for r in results.values() if r["bag"]]
    if not bags or list(results) == ["uncontrolled"]:
        # Uncontrolled alone: `analyze` pairs each controlled run with it and finds none, so the
        # table is the plant's measured histories (peaks, no reduction ratios), with the bag named.
        return _report_without_bags(args, specimen, gm, results, extra, bags)
    # The table a user keeps is the one computed from the bags alone (what `pcatmd analyze`
    # prints for a real table's bags too), followed by the bag and plot paths; --json is the
    # same analysis as JSON, so the two never disagree.
    from pcatmd_sim.cli.analyze import report

    if args.json:
        evaluations, _ = report(bags, out=out / "plots", fmt="json", stream=_Null())
        objs = []
        for ev in evaluations:
            obj = ev.as_json()
            obj.update({k: v for k, v in extra.items() if k not in ("bags",)})
            obj["source"] = "bags recorded by this experiment (pcatmd analyze)"
            obj["plots"] = ev.plots
            objs.append(obj)
        print(json.dumps(objs, indent=2, default=_json_default))
        return failure_exit(evaluations, args.allow_limit_violations)
    if te is not None:
        print(f"servo velocity tracking error: max {te:.4f} m/s (paper Fig. 15: 0.010 m/s)")
    print(f"analysis of the bags ({shell_quote('pcatmd', 'analyze', shown_path(out))}):")
    evaluations, _ = report(bags, out=out / "plots")
    return failure_exit(evaluations, args.allow_limit_violations)


def _run_cases(args: argparse.Namespace, cases: list[str], gm: Any, gains: Any, gains_src: str,
               seed: int | None, out: Path, config: Path, pca_extra: dict[str, Any] | None = None
               ) -> tuple[str, dict[str, dict[str, Any]]]:
    """One :func:`run_one` per case, the runs sharing a new experiment id; a line per run on
    stderr. ``gains``: one pair, or one per ATMD; ``pca_extra``: run_one keys for the pca_atmd run
    only (``kill_controller``)."""
    from pcatmd_msgs_json import new_run_id

    experiment_id = new_run_id("experiment")
    results: dict[str, dict[str, Any]] = {}
    base = {"gains": gains, "gains_source": gains_src, "actuator": args.actuator, "friction": args.friction,
            "quantize": args.quantize, "force_limit_n": args.force_limit, "config": str(config),
            "launch": args.launch}
    pf = preflight(args, config, base)
    for case in cases:
        t0 = time.monotonic()
        res = run_one({
            **base, "ground_motion": gm, "record": gm.name, "case": case,
            "noise_seed": seed, "noise_std": args.noise_std, "clock": args.clock,
            "bag": str(out / case), "duration_s": args.duration,
            "namespace": args.namespace, "experiment_id": experiment_id, "preflight": pf,
            **((pca_extra or {}) if case == "pca_atmd" else {}),
        })
        res["preflight"] = pf
        m = res["meta"]
        print(f"  {case}: {m['samples']} samples in {time.monotonic() - t0:.1f} s "
              f"({m.get('steps_per_s', 0):.0f} steps/s in the loop), passive-fallback samples "
              f"{m['passive_fallback_samples']}, {timing_counts(m, args.clock)}", file=sys.stderr)
        results[case] = res
    return experiment_id, results


def timing_counts(meta: dict[str, Any], clock: str) -> str:
    """The run's timing counters, each named for what it counts. Lock-step: the deadline misses
    (0: the plant waits for every command). Real time also the skipped periods: Δt slots the
    plant's tick left without a sample because it came late, what ``pcatmd analyze`` finds as gaps
    in the bag's stamps (a deadline miss is a command not back by the next tick; an uncontrolled
    run has none, yet its tick can come late). Samples missing from the bag have their own line."""
    misses = f"deadline misses {meta['deadline_misses']}"
    if clock != "realtime":
        return misses
    what = ("no commands in this case" if meta.get("case", "pca_atmd") != "pca_atmd"
            else "commands not back by the next tick")
    return (f"{misses} ({what}), skipped periods {meta.get('skipped_periods', 0)} (Δt slots without a "
            "sample: the plant's tick came late)")


def check_preflight_options(args: argparse.Namespace) -> None:
    """``--preflight-fraction``: a share of the sample period, 0 < F <= 1 (one line, exit 2)."""
    frac = getattr(args, "preflight_fraction", None)
    if frac is not None and not (math.isfinite(frac) and 0 < frac <= 1):
        raise PcatmdError(f"--preflight-fraction: a share of the sample period, 0 < F <= 1 (e.g. 0.6), "
                          f"got {frac:g}")


def preflight(args: argparse.Namespace, config: Path, spec: dict[str, Any]) -> dict[str, Any] | None:
    """Real time only, unless ``--no-preflight``: the pre-flight's lock-step loop of the run's graph
    shape (:mod:`pcatmd_sim.experiment.preflight`), its line on stderr; refused real time raises
    with that line (exit 2, before any run). Returns the figures for the run metadata, or None."""
    if getattr(args, "clock", "lockstep") != "realtime" or getattr(args, "no_preflight", False):
        return None
    from pcatmd_control.config.specimen import load_specimen

    from pcatmd_sim.experiment.preflight import DEFAULT_FRACTION, measure

    specimen = load_specimen(config)
    n_atmds = specimen.n_atmds
    frac = getattr(args, "preflight_fraction", None) or DEFAULT_FRACTION
    print(f"pre-flight: a {frac:.0%}-of-Δt check of the loop's round trip (lock-step, "
          f"{args.launch} launch; --no-preflight skips it) ...", file=sys.stderr)
    result = measure(dict(spec, config=str(config)), specimen.dt, n_atmds, frac, run_one=run_one)
    if not result.ok:
        raise PcatmdError(result.line)
    print(f"  {result.line}", file=sys.stderr)
    return result.as_dict()


def with_preflight(run_one_fn: Any, pf: dict[str, Any] | None) -> Any:
    """``run_one`` whose every run's metadata carries the pre-flight's figures (the campaign)."""
    if pf is None:
        return run_one_fn
    return lambda spec: run_one_fn(dict(spec, preflight=pf))


class _Null:
    def write(self, _text: str) -> int:
        return 0

    def flush(self) -> None:
        pass


def _kill_option(text: str | None, args: argparse.Namespace) -> tuple[str, float] | None:
    """``--kill-controller NAME@S`` -> (NAME, S), checked (the ATMD name against the config later)."""
    if text is None:
        return None
    name, sep, sec = text.partition("@")
    try:
        after = float(sec)
    except ValueError:
        after = math.nan
    if not sep or not name or not (math.isfinite(after) and after > 0):
        raise PcatmdError(f"--kill-controller: expected NAME@SECONDS (e.g. floor9@1.0, seconds > 0), "
                          f"got {text!r}")
    if args.duration and after >= args.duration:
        raise PcatmdError(f"--kill-controller: {after:g} s is not within the --duration {args.duration:g} s "
                          "played")
    return name, after


def _report_per_floor(args: argparse.Namespace, ms: Any, results: dict[str, dict[str, Any]],
                      experiment_id: str, out: Path, gains: Any, seed: int | None,
                      kill: tuple[str, float] | None) -> int:
    """The report of a list-form experiment: ``analyze``'s per-floor view of the bags, each ATMD's
    passive-fallback samples and, with ``--kill-controller``, what the kill cost."""
    bags = [r["bag"] for r in results.values() if r["bag"]]
    if not bags:
        raise PcatmdError("experiment: no bags were recorded (pcatmd_sim.nodes.bag_recorder_node not in "
                          "this build); runs with several ATMDs are analysed from their bags")
    from pcatmd_sim.cli.analyze import report

    fallback = fallback_lines(results.get("pca_atmd", {}).get("meta", {}))
    full = None
    if kill is not None:
        full = _full_run_offline(ms, results["pca_atmd"], gains, seed, args)
    if args.json:
        evaluations, _ = report(bags, out=out / "plots", fmt="json", stream=_Null())
        objs = []
        for ev in evaluations:
            obj = ev.as_json()
            obj["source"] = "bags recorded by this experiment (pcatmd analyze)"
            obj["runs"] = {c: r["meta"] for c, r in results.items()}
            obj["experiment_id"] = experiment_id
            if full is not None:
                obj["controller_killed"] = dict(results["pca_atmd"]["meta"]["controller_killed"],
                                                every_controller_offline=full)
            objs.append(obj)
        print(json.dumps(objs, indent=2, default=_json_default))
        return failure_exit(evaluations, args.allow_limit_violations)
    print(f"analysis of the bags ({shell_quote('pcatmd', 'analyze', shown_path(out))}):")
    evaluations, _ = report(bags, out=out / "plots")  # the one-ATMD experiment's plots place
    for line in fallback:
        print(line)
    if full is not None and evaluations:
        for line in kill_cost_lines(evaluations[0].metrics["pca_atmd"].per_floor(), full,
                                    results["pca_atmd"]["meta"], ms.dt):
            print(line)
    return failure_exit(evaluations, args.allow_limit_violations)


def _full_run_offline(ms: Any, killed: dict[str, Any], gains: Any, seed: int | None,
                      args: argparse.Namespace) -> dict[str, Any]:
    """The pca_atmd case of the offline simulator on the samples the killed run played,
    with its noise: every controller running (what the run would have been without the kill)."""
    from pcatmd_sim.plant.metrics import building_weight, reference_floor
    from pcatmd_sim.plant.offline import atmds_noise, simulate_all
    from pcatmd_sim.plant.table5 import per_floor_record_metrics

    xg = np.asarray(killed["response"].ground_accel, dtype=float)
    noise = atmds_noise(xg.size, ms.n_atmds, args.noise_std, seed)
    res = simulate_all(ms, xg, gains, None, noise, args.force_limit, ("uncontrolled", "pca_atmd"))
    floor = reference_floor(args.noise_std if seed is not None else None)
    return per_floor_record_metrics(res, building_weight(ms), ms.names, ms.system.atmds, floor)["pca_atmd"]


def kill_cost_lines(killed: dict[str, Any], full: dict[str, Any], meta: dict[str, Any],
                    dt: float) -> list[str]:
    """What losing one controller cost: the roof's and the worst floor's RL1/RL2 of the run (from
    its bags) beside the same record with every controller running (offline), and the lost ATMD's
    force. Decentralised: the other ATMDs' rows show they kept pushing."""
    info = meta["controller_killed"]
    name = info["atmd"]
    mine = next(a for a in meta.get("atmds", []) if a["name"] == name)
    n = int(meta.get("samples") or 0)
    t_kill = (n - int(mine["passive_fallback_samples"])) * dt

    def pct(x: float | None) -> str:
        return "—" if x is None else f"{x:.1f} %"

    def row(label: str, c: dict[str, Any]) -> str:
        w = c.get("worst_floor") or {}
        forces = "; ".join(f"{a['name']} {a['rms_force_N'] / 1e3:.2f}" for a in c["atmds"])
        return (f"  {label:<34}roof RL1 {pct(c['RL1_pct']):>8}  RL2 {pct(c['RL2_pct']):>8}  |  worst floor "
                f"RL1 {pct(w.get('RL1_pct')):>8}  RL2 {pct(w.get('RL2_pct')):>8}  |  RMS force kN: {forces}")

    return [f"cost of losing {name}'s controller (SIGKILL after {info['after_samples']} of its commands; "
            f"its ATMD passive from t = {t_kill:.3f} s, the others controlling):",
            row(f"this run ({name} passive)", killed), row("every controller (offline)", full)]


def fallback_lines(meta: dict[str, Any]) -> list[str]:
    """Per ATMD of a pca_atmd run: the samples it ran as a passive TMD (its controller silent),
    the price of a lost controller the table above shows (decentralised: the others go on)."""
    atmds = meta.get("atmds") or []
    n = int(meta.get("samples") or meta.get("n_samples") or 0)
    if not atmds or not any(a["passive_fallback_samples"] for a in atmds):
        return []
    out = ["passive fallback per ATMD (its controller silent; the others kept controlling):"]
    for a in atmds:
        k = int(a["passive_fallback_samples"])
        share = f" ({100.0 * k / n:.1f} % of the run)" if n else ""
        out.append(f"  {a['name']} (floor {a['floor']}): {k} samples{share}, {a['fallback_events']} "
                   "fallback event(s)")
    return out


def _report_without_bags(args: argparse.Namespace, specimen: Any, gm: Any, results: dict, extra: dict,
                         bags: list[str] | None = None) -> int:
    """The plant's measured histories: all there is without a recorder in this build, and the
    table of an uncontrolled-only experiment (``bags`` its bag: no controlled run to pair with)."""
    from pcatmd_sim.plant.metrics import reference_floor
    from pcatmd_sim.plant.table5 import assess, format_table, record_json

    floor = reference_floor(args.noise_std if not args.no_noise else None)
    metrics = record_metrics({c: r["response"] for c, r in results.items()}, building_weight(specimen), floor)
    played = len(results["uncontrolled"]["response"].t) * specimen.dt
    assessment = assess(metrics, specimen.limits, played, gm.accel.size * specimen.dt, floor)
    if args.json:
        extra = dict(extra, source="ROS 2 node graph (plant_node measured time histories)", plots=[])
        print(json.dumps([record_json(gm, metrics, extra, assessment)], indent=2, default=_json_default))
        return 0
    print(format_table([(gm, metrics)], [assessment], source="plant_node's measured histories"))
    if bags:
        print(f"bags: {', '.join(bags)} (uncontrolled only: no controlled run to reduce, so no RL; "
              "`pcatmd analyze` compares it with a controlled run of the same experiment)")
    else:
        print("bags: none (pcatmd_sim.nodes.bag_recorder_node not in this build)")
    return 0


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")
