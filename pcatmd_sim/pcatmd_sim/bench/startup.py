"""Node start-up to first match, CPU and memory, per node process (part of ``pcatmd benchmark ros``;
alone: ``python -m pcatmd_sim.bench.startup [--repeats N] [--nodes a,b] [--json]``).

For each node executable (plant, filter, phase controller, velocity predictor, recorder, and the
plant given a named record, which resamples it at start) and for the bare baseline relay
(:mod:`pcatmd_sim.bench.bare_chain`, run with ``python -I``: no pcatmd code, no pcatmd DDS
profile): start the process with the command and environment
:class:`~pcatmd_sim.experiment.launcher.Launcher` builds for ``pcatmd experiment`` in ``modules``
mode (``python -m <pkg>.nodes.<exe> --ros-args --params-file <specimen> --params-file <run
params> -r __ns:=<fresh>``: the installed executables run the same module, without the ``ros2
run`` wrapper's own start), so the probe follows whatever parameters and names the nodes take,
while this process holds a publisher on one of the node's input topics (a relative name in the
node's namespace). Figures, each min / median / max of the repeats beside the bare relay's:

* spawn -> first match: until that publisher is matched with the node's subscription (polled
  every 1 ms; rmw matching runs in the DDS threads, nothing needs spinning here);
* after the interpreter is up: the same minus the median spawn -> exit of ``python -c pass``;
* CPU until matched: user + system time of the process at the match (/proc/PID/stat), the
  steadier figure on a busy machine (wall time waits for the CPU, CPU time does not);
* import only: spawn -> exit of ``python -c "import <pkg>.nodes.<exe>"`` against the bare relay's
  imports, free of the DDS discovery time that makes first-match figures spread;
* peak RSS: VmHWM 0.3 s after the match.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pcatmd_sim.bench import stats
from pcatmd_sim.bench.procs import BenchError, bare_env, peak_rss_bytes, spawn, stop


@dataclass(frozen=True)
class StartupNode:
    """One process to probe: ``label`` names the figure (the executable, or a variant of it)."""

    label: str
    package: str
    executable: str
    topic: str  # an input it subscribes (relative name)
    msg_type: str  # "Imu" | "JointState"
    params: dict[str, Any] = field(default_factory=dict)  # RECORD_FILE / OUTPUT are filled in


#: As the launcher starts them; the plant waits for a subscriber that never comes, so it idles.
_PLANT_WAIT = {"wait_subscribers": ["nobody:1"], "startup_timeout_s": 60.0}
NODES = (
    StartupNode("plant_node", "pcatmd_sim", "plant_node", "atmd/force_command", "JointState",
                {"record_file": "RECORD_FILE", **_PLANT_WAIT}),
    StartupNode("filter_node", "pcatmd_control", "filter_node", "floor3/acceleration", "Imu"),
    StartupNode("phase_controller_node", "pcatmd_control", "phase_controller_node", "atmd/joint_states",
                "JointState"),
    StartupNode("velocity_predictor_node", "pcatmd_control", "velocity_predictor_node",
                "atmd/force_command", "JointState"),
    StartupNode("bag_recorder_node", "pcatmd_sim", "bag_recorder_node", "atmd/joint_states", "JointState",
                {"output": "OUTPUT"}),
    # As a hand-written script starts it: a named record, resampled to Δt at start.
    StartupNode("plant_node_named_record", "pcatmd_sim", "plant_node", "atmd/force_command", "JointState",
                {"record": "el_centro", "pga_gal": 65.0, **_PLANT_WAIT}),
)
BARE_SCRIPT = Path(__file__).with_name("bare_chain.py")
MATCH_TIMEOUT_S = 60.0  # a bound on a hang (a round started together waits for the cores)
#: What the bare relay imports (the baseline of the import-only figure).
BARE_IMPORTS = "import numpy, rclpy, rclpy.experimental; from sensor_msgs.msg import Imu, JointState"


def cpu_s(pid: int) -> float | None:
    """CPU time (user + system, s) process ``pid`` has used so far (/proc/PID/stat)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


#: One process a start-up probe starts: (command, input topic, message class, log file, environment).
ProbeItem = tuple[list[str], str, type, Path, dict[str, str]]


def _probe(items: list[ProbeItem], node: Any) -> list[dict[str, float]]:
    """Spawn the processes of ``items`` together (a list of one: the process alone) and give each
    its spawn -> first match (s), CPU until then (s), and peak RSS (bytes) at least 0.3 s after
    its match."""
    from pcatmd_control.nodes.qos import with_liveliness
    from rclpy.qos import QoSProfile

    # Offering the command writers' liveliness lease matches every reader (the plant's command
    # input asks for it; the other nodes' inputs ask for none).
    qos = with_liveliness(QoSProfile(depth=10))
    pubs = [node.create_publisher(t, topic, qos) for _, topic, t, _, _ in items]
    procs: list[Any] = []
    try:
        t0: list[float] = []
        for cmd, _, _, log, env in items:
            t0.append(time.monotonic())
            procs.append(spawn(cmd, log, env))
        match: list[float | None] = [None] * len(items)
        cpu: list[float | None] = [None] * len(items)
        while any(m is None for m in match):
            for i, (pub, proc) in enumerate(zip(pubs, procs, strict=True)):
                if match[i] is not None:
                    continue
                cmd, topic, _, log, _ = items[i]
                if pub.get_subscription_count() >= 1:
                    match[i], cpu[i] = time.monotonic() - t0[i], cpu_s(proc.pid)
                elif proc.poll() is not None:
                    tail = log.read_text(errors="replace").splitlines()[-3:]
                    raise BenchError(
                        f"start-up probe: {' '.join(cmd[:3])} exited with {proc.returncode}: "
                        + " | ".join(tail)
                    )
                elif time.monotonic() - t0[i] > MATCH_TIMEOUT_S:
                    raise BenchError(
                        f"start-up probe: {' '.join(cmd[:3])} not matched on {topic} "
                        f"within {MATCH_TIMEOUT_S:g} s"
                    )
            time.sleep(0.001)
        time.sleep(0.3)
        rss = [peak_rss_bytes(p.pid) or 0 for p in procs]
    finally:
        stop(procs)
        for pub in pubs:
            node.destroy_publisher(pub)
    return [{"match_s": float(m), "cpu_s": float("nan") if c is None else c, "rss": float(r)}
            for m, c, r in zip(match, cpu, rss, strict=True)]


def _run_to_exit(runs: list[tuple[str, Path, dict[str, str]]]) -> list[float]:
    """Spawn -> exit (s) of ``python -c CODE`` for each ``(CODE, log, env)`` of ``runs``, started
    together (a list of one: alone; ``pass``: the interpreter's own start)."""
    t0: list[float] = []
    procs: list[Any] = []
    took: list[float | None] = [None] * len(runs)
    try:
        for code, log, env in runs:
            t0.append(time.monotonic())
            procs.append(spawn([sys.executable, "-c", code], log, env))
        end = time.monotonic() + 60.0
        while any(t is None for t in took):
            for i, proc in enumerate(procs):
                if took[i] is None and proc.poll() is not None:
                    took[i] = time.monotonic() - t0[i]
                    if proc.returncode != 0:
                        code, log, _ = runs[i]
                        raise BenchError(f"start-up probe: python -c {code!r} failed: "
                                         f"{log.read_text(errors='replace')[-300:]}")
            if time.monotonic() > end:
                raise BenchError("start-up probe: python -c did not exit within 60 s")
            time.sleep(0.001)
    finally:
        stop(procs)
    return [float(t) for t in took]


def run_startup(config: Path, repeats: int, print_fn: Callable[..., None],
                nodes: tuple[StartupNode, ...] = NODES, src: str | None = None,
                together: bool = False) -> dict[str, Any]:
    """Start-up and memory figures of every node against the bare relay, ``repeats`` rounds
    (each round: the interpreter, the imports, the bare relay, then every node once, so load that
    drifts hits all of them). ``src``: a source tree to run the nodes from instead (A/B).
    ``together`` (``benchmark ros --quick``): a round's imports start at once, then its bare relay
    and nodes at once -- a smoke check's minutes, not one process's start-up: every figure and its
    baseline then share the round's contention for the cores."""
    import rclpy
    from sensor_msgs.msg import Imu, JointState

    from pcatmd_sim.experiment.launcher import Launcher, NodeSpec
    from pcatmd_sim.ground_motions import load_record

    tmp = Path(tempfile.mkdtemp(prefix="pcatmd_bench_startup_"))
    rec = tmp / "record.npy"
    # A real record (the plant refuses an all-zero one); only its first samples are played.
    np.save(rec, load_record("el_centro", pga_gal=65, dt=0.005).accel[:400])
    bare = bare_env()

    def launcher(ns: str) -> Launcher:
        la = Launcher(config, ns, "modules", tmp / ns.strip("/"))
        if src:
            la.env["PYTHONPATH"] = os.pathsep.join(
                str(Path(src) / p) for p in ("pcatmd_msgs_json", "pcatmd_control", "pcatmd_sim"))
        return la

    node_env = launcher("/pcatmd_bench_start").env
    types = {"Imu": Imu, "JointState": JointState}
    interp: list[float] = []
    bare_imp: list[float] = []
    bare_runs: list[dict[str, float]] = []
    imports: dict[str, list[float]] = {n.label: [] for n in nodes}
    runs_of: dict[str, list[dict[str, float]]] = {n.label: [] for n in nodes}
    context = rclpy.Context()
    rclpy.init(context=context)
    probe = rclpy.create_node("pcatmd_bench_probe", context=context)
    state = stats.machine_state()
    try:
        for r in range(max(stats.MIN_REPEATS, repeats)):
            # The round's runs to exit: the interpreter, the bare imports, every node module's.
            runs: list[tuple[str, Path, dict[str, str]]] = [("pass", tmp / "interp.log", bare),
                                                            (BARE_IMPORTS, tmp / "imp_bare.log", bare)]
            own = [n for n in nodes if n.label == n.executable]  # a variant imports the same module
            runs += [(f"import {n.package}.nodes.{n.executable}", tmp / f"imp_{n.label}.log", node_env)
                     for n in own]
            took = _in_groups(runs, _batches(len(runs), together), _run_to_exit)
            interp.append(took[0])
            bare_imp.append(took[1])
            for n, t in zip(own, took[2:], strict=True):
                imports[n.label].append(t)
            # The round's probes: the bare relay, then every node.
            ns = f"/pcatmd_bench_start_{uuid.uuid4().hex[:6]}"
            cmd = [sys.executable, "-I", str(BARE_SCRIPT), "relay", "--ns", ns]
            items: list[ProbeItem] = [(cmd, f"{ns}/floor3/acceleration", Imu, tmp / "bare.log", bare)]
            for n in nodes:
                ns = f"/pcatmd_bench_start_{uuid.uuid4().hex[:6]}"
                fill = {"RECORD_FILE": str(rec), "OUTPUT": str(tmp / f"bag_{r}_{uuid.uuid4().hex[:4]}")}
                params = {k: fill.get(v, v) if isinstance(v, str) else v for k, v in n.params.items()}
                la = launcher(ns)
                items.append((la.command(NodeSpec(n.package, n.executable, params)), f"{ns}/{n.topic}",
                              types[n.msg_type], tmp / f"{n.label}.log", la.env))
            kinds = ["bare_relay", *(n.executable for n in nodes)]
            got = _in_groups(items, _batches(len(items), together, kinds), lambda b: _probe(b, probe))
            bare_runs.append(got[0])
            for n, x in zip(nodes, got[1:], strict=True):
                runs_of[n.label].append(x)
    finally:
        probe.destroy_node()
        rclpy.try_shutdown(context=context)
        shutil.rmtree(tmp, ignore_errors=True)
    out: dict[str, Any] = {"machine_before": state, "interpreter_start": stats.summary(interp, "s"),
                           "started": "a round's processes together" if together else "one at a time",
                           "nodes": {}}
    med_interp = out["interpreter_start"]["median"]
    print_fn(f"  interpreter start (python -c pass): {stats.triple(out['interpreter_start'])}; "
             f"{stats.load_text(state)}")

    def col(rs: list[dict[str, float]], key: str, minus: float = 0.0) -> list[float]:
        return [r[key] - minus for r in rs]

    for n in nodes:
        rs, what = runs_of[n.label], n.label
        entry = {
            "spawn_to_first_match": stats.compare(
                col(rs, "match_s"), col(bare_runs, "match_s"), "s", False, f"{what} spawn -> first match",
                "bare rclpy relay"),
            "after_interpreter": stats.compare(
                col(rs, "match_s", med_interp), col(bare_runs, "match_s", med_interp), "s", False,
                f"{what} first match after the interpreter is up", "bare rclpy relay"),
            "cpu_until_matched": stats.compare(
                col(rs, "cpu_s"), col(bare_runs, "cpu_s"), "s", False, f"{what} CPU until matched",
                "bare rclpy relay"),
            "peak_rss": stats.compare(
                col(rs, "rss"), col(bare_runs, "rss"), "bytes", False, f"{what} peak RSS",
                "bare rclpy relay"),
        }
        if imports[n.label]:
            entry["import_only"] = stats.compare(
                imports[n.label], bare_imp, "s", False, f"{what} python -c 'import <node module>'",
                "python -c 'import rclpy, numpy, sensor_msgs'")
        out["nodes"][n.label] = entry
        for c in entry.values():
            print_fn("  " + stats.line(c))
    out["machine_after"] = stats.machine_state()
    return out


def _batches(n: int, together: bool, kinds: list[str] | None = None) -> list[list[int]]:
    """The groups (indices 0 .. n-1) a round's processes start in, in order: one at a time, or
    ``together`` as few groups as hold at most one process of each kind (``kinds``, one per
    process): two lock-step plants never share a domain (the second refuses: one /clock per
    domain)."""
    if not together:
        return [[i] for i in range(n)]
    groups: list[tuple[set[str], list[int]]] = []
    for i in range(n):
        kind = kinds[i] if kinds is not None else str(i)
        g = next((g for g in groups if kind not in g[0]), None)
        if g is None:
            g = (set(), [])
            groups.append(g)
        g[0].add(kind)
        g[1].append(i)
    return [g[1] for g in groups]


def _in_groups(items: list[Any], groups: list[list[int]], run: Callable[[list[Any]], list[Any]]) -> list[Any]:
    """``run`` on each group of ``items`` in turn; the results in the order of ``items``."""
    out: list[Any] = [None] * len(items)
    for g in groups:
        for i, r in zip(g, run([items[i] for i in g]), strict=True):
            out[i] = r
    return out


def main(argv: list[str] | None = None) -> int:
    from pcatmd_control.config.specimen import default_config_path

    ap = argparse.ArgumentParser(prog="python -m pcatmd_sim.bench.startup",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="rounds (>= 3)")
    ap.add_argument("--nodes", default="",
                    help="comma-separated subset of " + ", ".join(n.label for n in NODES))
    ap.add_argument("--src", default=None,
                    help="a source tree to run the nodes from (A/B against another tree)")
    ap.add_argument("--json", action="store_true",
                    help="print the figures as JSON at the end (the text goes to stderr then)")
    args = ap.parse_args(argv)
    want = [s for s in args.nodes.split(",") if s]
    unknown = sorted(set(want) - {n.label for n in NODES})
    if unknown:
        print(f"error: --nodes: unknown {', '.join(unknown)}", file=sys.stderr)
        return 2
    nodes = tuple(n for n in NODES if not want or n.label in want)

    def emit(*parts: object) -> None:
        print(*parts, file=sys.stderr if args.json else sys.stdout, flush=True)

    res = run_startup(default_config_path(), args.repeats, emit, nodes, args.src)
    if args.json:
        print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
