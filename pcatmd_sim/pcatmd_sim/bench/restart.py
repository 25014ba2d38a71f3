"""How fast a restarted controller takes control back, and what a killed recorder costs the loop
(``python -m pcatmd_sim.bench.restart``).

One real-time run of the PCA-ATMD node set as the fault table starts it (one process per node,
``ros2 run`` when installed, recorder on), long enough for every cycle:

* ``--restarts N`` times: SIGKILL the controller's group, wait ``--gap`` s, start a new controller
  (the same spec) and wait for the plant's ``control_resumed`` event. The figure is the time from
  the new controller's spawn to that event's arrival at a probe node in this process (what
  ``tests/ros/test_graph.py`` and the fault table measure), with a timeline from the node's own
  start-up trace (``PCATMD_STARTUP_TRACE=1``: imports done, ``rclpy.init``, node built, first match
  and first message of each subscription, wall clock).
* then ``--recorder-kills M`` times: SIGKILL the recorder, count the samples the plant played
  without a fresh command over the next ``--window`` s, and start a new recorder on a new bag.

Nothing is asserted: speed is measured (docs/nodes.md, docs/lifecycle.md quote the figures).
The machine's load average is printed with the figures.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

#: The start-up trace lines the nodes log with ``PCATMD_STARTUP_TRACE=1`` (nodes.spin.startup_trace).
#: Environment that changes what is measured, echoed with the figures.
ENV_SHOWN = ("FASTRTPS_DEFAULT_PROFILES_FILE", "RMW_IMPLEMENTATION")
TRACE_RE = re.compile(r"startup-trace (?P<what>.+?) wall=(?P<wall>[0-9.]+)")


def _loadavg() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "?"


def _trace(log: Path, since_wall: float) -> dict[str, float]:
    """Milestones (name -> wall time) the node logged after ``since_wall``."""
    out: dict[str, float] = {}
    if not log.is_file():
        return out
    for line in log.read_text(errors="replace").splitlines():
        m = TRACE_RE.search(line)
        if m and float(m["wall"]) >= since_wall:
            out.setdefault(m["what"], float(m["wall"]))
    return out


def run(restarts: int, gap_s: float, recorder_kills: int, window_s: float, mode: str,
        config: str | None, settle_s: float) -> dict[str, Any]:
    from pcatmd_control.config.specimen import default_config_path

    from pcatmd_sim.experiment.faults.harness import Observer, Settings, graph_run
    from pcatmd_sim.experiment.processes import node_process_age_s

    out = Path(tempfile.mkdtemp(prefix="pcatmd_restart_bench_"))
    s = Settings(str(config or default_config_path()), out, mode, None, None)
    seconds = 20.0 + restarts * (gap_s + 4.0 + settle_s) + recorder_kills * (window_s + 3.0)
    os.environ["PCATMD_STARTUP_TRACE"] = "1"
    run_ = graph_run(s, "bench", seconds)
    obs = Observer(run_.namespace)
    la = run_.launcher
    rows: list[dict[str, Any]] = []
    rec_rows: list[dict[str, Any]] = []
    try:
        run_.start()
        if not obs.spin_until(lambda: obs.last_k >= 400, 90):
            raise RuntimeError(f"run did not start (logs in {run_.run_dir})")
        log = la.run_dir / "phase_controller_node.log"
        for i in range(restarts):
            obs.spin_for(settle_s)
            t_kill = time.monotonic()
            la.kill("phase_controller_node")
            obs.spin_for(gap_s)
            wall0, t0 = time.time(), time.monotonic()
            proc = la.start(run_.specs["phase_controller_node"])
            age = None
            while age is None and time.monotonic() - t0 < 30:  # the node process, once it runs
                obs.spin_for(0.01)
                age = node_process_age_s(proc.pid, "phase_controller_node")
            start_wall = None if age is None else time.time() - age
            obs.spin_until(lambda t0=t0: obs.event_after(t0, "control_resumed") is not None, 30)
            resumed = obs.event_after(t0, "control_resumed")
            obs.spin_for(0.3)
            tr = {k: round(v - wall0, 3) for k, v in _trace(log, wall0).items()}
            node_start = None if start_wall is None else start_wall - wall0
            row = {"i": i, "gap_s": round(t0 - t_kill, 3),
                   "spawn_to_control_s": None if resumed is None else round(resumed - t0, 3),
                   "node_start_s": None if node_start is None else round(node_start, 3),
                   "node_start_to_control_s": None if resumed is None or node_start is None
                   else round(resumed - t0 - node_start, 3),
                   "trace_s": tr}
            rows.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
        for i in range(recorder_kills):
            obs.spin_for(settle_s)
            k0 = len(obs.stamps) - 1
            t_kill = time.monotonic()
            la.kill("bag_recorder_node")
            obs.spin_for(window_s)
            k1 = len(obs.stamps) - 1
            fb = [w - t_kill for w, e in obs.events if w >= t_kill and e.get("event") == "fallback_passive"]
            # samples the probe saw played in the window (200 Hz: window_s * 200 when none stalled)
            rec_rows.append({"i": i, "seen_in_window": k1 - k0, "fallbacks_after_s": fb})
            spec = run_.specs["bag_recorder_node"]
            params = dict(spec.params, output=str(out / f"bench_rec{i + 1}"))
            la.start(type(spec)(spec.package, spec.executable, params))
            obs.spin_for(3.0)
        la.kill("phase_controller_node")  # ends the run early: the plant stays passive to the end
        la.kill("bag_recorder_node")
        la.kill("filter_node")
        la.stop("plant_node")
    finally:
        obs.close()
        run_.close(True)
        shutil.rmtree(out, ignore_errors=True)
    times = [r["spawn_to_control_s"] for r in rows if r["spawn_to_control_s"] is not None]
    own = [r["node_start_to_control_s"] for r in rows if r["node_start_to_control_s"] is not None]
    summary = {"loadavg": _loadavg(), "restarts": len(rows), "resumed": len(times),
               "median_s": statistics.median(times) if times else None,
               "min_s": min(times) if times else None, "max_s": max(times) if times else None,
               "node_start_to_control_median_s": statistics.median(own) if own else None,
               # per recorder kill: the plant's fallbacks in the window (0 = the loop never went
               # 0.2 s without a fresh command) and the samples the probe saw played (200 Hz)
               "recorder_kill_fallbacks": [len(r["fallbacks_after_s"]) for r in rec_rows],
               "recorder_kill_samples_seen": [r["seen_in_window"] for r in rec_rows],
               "env": {k: os.environ[k] for k in ENV_SHOWN if k in os.environ}}
    return {"summary": summary, "restarts": rows, "recorder_kills": rec_rows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pcatmd_sim.bench.restart",
                                 description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--restarts", type=int, default=8)
    ap.add_argument("--gap", type=float, default=0.5, help="s from the kill to the restart (default 0.5)")
    ap.add_argument("--recorder-kills", type=int, default=0)
    ap.add_argument("--window", type=float, default=3.0, help="s counted after a recorder kill")
    ap.add_argument("--settle", type=float, default=1.5, help="s of control before each fault")
    ap.add_argument("--launch", choices=("installed", "modules"), default="installed")
    ap.add_argument("--config", default=None)
    a = ap.parse_args(argv)
    # NaN and inf went through (a traceback from the record length); --window 0 was refused as
    # "must be >= 0"; a bad or list-form --config gave a traceback (after 90 s for the latter).
    bad = [f"--{n} must be a whole number >= 0, got {v}" for n, v in
           (("restarts", a.restarts), ("recorder-kills", a.recorder_kills)) if v < 0]
    bad += [f"--{n} must be a finite number of seconds {'>' if strict else '>='} 0, got {v}"
            for n, v, strict in (("gap", a.gap, False), ("window", a.window, True),
                                 ("settle", a.settle, False))
            if not (math.isfinite(v) and (v > 0 if strict else v >= 0))]
    if bad:
        print(f"restart bench: error: {bad[0]}", file=sys.stderr)
        return 2
    from pcatmd_control.errors import PcatmdError

    from pcatmd_sim.experiment.faults import check_one_atmd_config

    try:
        config = check_one_atmd_config(a.config)
    except PcatmdError as err:
        print(f"restart bench: error: {err}", file=sys.stderr)
        return 2
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    res = run(a.restarts, a.gap, a.recorder_kills, a.window, a.launch, config, a.settle)
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
