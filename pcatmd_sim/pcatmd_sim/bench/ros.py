"""ROS graph benchmark (``pcatmd benchmark ros``): the project's node graph against a bare rclpy chain
of the same shape, measured in the same invocation, every figure min / median / max of repeats.

Project side: the force-mode PCA-ATMD loop plant -> filter -> controller -> plant, started as
``pcatmd experiment`` starts it -- :func:`~pcatmd_sim.experiment.launcher.run_graph` (one process
per node, the recorder writing an mcap bag) or
:func:`~pcatmd_sim.experiment.single_run.run_one` with ``launch: composed`` (nodes in this
process on one EventsExecutor, the recorder its own process); the per-node processes start as
``python -m <pkg>.nodes.<exe>`` (launch mode ``modules``: the same node code as the installed
executables, without the ``ros2 run`` wrapper, which forwards no signal), El Centro at 65 gal (repeated to
length), noise seed 0, the specimen's gains. Baseline side: :mod:`pcatmd_sim.bench.bare_chain`,
plain rclpy processes with the same hops, message types, QoS and executor, and a plain rosbags
sink where the project has its recorder. Runs alternate project / baseline, so load that drifts
during the benchmark hits both.

Figures (ratio = project median / baseline median):

* lock-step throughput (steps/s; 200 steps/s = real time) per shape: process per node and composed,
  each with and without the recorder, and process per ATMD (the filter and controller in one
  process, ``--launch per-atmd``; the bare relay and pair in one process) with it;
* real time at 200 Hz (process per node, process per ATMD, composed; recorder on): sample -> command latency
  p50 / p99 and deadline misses (an answer not there at the next tick, or later than one period);
* start-up of every node process to its first matched subscription, the CPU it used until then,
  and its peak RSS (:mod:`pcatmd_sim.bench.startup`); peak RSS of every node process during the
  lock-step runs.

Targets, judged on this run's ratios: process-per-node lock-step >= 1.0 of the bare
chain; real-time deadline misses no more than the bare chain's (totals over the repeats); composed
lock-step >= 1.3 x its reference figure, 0.91 of the bare process-per-node chain
(:data:`COMPOSED_BEFORE_RATIO`): here composed without recorder over the bare process-per-node
chain without recorder, >= 1.3 x 0.91.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
from pcatmd_control.config.specimen import default_config_path, load_specimen

from pcatmd_sim.bench import stats
from pcatmd_sim.bench.procs import BenchError, RssSampler, spawn, stop

BARE_SCRIPT = Path(__file__).with_name("bare_chain.py")
NODE_EXES = ("plant_node", "filter_node", "phase_controller_node", "bag_recorder_node")
BARE_ROLES = ("source", "relay", "pair", "sink", "composed")
#: (key, shape, recorder) of the lock-step comparisons; the first is the experiment's shape.
#: Shapes: ``process`` one process per node; ``atmd`` the filter and controller in one process
#: (``--launch per-atmd``; bare: relay and pair in one process), the plant its own; ``composed``
#: every node in one process.
LOCKSTEP_SHAPES = (
    ("process_per_node", "process", True),
    ("process_per_node_no_recorder", "process", False),
    ("process_per_atmd", "atmd", True),
    ("composed", "composed", True),
    ("composed_no_recorder", "composed", False),
)
REALTIME_SHAPES = (("process_per_node", "process", True), ("process_per_atmd", "atmd", True),
                   ("composed", "composed", True))
#: The composed graph's speed as a ratio of a bare per-process rclpy chain (no recorder) in the
#: same run: its reference 0.91 and the target 1.3 times that.
COMPOSED_BEFORE_RATIO = 0.91
COMPOSED_GAIN_TARGET = 1.3


def _record(steps: int, dt: float) -> np.ndarray:
    from pcatmd_sim.ground_motions import load_record

    xg = load_record("el_centro", pga_gal=65, dt=dt).accel
    return np.resize(xg, steps)  # repeat the record if the run is longer than it


def _label(cmd: list[str]) -> str | None:
    """Which node a process of a run is (None: the ``ros2 run`` wrapper, or not ours)."""
    if len(cmd) > 2 and cmd[1].endswith("/ros2") and cmd[2] == "run":
        return None
    for c in cmd[:4]:
        name = c.rsplit("/", 1)[-1].rsplit(".", 1)[-1]
        if name in NODE_EXES:
            return name
    if any(c.endswith("bare_chain.py") for c in cmd):
        i = next(i for i, c in enumerate(cmd) if c.endswith("bare_chain.py"))
        return f"bare_{cmd[i + 1]}" if i + 1 < len(cmd) and cmd[i + 1] in BARE_ROLES else None
    return None


# --- one run of each side ----------------------------------------------------------------------
def _sampler(shape: str, ns: str) -> Any:
    """The RSS sampler of a run, process per node only. Composed, the project's nodes spin in
    this very process, where the sampler's /proc scan (a Python loop every 50 ms) would compete
    with their executor for the GIL, while the bare composed chain runs in a process of its own;
    the composed shape reports no per-node RSS, so neither side samples there (a possible bias
    is removed; an A/B of the deadline misses with and without the sampler shows none beyond the
    noise)."""
    return RssSampler(ns, _label) if shape == "process" else contextlib.nullcontext()


def _project(
    shape: str, recorder: bool, clock: str, xg: np.ndarray, tmp: Path, mode: str, executor: str,
    segments: int = 1, dt: float = 0.005,
) -> list[dict[str, Any]]:
    from pcatmd_sim.experiment.launcher import run_graph
    from pcatmd_sim.experiment.single_run import run_one

    ns = f"/pcatmd_bench_{uuid.uuid4().hex[:8]}"
    run_dir = tmp / ns.strip("/")
    bag = run_dir / "bag" if recorder else None
    with _sampler(shape, ns) as rss:
        if shape in ("process", "atmd"):
            r = run_graph(
                params_file=default_config_path(),
                ground_accel=xg,
                case="pca_atmd",
                clock=clock,
                noise_seed=0,
                bag=bag,
                namespace=ns,
                mode=mode,
                run_dir=run_dir,
                executor=executor,
                node_sets=shape == "atmd",
            )
        else:
            gm = SimpleNamespace(
                name="el_centro", accel=xg, pga_gal=65.0, substitute_for=None, provenance=None
            )
            r = run_one(
                {
                    "ground_motion": gm,
                    "case": "pca_atmd",
                    "clock": clock,
                    "noise_seed": 0,
                    "bag": str(bag) if bag else None,
                    "launch": "composed",
                    "namespace": ns,
                    "run_dir": str(run_dir),
                }
            )
    meta, lat = r["meta"], np.asarray(r["latency_s"])
    if recorder and (bag is None or not any(bag.glob("*.mcap"))):
        raise BenchError(f"benchmark ros: the recorder wrote no bag in {bag}")
    shutil.rmtree(run_dir, ignore_errors=True)
    resends, peaks = int(meta.get("retransmissions", 0)), rss.by_label() if rss else {}
    if segments > 1:
        parts = split_segments(lat, r["sent_wall_s"], segments, dt, clock, resends, peaks)
        # The whole run's per-sample round trips (s): --quick's pre-flight calibration reads its
        # verdict from the lock-step runs instead of starting each graph once more.
        parts[0]["run_latency_s"] = lat
        return parts
    return [_figures(float(meta["steps_per_s"]), lat, int(meta.get("deadline_misses", 0)), resends, peaks)]


def split_segments(latency_s: Any, sent_wall_s: Any, segments: int, dt: float, clock: str,
                   resends: int = 0, rss: dict[str, int] | None = None) -> list[dict[str, Any]]:
    """One run's per-sample figures cut into ``segments`` consecutive equal parts, one figure set
    each (the ``--quick`` repeats: one graph start per shape and side instead of one per repeat;
    the graph's start-up is in none of them, as in the full runs' figures). ``latency_s``: sample
    -> command (s, NaN = never answered); ``sent_wall_s``: each sample's first publish
    (monotonic, s). Lock-step steps/s of a part: its samples over the wall time from its first
    sample's publish to the next part's (the last part: to its last answer). Real-time deadline
    misses of a part: samples answered later than one period Δt = ``dt`` (s), or never."""
    lat = np.asarray(latency_s, dtype=float)
    if lat.ndim == 2:  # several ATMDs: the step waits for the slowest
        lat = np.where(np.isnan(lat).any(axis=1), np.nan, lat.max(axis=1, initial=-np.inf))
    wall = np.asarray(sent_wall_s, dtype=float)
    n = lat.size
    edges = np.linspace(0, n, segments + 1).round().astype(int)
    out = []
    for i, (a, b) in enumerate(itertools.pairwise(edges)):
        seg = lat[a:b]
        end = wall[b] if b < n else wall[b - 1] + lat[b - 1]
        span = end - wall[a]
        sps = float((b - a) / span) if math.isfinite(span) and span > 0 else math.nan
        misses = int(np.count_nonzero(~np.isfinite(seg) | (seg > dt))) if clock == "realtime" else 0
        out.append(_figures(sps, seg, misses, resends if i == 0 else 0, rss or {}))
    return out


def project_qos_depths(clock: str) -> tuple[int, int]:
    """(publisher depth, loop-subscription depth) the project's nodes use in ``clock`` mode, read
    from their own QoS helpers, so the bare chain keeps the same QoS when the nodes change it."""
    from pcatmd_control.nodes import qos

    writer_qos = getattr(qos, "writer_qos", None)  # per clock mode (lock-step deep), where present
    pub = writer_qos(clock).depth if writer_qos else qos.data_qos().depth
    loop_qos = getattr(qos, "loop_qos", None)  # per clock mode, where the nodes have it
    return pub, (loop_qos(clock).depth if loop_qos else pub)


def bare_chain_run(shape: str, recorder: bool, clock: str, steps: int, tmp: Path, executor: str,
          segments: int = 1, dt: float = 0.005) -> list[dict[str, Any]]:
    ns = f"/pcatmd_bare_{uuid.uuid4().hex[:8]}"
    run_dir = tmp / ns.strip("/")
    run_dir.mkdir(parents=True)
    base = [sys.executable, "-I", str(BARE_SCRIPT)]
    pub_depth, sub_depth = project_qos_depths(clock)
    common = ["--ns", ns, "--executor", executor]
    common += ["--pub-depth", str(pub_depth), "--sub-depth", str(sub_depth)]
    result = run_dir / "result.json"
    procs: list[subprocess.Popen] = []
    code: int | None = None
    timeout = 60.0 + 3.0 * steps * 0.005
    with _sampler(shape, ns) as rss:
        try:
            if recorder:
                procs.append(
                    spawn([*base, "sink", *common, "--bag", str(run_dir / "bag")], run_dir / "sink.log")
                )
            roles = {"process": ["relay", "pair"], "atmd": ["relay_pair"]}.get(shape, [])
            for role in roles:
                procs.append(spawn([*base, role, *common], run_dir / f"{role}.log"))
            src_role = "source" if shape == "process" else "composed"
            src = spawn(
                [
                    *base,
                    src_role,
                    *common,
                    "--steps",
                    str(steps),
                    "--clock",
                    clock,
                    "--result",
                    str(result),
                    "--timeout",
                    str(timeout),
                    *(["--sink"] if recorder else []),
                ],
                run_dir / "source.log",
            )
            procs.append(src)
            with contextlib.suppress(subprocess.TimeoutExpired):
                code = src.wait(timeout=timeout + 10)
            if recorder:
                time.sleep(1.0)  # the bare sink takes the last messages (it has no run_finished)
        finally:
            stop(procs)
    if code != 0 or not result.is_file():
        log = (run_dir / "source.log").read_text(errors="replace").splitlines()[-5:]
        raise BenchError(f"benchmark ros: bare chain source exited with {code}: {' | '.join(log)}")
    r = json.loads(result.read_text())
    shutil.rmtree(run_dir, ignore_errors=True)
    peaks = rss.by_label() if rss else {}
    if segments > 1:
        return split_segments(np.array(r["latency_s"], dtype=float), np.array(r["sent_wall_s"], dtype=float),
                              segments, dt, clock, r["handshake_resends"], peaks)
    lat = np.array([r["latency_p50_s"], r["latency_p99_s"]])
    out = _figures(r["steps_per_s"], None, r["deadline_misses"], r["handshake_resends"], peaks)
    out.update(
        latency_p50_s=lat[0],
        latency_p99_s=lat[1],
        latency_max_s=r["latency_max_s"],
        unanswered=r["unanswered_samples"],
    )
    return [out]


def _figures(
    sps: float, lat: np.ndarray | None, misses: int, resends: int, rss: dict[str, int]
) -> dict[str, Any]:
    out: dict[str, Any] = {
        "steps_per_s": sps,
        "deadline_misses": misses,
        "handshake_resends": resends,
        "peak_rss_bytes": rss,
    }
    if lat is not None:
        ok = lat[np.isfinite(lat)]
        nan = float("nan")
        out.update(
            latency_p50_s=float(np.percentile(ok, 50)) if ok.size else nan,
            latency_p99_s=float(np.percentile(ok, 99)) if ok.size else nan,
            latency_max_s=float(ok.max()) if ok.size else nan,
            unanswered=int(lat.size - ok.size),
        )
    return out


# --- the benchmark -----------------------------------------------------------------------------
def run_benchmark(
    print_fn: Callable[..., None] = print,
    quick: bool = False,
    repeats: int = 3,
    mode: str = "modules",
    executor: str = "events",
    realtime_s: float | None = None,
) -> dict[str, Any]:
    """Measure and print; returns every figure (JSON-ready). ``mode``: how the per-node processes
    start (``modules`` = ``python -m`` from this tree, the default: the same node code, and signals reach
    the node directly; ``installed`` = as ``pcatmd experiment``, through ``ros2 run`` when the ROS 2
    CLI is on PATH)."""
    spec = load_specimen(default_config_path())
    dt = spec.dt
    repeats = max(stats.MIN_REPEATS, repeats)
    steps = 200 if quick else 12000
    seconds = realtime_s or (1.0 if quick else 60.0)
    rt_steps = round(seconds / dt)
    tmp = Path(tempfile.mkdtemp(prefix="pcatmd_bench_ros_"))
    state = stats.machine_state()
    out: dict[str, Any] = {
        "about": (
            "project figures beside a bare rclpy chain of the same hops, QoS and executor, measured "
            "in the same invocation; ratio = project median / baseline median"
        ),
        "machine_before": state,
        "repeats": repeats,
        "quick": quick,
        # --quick: every figure's repeats are consecutive parts of one run per shape and side
        # (split_segments), so the graphs start once each; without it, one run per repeat.
        "repeats_are": "consecutive parts of one run" if quick else "separate runs",
        "launch_mode": mode,
        "executor": executor,
        "dt_s": dt,
        "lockstep_steps": steps,
        "realtime_seconds": seconds,
        "qos_depths_pub_sub": {c: project_qos_depths(c) for c in ("lockstep", "realtime")},
    }
    print_fn(
        f"ros graph benchmark, {repeats} repeats per figure, alternating project / bare chain; "
        f"{stats.load_text(state)}"
    )
    took: dict[str, float] = {}
    out["section_wall_s"] = took  # where a --quick run's minutes go, on this machine at this load
    try:
        t0 = time.monotonic()
        ctx = _Sections(dt, tmp, mode, executor, repeats, print_fn, quick)
        lockstep_runs = _lockstep(out, steps, ctx)
        took["lockstep"] = time.monotonic() - t0
        t0 = time.monotonic()
        _realtime(out, rt_steps, ctx, lockstep_runs if quick else None)
        took["realtime_and_preflight"] = time.monotonic() - t0
        from pcatmd_sim.bench.startup import run_startup

        t0 = time.monotonic()
        print_fn("start-up to first matched subscription, and peak RSS, per node process:")
        out["startup"] = run_startup(default_config_path(), repeats, print_fn, together=quick)
        took["startup"] = time.monotonic() - t0
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    out["machine_after"] = stats.machine_state()
    out["targets"] = _targets(out, print_fn)
    spent = ", ".join(f"{k.replace('_', ' ')} {v:.0f} s" for k, v in took.items())
    print_fn(f"wall time per section: {spent}; machine after: {stats.load_text(out['machine_after'])}")
    return out


@dataclass(frozen=True)
class _Sections:
    """What the lock-step and real-time sections of one invocation share: the sample period
    ``dt`` (s), the scratch directory, how the project's node processes start (``mode``), the
    executor, the repeats per figure, where lines go, and ``segmented`` (``--quick``: one run of
    ``repeats`` × ``n`` samples per shape and side, its figures cut into ``repeats`` consecutive
    parts, :func:`split_segments`)."""

    dt: float
    tmp: Path
    mode: str
    executor: str
    repeats: int
    print_fn: Callable[..., None]
    segmented: bool = False

    def alternating(self, shapes: tuple[tuple[str, str, bool], ...], clock: str, n: int
                    ) -> dict[str, dict[str, list[dict]]]:
        """``repeats`` rounds of every shape, project then bare chain each time (load that drifts
        during the benchmark hits both sides): ``{key: {"project": [...], "bare": [...]}}``."""
        rounds, parts = (1, self.repeats) if self.segmented else (self.repeats, 1)
        dt, tmp, executor = self.dt, self.tmp, self.executor
        xg = _record(n * parts, dt)
        runs: dict[str, dict[str, list[dict]]] = {k: {"project": [], "bare": []} for k, *_ in shapes}
        for _ in range(rounds):
            for key, shape, rec in shapes:
                runs[key]["project"] += _project(shape, rec, clock, xg, tmp, self.mode, executor, parts, dt)
                runs[key]["bare"] += bare_chain_run(shape, rec, clock, n * parts, tmp, executor, parts, dt)
        return runs

    def section(self, shapes: tuple[tuple[str, str, bool], ...], clock: str, n: int, title: str,
                entry: Callable[[str, str, bool, list[dict], list[dict]], dict[str, Any]]
                ) -> tuple[dict[str, Any], dict[str, dict[str, list[dict]]]]:
        """Run every shape (:meth:`alternating`), print ``title``, then ``entry(key, shape,
        recorder, project_runs, bare_runs)`` of each shape: the section's figures by key, and the
        runs."""
        runs = self.alternating(shapes, clock, n)
        self.print_fn(title)
        section = {key: entry(key, shape, rec, runs[key]["project"], runs[key]["bare"])
                   for key, shape, rec in shapes}
        return section, runs


def _compare(p: list[dict], b: list[dict], key: str, unit: str, higher: bool, what: str) -> dict[str, Any]:
    """Figure ``key`` of the project runs beside the same figure of the bare-chain runs."""
    return stats.compare([r[key] for r in p], [r[key] for r in b], unit, higher, what, "bare chain")


def _lockstep(out: dict, steps: int, ctx: _Sections) -> dict[str, dict[str, list[dict]]]:
    """The lock-step section (``out["lockstep"]``); returns its runs (:meth:`_Sections.alternating`)."""
    dt = ctx.dt

    def entry(key: str, shape: str, rec: bool, p: list[dict], b: list[dict]) -> dict[str, Any]:
        c = _compare(p, b, "steps_per_s", "steps/s", True, f"  {key.replace('_', ' ')}")
        e: dict[str, Any] = {
            "shape": shape,
            "recorder": rec,
            "throughput": c,
            "x_realtime_median": c["figure"]["median"] * dt,
            "handshake_resends": {
                "project": [r["handshake_resends"] for r in p],
                "bare": [r["handshake_resends"] for r in b],
            },
        }
        ctx.print_fn(stats.line(c) + f" = {c['figure']['median'] * dt:.1f}x real time")
        if shape == "process":
            e["peak_rss"] = _rss(p, b, ctx.print_fn)
        return e

    out["lockstep"], runs = ctx.section(LOCKSTEP_SHAPES, "lockstep", steps,
                                        f"lock-step, {steps} steps (200 steps/s = real time):", entry)
    return runs


def _rss(project: list[dict], bare: list[dict], print_fn: Callable[..., None]) -> dict[str, Any]:
    """Peak RSS of every node process during the runs, against the bare relay's."""
    base = [r["peak_rss_bytes"].get("bare_relay", 0) for r in bare]
    out = {}
    for exe in NODE_EXES:
        vals = [r["peak_rss_bytes"][exe] for r in project if exe in r["peak_rss_bytes"]]
        if vals and any(base):
            out[exe] = stats.compare(vals, base, "bytes", False, f"    peak RSS {exe}", "bare relay")
            print_fn(stats.line(out[exe]))
    return out


def _realtime(out: dict, n: int, ctx: _Sections,
              lockstep_runs: dict[str, dict[str, list[dict]]] | None = None) -> None:
    """The real-time section and the pre-flight calibration; ``lockstep_runs`` (--quick): the
    lock-step section's runs, whose round trips give the pre-flight verdicts."""

    def entry(key: str, shape: str, _rec: bool, p: list[dict], b: list[dict]) -> dict[str, Any]:
        what = key.replace("_", " ")
        e = {
            "shape": shape,
            "samples_per_run": n,
            "latency_p50": _compare(p, b, "latency_p50_s", "s", False, f"  {what}: sample -> command p50"),
            "latency_p99": _compare(p, b, "latency_p99_s", "s", False, f"  {what}: sample -> command p99"),
            "deadline_misses": stats.compare_counts(
                [r["deadline_misses"] for r in p],
                [r["deadline_misses"] for r in b],
                n,
                f"  {what}: deadline misses per run",
                "bare chain",
            ),
            "unanswered_samples": {
                "project": [r["unanswered"] for r in p],
                "bare": [r["unanswered"] for r in b],
            },
        }
        for k in ("latency_p50", "latency_p99", "deadline_misses"):
            ctx.print_fn(stats.line(e[k]))
        return e

    section, _ = ctx.section(REALTIME_SHAPES, "realtime", n,
                             f"real time 200 Hz, {n * ctx.dt:g} s = {n} samples per run, recorder on:", entry)
    out["realtime"] = section
    out["preflight_calibration"] = _preflight_calibration(section, ctx.dt, ctx.mode, ctx.print_fn,
                                                          lockstep_runs)


#: --quick: the lock-step run whose round trips stand for each real-time shape's pre-flight (the
#: pre-flight runs the graph without a recorder; process per ATMD has only the run with one).
PREFLIGHT_FROM_LOCKSTEP = {"process_per_node": "process_per_node_no_recorder",
                           "process_per_atmd": "process_per_atmd", "composed": "composed_no_recorder"}


def _preflight_calibration(section: dict[str, Any], dt: float, mode: str, print_fn: Callable[..., None],
                           lockstep_runs: dict[str, dict[str, list[dict]]] | None = None) -> dict[str, Any]:
    """The real-time pre-flight (:mod:`pcatmd_sim.experiment.preflight`) of each real-time shape,
    beside the deadline misses that shape's real-time runs just had: whether its verdict (p99 of
    the lock-step round trip against 60 % of Δt) foretold them on this machine. With
    ``lockstep_runs`` (--quick) the verdict is :func:`~pcatmd_sim.experiment.preflight.decide` on
    the round trips of that shape's lock-step run (:data:`PREFLIGHT_FROM_LOCKSTEP`), the same
    figure the pre-flight measures, without a graph start of its own; else a pre-flight run."""
    from pcatmd_sim.experiment.preflight import decide, measure, node_processes, round_trips, unanswered

    cal: dict[str, Any] = {}
    for key, shape, _rec in REALTIME_SHAPES:
        launch = {"composed": "composed", "atmd": "per-atmd"}.get(shape, mode)
        if lockstep_runs is not None:
            src = lockstep_runs[PREFLIGHT_FROM_LOCKSTEP[key]]["project"][0]
            lat = src["run_latency_s"]
            p50, p99, n = round_trips(lat)
            v = decide(p50, p99, dt, samples=n, launch=launch,
                       processes=node_processes(launch, 1, "force", recorder=False),
                       steps_per_s=float(src["steps_per_s"]), loadavg_1min=os.getloadavg()[0],
                       unanswered=unanswered(lat))
        else:
            v = measure({"config": str(default_config_path()), "launch": launch, "actuator": "force"}, dt, 1)
        misses = section[key]["deadline_misses"]
        runs, per_run = len(misses["figure"]["values"]), misses["samples_per_run"]
        cal[key] = {"preflight": v.as_dict(), "realtime_misses_total": misses["figure_total"],
                    "realtime_samples_total": runs * per_run}
        print_fn(f"  pre-flight of {key.replace('_', ' ')}: p99 {v.p99_s * 1e3:.2f} ms = "
                 f"{100 * v.p99_s / dt:.0f} % of Δt -> {'passes' if v.ok else 'refuses'}; its real-time runs "
                 f"missed {misses['figure_total']} of {runs * per_run} deadlines")
    return cal


def _targets(out: dict, print_fn: Callable[..., None]) -> dict[str, Any]:
    lock = out["lockstep"]["process_per_node"]["throughput"]
    rt = out["realtime"]["process_per_node"]["deadline_misses"]
    rt_c = out["realtime"]["composed"]["deadline_misses"]
    t = {
        "lockstep_process_per_node_ratio_ge_1": {"ratio": lock["ratio"], "met": bool(lock["ratio"] >= 1.0)},
        "realtime_process_per_node_misses_le_bare": {
            "project_total": rt["figure_total"],
            "bare_total": rt["baseline_total"],
            "met": rt["figure_total"] <= rt["baseline_total"],
        },
        "realtime_composed_misses_le_bare": {
            "project_total": rt_c["figure_total"],
            "bare_total": rt_c["baseline_total"],
            "met": rt_c["figure_total"] <= rt_c["baseline_total"],
        },
    }
    comp = out["lockstep"]["composed_no_recorder"]["throughput"]["figure"]["median"]
    bare_proc = out["lockstep"]["process_per_node_no_recorder"]["throughput"]["baseline"]["median"]
    comp_ratio = comp / bare_proc if bare_proc > 0 else float("nan")
    need = COMPOSED_GAIN_TARGET * COMPOSED_BEFORE_RATIO
    t["lockstep_composed_ge_1_3_x_before"] = {
        "ratio_to_bare_process_chain": comp_ratio,
        "before_ratio": COMPOSED_BEFORE_RATIO,
        "required_ratio": need,
        "met": bool(comp_ratio >= need),
    }
    ok = {True: "met", False: "NOT met"}
    print_fn(
        "targets: process-per-node lock-step >= 1.0 x bare chain: "
        f"{ok[t['lockstep_process_per_node_ratio_ge_1']['met']]} "
        f"(ratio {lock['ratio']:.2f}); real-time misses <= bare chain's: process per node "
        f"{ok[t['realtime_process_per_node_misses_le_bare']['met']]} ({rt['figure_total']} vs "
        f"{rt['baseline_total']}), composed {ok[t['realtime_composed_misses_le_bare']['met']]} "
        f"({rt_c['figure_total']} vs {rt_c['baseline_total']}); composed lock-step >= "
        f"{COMPOSED_GAIN_TARGET:g} x its {COMPOSED_BEFORE_RATIO:g} of the bare process chain before: "
        f"{ok[t['lockstep_composed_ge_1_3_x_before']['met']]} (ratio {comp_ratio:.2f}, needs {need:.2f})"
    )
    return t
