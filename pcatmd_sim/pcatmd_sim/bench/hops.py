"""Where a lock-step step's time goes (``pcatmd benchmark hops``): one step of the force-mode loop
plant -> filter_node -> phase_controller_node -> plant, timed at every callback and publish of
every node, per process and composed, beside the same machine's bare costs.

Tracing: every node process (and, composed, this one) gets a wrapper around
``rclpy.publisher.Publisher.publish`` and around every subscription callback created through
``rclpy.node.Node.create_subscription``; each records ``(time.monotonic_ns(), event, topic)``.
CLOCK_MONOTONIC is one clock for every process of the machine, so the events of four processes
line up. Per process the wrapper is installed by a ``sitecustomize`` module put first on the node
processes' ``PYTHONPATH`` (the node code itself is not changed), enabled by ``PCATMD_HOP_TRACE``
(the directory each process writes its trace to at exit).

A step k (k past the warm-up) is cut into, in order:

* ``plant publish``: the plant's ``publish`` of the floor acceleration (the rmw write; the bytes are
  built before, by the plant's own CDR templates);
* ``hop plant -> filter``: from that publish's return to the filter's callback starting: the DDS
  transport on loopback, Fast DDS's receive thread, its hand-over to the executor and the
  executor's wake-up (one Python thread switch under the GIL) -- nothing of ours runs there
  (negative when the filter, on the other CPU, started before the plant's publish call returned);
* ``filter callback`` up to its publish, ``filter publish``, the filter's callback after it;
* ``hop filter -> controller``, ``controller callback`` (its pairing of the two inputs and the
  gain, Eq. 14), ``controller publish``;
* ``hop controller -> plant``, then ``plant callback`` to the next sample's publish (the model's
  step, the truth topics).

Beside them, platform references measured in the same invocation: a UDP ping-pong on loopback
between two plain Python processes (the kernel's and the hypervisor's cost of a wake-up by a
packet, no DDS, no rclpy), and ``rclpy.serialization.serialize_message`` of the loop's message
types (what a node that publishes message objects pays per message; ours publish bytes).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from pcatmd_sim.bench import stats

TRACE_ENV = "PCATMD_HOP_TRACE"
#: The sitecustomize the node processes load (it imports :func:`install` when TRACE_ENV is set).
SITECUSTOMIZE = """\
import os
if os.environ.get("PCATMD_HOP_TRACE"):
    try:
        from pcatmd_sim.bench.hops import install
        install(os.environ["PCATMD_HOP_TRACE"])
    except Exception as err:  # a trace must never stop a node
        import sys
        print(f"hop trace not installed: {err}", file=sys.stderr)
"""
STEPS = 400
WARMUP = 50

_events: list[tuple[int, str, str]] = []
_originals: dict[str, Any] = {}


def install(trace_dir: str | None) -> None:
    """Wrap rclpy's publish and every subscription callback created from now on; write the events
    to ``<trace_dir>/<pid>.json`` at exit (None: keep them in this process, :func:`uninstall`)."""
    import atexit

    import rclpy.node
    import rclpy.publisher

    _originals.setdefault("publish", rclpy.publisher.Publisher.publish)
    _originals.setdefault("create_subscription", rclpy.node.Node.create_subscription)

    now = time.monotonic_ns
    ev = _events
    pub_orig = rclpy.publisher.Publisher.publish

    def publish(self, msg):  # type: ignore[no-untyped-def]
        topic = self.topic_name
        ev.append((now(), "pub_begin", topic))
        try:
            return pub_orig(self, msg)
        finally:
            ev.append((now(), "pub_end", topic))

    rclpy.publisher.Publisher.publish = publish  # type: ignore[method-assign]
    sub_orig = rclpy.node.Node.create_subscription

    def create_subscription(self, msg_type, topic, callback, *args, **kwargs):  # type: ignore[no-untyped-def]
        name = self.resolve_topic_name(topic) if hasattr(self, "resolve_topic_name") else topic

        def traced(msg, _cb=callback, _name=name):  # type: ignore[no-untyped-def]
            ev.append((now(), "cb_begin", _name))
            try:
                return _cb(msg)
            finally:
                ev.append((now(), "cb_end", _name))

        return sub_orig(self, msg_type, topic, traced, *args, **kwargs)

    rclpy.node.Node.create_subscription = create_subscription  # type: ignore[method-assign]

    def dump() -> None:
        Path(trace_dir).mkdir(parents=True, exist_ok=True)  # type: ignore[arg-type]
        (Path(trace_dir) / f"{os.getpid()}.json").write_text(json.dumps(ev))  # type: ignore[arg-type]

    if trace_dir is not None:
        atexit.register(dump)


def uninstall() -> None:
    """rclpy's own publish and create_subscription again (this process's trace ends)."""
    import rclpy.node
    import rclpy.publisher

    if "publish" in _originals:
        rclpy.publisher.Publisher.publish = _originals.pop("publish")  # type: ignore[method-assign]
        rclpy.node.Node.create_subscription = _originals.pop("create_subscription")  # type: ignore[method-assign]


def _load(trace_dir: Path) -> list[tuple[int, str, str]]:
    out: list[tuple[int, str, str]] = []
    for f in trace_dir.glob("*.json"):
        out += [tuple(e) for e in json.loads(f.read_text())]  # type: ignore[misc]
    return sorted(out)


def breakdown(events: list[tuple[int, str, str]], ns: str, floor: int = 3,
              warmup: int = WARMUP) -> dict[str, Any]:
    """Per-step segments (s) from a lock-step run's events: ``{segment: {median, p99}}`` and the
    step's total. A step starts at the plant's ``pub_begin`` on the floor acceleration; the events
    after it, in time order, are matched to the loop's hops (the lock-step loop has one sample in
    flight, so order is enough)."""
    acc, filt = f"{ns}/floor{floor}/acceleration", f"{ns}/floor{floor}/acceleration/filtered"
    cmd = f"{ns}/atmd/force_command"
    starts = [i for i, e in enumerate(events) if e[1] == "pub_begin" and e[2] == acc]
    segs: dict[str, list[float]] = {}

    def first(i0: int, i1: int, kind: str, topic: str) -> int | None:
        for j in range(i0, i1):
            if events[j][1] == kind and events[j][2] == topic:
                return j
        return None

    # (key, event, topic, key whose event the search starts at): a receiver's callback is looked
    # for from its sender's publish *begin* -- on two CPUs it can start before the sender's
    # publish call has returned (the hop is then negative; the segments still add up to the step).
    order = [("p_pub_end", "pub_end", acc, "a"), ("f_cb", "cb_begin", acc, "a"),
             ("f_pub", "pub_begin", filt, "f_cb"), ("f_pub_end", "pub_end", filt, "f_pub"),
             ("c_cb", "cb_begin", filt, "f_pub"), ("c_pub", "pub_begin", cmd, "c_cb"),
             ("c_pub_end", "pub_end", cmd, "c_pub"), ("p_cb", "cb_begin", cmd, "c_pub")]
    for a, b in zip(starts[warmup:], starts[warmup + 1:], strict=False):
        idx = {"a": a}
        for key, kind, topic, after in order:
            j = first(idx[after], b, kind, topic)
            if j is None:
                break
            idx[key] = j
        if len(idx) != len(order) + 1:
            continue
        t = {k: events[j][0] * 1e-9 for k, j in idx.items()}
        t0, t_next = events[a][0] * 1e-9, events[b][0] * 1e-9
        for name, x, y in (("plant publish", t0, t["p_pub_end"]),
                           ("hop plant -> filter", t["p_pub_end"], t["f_cb"]),
                           ("filter callback to its publish", t["f_cb"], t["f_pub"]),
                           ("filter publish", t["f_pub"], t["f_pub_end"]),
                           ("hop filter -> controller", t["f_pub_end"], t["c_cb"]),
                           ("controller callback to its publish", t["c_cb"], t["c_pub"]),
                           ("controller publish", t["c_pub"], t["c_pub_end"]),
                           ("hop controller -> plant", t["c_pub_end"], t["p_cb"]),
                           ("plant callback to the next sample", t["p_cb"], t_next),
                           ("round trip (publish -> command)", t0, t["p_cb"]),
                           ("step", t0, t_next)):
            segs.setdefault(name, []).append(y - x)
    # The mean too: each step has its slow hop in a different place, so the medians of the segments
    # add up to much less than the round trip's median; the means add up to the round trip's mean.
    return {k: {"median_s": float(np.median(v)), "mean_s": float(np.mean(v)),
                "p99_s": float(np.percentile(v, 99)), "n": len(v)} for k, v in segs.items()}


def _traced_run(shape: str, tmp: Path) -> dict[str, Any]:
    """One lock-step pca_atmd run of ``shape`` (``process`` | ``composed``), no recorder, traced."""
    from pcatmd_control.config.specimen import default_config_path

    from pcatmd_sim.experiment.launcher import run_graph
    from pcatmd_sim.experiment.single_run import run_one

    ns = f"/pcatmd_hops_{uuid.uuid4().hex[:8]}"
    trace = tmp / ns.strip("/")
    xg = 1e-3 * np.sin(np.arange(STEPS) * 0.05)
    if shape == "process":
        site = tmp / "site"
        site.mkdir(exist_ok=True)
        (site / "sitecustomize.py").write_text(SITECUSTOMIZE)
        old = {k: os.environ.get(k) for k in ("PYTHONPATH", TRACE_ENV)}
        os.environ["PYTHONPATH"] = os.pathsep.join([str(site), *filter(None, [old["PYTHONPATH"]])])
        os.environ[TRACE_ENV] = str(trace)
        try:
            r = run_graph(params_file=default_config_path(), ground_accel=xg, case="pca_atmd",
                          clock="lockstep", bag=None, namespace=ns, mode="modules", run_dir=tmp / "run")
        finally:
            for k, v in old.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        events = _load(trace)
    else:
        from types import SimpleNamespace

        _events.clear()
        install(None)
        gm = SimpleNamespace(name="hops", accel=xg, pga_gal=0.1, substitute_for=None, provenance=None)
        try:
            r = run_one({"ground_motion": gm, "case": "pca_atmd", "clock": "lockstep", "bag": None,
                         "launch": "composed", "namespace": ns, "run_dir": str(tmp / "run_c")})
        finally:
            uninstall()
        events = sorted(_events)
    out = breakdown(events, ns)
    out["steps_per_s"] = float(r["meta"]["steps_per_s"])
    return out


def udp_ping_pong(n: int = 2000) -> dict[str, Any]:
    """Round trip (s) of a 64-byte UDP datagram on loopback between this process and a plain Python
    echo process: the platform's cost of two wake-ups by a packet (kernel, scheduler, hypervisor)."""
    echo = ("import socket,sys\ns=socket.socket(socket.AF_INET,socket.SOCK_DGRAM)\ns.bind(('127.0.0.1',0))\n"
            "print(s.getsockname()[1],flush=True)\n"
            "while True:\n d,a=s.recvfrom(2048)\n if d==b'q': break\n s.sendto(d,a)\n")
    p = subprocess.Popen([sys.executable, "-I", "-c", echo], stdout=subprocess.PIPE, text=True)
    try:
        port = int(p.stdout.readline())  # type: ignore[union-attr]
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.settimeout(2.0)
        rtt = np.empty(n)
        msg = b"x" * 64
        for i in range(n):
            t0 = time.perf_counter()
            s.sendto(msg, ("127.0.0.1", port))
            s.recvfrom(2048)
            rtt[i] = time.perf_counter() - t0
        s.sendto(b"q", ("127.0.0.1", port))
        s.close()
    finally:
        try:
            p.wait(timeout=2)
        except subprocess.TimeoutExpired:
            p.kill()
    rtt = rtt[100:]
    return {"median_s": float(np.median(rtt)), "p99_s": float(np.percentile(rtt, 99)), "n": int(rtt.size)}


def serialization_cost(n: int = 2000) -> dict[str, Any]:
    """``serialize_message`` time (s) of an Imu and a 1-joint JointState, as rclpy does it inside
    ``publish`` for a node that publishes message objects."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu, JointState

    j = JointState(name=["atmd3"], position=[0.0], velocity=[0.0], effort=[0.0])
    out = {}
    for label, msg in (("Imu", Imu()), ("JointState", j)):
        t = np.empty(n)
        for i in range(n):
            t0 = time.perf_counter()
            serialize_message(msg)
            t[i] = time.perf_counter() - t0
        out[label] = {"median_s": float(np.median(t)), "p99_s": float(np.percentile(t, 99))}
    return out


def run_benchmark(print_fn: Callable[..., None] = print, quick: bool = False, repeats: int = 3,
                  **_: Any) -> dict[str, Any]:
    """Trace both shapes and measure the platform references; print one table per shape."""
    tmp = Path(tempfile.mkdtemp(prefix="pcatmd_hops_"))
    out: dict[str, Any] = {"machine_before": stats.machine_state(), "steps": STEPS, "warmup": WARMUP}
    print_fn(f"one lock-step step, traced ({STEPS} steps, the first {WARMUP} left out); "
             f"{stats.load_text(out['machine_before'])}")
    out["udp_loopback_round_trip"] = udp_ping_pong(500 if quick else 2000)
    out["serialize_message"] = serialization_cost(500 if quick else 2000)
    for shape in ("process", "composed"):
        out[shape] = _traced_run(shape, tmp)
    for shape in ("process", "composed"):
        r = out[shape]
        print_fn(f"  {'one process per node' if shape == 'process' else 'composed (one process)'}: "
                 f"{r['steps_per_s']:.0f} steps/s")
        for name, v in r.items():
            if isinstance(v, dict):
                print_fn(f"    {name:<38} median {v['median_s'] * 1e3:7.3f}   "
                         f"mean {v['mean_s'] * 1e3:7.3f}   p99 {v['p99_s'] * 1e3:7.3f} ms")
    u = out["udp_loopback_round_trip"]
    print_fn(f"  platform: UDP loopback round trip between two plain Python processes: median "
             f"{u['median_s'] * 1e3:.3f} ms, p99 {u['p99_s'] * 1e3:.3f} ms")
    for label, v in out["serialize_message"].items():
        print_fn(f"  rclpy serialize_message({label}): median {v['median_s'] * 1e6:.1f} µs")
    out["machine_after"] = stats.machine_state()
    print_fn(f"machine after: {stats.load_text(out['machine_after'])}")
    import shutil

    shutil.rmtree(tmp, ignore_errors=True)
    return out

