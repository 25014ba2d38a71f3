"""All pcatmd nodes of one run composed in one process on one executor (fast lock-step batches).

The same node classes as the one-process-per-node deployment, with the same parameters (the
specimen params file, flattened, plus each node's run parameters, given as
``parameter_overrides``); only the hosting differs. rclpy's ``EventsExecutor`` is used by default:
REFERENCE §5 measured it at about 10× real time for a 4-hop lock-step chain in one process,
against 1.8× for the ``SingleThreadedExecutor`` in one process.

Run it as ``python -m pcatmd_sim.experiment.composed --params-file config/paper_specimen.yaml --record-file
X.npy --result-file R.npz [--case pca_atmd] [--actuator force]``, or call :func:`run_composed`.
"""

from __future__ import annotations

import argparse
import gc
import math
import sys
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy
from pcatmd_control.config.specimen import read_parameter_file
from pcatmd_control.errors import PcatmdError
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.parameter import Parameter

from pcatmd_sim.experiment.stop_signals import Interrupted, StopSignals

EXECUTORS = ("events", "single")


def _overrides(flat: dict[str, Any]) -> list[Parameter]:
    out = []
    for name, value in flat.items():
        if isinstance(value, list | tuple):
            numeric = all(isinstance(v, int | float) for v in value)
            value = [float(v) for v in value] if numeric else list(value)
        out.append(Parameter(name, value=value))
    return out


def run_composed(params_file: str | Path, plant_params: dict[str, Any],
                 controller_params: dict[str, Any] | None = None, namespace: str | None = None,
                 executor: str = "events", timeout_s: float = 600.0,
                 extra_nodes: bool = True, stop: StopSignals | None = None,
                 linger_until: Callable[[], bool] | None = None, linger_s: float = 0.0,
                 atmds: list[tuple[str, tuple[float, float] | None]] | None = None,
                 relay_params: dict[str, Any] | None = None,
                 kill_controller: tuple[str, int] | None = None) -> dict[str, Any]:
    """Build the nodes ``plant_params['case']``/``['actuator']`` need in this process, spin until the
    plant has finished (or ``timeout_s`` of wall time), and return the plant's health dict.

    ``linger_until``: after the plant has finished, keep every node (and so its DDS writers, which
    hold the samples a slow reader has not acknowledged yet) alive and spinning until this returns
    True -- the recorder process has closed its bag -- or ``linger_s`` (s) have passed. Destroying
    the writers at once lost the end of the run in a loaded recorder (41 of 400 samples).

    ``atmds``: a list-form config's ATMDs, (name, (Ga, ga) or None = the config's) each: one node
    set per ATMD in the child namespace ``atmd_<name>`` (``controller_params`` then holds only
    what every controller shares, e.g. ``force_limit_n``). ``relay_params``: given to every filter,
    controller and predictor (e.g. ``min_subscribers``: answer the first sample once the output
    has the next node and a recorder of another process as readers, as the per-process launch).

    ``kill_controller``: (ATMD name, n) -- that ATMD's phase controller node is taken out of the
    executor once it has sent n commands (it never answers again, as after a SIGKILL of its
    process; destroyed at the end with the others, so the recorder still gets what it sent); the
    plant then runs that ATMD as the passive TMD (its command timeout) while the other node sets
    go on. The returned dict then has ``controller_killed`` (atmd, after_samples,
    commands_seen: what it had sent when stopped).

    ``stop``: the caller's :class:`StopSignals`; without one, this call installs its own for the
    run (flag-only SIGINT/SIGTERM/SIGHUP handlers). Either way a signal ends the spin within 0.1 s,
    every node is destroyed and :class:`Interrupted` (a KeyboardInterrupt) is raised."""
    if stop is None:
        with StopSignals() as own:
            return run_composed(params_file, plant_params, controller_params, namespace, executor,
                                timeout_s, extra_nodes, own, linger_until, linger_s, atmds, relay_params,
                                kill_controller)
    from pcatmd_control.nodes.filter_node import FilterNode
    from pcatmd_control.nodes.phase_controller_node import PhaseControllerNode
    from pcatmd_control.nodes.spin import use_fast_discovery
    from pcatmd_control.nodes.velocity_predictor_node import VelocityPredictorNode

    from pcatmd_sim.nodes.plant_node import PlantNode

    if executor not in EXECUTORS:
        raise PcatmdError(f"executor: expected one of {', '.join(EXECUTORS)}, got {executor!r}")
    namespace = namespace or f"/pcatmd_{uuid.uuid4().hex[:8]}"
    base = {k: v for k, v in read_parameter_file(params_file).items()}
    case = plant_params.get("case", "pca_atmd")
    clock = plant_params.get("clock", "lockstep")
    actuator = str(plant_params.get("actuator", "force")).replace("-", "_")
    # (class, run parameters, child namespace): one node set per ATMD, the plant last.
    classes: list[tuple[type, dict[str, Any], str]] = []
    sets: list[tuple[str, dict[str, Any]]] = [("", dict(controller_params or {}))]
    if atmds is not None:
        sets = []
        for name, pair in atmds:
            own = {"atmd": name}
            if pair is not None:
                own.update({"gains.Ga": float(pair[0]), "gains.ga": float(pair[1])})
            sets.append((f"atmd_{name}", {**(controller_params or {}), **own}))
    relay = {"clock": clock, **(relay_params or {})}
    if case == "pca_atmd" and extra_nodes:
        for sub, ctrl in sets:
            pick = {k: v for k, v in ctrl.items() if k == "atmd"}
            classes.append((FilterNode, {**relay, **pick}, sub))
            classes.append((PhaseControllerNode, {**relay, **ctrl}, sub))
            if actuator == "servo_velocity":
                classes.append((VelocityPredictorNode, {**relay, **pick}, sub))
    classes.append((PlantNode, dict(plant_params), ""))
    # The node processes' Fast DDS profile (heartbeats every 0.1 s, not 3 s): a slow reader -- the
    # recorder -- gets what it missed resent within 0.1 s, not in rounds 3 s apart. Read at the
    # process's first participant (the caller sets it earlier when it makes one first).
    use_fast_discovery()
    context = rclpy.Context()
    rclpy.init(context=context)
    nodes = []
    try:
        if executor == "events":
            from rclpy.experimental import EventsExecutor

            ex = EventsExecutor(context=context)
        else:
            ex = SingleThreadedExecutor(context=context)
        # Lock-step runs every node on sim time (docs/topics.md); in one process they take it from
        # the plant directly instead of each subscribing to /clock.
        base["use_sim_time"] = clock == "lockstep"
        for cls, params, sub in classes:
            overrides = _overrides({**base, **params})
            ns = namespace.rstrip("/") + "/" + sub if sub else namespace
            node = cls(context=context, namespace=ns, parameter_overrides=overrides)
            nodes.append(node)
            ex.add_node(node)
        plant = nodes[-1]
        victim, killed, killed_at = None, None, math.nan
        if kill_controller is not None:
            sub = f"atmd_{kill_controller[0]}"
            victim = next((node for (cls, _, s_), node in zip(classes, nodes, strict=True)
                           if cls is PhaseControllerNode and s_ == sub), None)
            if victim is None:
                raise PcatmdError(f"kill_controller: no phase controller in {sub} (a pca_atmd run of a "
                                  "config with several ATMDs)")
        if clock == "lockstep":
            for node in nodes[:-1]:
                node.share_clock_of(plant)
        # Everything built so far lives for the whole run: out of the collector's generations, so
        # a full collection never pauses the loop (the node processes do the same, nodes.spin).
        gc.collect()
        gc.freeze()
        deadline = time.monotonic() + timeout_s
        while context.ok() and not plant.finished and time.monotonic() < deadline and not stop.requested:
            ex.spin_once(timeout_sec=0.1)
            if victim is not None and victim.health["commands"] >= kill_controller[1]:
                # Checked after every callback: in lock-step the victim's next command needs the
                # plant's next sample first, so it goes after exactly n commands. Out of the
                # executor it never runs a callback again (dead, for the graph); the node itself is
                # destroyed with the others at the end, so that its writer still resends to a slow
                # recorder the commands it sent before -- destroyed now, it lost 910 of 1200 in a bag.
                killed = {"atmd": kill_controller[0], "after_samples": int(kill_controller[1]),
                          "commands_seen": int(victim.health["commands"])}
                killed_at = time.time()  # wall clock, as the plant's event times
                ex.remove_node(victim)
                victim = None
        stop.check("composed run")
        if not context.ok():
            raise Interrupted("composed run interrupted (context shut down)")
        if not plant.finished:
            raise PcatmdError(f"composed run: the plant did not finish within {timeout_s:g} s")
        if plant.exit_code:
            raise PcatmdError(f"composed run: the plant stopped: {plant.message}")
        if linger_until is not None:
            end = time.monotonic() + linger_s
            while context.ok() and not stop.requested and time.monotonic() < end and not linger_until():
                ex.spin_once(timeout_sec=0.05)
            stop.check("composed run")
        health = dict(plant.health)
        if kill_controller is not None:
            if killed is None:
                raise PcatmdError(f"kill_controller: {kill_controller[0]}'s controller sent "
                                  f"{0 if victim is None else victim.health['commands']} commands, not "
                                  f"{kill_controller[1]}, before the run ended")
            health["controller_killed"] = killed
            health["killed_at_unix_s"] = killed_at
        return health
    finally:
        gc.unfreeze()  # a caller running several cases in this process collects this run's garbage
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pcatmd_sim.experiment.composed",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--params-file", required=True)
    ap.add_argument("--record-file", required=True)
    ap.add_argument("--result-file", default="")
    ap.add_argument("--case", default="pca_atmd")
    ap.add_argument("--actuator", default="force")
    ap.add_argument("--clock", default="lockstep")
    ap.add_argument("--executor", default="events", choices=EXECUTORS)
    ap.add_argument("--namespace", default=None)
    args = ap.parse_args(argv)
    try:
        plant = {"case": args.case, "actuator": args.actuator, "clock": args.clock,
                 "record_file": args.record_file, "result_file": args.result_file}
        health = run_composed(args.params_file, plant, namespace=args.namespace, executor=args.executor)
    except KeyboardInterrupt as err:
        from pcatmd_sim.experiment.stop_signals import exit_code

        return exit_code(err)
    except ExternalShutdownException:
        return 130
    except PcatmdError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"{health['samples']} samples, {health.get('steps_per_s', 0):.0f} steps/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
