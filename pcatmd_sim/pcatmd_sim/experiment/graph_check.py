"""A run never joins another run: before it starts, the launcher looks at the
ROS graph, and a namespace that nodes already use is refused with one line naming them.

Discovery is not instant. Measured here (Fast DDS, loopback, a node already running): a new
participant saw it after 0.01-0.13 s in most of 27 tries, but after 1.2-2.9 s in 9 of them
(it then waits for the other side's periodic announcement, every 3 s by default). So the graph
is watched by one participant per process that lives as long as the process (:func:`watch`), and
a namespace is declared free only once that watch is :data:`DISCOVERY_S` old; later checks in the
same process (the second case of an experiment, the next run of a campaign) are immediate.

A watch that lives long also keeps a participant whose process was SIGKILLed until its lease
expires (about 20 s, measured). With Fast DDS an endpoint's GUID carries the low 16 bits of the
writer's PID (bytes 4-5 of the GUID prefix, checked against ``os.getpid()`` of running nodes):
nodes whose every endpoint belongs to a PID that no longer runs on this host are not counted,
nor are nodes the graph names without any endpoint (ghosts of finished processes). Endpoints of
other hosts (GUID bytes 2-3) always count: this host's process table says nothing about them.
"""

from __future__ import annotations

import atexit
import os
import time
from typing import Any

from pcatmd_sim.experiment.errors import ClockInUseError, NamespaceInUseError

#: How old the graph watch must be before a namespace counts as free (s); see the module docstring.
DISCOVERY_S = 3.5
#: After the first user is seen, how long at least to keep looking for the others (s), to name
#: them all (a young watch keeps looking until it is DISCOVERY_S old).
COLLECT_S = 0.3
_EPROSIMA = b"\x01\x0f"


class GraphWatch:
    """One hidden rclpy node on its own context, only queried (graph data needs no spinning)."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.signals import SignalHandlerOptions

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.name = f"_pcatmd_graph_watch_{os.getpid()}"
        self.node = rclpy.create_node(self.name, context=self.context, start_parameter_services=False,
                                      enable_rosout=False)
        self.started = time.monotonic()

    @property
    def age_s(self) -> float:
        return time.monotonic() - self.started

    def users(self, namespace: str) -> list[str]:
        """Fully qualified names of the nodes in ``namespace`` (or below it), stale ones left out."""
        ns = namespace.rstrip("/") or "/"

        def inside(node_ns: str) -> bool:
            return node_ns == ns or node_ns.startswith(ns.rstrip("/") + "/")

        # Hidden nodes (a leading '_', e.g. the `ros2` CLI's daemon) run no loop and use no
        # pcatmd topic: they do not make a namespace busy.
        found = {_fqn(n, s) for n, s in self.node.get_node_names_and_namespaces()
                 if inside(s) and n != self.name and not n.startswith("_")}
        if not found:
            return []
        # A node named in the graph without a single live endpoint of its own is a ghost: rmw
        # keeps a node list that a participant's last graph message brought in after the
        # participant itself was gone (seen: a plant node of a finished run listed for minutes;
        # ros2/ros2#514, ros2/ros2#1413). A live node's endpoints are discovered with it (a young
        # watch keeps looking: wait_users).
        return sorted(found & _nodes_with_live_endpoints(self.node, inside))

    def wait_users(self, namespace: str, discovery_s: float = DISCOVERY_S) -> list[str]:
        """Users of ``namespace``, looking until the watch is ``discovery_s`` old (at once if it is)."""
        while True:
            found = self.users(namespace)
            if found:
                # Name them all: the others of a node set may be discovered a little later.
                time.sleep(max(COLLECT_S, discovery_s - self.age_s))
                return self.users(namespace) or found
            if self.age_s >= discovery_s:
                return []
            time.sleep(0.05)

    def clock_publishers(self) -> list[str]:
        """Nodes that publish ``/clock``: of this host only while their process runs, of another
        host always (see :func:`stale_endpoint`)."""
        host = own_host(self.node)
        live = _live_pids16() if os.path.isdir("/proc") else None
        return sorted({_fqn(info.node_name, info.node_namespace)
                       for info in self.node.get_publishers_info_by_topic("/clock")
                       if not stale_endpoint(bytes(info.endpoint_gid), host, live)})

    def close(self) -> None:
        try:
            self.node.destroy_node()
        finally:
            self._rclpy.try_shutdown(context=self.context)


def _fqn(name: str, namespace: str) -> str:
    return f"{namespace.rstrip('/')}/{name}"


def own_host(node: Any) -> bytes | None:
    """The host part of ``node``'s Fast DDS GUIDs (prefix bytes 2-3), read from one of its own
    endpoints (every rclpy node publishes ``/parameter_events``); None on another rmw."""
    me = _fqn(node.get_name(), node.get_namespace())
    for topic in ("/parameter_events", "/clock", "/rosout"):
        for info in node.get_publishers_info_by_topic(topic):
            gid = bytes(info.endpoint_gid)
            if _fqn(info.node_name, info.node_namespace) == me and gid[:2] == _EPROSIMA:
                return gid[2:4]
    return None


def stale_endpoint(gid: bytes, host: bytes | None, live: set[int] | None) -> bool:
    """True for the endpoint of a process of this host that no longer runs: a Fast DDS GUID
    (vendor bytes 0-1) of this ``host`` (bytes 2-3) whose PID's low 16 bits (bytes 4-5) are not
    in ``live``. An endpoint of another host, of another DDS vendor, or seen where this host or
    its processes are unknown (``host`` or ``live`` None) is never stale: only this host's
    process table can say a process is gone."""
    if live is None or host is None or len(gid) < 6 or gid[:2] != _EPROSIMA or gid[2:4] != host:
        return False
    return int.from_bytes(gid[4:6], "little") not in live


def _nodes_with_live_endpoints(node: Any, inside: Any) -> set[str]:
    """Names of the nodes in the namespaces ``inside`` accepts that have at least one endpoint
    that is not :func:`stale_endpoint`."""
    host = own_host(node)
    live = _live_pids16() if os.path.isdir("/proc") else None
    out: set[str] = set()
    for topic, _types in node.get_topic_names_and_types():
        for info in (*node.get_publishers_info_by_topic(topic), *node.get_subscriptions_info_by_topic(topic)):
            if inside(info.node_namespace) and not stale_endpoint(bytes(info.endpoint_gid), host, live):
                out.add(_fqn(info.node_name, info.node_namespace))
    return out


def _live_pids16() -> set[int]:
    """Low 16 bits of the PIDs of this host's live processes (zombies are dead)."""
    out = set()
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat", "rb") as fh:
                    state = fh.read().rsplit(b")", 1)[1].split()[0]
            except (OSError, IndexError):
                continue
            if state not in (b"Z", b"X"):
                out.add(int(d) & 0xFFFF)
    return out


def other_clock_publishers(node: Any) -> list[str]:
    """Nodes other than ``node`` that publish ``/clock``, as ``node`` (a lock-step plant, which
    publishes it too) sees the graph. A stale endpoint of this host (:func:`stale_endpoint`: a
    killed plant's) is left out; one of another host always counts. An endpoint whose node is not
    yet discovered (rmw names it ``_NODE_NAME_UNKNOWN_``) waits for a later look, which names the
    node the refusal is about."""
    me = _fqn(node.get_name(), node.get_namespace())
    host = own_host(node)
    live = _live_pids16() if os.path.isdir("/proc") else None
    return sorted({_fqn(info.node_name, info.node_namespace)
                   for info in node.get_publishers_info_by_topic("/clock")
                   if _fqn(info.node_name, info.node_namespace) != me
                   and info.node_name != "_NODE_NAME_UNKNOWN_"
                   and not stale_endpoint(bytes(info.endpoint_gid), host, live)})


_WATCH: GraphWatch | None = None


def watch() -> GraphWatch:
    """This process's graph watch, created on first use (call early: discovery takes a while)."""
    global _WATCH
    if _WATCH is None:
        _WATCH = GraphWatch()
        atexit.register(close_watch)
    return _WATCH


def close_watch() -> None:
    global _WATCH
    if _WATCH is not None:
        w, _WATCH = _WATCH, None
        w.close()


#: Namespaces this process found free and has run in. The runs of one experiment follow each
#: other in one namespace; the previous run's nodes were stopped by their groups before the next
#: starts, but other participants can still list them for a while (discovery lag), which is not
#: another run.
_CLAIMED: set[str] = set()


def ensure_namespace_free(namespace: str, discovery_s: float = DISCOVERY_S,
                          clock: str | None = None) -> float:
    """Raise :class:`NamespaceInUseError` if nodes use ``namespace`` and, for a ``lockstep``
    ``clock``, :class:`ClockInUseError` if a node anywhere in the domain publishes ``/clock``;
    returns the seconds it took. A namespace this process already claimed is not looked at again
    (see ``_CLAIMED``). The race of two runs starting together on one host is closed before this,
    by :func:`.run_claim.claim_run`; this sees the runs of other hosts too."""
    t0 = time.monotonic()
    if namespace in _CLAIMED:
        return 0.0
    w = watch()
    users = w.wait_users(namespace, discovery_s)
    if users:
        raise NamespaceInUseError(namespace, users)
    if clock == "lockstep":
        clocks = w.clock_publishers()
        if clocks:
            from pcatmd_sim.experiment.run_claim import domain_id

            raise ClockInUseError(domain_id(), ", ".join(clocks))
    _CLAIMED.add(namespace)
    return time.monotonic() - t0
