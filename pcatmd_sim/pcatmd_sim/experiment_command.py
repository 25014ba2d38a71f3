"""``pcatmd experiment`` -- run the cases of a record through the ROS 2 node set and report
Table 5's row, measured from the runs.

    pcatmd experiment --record el_centro --pga-gal 65 [--gains FILE|paper] [--noise-seed N | --no-noise]
                      [--clock lockstep|realtime] [--actuator force|servo-velocity]
                      [--cases uncontrolled,pca_atmd[,passive]] [--friction | --no-friction]
                      [--out DIR] [--launch installed|modules|composed] [--json]
    pcatmd experiment --record all     # the paper's seven cases (pcatmd_sim.campaign)

Each case is one plant run: ``uncontrolled`` (slider locked), ``passive`` (u = 0) and
``pca_atmd`` with filter_node + phase_controller_node (+ velocity_predictor_node in servo-velocity
mode), one process per node (:mod:`pcatmd_sim.launcher`). When the bag recorder exists, each run
is recorded to ``<out>/<case>`` (default ``--out bags/<YYYYmmdd-HHMMSS>_<record>``). The metrics
come from the plant's measured time histories (:mod:`pcatmd_sim.metrics`), the same fields as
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
import uuid
from pathlib import Path
from typing import Any

import numpy as np
from pcatmd_control.complete_model import PhaseGains
from pcatmd_control.errors import PcatmdError
from pcatmd_control.specimen import Specimen, default_config_path, load_specimen

from .metrics import building_weight, record_metrics
from .offline import Response
from .sensor_noise import DEFAULT_NOISE_STD

CASES = ("uncontrolled", "passive", "pca_atmd")
LAUNCH_MODES = ("installed", "modules", "composed")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("experiment",
                              help="run a record through the ROS 2 node set (plant + controller)")
    from .simulate_command import add_run_options

    add_run_options(p)
    p.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--actuator", choices=("force", "servo-velocity"), default="force")
    p.add_argument("--cases", default="uncontrolled,pca_atmd",
                   help="comma-separated: uncontrolled, pca_atmd, passive (default uncontrolled,pca_atmd)")
    fr = p.add_mutually_exclusive_group()
    fr.add_argument("--friction", dest="friction", action="store_true", help="slider friction on")
    fr.add_argument("--no-friction", dest="friction", action="store_false",
                    help="slider friction off (default)")
    p.set_defaults(friction=False)
    p.add_argument("--quantize", action="store_true", help="encoder quantisation (40 mm / 131072 counts)")
    p.add_argument("--out", default=None, help="bag directory (default bags/<YYYYmmdd-HHMMSS>_<record>/)")
    p.add_argument("--launch", choices=LAUNCH_MODES, default="installed",
                   help="installed executables (ros2 run if present; default), source modules, or all "
                        "nodes composed in one process")
    p.add_argument("--duration", type=float, default=0.0, help="play only the first S seconds (0 = all)")
    p.add_argument("--namespace", default="/pcatmd",
                   help="topic namespace of the node set (default /pcatmd, the documented contract)")
    p.add_argument("--config", default=None,
                   help="specimen parameter file (default config/paper_specimen.yaml)")
    p.add_argument("--json", action="store_true", help="print the same fields as `pcatmd simulate --json`")
    p.set_defaults(func=run)


# --- one run ------------------------------------------------------------------------------
def _gains_pair(gains: Any) -> tuple[float, float] | None:
    if gains is None:
        return None
    if isinstance(gains, PhaseGains):
        return float(gains.Ga), float(gains.ga)
    if isinstance(gains, dict):
        return float(gains["Ga"]), float(gains["ga"])
    Ga, ga = gains
    return float(Ga), float(ga)


def _metadata_json(spec: dict, specimen: Specimen, gm: Any, gains: tuple[float, float] | None) -> str:
    try:
        from pcatmd_control.specimen import read_parameter_file

        from pcatmd_msgs_json import encode, new_run_id, run_metadata
    except ImportError:
        return ""
    seed = spec.get("noise_seed")
    md = run_metadata(
        run_id=spec.get("run_id") or new_run_id(spec["case"]),
        specimen_name=specimen.name,
        specimen_parameters=read_parameter_file(spec["config"]),
        record_key=getattr(gm, "name", str(spec.get("record"))),
        substitute_for=getattr(gm, "substitute_for", None),
        provenance=getattr(gm, "provenance", None),
        pga_gal=float(getattr(gm, "pga_gal", spec.get("pga_gal") or 0.0)),
        case=spec["case"],
        gains=None if gains is None else {"Ga": gains[0], "ga": gains[1]},
        filter_sos=specimen.filter.sos.tolist(),
        clock=spec.get("clock", "lockstep"),
        actuator=spec.get("actuator", "force").replace("-", "_"),
        noise=None if seed is None else {"seed": int(seed),
                                         "std": float(spec.get("noise_std") or DEFAULT_NOISE_STD)},
        dt_s=specimen.dt,
        duration_s=len(gm.accel) * specimen.dt if hasattr(gm, "accel") else None,
        campaign=spec.get("campaign"),
    )
    return encode(md, "run_metadata")


def run_one(spec: dict[str, Any]) -> dict[str, Any]:
    """Run one case of one record through the node graph (the campaign calls this).

    ``spec`` keys (SI units): ``record`` (name for ``load_record``) or ``ground_motion`` (a loaded
    GroundMotion at the specimen's Δt), ``pga_gal`` (None = Table 4's / unscaled), ``case``
    (uncontrolled | passive | pca_atmd), ``gains`` (PhaseGains, {Ga, ga} or (Ga, ga); None = the
    config's), ``noise_seed`` (int or None = no noise), ``noise_std`` (m/s²), ``clock``
    (lockstep | realtime), ``actuator`` (force | servo_velocity), ``bag`` or ``bag_path`` (bag
    directory to create, or None), ``friction`` (bool), ``quantize`` (bool), ``force_limit_n``,
    ``duration_s``, ``config`` (params file), ``launch`` (installed | modules | composed),
    ``run_id``, ``campaign``, ``namespace`` (topic namespace; None = a fresh one per run).

    Returns ``{"case", "response": offline.Response, "bag": path or None, "meta": the plant's
    counters (samples, steps_per_s, passive_fallback_samples, deadline_misses, ...),
    "tracking_error_max": m/s or None, "latency_s": array}``.
    """
    config = Path(spec.get("config") or default_config_path())
    spec = dict(spec, config=str(config))
    specimen = load_specimen(config)
    case = spec.get("case", "pca_atmd")
    if case not in CASES:
        raise PcatmdError(f"case: expected one of {', '.join(CASES)}, got {case!r}")
    gm = spec.get("ground_motion")
    if gm is None:
        from .simulate_command import load_input

        gm = load_input(specimen, spec["record"], spec.get("pga_gal"))
    xg = np.asarray(gm.accel, dtype=float)
    duration = float(spec.get("duration_s") or 0.0)
    if duration > 0:
        xg = xg[: max(2, round(duration / specimen.dt))]
    gains = _gains_pair(spec.get("gains"))
    actuator = str(spec.get("actuator", "force")).replace("-", "_")
    launch = spec.get("launch", "installed")
    if launch not in LAUNCH_MODES:
        raise PcatmdError(f"launch: expected one of {', '.join(LAUNCH_MODES)}, got {launch!r}")
    bag = spec.get("bag") or spec.get("bag_path")  # the campaign says bag_path
    md = _metadata_json(dict(spec, case=case), specimen, gm, gains) if bag else ""
    force_limit = spec.get("force_limit_n")
    if force_limit is not None and not math.isfinite(force_limit):
        force_limit = None
    common = dict(
        params_file=config, ground_accel=xg, case=case, actuator=actuator,
        clock=spec.get("clock", "lockstep"),
        gains=gains, noise_seed=spec.get("noise_seed"), noise_std=spec.get("noise_std"),
        friction=bool(spec.get("friction", False)), quantize=bool(spec.get("quantize", False)),
        force_limit_n=force_limit, floor=specimen.atmd.floor,
    )
    namespace = spec.get("namespace")  # None: a fresh one per run (tests running side by side)
    if launch == "composed":
        result = _run_composed(common, bag, md, spec.get("run_dir"), namespace)
    else:
        from .launcher import run_graph

        result = run_graph(**common, bag=bag, metadata_json=md, mode=launch, run_dir=spec.get("run_dir"),
                           namespace=namespace,
                           plant_params={"run_id": spec.get("run_id", "run")})
    resp = result_response(result, case, specimen.dt)
    te = result.get("tracking_error")
    te_max = float(np.nanmax(np.abs(te))) if te is not None and np.any(np.isfinite(te)) else None
    return {"case": case, "response": resp, "bag": result.get("bag"), "meta": result["meta"],
            "tracking_error_max": te_max, "latency_s": result.get("latency_s"), "ground_motion": gm}


def _run_composed(common: dict, bag: Any, md: str, run_dir: Any, namespace: str | None) -> dict[str, Any]:
    """All nodes in this process (EventsExecutor); the recorder, if any, as its own process."""
    import tempfile

    from .composed import run_composed
    from .launcher import RECORDER_GRACE_S, Launcher, NodeSpec, load_result, recorder_available, wait_list

    ns = namespace or f"/pcatmd_{uuid.uuid4().hex[:8]}"
    rd = Path(run_dir or tempfile.mkdtemp(prefix="pcatmd_run_"))
    rd.mkdir(parents=True, exist_ok=True)
    case, actuator = common["case"], common["actuator"]
    record_file, result_file = rd / f"{case}.record.npy", rd / f"{case}.result.npz"
    np.save(record_file, common["ground_accel"])
    recorder = bag is not None and recorder_available()
    plant = {"case": case, "actuator": actuator, "clock": common["clock"], "record_file": str(record_file),
             "result_file": str(result_file), "friction": common["friction"], "quantize": common["quantize"],
             "noise_seed": -1 if common["noise_seed"] is None else int(common["noise_seed"]),
             # In one process the controller nodes exist before the plant: wait for the recorder only.
             "wait_subscribers": wait_list("uncontrolled", actuator, recorder, common["floor"]) or [""]}
    if common["noise_std"] is not None:
        plant["noise_std"] = float(common["noise_std"])
    ctrl: dict[str, Any] = {}
    if common["gains"] is not None:
        ctrl = {"gains.Ga": common["gains"][0], "gains.ga": common["gains"][1]}
    if common["force_limit_n"] is not None:
        ctrl["force_limit_n"] = float(common["force_limit_n"])
    launcher = Launcher(common["params_file"], ns, "modules", rd) if recorder else None
    try:
        if launcher is not None:
            Path(bag).parent.mkdir(parents=True, exist_ok=True)
            launcher.start(NodeSpec("pcatmd_sim", "bag_recorder_node",
                                    {"output": str(bag), "metadata_json": md}))
        run_composed(common["params_file"], plant, ctrl, namespace=ns)
        if launcher is not None:
            time.sleep(RECORDER_GRACE_S)  # let the recorder drain what the plant sent last
    finally:
        if launcher is not None:
            launcher.stop_all()
    out = load_result(result_file)
    out["bag"] = str(bag) if recorder else None
    return out


def result_response(result: dict[str, Any], case: str, dt: float) -> Response:
    """The plant's measured time histories as an offline :class:`Response` (so the metrics and
    plots of ``pcatmd simulate`` apply unchanged)."""
    disp = np.asarray(result["floor_disp"])
    drift = np.diff(np.hstack([np.zeros((disp.shape[0], 1)), disp]), axis=1)
    if case != "uncontrolled" and result["meta"]["actuator"] != "force":
        # Servo mode: the motor force averaged over step k is what acted; the plant reports it at
        # t_{k+1} (JointState effort = force over the last step), so shift it back to k.
        force = np.append(np.asarray(result["applied_force"])[1:], 0.0)
    elif case == "pca_atmd":
        force = np.nan_to_num(np.asarray(result["command"], dtype=float))
    else:
        force = np.zeros(disp.shape[0])
    return Response(
        case=case, dt=dt, t=np.asarray(result["t"]), ground_accel=np.asarray(result["ground_accel"]),
        roof_abs_accel=np.asarray(result["floor_abs_accel"])[:, -1], floor_disp=disp,
        floor_vel=np.asarray(result["floor_vel"]), floor_abs_accel=np.asarray(result["floor_abs_accel"]),
        drift=drift, stroke=np.asarray(result["stroke"]), rel_velocity=np.asarray(result["rel_velocity"]),
        force=np.asarray(force, dtype=float),
        measured_accel=np.asarray(result["measured_accel"]) if case == "pca_atmd" else None,
    )


# --- command ------------------------------------------------------------------------------
def _cases(text: str) -> list[str]:
    cases = [c.strip() for c in text.split(",") if c.strip()]
    bad = [c for c in cases if c not in CASES]
    if bad or not cases:
        raise PcatmdError(f"--cases: expected a comma-separated subset of {', '.join(CASES)}, got {text!r}")
    if "uncontrolled" not in cases:
        cases.insert(0, "uncontrolled")  # RL1/RL2 need it as the reference
    return list(dict.fromkeys(cases))


def run(args: argparse.Namespace) -> int:
    from .simulate_command import check_run_options

    check_run_options(args)
    if not (math.isfinite(args.duration) and args.duration >= 0):
        raise PcatmdError(f"--duration: must be >= 0 s, got {args.duration}")
    cases = _cases(args.cases)
    if args.record == "all":
        if importlib.util.find_spec("pcatmd_sim.campaign") is None:
            raise PcatmdError("--record all: needs pcatmd_sim.campaign (not in this build)")
        from . import campaign

        return int(campaign.run_campaign(args, run_one=run_one))
    config = Path(args.config or default_config_path())
    specimen = load_specimen(config)
    from .simulate_command import load_input, record_json, resolve_gains

    gm = load_input(specimen, args.record, args.pga_gal)
    gains, gains_src = resolve_gains(specimen, args.gains)
    from pcatmd_control.gain_design import check_gains

    check_gains(specimen, gains)
    seed = None if args.no_noise else args.noise_seed
    out = Path(args.out) if args.out else Path("bags") / f"{time.strftime('%Y%m%d-%H%M%S')}_{gm.name}"
    log = sys.stderr
    print(f"gains: Ga = {gains.Ga:.4f} N·s/m, ga = {gains.ga:.4f} s ({gains_src}); clock {args.clock}, "
          f"actuator {args.actuator}, launch {args.launch}", file=log)
    results: dict[str, dict[str, Any]] = {}
    for case in cases:
        t0 = time.monotonic()
        res = run_one({
            "ground_motion": gm, "record": gm.name, "case": case, "gains": gains, "noise_seed": seed,
            "noise_std": args.noise_std, "clock": args.clock, "actuator": args.actuator,
            "bag": str(out / case), "friction": args.friction, "quantize": args.quantize,
            "force_limit_n": args.force_limit, "duration_s": args.duration, "config": str(config),
            "launch": args.launch, "namespace": args.namespace,
        })
        m = res["meta"]
        print(f"  {case}: {m['samples']} samples in {time.monotonic() - t0:.1f} s "
              f"({m.get('steps_per_s', 0):.0f} steps/s in the loop), passive-fallback samples "
              f"{m['passive_fallback_samples']}, deadline misses {m['deadline_misses']}", file=log)
        results[case] = res
    metrics = record_metrics({c: r["response"] for c, r in results.items()}, building_weight(specimen))
    extra: dict[str, Any] = {
        "gains": {"Ga": gains.Ga, "ga": gains.ga, "source": gains_src},
        "noise": {"seed": seed, "std": args.noise_std if seed is not None else 0.0},
        "clock": args.clock, "actuator": args.actuator.replace("-", "_"), "friction": args.friction,
        "source": "ROS 2 node graph (plant_node measured time histories)",
        "bags": {c: r["bag"] for c, r in results.items()},
        "runs": {c: r["meta"] for c, r in results.items()},
    }
    te = results.get("pca_atmd", {}).get("tracking_error_max")
    if te is not None:
        extra["velocity_tracking_error_max_m_per_s"] = te
    if args.json:
        print(json.dumps([record_json(gm, metrics, extra)], indent=2, default=_json_default))
        return 0
    if te is not None:
        print(f"servo velocity tracking error: max {te:.4f} m/s (paper Fig. 15: 0.010 m/s)")
    bags = [r["bag"] for r in results.values() if r["bag"]]
    if not bags:
        print(format_row(gm, metrics))
        print("bags: none (pcatmd_sim.nodes.bag_recorder_node not in this build)")
        return 0
    # The table a user keeps is the one computed from the bags alone (what `pcatmd analyze`
    # prints for a real table's bags too), followed by the bag and plot paths.
    from .analyze_command import report

    print(f"analysis of the bags (pcatmd analyze {out}):")
    report(bags, out=out / "plots")
    return 0


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def format_row(gm: Any, metrics: dict) -> str:
    """Table 5's row (uncontrolled peak, PCA peak, stroke, RL1, RL2) beside the paper's."""
    from .paper_results import paper_row

    unc = metrics["uncontrolled"]
    lines = [f"{'record':<13}{'PGA':>6}  {'case':<13}{'w/o ctrl':>9}{'peak':>8}{'stroke':>8}"
             f"{'RL1':>7}{'RL2':>7}",
             f"{'':<13}{'gal':>6}  {'':<13}{'m/s²':>9}{'m/s²':>8}{'cm':>8}{'%':>7}{'%':>7}"]
    name = gm.name + ("*" if gm.substitute_for else "")
    for case in ("pca_atmd", "passive"):
        if case in metrics:
            c = metrics[case]
            lines.append(f"{name:<13}{gm.pga_gal:>6.1f}  {case:<13}{unc.peak_abs_accel:>9.3f}"
                         f"{c.peak_abs_accel:>8.3f}{c.peak_stroke_m * 100:>8.2f}{c.RL1_pct:>7.1f}"
                         f"{c.RL2_pct:>7.1f}")
    p = paper_row(gm.name)
    if p is not None:
        lines.append(f"{'paper Tab. 5':<13}{'':>6}  {'pca_atmd':<13}{p.uncontrolled_peak:>9.3f}"
                     f"{p.pca_peak:>8.3f}"
                     f"{p.stroke_cm:>8.2f}{p.RL1_pct:>7.1f}{p.RL2_pct:>7.1f}")
    if gm.substitute_for:
        lines.append(f"* {gm.name}: substitute for {gm.substitute_for}")
    return "\n".join(lines)
