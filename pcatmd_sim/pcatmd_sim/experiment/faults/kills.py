"""The kill faults, one run each: a node SIGKILLed (plant, recorder), the launcher SIGTERMed or
SIGKILLed (in a child process, :func:`child_main`), one ATMD's controller of a 3-ATMD run SIGKILLed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable
from pathlib import Path

import numpy as np

from pcatmd_sim.experiment import processes
from pcatmd_sim.experiment.faults.harness import (
    MULTI_CONFIG,
    MULTI_KILL_S,
    MULTI_SECONDS,
    MULTI_VICTIM,
    FaultRow,
    Observer,
    Settings,
    bag_status,
    control_counts,
    fresh_namespace,
    graph_run,
    lost_from_bag,
    played_count,
    readable_stamps,
    uncontrolled_count,
)
from pcatmd_sim.experiment.stop_signals import StopSignals


def node_kill_run(s: Settings, exe: str, stop: StopSignals, log: Callable[[str], None]) -> FaultRow:
    """SIGKILL the plant or the recorder 1.5 s into a 5 s run."""
    from pcatmd_sim.experiment.errors import LaunchError

    seconds = 5.0
    name = "plant_sigkill" if exe == "plant_node" else "recorder_sigkill"
    run = graph_run(s, name, seconds)
    obs = Observer(run.namespace)
    ok = False
    try:
        run.start(stop)
        if not obs.spin_until(lambda: obs.last_k >= 300, 90, stop):
            raise RuntimeError(f"{name} run did not start (logs in {run.run_dir})")
        t_kill = time.monotonic()
        if exe == "plant_node":
            seen_at_kill = len(obs.stamps)
            processes.signal_group(run.launcher.procs["plant_node"].pid, signal.SIGKILL)
            try:
                run.wait(stop)
                error = ""
            except LaunchError as err:
                error = str(err)
            t_seen = time.monotonic()
            obs.spin_until(lambda: obs.diag_after(t_kill, "phase_controller_node") is not None
                           and obs.diag_after(t_kill, "filter_node") is not None, 1.0, stop)
            stale = [t for t in (obs.diag_after(t_kill, "phase_controller_node"),
                                 obs.diag_after(t_kill, "filter_node")) if t is not None]
            t0 = time.monotonic()
            codes = run.launcher.stop_all()
            t_stopped = time.monotonic() - t0
            cell, facts = bag_status(Path(run.bag))
            stamps = readable_stamps(Path(run.bag))
            played, played_before = played_count(obs, stamps), played_count(obs, stamps, seen_at_kill)
            first = min([t_seen, *stale])
            by = ("node /diagnostics (stale input)" if stale and first == min(stale)
                  else "launcher (the plant's process ended)")
            row = FaultRow("plant_sigkill", "plant SIGKILL", first - t_kill, by,
                           f"launcher: '{error.split(':')[0]}: killed by SIGKILL', stopped the other "
                           f"{len(codes) - 1} nodes in {t_stopped:.2f} s, bag closed",
                           None, lost_from_bag(obs, stamps), cell,
                           {"played": played, "played_at_kill": played_before, "launcher_error": error,
                            "stale_reports_after_s": [t - t_kill for t in stale], "exit_codes": codes,
                            "bag": facts})
        else:
            seen_at_kill = len(obs.stamps)
            processes.signal_group(run.launcher.procs["bag_recorder_node"].pid, signal.SIGKILL)
            obs.spin_until(lambda: "bag_recorder_node" in run.watch_children(), 2.0, stop)
            seen = run.deaths.get("bag_recorder_node", (None, None))[0]
            run.wait(stop)
            result = run.finish(stop, check_recorder=False)
            played = int(result["meta"]["samples"])
            cell, facts = bag_status(Path(run.bag))
            in_bag = facts.get("samples_in_bag", 0)
            at_kill = played_count(obs, readable_stamps(Path(run.bag)), seen_at_kill)
            unc = uncontrolled_count(np.asarray(result["controlled"], bool), 0)
            row = FaultRow("recorder_sigkill", "recorder SIGKILL", None if seen is None else seen - t_kill,
                           "launcher (the recorder's process ended)" if seen else "nothing",
                           f"run went on to the end ({unc} samples without control); the bag keeps "
                           f"{in_bag} samples, up to its last flush ({max(0, at_kill - in_bag)} samples "
                           f"before the kill were not yet flushed)",
                           unc, max(0, played - in_bag), cell,
                           {"played": played, "played_at_kill": at_kill, "uncontrolled": unc,
                            "fallback_events": int(result["meta"].get("fallback_events", 0)), "bag": facts,
                            "control_after_kill": control_counts(np.asarray(result["controlled"], bool),
                                                                 at_kill)})
        ok = True
    finally:
        obs.close()
        run.close(ok)
    log(f"{name}: done")
    return row


CHILD = "--child"


def launcher_kill_run(s: Settings, sig: signal.Signals, stop: StopSignals, log: Callable[[str], None]
                      ) -> FaultRow:
    """A launcher process (``run_one``, as ``pcatmd experiment`` calls it) gets ``sig`` 1.5 s into
    its run; measured: how long until no process of the run is left, and the bag."""
    name = f"launcher_{sig.name.lower()}"
    ns = fresh_namespace(name)
    bag = s.out / name
    outer = os.environ.get(processes.RUN_MARKER_ENV, "")
    marker = f"{outer}/faults-{uuid.uuid4().hex[:10]}" if outer else f"faults-{uuid.uuid4().hex[:10]}"
    spec = {"record": "el_centro", "pga_gal": 65.0, "case": "pca_atmd", "clock": "realtime",
            "duration_s": 30.0, "bag": str(bag), "launch": s.mode, "namespace": ns, "config": s.config,
            "ros2": s.ros2, "noise_seed": 0,
            "gains": list(s.gains) if s.gains is not None else None}
    env = dict(os.environ)
    env[processes.RUN_MARKER_ENV] = marker
    obs = Observer(ns)
    proc = subprocess.Popen([sys.executable, "-m", "pcatmd_sim.experiment.faults", CHILD, json.dumps(spec)],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        if not obs.spin_until(lambda: obs.last_k >= 300 or proc.poll() is not None, 90, stop):
            raise RuntimeError(f"{name}: the launcher's run did not start")
        n_procs = len(processes.marked_processes(marker))
        t_sig = time.monotonic()
        os.kill(proc.pid, sig)
        end = t_sig + 30
        while time.monotonic() < end and processes.marked_processes(marker):
            obs.spin_for(0.05, stop)
        gone = time.monotonic()
        left = processes.marked_processes(marker)
        try:
            _, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            err = ""
    finally:
        obs.close()
        if proc.poll() is None:
            processes.signal_group(proc.pid, signal.SIGKILL)
            proc.wait()
    for pid in left:  # the table reports them; the harness must not leave them behind
        if _alive(pid):
            os.kill(pid, signal.SIGKILL)
    cell, facts = bag_status(bag)
    stamps = readable_stamps(bag)
    played = played_count(obs, stamps)
    how = ("flag handler -> every node group SIGINT" if sig == signal.SIGTERM
           else "kernel parent-death signal (SIGTERM) to every node")
    action = (f"{n_procs} processes of the run all ended in {gone - t_sig:.2f} s ({how}); "
              f"launcher exit {proc.returncode}" if not left
              else f"{len(left)} of {n_procs} processes LEFT RUNNING: {processes.describe(left)}")
    log(f"{name}: done")
    return FaultRow(name, f"launcher {sig.name}", gone - t_sig if not left else None,
                    "every process of the run gone (run marker)" if not left else "processes left",
                    action, None, lost_from_bag(obs, stamps), cell,
                    {"processes": n_procs, "left": left, "launcher_exit": proc.returncode,
                     "launcher_stderr": err[-300:], "played": played, "bag": facts})


def atmd_kill_run(s: Settings, stop: StopSignals, log: Callable[[str], None]) -> FaultRow:
    """One ATMD's phase controller SIGKILLed on the 3-ATMD tall building (``experiment
    --kill-controller``, a process per node, recorder on, lock-step, no noise): detected by the
    plant's ``fallback_passive`` event for that ATMD (its wall time minus the kill's; the plant's
    ``command_timeout_s`` is 1 s for these runs), that ATMD passive to the end while the others
    keep controlling, and what it cost: the roof's and the worst floor's RL1 of the run against
    the offline run with every controller (uncontrolled reference offline too: lock-step ROS runs
    equal the offline simulator for any number of ATMDs, as the ROS tests hold)."""
    import datetime as _dt

    from pcatmd_control.config.specimen import default_config_path, load_specimen

    from pcatmd_sim.bags.analysis import load_run
    from pcatmd_sim.experiment.single_run import run_one
    from pcatmd_sim.plant.metrics import building_weight
    from pcatmd_sim.plant.offline import simulate
    from pcatmd_sim.plant.run_inputs import load_input, resolve_gains
    from pcatmd_sim.plant.table5 import per_floor_record_metrics

    stop.check("fault table")
    config = Path(default_config_path()).parent / MULTI_CONFIG
    ms = load_specimen(config)
    gains, _ = resolve_gains(ms, None)  # designed: what `experiment --config` runs
    gm = load_input(ms, "el_centro", 65.0)
    n = round(MULTI_SECONDS / ms.dt)
    bag = s.out / "atmd_controller_sigkill" / "pca_atmd"
    bag.parent.mkdir(parents=True, exist_ok=True)
    res = run_one({"ground_motion": gm, "case": "pca_atmd", "gains": list(gains), "config": str(config),
                   "launch": s.mode, "duration_s": MULTI_SECONDS, "noise_seed": None, "bag": str(bag),
                   "kill_controller": (MULTI_VICTIM, MULTI_KILL_S), "namespace": fresh_namespace("atmd_kill"),
                   "ros2": s.ros2, "run_dir": str(s.out / "atmd_controller_sigkill" / "logs")})
    meta = res["meta"]
    i = ms.names.index(MULTI_VICTIM)
    atmds = meta["atmds"]
    passive = int(atmds[i]["passive_fallback_samples"])
    others = [a for j, a in enumerate(atmds) if j != i]
    events = load_run(bag).events
    fb = next((e for e in events if e.get("event") == "fallback_passive"
               and (e.get("details") or {}).get("atmd") == MULTI_VICTIM), None)
    detected = None
    if fb is not None and res.get("killed_at_unix_s") is not None:
        at = _dt.datetime.fromisoformat(str(fb["time"]).replace("Z", "+00:00")).timestamp()
        detected = max(0.0, at - float(res["killed_at_unix_s"]))  # event times are to the ms
    xg = gm.accel[:n]
    unc = simulate(ms, xg, "uncontrolled")
    full = simulate(ms, xg, "pca_atmd", gains)
    w = building_weight(ms)
    got = per_floor_record_metrics({"uncontrolled": unc, "pca_atmd": res["response"]}, w, ms.names,
                               ms.system.atmds)["pca_atmd"]
    ref = per_floor_record_metrics({"uncontrolled": unc, "pca_atmd": full}, w, ms.names,
                               ms.system.atmds)["pca_atmd"]
    keep = "; ".join(f"{a['name']} {a['passive_fallback_samples']}" for a in others)
    rms = {a["name"]: a["rms_force_N"] / 1e3 for a in got["atmds"]}
    rms_full = {a["name"]: a["rms_force_N"] / 1e3 for a in ref["atmds"]}
    cell, facts = bag_status(bag)
    action = (f"{MULTI_VICTIM} passive TMD (u = 0) for the rest of the run ({passive * ms.dt:.1f} s); the "
              f"others kept controlling (samples without a command: {keep}); cost against every "
              f"controller (offline): roof RL1 {got['RL1_pct']:.1f} % vs {ref['RL1_pct']:.1f} %, worst-floor "
              f"RL1 {got['worst_floor']['RL1_pct']:.1f} % vs {ref['worst_floor']['RL1_pct']:.1f} %, "
              f"{MULTI_VICTIM} RMS force {rms[MULTI_VICTIM]:.2f} vs {rms_full[MULTI_VICTIM]:.2f} kN")
    row = FaultRow("atmd_controller_sigkill",
                   f"one ATMD's controller SIGKILL ({MULTI_VICTIM} of {ms.n_atmds}, {MULTI_CONFIG}, "
                   f"lock-step, {MULTI_KILL_S:g} s into a {MULTI_SECONDS:g} s run)",
                   detected, f"plant_node fallback_passive event ({MULTI_VICTIM} only)" if fb else "nothing",
                   action, passive,
                   None if facts.get("samples_in_bag") is None
                   else max(0, int(meta["samples"]) - int(facts["samples_in_bag"])), cell,
                   {"controller_killed": meta["controller_killed"], "samples": int(meta["samples"]),
                    "atmds": atmds, "gains": [{"name": nm, "Ga": g.Ga, "ga": g.ga}
                                              for nm, g in zip(ms.names, gains, strict=True)],
                    "killed": {"roof_RL1_pct": got["RL1_pct"], "roof_RL2_pct": got["RL2_pct"],
                               "worst_floor": got["worst_floor"], "rms_force_kN": rms},
                    "every_controller_offline": {"roof_RL1_pct": ref["RL1_pct"],
                                                 "roof_RL2_pct": ref["RL2_pct"],
                                                 "worst_floor": ref["worst_floor"], "rms_force_kN": rms_full},
                    "bag": facts})
    log("atmd_controller_sigkill: done")
    return row


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
        return True
    except OSError:
        return False


def child_main(spec_json: str) -> int:
    """The launcher process of the launcher rows: one ``run_one``."""
    from pcatmd_sim.experiment.single_run import run_one

    spec = json.loads(spec_json)
    try:
        run_one(spec)
    except KeyboardInterrupt as err:
        from pcatmd_sim.experiment.stop_signals import exit_code

        print(f"interrupted: {err}", file=sys.stderr, flush=True)
        return exit_code(err)
    return 0
