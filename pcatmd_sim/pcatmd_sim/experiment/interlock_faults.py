"""The interlock rows of the fault table (docs/lifecycle.md): what the interlocks
(:mod:`pcatmd_control.law.interlock`) and the plant's end stops and motor limit do when the computer
is late or the loop goes wrong. Each row is one short run of the node set with its recorder
(:func:`pcatmd_sim.experiment.single_run.run_one`), its fault present from sample 0, and what the
row says is read back from the run's bag (``pcatmd analyze``'s reader):

* ``cpu_overload`` -- real time with 2× as many busy loops as cores beside it;
* ``command_delay_1`` / ``command_delay_2`` -- lock-step, the plant applies every command 1 or 2
  samples late (``inject_command_delay_samples``): the delay a deadline miss adds;
* ``stroke_interlock`` -- lock-step, El Centro at 200 gal (3× the paper's): the stroke reaches the
  interlock's level;
* ``command_flood_nan`` -- real time, a third-party writer floods ``atmd/force_command`` with NaN
  and inf beside the controller.

"time to detect" is the time of the interlock's trip from the run's start (the fault is there
from the start); "samples without a command" the samples the plant ran without a fresh command
(the bag is checked against the limits, not per sample). Every row says whether the bag stayed
within the specimen's stroke and motor force limits.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

ROWS = ("cpu_overload", "command_delay_1", "command_delay_2", "stroke_interlock", "command_flood_nan")
SECONDS = 3.0


@contextlib.contextmanager
def busy_loops(n: int, seconds: float = 120.0) -> Iterator[list[subprocess.Popen]]:
    """``n`` busy loops (one Python process each, ended by ``timeout`` after ``seconds`` at most),
    stopped when the block ends: each in a process group of its own, killed whole (killing only
    ``timeout`` would leave its child spinning)."""
    procs = [subprocess.Popen(["timeout", str(int(seconds)), sys.executable, "-c", "while True: pass"],
                              start_new_session=True)
             for _ in range(n)]
    try:
        yield procs
    finally:
        for p in procs:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, signal.SIGKILL)
        for p in procs:
            p.wait(timeout=10)


FLOOD = r"""
import math, sys, uuid, rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from pcatmd_control.nodes.qos import command_qos
ns = sys.argv[1]
rclpy.init()
# Outside the run's namespace (a run refuses a namespace already in use); its publisher is made
# once the run's plant is there.
node = rclpy.create_node(f"nan_flood_{uuid.uuid4().hex[:6]}")
values = [math.nan, math.inf, -math.inf]
state = {"pub": None, "n": 0}
def tick():
    if state["pub"] is None:
        if ("plant_node", ns) not in node.get_node_names_and_namespaces():
            return
        state["pub"] = node.create_publisher(JointState, ns + "/atmd/force_command", command_qos("realtime"))
    m = JointState()
    m.header.stamp = node.get_clock().now().to_msg()
    m.name = ["atmd3"]
    m.effort = [values[state["n"] % 3]]
    state["pub"].publish(m)
    state["pub"].assert_liveliness()
    state["n"] += 1
node.create_timer(0.001, tick)
ex = SingleThreadedExecutor()
ex.add_node(node)
try:
    ex.spin()
except (KeyboardInterrupt, Exception):
    pass
"""

def bag_summary(bag: Path, limits: Any, trip_fraction: float = 0.9) -> dict[str, Any]:
    """What the bag of a pca_atmd run says: peaks, the interlock's trips, the failure lines, and
    the sample indices of the first stroke at the interlock level and of the trip."""
    from pcatmd_sim.bags.analysis import load_run, run_data_failures

    run = load_run(bag)
    r = run.response
    stroke = np.abs(np.asarray(r.stroke, dtype=float))
    motor = None
    if r.motor_force is not None:
        motor = np.abs(np.nan_to_num(np.asarray(r.motor_force, dtype=float)))
    force = np.abs(np.nan_to_num(np.asarray(r.force, dtype=float)))
    level = trip_fraction * float(limits.stroke_m)
    over = np.flatnonzero(np.any(stroke.reshape(stroke.shape[0], -1) >= level, axis=1))
    trips = [e for e in run.events if e.get("event") == "interlock_tripped"]
    trip_k = trip_t = None
    if trips:
        ns = (trips[0].get("details") or {}).get("stamp_ns")
        if isinstance(ns, int):
            # In real time a stamp is the plant's clock, not k·dt (sample 0 is re-sent until the
            # loop answers it): the trip's time is its stamp, its sample the first one stamped
            # at or after it.
            trip_t = (ns - run.t0_ns) * 1e-9
            trip_k = int(np.searchsorted(r.t, trip_t - 1e-9))
    done = next((e.get("details") or {} for e in run.events if e.get("event") == "run_finished"), {})
    return {
        "peak_stroke_m": float(stroke.max()),
        "peak_motor_force_N": None if motor is None else float(motor.max()),
        "peak_command_N": float(force.max()), "finite": bool(np.all(np.isfinite(r.stroke))),
        "within_limits": bool(stroke.max() <= limits.stroke_m * (1 + 1e-9)
                              and (motor is None or motor.max() <= limits.motor_force_n * (1 + 1e-9))
                              and force.max() <= limits.motor_force_n * (1 + 1e-9)),
        "trips": [{"reason": e.get("reason"), "kind": (e.get("details") or {}).get("kind")} for e in trips],
        "trip_k": trip_k, "trip_t_s": trip_t, "first_at_level_k": int(over[0]) if over.size else None,
        "failures": run_data_failures({"pca_atmd": run}, limits),
        "deadline_misses": done.get("deadline_misses"), "passive_fallback_samples": done.get(
            "passive_fallback_samples"), "nonfinite_commands": done.get("nonfinite_commands"),
        "end_stop_impacts": done.get("end_stop_impacts"), "samples": done.get("samples"),
    }


def _run(s: Any, name: str, clock: str, pga: float = 65.0, seconds: float = SECONDS,
         plant_params: dict | None = None, namespace: str | None = None) -> dict[str, Any]:
    from pcatmd_control.config.specimen import load_specimen

    from pcatmd_sim.experiment.single_run import run_one
    from pcatmd_sim.ground_motions import load_record
    from pcatmd_sim.plant.run_inputs import resolve_gains

    spec = load_specimen(s.config)
    (gains,), src = resolve_gains(spec, None)  # the default (designed) gains, what `experiment` runs
    gm = load_record("el_centro", pga_gal=pga, dt=spec.dt)
    res = run_one({"ground_motion": gm, "record": gm.name, "case": "pca_atmd", "gains": gains,
                   "gains_source": src, "noise_seed": 0, "clock": clock, "bag": str(s.out / name),
                   "duration_s": seconds, "config": s.config, "launch": s.mode, "ros2": s.ros2,
                   "namespace": namespace, "run_id": name, "plant_params": plant_params or {}})
    out = bag_summary(Path(res["bag"]), spec.limits)
    out["bag_path"] = str(res["bag"])
    out["meta"] = {k: res["meta"].get(k) for k in ("deadline_misses", "passive_fallback_samples",
                                                    "motor_saturated_samples", "end_stop_impacts")}
    return out


def _row(key: str, fault: str, b: dict[str, Any]):
    from pcatmd_sim.experiment.faults import FaultRow

    tripped = bool(b["trips"])
    action = (f"interlock tripped ({b['trips'][0]['kind']}): {b['trips'][0]['reason']}; run fails (exit 4)"
              if tripped else ("run fails (exit 4): " + "; ".join(b["failures"]) if b["failures"]
                               else "stayed within limits (exit 0)"))
    action += (f"; peak stroke {b['peak_stroke_m'] * 100:.2f} cm, peak u {b['peak_command_N']:.1f} N"
               + ("" if b["peak_motor_force_N"] is None else f", motor {b['peak_motor_force_N']:.1f} N"))
    lost = b.get("passive_fallback_samples")
    return FaultRow(key=key, fault=fault, detected_s=b["trip_t_s"],
                    detected_by="interlock (phase_controller_node)" if tripped else "—",
                    action=action, uncontrolled_samples=lost, missing_from_bag=None,
                    bag="within limits" if b["within_limits"] else "BEYOND the limits", details=b)


def interlock_rows(s: Any, want: set[str], log: Callable[[str], None]) -> list:
    """The rows of :data:`ROWS` in ``want``, measured under ``s.out``."""
    rows = []
    if "cpu_overload" in want:
        n = 2 * (os.cpu_count() or 1)
        log(f"interlock: real-time run beside {n} busy loops")
        with busy_loops(n):
            b = _run(s, "cpu_overload", "realtime")
        rows.append(_row("cpu_overload", f"CPU overload: {n} busy loops (2x cores), real time", b))
    for d in (1, 2):
        if f"command_delay_{d}" in want:
            log(f"interlock: lock-step run with {d} sample(s) of injected command delay")
            b = _run(s, f"command_delay_{d}", "lockstep", plant_params={"inject_command_delay_samples": d})
            rows.append(_row(f"command_delay_{d}", f"{d} extra sample(s) of command delay (injected)", b))
    if "stroke_interlock" in want:
        log("interlock: lock-step run at 200 gal (the stroke reaches the interlock)")
        b = _run(s, "stroke_interlock", "lockstep", pga=200.0)
        rows.append(_row("stroke_interlock", "stroke at the interlock (El Centro at 200 gal)", b))
    if "command_flood_nan" in want:
        import uuid

        ns = f"/pcatmd_flood_{uuid.uuid4().hex[:6]}"
        log("interlock: real-time run with a NaN/inf command flood")
        flood = subprocess.Popen([sys.executable, "-c", FLOOD, ns], stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
        try:
            b = _run(s, "command_flood_nan", "realtime", namespace=ns)
        finally:
            flood.kill()
            flood.wait(timeout=10)
        row = _row("command_flood_nan", "command flood of NaN/inf (a third-party writer, 1 kHz)", b)
        row.detected_by = "plant_node (non-finite commands never applied)"
        row.action = (f"{b['nonfinite_commands']} non-finite commands ignored, the ATMD passive for "
                      f"{b['passive_fallback_samples']} samples; " + row.action)
        rows.append(row)
    return rows
