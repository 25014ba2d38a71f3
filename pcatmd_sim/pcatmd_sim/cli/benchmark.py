"""``pcatmd benchmark [offline|ros|bags|hops|delay|all]`` -- speed figures (and ``delay``: what the
delay margin costs in RL2), printed (never asserted in tests).

Each part lives in its own module of :mod:`pcatmd_sim.bench` with ``run_benchmark(print_fn, quick,
repeats, ...) -> dict`` and measures every figure ``--repeats`` times (at least 3) beside a
baseline run in the same invocation; it prints ``figure (baseline, ratio)`` with min / median /
max, and the machine's load. ``--json`` prints one self-describing object at the end (the text
goes to stderr then).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
from pathlib import Path

from pcatmd_control.errors import PcatmdError

PARTS = {
    "offline": (
        "pcatmd_sim.bench.offline",
        "offline simulator vs a plain numpy loop, scipy.signal.lfilter (compiled) and dlsim",
    ),
    "ros": (
        "pcatmd_sim.bench.ros",
        "node graph vs a bare rclpy chain: lock-step, real time, start-up, memory",
    ),
    "bags": ("pcatmd_sim.bench.bags", "rosbag2 write / read / decode vs rosbags used directly"),
    "hops": (
        "pcatmd_sim.bench.hops",
        "one lock-step step traced hop by hop (per process and composed) beside UDP loopback",
    ),
    "delay": (
        "pcatmd_sim.bench.delay",
        "RL2 on the seven records: the delay-robust default vs the design without the delay margin",
    ),
    "design": ("pcatmd_sim.bench.design",
               "gain design against model size (n = 16 ... 150 states, 30-/60-storey, 10 ATMDs) vs one "
               "scipy Lyapunov solve; record-suite campaign on every core vs one"),
    "interlock": ("pcatmd_sim.bench.interlock",
                  "real time at 0, 2, 4 busy loops: deadline misses, interlock trips, peak stroke "
                  "vs the bare chain"),
}
LAUNCH_MODES = ("modules", "installed")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "benchmark", help="measure speed against same-run baselines (offline simulator, ROS graph, bag I/O)"
    )
    p.add_argument("part", nargs="?", default="all", choices=[*PARTS, "all"])
    p.add_argument("--json", action="store_true", help="print all figures as one JSON object at the end")
    p.add_argument(
        "--quick", action="store_true", help="short runs, same structure (smoke check; the figures are noisy)"
    )
    p.add_argument("--repeats", type=int, default=3, help="repeats of every figure (>= 3, default 3)")
    p.add_argument(
        "--launch",
        default="modules",
        choices=LAUNCH_MODES,
        help="ros: how node processes start (modules = python -m from this tree; installed = "
        "as `pcatmd experiment` does)",
    )
    p.add_argument(
        "--executor",
        default="events",
        choices=("events", "single"),
        help="ros: executor of every node process and of the bare chain (default events)",
    )
    p.add_argument(
        "--realtime-seconds",
        type=float,
        default=None,
        help="ros: length of each real-time run (default 60 s; --quick 1 s)",
    )
    p.add_argument("--out", type=Path, default=Path("out") / "benchmark",
                   help="design: directory of the log-log plot design_scaling.png (default out/benchmark)")
    p.set_defaults(func=run)


def _check(args: argparse.Namespace) -> None:
    if not 3 <= args.repeats <= 1000:  # a huge count is a run that never ends
        raise PcatmdError(f"--repeats: 3..1000 (every figure is min / median / max), got {args.repeats}")
    rs = args.realtime_seconds
    if rs is not None and not (math.isfinite(rs) and 0.5 <= rs <= 3600):
        raise PcatmdError(f"--realtime-seconds: must be in 0.5..3600 s, got {rs}")


def run(args: argparse.Namespace) -> int:
    _check(args)
    from pcatmd_sim.bench import stats

    names = list(PARTS) if args.part == "all" else [args.part]
    results: dict[str, object] = {
        "about": (
            "pcatmd benchmark: every figure is min / median / max of `repeats` runs beside a baseline "
            "measured in the same invocation; ratio = figure median / baseline median, with "
            "higher_is_better saying which way is good; machine_before/after give the load "
            "(os.getloadavg) while it ran"
        ),
        "command": " ".join(["pcatmd", "benchmark", *sys.argv[2:]])
        if sys.argv[1:2] == ["benchmark"]
        else None,
        "machine": stats.machine_state(),
    }
    emit = _printer(args.json)
    for name in names:
        module_name, title = PARTS[name]
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as err:
            raise PcatmdError(f"benchmark {name}: not available in this build ({err.name})") from None
        emit(f"== {name}: {title}")
        kwargs: dict[str, object] = {"quick": args.quick, "repeats": args.repeats}
        if name in ("ros", "interlock"):
            kwargs.update(mode=args.launch, executor=args.executor, realtime_s=args.realtime_seconds)
        if name == "design":
            kwargs.update(out=args.out)
        results[name] = module.run_benchmark(print_fn=emit, **kwargs)
    if args.json:
        print(json.dumps(results, indent=2, default=_json_default))
    return 0


def _json_default(x: object) -> object:
    try:
        return float(x)  # numpy scalars
    except (TypeError, ValueError):
        return str(x)


def _printer(to_stderr: bool):
    def emit(*parts: object) -> None:
        print(*parts, file=sys.stderr if to_stderr else sys.stdout, flush=True)

    return emit
