"""One case of one record through the node graph: ``run_one`` (what ``pcatmd experiment`` and the
campaign call), per process (:mod:`pcatmd_sim.experiment.launcher`) or composed
(:mod:`pcatmd_sim.experiment.composed`), and the plant's measured result as an offline
:class:`~pcatmd_sim.plant.offline.Response`."""

from __future__ import annotations

import math
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np
from pcatmd_control.config.specimen import Specimen, default_config_path, load_specimen
from pcatmd_control.errors import PcatmdError
from pcatmd_control.model.complete_model import PhaseGains

from pcatmd_sim.plant.sensor_noise import DEFAULT_NOISE_STD
from pcatmd_sim.text import shell_quote

CASES = ("uncontrolled", "passive", "pca_atmd")
#: installed executables (one process per node), source modules (the same, ``python -m``), every
#: node composed in this process, or per ATMD one process for its loop nodes (installed
#: ``atmd_node_set``; the plant and the recorder their own).
LAUNCH_MODES = ("installed", "modules", "composed", "per-atmd")


def _gains_pair(gains: Any) -> tuple[float, float] | None:
    if gains is None:
        return None
    if isinstance(gains, PhaseGains):
        return float(gains.Ga), float(gains.ga)
    if isinstance(gains, dict):
        return float(gains["Ga"]), float(gains["ga"])
    Ga, ga = gains
    return float(Ga), float(ga)


def metadata_json(spec: dict, specimen: Specimen, gm: Any, gains: tuple[float, float] | None,
                   played_samples: int | None = None,
                   atmd_gains: list[tuple[float, float]] | None = None) -> str:
    """The run metadata of one run: exactly what ran (schema v2, docs/bags.md) -- the gains the
    controller used (none when no controller ran), friction and quantisation as applied, the
    played duration beside the record's, and the experiment id the analysis pairs runs by."""
    try:
        from pcatmd_control.config.specimen import read_parameter_file

        from pcatmd_msgs_json import encode, new_run_id, run_metadata
    except ImportError:
        return ""
    from pcatmd_sim.plant.shaking_table import DEFAULT_FRICTION, ENCODER_RESOLUTION_M

    seed = spec.get("noise_seed")
    case = spec["case"]
    ran_gains = gains if case == "pca_atmd" else None
    source = None
    if ran_gains is not None:
        source = spec.get("gains_source") or "given to run_one (e.g. a campaign's settings)"
    elif case == "pca_atmd":  # no gains given: the nodes run the config's gains: block
        cfg = specimen.gains
        ran_gains = None if cfg is None else (cfg.Ga, cfg.ga)
        source = f"the gains: block of {spec['config']}"
    # Only the specimen: the config's gains: block is not what ran (``gains`` is).
    params = {k: v for k, v in read_parameter_file(spec["config"]).items() if k.startswith("specimen.")}
    friction = None
    if spec.get("friction") and case != "uncontrolled":
        friction = {"coulomb_n": DEFAULT_FRICTION.coulomb_n,
                    "viscous_n_s_per_m": DEFAULT_FRICTION.viscous_n_s_per_m,
                    "smoothing_m_per_s": DEFAULT_FRICTION.smoothing_m_per_s}
    quantize = ({"resolution_m": ENCODER_RESOLUTION_M}
                if spec.get("quantize") and case != "uncontrolled" else None)
    limit = spec.get("force_limit_n")
    limit = float(limit) if limit is not None and math.isfinite(float(limit)) and case == "pca_atmd" else None
    experiment_id = spec.get("experiment_id")
    if experiment_id is None and spec.get("campaign"):
        experiment_id = f"campaign/{spec['campaign']}"  # a resumed campaign keeps its directory name
    n_record = len(gm.accel) if hasattr(gm, "accel") else None
    atmds = None

    if specimen.list_form and spec.get("multi"):
        # Several ATMDs: each one's gains and filter, and the namespace its node set ran in.
        ctrl = case == "pca_atmd"
        cfg = specimen.atmd_gains
        pairs = atmd_gains if atmd_gains is not None else \
            (None if cfg is None else [(g.Ga, g.ga) for g in cfg])
        atmds = [{"name": e.name, "floor": int(e.atmd.floor), "namespace": f"atmd_{e.name}",
                  "gains": None if not ctrl or pairs is None else {"Ga": float(pairs[i][0]),
                                                                   "ga": float(pairs[i][1])},
                  "filter": {"sos": e.filter.sos.tolist()} if ctrl else None}
                 for i, e in enumerate(specimen.entries)]
        ran_gains = None
        source = (spec.get("gains_source") or "given to run_one") if ctrl else None
    md = run_metadata(
        run_id=spec.get("run_id") or new_run_id(case),
        specimen_name=specimen.name,
        specimen_parameters=params,
        record_key=getattr(gm, "name", str(spec.get("record"))),
        substitute_for=getattr(gm, "substitute_for", None),
        provenance=getattr(gm, "provenance", None),
        pga_gal=float(getattr(gm, "pga_gal", spec.get("pga_gal") or 0.0)),
        case=case,
        gains=None if ran_gains is None else {"Ga": float(ran_gains[0]), "ga": float(ran_gains[1])},
        gains_source=source,
        filter_sos=specimen.filter.sos.tolist() if case == "pca_atmd" else None,
        clock=spec.get("clock", "lockstep"),
        # The locked slider has no actuator: the plant runs an uncontrolled case in force mode.
        actuator="force" if case == "uncontrolled" else spec.get("actuator", "force").replace("-", "_"),
        noise=None if seed is None else {"seed": int(seed),
                                         "std": float(spec.get("noise_std") or DEFAULT_NOISE_STD)},
        dt_s=specimen.dt,
        duration_s=None if n_record is None else n_record * specimen.dt,
        played_duration_s=None if played_samples is None else played_samples * specimen.dt,
        campaign=spec.get("campaign"),
        experiment_id=experiment_id,
        friction=friction,
        quantize=quantize,
        force_limit_n=limit,
        specimen_limits=specimen.limits.as_dict(),
        launch=spec.get("launch"),
        namespace=spec.get("namespace"),
        atmds=atmds,
        preflight=spec.get("preflight"),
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
    ``run_id``, ``campaign``, ``kill_controller`` ((ATMD name, s): its controller SIGKILLed
    after s seconds of commands; with ``fault``, a callable, that is called instead),
    ``namespace`` (topic namespace; None = a fresh one per run; a given
    one is checked to be free first), ``ros2`` (path of the ROS 2 CLI, False = never, None = PATH).

    Returns ``{"case", "response": offline.Response, "bag": path or None, "meta": the plant's
    counters (samples, steps_per_s, passive_fallback_samples, deadline_misses, ...),
    "tracking_error_max": m/s or None, "latency_s": array, "sent_wall_s": array (each sample's
    first publish, monotonic s)}``.
    """
    config = Path(spec.get("config") or default_config_path())
    spec = dict(spec, config=str(config))
    specimen = load_specimen(config)
    multi = spec["multi"] = specimen.list_form
    case = spec.get("case", "pca_atmd")
    if case not in CASES:
        raise PcatmdError(f"case: expected one of {', '.join(CASES)}, got {case!r}")
    gm = spec.get("ground_motion")
    if gm is None:
        from pcatmd_sim.plant.run_inputs import load_input

        gm = load_input(specimen, spec["record"], spec.get("pga_gal"))
    xg = np.asarray(gm.accel, dtype=float)
    duration = float(spec.get("duration_s") or 0.0)
    if duration > 0:
        xg = xg[: max(2, round(duration / specimen.dt))]
    atmd_gains = None
    if multi:
        # One (Ga, ga) per ATMD, or None: each controller runs its config's gains.<name>.
        given = spec.get("gains")
        atmd_gains = None if given is None else [_gains_pair(g) for g in given]
        if atmd_gains is not None and len(atmd_gains) != specimen.n_atmds:
            raise PcatmdError(f"gains: expected one (Ga, ga) per ATMD ({specimen.n_atmds}), "
                              f"got {len(atmd_gains)}")
        gains = None
    else:
        gains = _gains_pair(spec.get("gains"))
    actuator = str(spec.get("actuator", "force")).replace("-", "_")
    launch = spec.get("launch", "installed")
    if launch not in LAUNCH_MODES:
        raise PcatmdError(f"launch: expected one of {', '.join(LAUNCH_MODES)}, got {launch!r}")
    bag = spec.get("bag") or spec.get("bag_path")  # the campaign says bag_path
    md = metadata_json(dict(spec, case=case), specimen, gm, gains, len(xg), atmd_gains) if bag else ""
    # None: the controller's default (the specimen's motor_force_n); inf ("inf" from a campaign's
    # JSON settings) is passed on (no clamp).
    force_limit = spec.get("force_limit_n")
    force_limit = None if force_limit is None else float(force_limit)
    common = dict(
        params_file=config, ground_accel=xg, case=case, actuator=actuator,
        clock=spec.get("clock", "lockstep"),
        gains=gains, noise_seed=spec.get("noise_seed"), noise_std=spec.get("noise_std"),
        friction=bool(spec.get("friction", False)), quantize=bool(spec.get("quantize", False)),
        force_limit_n=force_limit, floor=specimen.atmd.floor,
    )
    if multi:
        common["gains"] = atmd_gains
        common["atmds"] = [(e.name, int(e.atmd.floor)) for e in specimen.entries]
    namespace = spec.get("namespace")  # None: a fresh one per run (tests running side by side)
    kill = spec.get("kill_controller")
    if kill is not None:
        # Decentralisation on the graph: one ATMD's controller is SIGKILLed after kill[1] s of its
        # commands; the plant drops that ATMD alone to the passive TMD.
        name = str(kill[0])
        if not multi or name not in specimen.names:
            raise PcatmdError(f"kill_controller: {name!r} is not an ATMD of {config} "
                              f"({', '.join(getattr(specimen, 'names', ())) or 'one-ATMD config'})")
        if case != "pca_atmd":
            raise PcatmdError("kill_controller: needs a pca_atmd run (the case where controllers run)")
        if launch == "per-atmd":
            raise PcatmdError("kill_controller: not with launch per-atmd (the controller shares its process "
                              "with its filter; installed, modules or composed kill the controller alone)")
        # Real time: 1 s, so a node stalled by a busy machine is not taken for a dead one (only the
        # kill is). Lock-step needs none: a late command is waited for while its writer is alive
        # (the plant's liveliness watch), and the kill loses that.
        timeout = spec.get("command_timeout_s") or (1.0 if common["clock"] == "realtime" else None)
        after = max(1, round(float(kill[1]) / specimen.dt))
    if kill is not None and launch == "composed":
        # Every node in this process: the victim's node leaves the executor after its n-th command.
        result = _run_composed(common, bag, md, spec.get("run_dir"), namespace, spec.get("ros2"),
                               kill=(name, after), command_timeout_s=timeout)
    elif kill is not None:
        plant_params = {"run_id": spec.get("run_id", "run"),
                        **({"command_timeout_s": float(timeout)} if timeout else {})}
        result = _run_graph_killing(dict(common, bag=bag, metadata_json=md, mode=launch,
                                         run_dir=spec.get("run_dir"), namespace=namespace,
                                         ros2=spec.get("ros2"), plant_params=plant_params),
                                    name, after, spec.get("fault"))
    elif launch == "composed":
        result = _run_composed(common, bag, md, spec.get("run_dir"), namespace, spec.get("ros2"))
    else:
        from pcatmd_sim.experiment.launcher import run_graph

        per_atmd = launch == "per-atmd"
        result = run_graph(**common, bag=bag, metadata_json=md, mode="installed" if per_atmd else launch,
                           node_sets=per_atmd, run_dir=spec.get("run_dir"),
                           namespace=namespace, ros2=spec.get("ros2"),
                           plant_params={"run_id": spec.get("run_id", "run"),
                                         **({"command_timeout_s": float(spec["command_timeout_s"])}
                                            if spec.get("command_timeout_s") else {}),
                                         **dict(spec.get("plant_params") or {})})
    resp = result_response(result, case, specimen)
    te = result.get("tracking_error")
    te_max = float(np.nanmax(np.abs(te))) if te is not None and np.any(np.isfinite(te)) else None
    return {"case": case, "response": resp, "bag": result.get("bag"), "meta": result["meta"],
            "bag_missing_samples": result.get("bag_missing_samples"),
            "tracking_error_max": te_max, "latency_s": result.get("latency_s"),
            "sent_wall_s": result.get("sent_wall_s"), "ground_motion": gm,
            "killed_at_unix_s": result.get("killed_at_unix_s")}


def _run_graph_killing(kwargs: dict[str, Any], name: str, after_samples: int,
                       fault: Any = None) -> dict[str, Any]:
    """:func:`launcher.run_graph` with ATMD ``name``'s controller SIGKILLed once it has answered
    ``after_samples`` samples (counted by a probe on its ``atmd/force_command``, so the kill comes
    at that point of the run whatever the load). The result's ``meta`` says what was killed and
    when (``controller_killed``). ``fault``: a callable run at that point instead of the SIGKILL
    (``run_one``'s spec key ``fault``: e.g. the network-namespace test cuts that ATMD host's link)."""
    from pcatmd_sim.experiment.launcher import GraphRun, LaunchError
    from pcatmd_sim.experiment.probe import GraphProbe
    from pcatmd_sim.experiment.stop_signals import Interrupted, StopSignals

    run = GraphRun(**kwargs)
    from pcatmd_control.graph.topic_names import atmd_namespace, run_topic

    topic = run_topic("force_command", 0, f"{atmd_namespace(name)}/")
    wait = run.specs["plant_node"].params["wait_subscribers"]
    # The plant waits for the probe too: it then counts the victim's commands from sample 0.
    wait[:] = [f"{t}:{int(c) + 1}" if t == topic else f"{t}:{c}" for t, _, c in
               (w.rpartition(":") for w in wait)]
    victim = f"atmd_{name}.phase_controller_node"
    # ... and the victim answers its first sample only once the probe is matched as a reader of
    # its commands (reliable, volatile: a reader matched later would miss them, and a short
    # lock-step run can be over before it is).
    run.specs[victim].params["min_subscribers"] = int(run.specs[victim].params.get("min_subscribers", 0)) + 1
    probe = GraphProbe.counting(f"{run.namespace}/{topic}")
    ok = False
    with StopSignals() as stop:
        try:
            run.start(stop)
            reached = probe.wait_for(after_samples, run.timeout_s,
                                     lambda: run.plant is not None and run.plant.poll() is None, stop)
            if not reached:
                raise LaunchError(f"kill_controller: {name}'s controller answered {probe.count} samples, "
                                  f"not {after_samples} (node logs kept in {run.run_dir})")
            if fault is None:
                run.launcher.kill(victim)
            else:
                fault()
            killed_at = time.time()  # wall clock, as the plant's event times (pcatmd faults)
            run.wait(stop)
            out = run.finish(stop)
            ok = True
        except Interrupted as err:
            run.launcher.stop_all()
            raise Interrupted(f"{err}; node logs kept in {run.run_dir}", err.signum) from None
        finally:
            probe.close()
            run.close(ok)
    out["meta"]["controller_killed"] = {"atmd": name, "after_samples": int(after_samples),
                                        "commands_seen": int(probe.count)}
    out["killed_at_unix_s"] = killed_at
    return out


def _run_composed(common: dict, bag: Any, md: str, run_dir: Any, namespace: str | None,
                  ros2: str | bool | None = None, kill: tuple[str, int] | None = None,
                  command_timeout_s: float | None = None) -> dict[str, Any]:
    """All nodes in this process (EventsExecutor); the recorder, if any, as its own process group
    (``ros2 run`` when the CLI is on PATH), with the lifecycle of the per-process launcher.

    The recorder ends by itself (``exit_on_run_end``) once it holds every sample the plant played;
    until then this process keeps its nodes -- and their DDS writers, which resend what the recorder
    has not acknowledged -- alive while the recorder keeps writing
    (:class:`~pcatmd_sim.experiment.recorder_drain.DrainProgress`). A bag that still lacks samples is
    said in one line (:func:`~pcatmd_sim.experiment.launcher.report_bag_shortfall`).

    ``kill``: (ATMD name, n): its controller node stops (leaves the executor) after n commands
    (:func:`~pcatmd_sim.experiment.composed.run_composed`); the result's ``meta`` then has
    ``controller_killed``, as the per-process kill's."""
    from pcatmd_control.nodes.spin import use_fast_discovery

    from pcatmd_sim.experiment.composed import run_composed
    from pcatmd_sim.experiment.console import node_console_to
    from pcatmd_sim.experiment.launcher import (
        RECORDER_START_DELAY_S,
        Launcher,
        LaunchError,
        NodeSpec,
        load_result,
        recorder_available,
        recorder_closed_its_bag,
        recorder_params,
        report_bag_shortfall,
        wait_list,
    )
    from pcatmd_sim.experiment.recorder_drain import PROGRESS_FILE, DrainProgress
    from pcatmd_sim.experiment.stop_signals import Interrupted, StopSignals

    # Before this process's first participant (the graph check's): the composed nodes' writers take
    # the node processes' Fast DDS profile (heartbeats every 0.1 s: what a slow recorder missed is
    # resent at once; composed.run_composed).
    use_fast_discovery()
    from pcatmd_sim.experiment.run_claim import claim_run

    claim = claim_run(namespace, common["clock"])  # released with the launcher, below
    try:
        if namespace is not None:
            from pcatmd_sim.experiment.graph_check import ensure_namespace_free

            ensure_namespace_free(namespace, clock=common["clock"])
        ns = namespace or f"/pcatmd_{uuid.uuid4().hex[:8]}"
        launcher = Launcher(common["params_file"], ns, "installed", run_dir, ros2=ros2)
    except BaseException:
        claim.release()
        raise
    rd = launcher.run_dir
    case, actuator = common["case"], common["actuator"]
    record_file, result_file = rd / f"{case}.record.npy", rd / f"{case}.result.npz"
    np.save(record_file, common["ground_accel"])
    recorder = bag is not None and recorder_available()
    atmds = common.get("atmds")
    channels = None if atmds is None else [(f"atmd_{n}/", int(j)) for n, j in atmds]
    plant = {"case": case, "actuator": actuator, "clock": common["clock"], "record_file": str(record_file),
             "result_file": str(result_file), "friction": common["friction"], "quantize": common["quantize"],
             "noise_seed": -1 if common["noise_seed"] is None else int(common["noise_seed"]),
             "metadata_json": md,
             # The controller nodes of this process are matched at once; the case's own list then
             # waits for the recorder on every topic (with several ATMDs' topics it can match some
             # of them late, and a topic the in-process nodes already read proves nothing of it).
             # They do not read the events (destroyed with the plant); the recorder does.
             "wait_subscribers": wait_list(case, actuator, recorder, common["floor"], channels,
                                           relays_read_events=False) or [""],
             "start_delay_s": RECORDER_START_DELAY_S if recorder else 0.0}
    if common["noise_std"] is not None:
        plant["noise_std"] = float(common["noise_std"])
    if command_timeout_s is not None:
        plant["command_timeout_s"] = float(command_timeout_s)
    ctrl: dict[str, Any] = {}
    if common["gains"] is not None and atmds is None:
        ctrl = {"gains.Ga": common["gains"][0], "gains.ga": common["gains"][1]}
    per_atmd = None
    if atmds is not None:
        pairs = common["gains"] or [None] * len(atmds)
        per_atmd = [(n, pair) for (n, _), pair in zip(atmds, pairs, strict=True)]
    if common["force_limit_n"] is not None:
        ctrl["force_limit_n"] = float(common["force_limit_n"])
    ok = False
    with StopSignals() as stop:
        try:
            rec_proc = None
            if recorder:
                # several ATMDs: their topics are under atmd_<name>/ (channels)
                rec_proc = launcher.start(NodeSpec("pcatmd_sim", "bag_recorder_node", {
                    **recorder_params(bag, "mcap", common["floor"], channels, common["actuator"]),
                    "exit_on_run_end": True, "use_sim_time": common["clock"] == "lockstep",
                    "progress_file": str(rd / PROGRESS_FILE)}))
                progress = DrainProgress(rd / PROGRESS_FILE)
            try:
                # With a recorder each relay waits for it on its output (the handshake then waits).
                # The nodes' console lines go to the run's log file, as a node process's do.
                with node_console_to(rd / "composed.log"):
                    health = run_composed(common["params_file"], plant, ctrl, namespace=ns, stop=stop,
                                          # the recorder's end, or it has stopped making progress
                                          linger_until=None if rec_proc is None else
                                          (lambda: rec_proc.poll() is not None
                                           or not progress.progressing()),
                                          linger_s=math.inf, atmds=per_atmd,
                                          relay_params={"min_subscribers": 2} if recorder else None,
                                          kill_controller=kill)
            except Interrupted:
                raise
            except PcatmdError as err:
                raise LaunchError(f"{err} (run files and the nodes' composed.log kept in {rd})") from None
            drained = True
            if rec_proc is not None:
                rc = rec_proc.poll()
                drained = rc is not None
                if rc is not None and not recorder_closed_its_bag(rc, bag):
                    repair = shell_quote("pcatmd", "bag", "repair", bag)
                    raise LaunchError(f"bag_recorder_node: stopped during the run: {bag} is not finished "
                                      f"({repair}; node log kept in {rd})")
            launcher.stop_all()
            out = load_result(result_file)
            if "controller_killed" in health:
                out["meta"]["controller_killed"] = health["controller_killed"]
                out["killed_at_unix_s"] = health["killed_at_unix_s"]
            if rec_proc is not None:
                out["bag_missing_samples"] = report_bag_shortfall(bag, ns, out["meta"], drained)
            ok = True
        except Interrupted as err:
            launcher.stop_all()
            raise Interrupted(f"{err}; run files kept in {rd}", err.signum) from None
        finally:
            try:
                launcher.stop_all()
                if ok:
                    launcher.remove_scratch()
            finally:
                claim.release()
    out["bag"] = str(bag) if recorder else None
    return out


def result_response(result: dict[str, Any], case: str, specimen: Specimen) -> Any:
    """The plant's measured time histories as an offline response, so the metrics and plots of
    ``pcatmd simulate`` apply unchanged: :class:`~pcatmd_sim.plant.offline.Response` (one column
    per ATMD, any number of ATMDs).

    ``force`` is each ATMD's commanded force u_i (the controller's, 0 when none ran; NaN = unknown
    in servo-velocity mode, where the plant receives reference velocities instead). Each ATMD's
    ``motor_force`` is what the motor delivered (:func:`pcatmd_sim.plant.metrics.motor_force`),
    from the force the plant applied; the plant reports that force at t_{k+1} (JointState effort =
    force over the last step), so it is shifted back to k."""
    from dataclasses import replace

    from pcatmd_sim.plant.metrics import motor_force
    from pcatmd_sim.plant.offline import Response

    disp = np.asarray(result["floor_disp"])
    n = disp.shape[0]
    m = specimen.n_atmds
    if case != "pca_atmd":
        force = np.zeros((n, m))
    elif result["meta"]["actuator"] == "force":
        force = np.nan_to_num(np.asarray(result["command"], dtype=float).reshape(n, m))
    else:
        force = np.full((n, m), np.nan)
    acc = np.asarray(result["floor_abs_accel"])
    keys = ("stroke", "rel_velocity") + (("measured_accel",) if case == "pca_atmd" else ())
    per = {k: np.asarray(result[k], dtype=float).reshape(n, m) for k in keys}
    resp = Response(
        case=case, dt=specimen.dt, t=np.asarray(result["t"]), ground_accel=np.asarray(result["ground_accel"]),
        floors=tuple(int(f) for f in specimen.floors), roof_abs_accel=acc[:, -1].copy(), floor_disp=disp,
        floor_vel=np.asarray(result["floor_vel"]), floor_abs_accel=acc,
        drift=np.diff(np.hstack([np.zeros((n, 1)), disp]), axis=1),
        stroke=per["stroke"], rel_velocity=per["rel_velocity"], force=force,
        measured_accel=per.get("measured_accel"),
    )
    if "applied_force" not in result:
        return resp
    if case == "uncontrolled":
        return replace(resp, motor_force=np.zeros((n, m)))  # the sliders are locked: the motors do nothing
    applied = np.asarray(result["applied_force"], dtype=float).reshape(n, m)
    applied = np.vstack([applied[1:], np.full((1, m), np.nan)])
    actuator = str(result["meta"]["actuator"])
    return replace(resp, motor_force=np.column_stack([
        motor_force(resp.stroke[:, i], resp.rel_velocity[:, i], applied[:, i], a, actuator)
        for i, a in enumerate(specimen.system.atmds)]))
