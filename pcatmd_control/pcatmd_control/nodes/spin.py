"""How a node process runs: the Jazzy-safe main (:func:`spin_node`, :func:`spin_nodes`), its
executors, signals, the discovery profile, and the start-up trace.

A node process builds its nodes, spins them on one executor until SIGINT/SIGTERM or every node
says it is finished, keeps its writers until every reader has what was published, and always
destroys the nodes and shuts rclpy down. Bad input is one line on stderr and exit code 2.
"""

from __future__ import annotations

import gc
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, MutableMapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from pcatmd_control.errors import PcatmdError
from pcatmd_control.nodes import parameters as prm
from pcatmd_control.nodes.parent_watch import watch_parent

if TYPE_CHECKING:
    from pcatmd_control.nodes.base import PcatmdNode

#: A node that ends by itself (the plant at the record's end, ``exit_on_run_end``) then stays at
#: most this long (s) more, until every reader has acknowledged what it published: its writer's
#: history is what a slow reader (a recorder on a loaded machine) is resent from, and it goes with
#: the process. A reader that never answers (a SIGKILLed one, until its lease ends) costs this.
ACK_WAIT_S = 10.0


#: ``PCATMD_STARTUP_TRACE=1``: every node process writes its start-up milestones to stderr (its
#: log), for ``python -m pcatmd_sim.bench.restart``. Off: no cost at all.
STARTUP_TRACE = os.environ.get("PCATMD_STARTUP_TRACE") == "1"


def startup_trace(what: str, wall: float | None = None) -> None:
    """One start-up milestone, ``startup-trace <what> wall=<s>`` on stderr (if tracing); ``wall``
    defaults to now (``time.time()``)."""
    if STARTUP_TRACE:
        print(f"startup-trace {what} wall={time.time() if wall is None else wall:.6f}", file=sys.stderr,
              flush=True)


#: Executors a node process can spin on (parameter ``executor``). ``events`` is rclpy's C++
#: EventsExecutor: per message it skips the wait-set rebuild the Python SingleThreadedExecutor
#: does, which is most of a hop's cost in a lock-step chain (docs/nodes.md has the figures).
EXECUTORS = prm.EXECUTORS
DEFAULT_EXECUTOR = "events"


def make_executor(kind: str, context: Any = None) -> Any:
    """An executor of ``kind`` (``events`` | ``single``) on ``context`` (None = the default)."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    if kind == "single":
        return SingleThreadedExecutor(context=context)
    raise PcatmdError(f"executor: expected one of {', '.join(EXECUTORS)}, got {kind!r}")


class StopOnSignal:
    """SIGINT/SIGTERM handlers that only set a flag, installed instead of rclpy's own.

    rclpy's handler shuts the context down from inside the signal; the EventsExecutor does not
    watch for that, and REFERENCE §5 saw relay processes on it ignore SIGTERM. Here the handler
    just records the signal; the spin loop checks the flag between ``spin_once`` calls, whose
    timeout bounds the reaction time. The previous handlers are restored by :meth:`restore`.
    The handlers are installed even where the signal was ignored: a node started in the background
    of a non-interactive shell inherits SIGINT ignored, and a Ctrl-C to its process group must
    still close it (and its bag).
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict[int, Any] = {}
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                self._old[s] = signal.signal(s, self._handle)

    def _handle(self, signum: int, frame: Any) -> None:
        self.signum = signum

    @property
    def stopped(self) -> bool:
        return self.signum is not None

    def restore(self) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old.clear()


def spin_node(factory: Callable[[], PcatmdNode], args: list[str] | None = None) -> int:
    """Jazzy-safe main of one node: :func:`spin_nodes` with one factory."""
    return spin_nodes([factory], args)


def spin_nodes(factories: Sequence[Callable[[], PcatmdNode]], args: list[str] | None = None) -> int:
    """Jazzy-safe main: ``rclpy.init`` returns None (no context manager); build every node of
    ``factories`` (in order) and spin them on one executor (the first node's parameter
    ``executor``: ``events`` | ``single``) until SIGINT/SIGTERM or every node says it is finished;
    always destroy the nodes and ``try_shutdown``. A signal ends the loop within
    ``SPIN_TIMEOUT_S``. Bad input (a params file rcl cannot parse, an unknown or out-of-range
    parameter) is one line on stderr and exit code 2. The exit code is the largest of the nodes'."""
    age0 = process_age_s()
    if age0 is not None:
        startup_trace("process start", time.time() - age0)
    startup_trace("imports done")
    stop = StopOnSignal()
    watch_parent()  # a node goes with its parent (launcher or `ros2 run`): SIGTERM, caught above
    nodes: list[PcatmdNode] = []
    executor = None
    try:
        use_fast_discovery()
        try:
            rclpy.init(args=args if args is not None else sys.argv,
                       signal_handler_options=SignalHandlerOptions.NO)
        except Exception as err:  # rcl's own argument / params-file errors (RCLError)
            print(f"error: --ros-args: {str(err).splitlines()[0]}", file=sys.stderr)
            return 2
        startup_trace("rclpy.init done")
        if stop.stopped:
            return 0
        for factory in factories:
            nodes.append(factory())
        startup_trace("node built")
        kind = str(nodes[0].p("executor"))
        executor = make_executor(kind)
        for node in nodes:
            node.health.setdefault("executor", kind)
            executor.add_node(node)
        age = process_age_s()
        for node in nodes:
            node.get_logger().info(f"ready {age:.2f} s after the process started" if age is not None
                                   else "ready")
        # Everything built so far (rclpy, numpy, the nodes) lives for the whole run: moving it out
        # of the collector's generations keeps a full collection from pausing the loop for ms.
        gc.collect()
        gc.freeze()
        while not stop.stopped and rclpy.ok() and not all(node.finished for node in nodes):
            executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
        # Ended by itself: keep the writers (and their histories) until every reader has what was
        # published -- a recorder stalled past the run's end is resent the end of the run from
        # here (docs/lifecycle.md); a signal still ends this at once.
        end = time.monotonic() + ACK_WAIT_S
        while (all(node.finished for node in nodes) and not stop.stopped and rclpy.ok()
               and time.monotonic() < end and any(node.unacknowledged_topics() for node in nodes)):
            executor.spin_once(timeout_sec=0.02)
        return max(int(node.exit_code) for node in nodes)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except PcatmdError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
        stop.restore()


#: Fast DDS profile of every node process (announcement period 0.25 s instead of 3 s).
FAST_DISCOVERY_PROFILE = Path(__file__).with_name("fastdds_discovery.xml")


def use_fast_discovery(env: MutableMapping[str, str] | None = None) -> None:
    """Point Fast DDS at :data:`FAST_DISCOVERY_PROFILE` unless a profile file is already set.

    Why: with discovery on loopback (unicast), a node that joins a running graph -- a restarted
    controller -- is matched only after the running nodes' next participant announcement, every
    3 s by default; and its samples, sent over shared memory, did not reach it for 1-3 s when it
    took the place of one killed a moment before (the profile's comment has the details). Must
    run before the process's first participant is created (``rclpy.init``/first node).

    With ``PCATMD_NETWORK`` set (``subnet``: an ATMD's node set on another computer), the
    discovery range and profile of that network instead (:func:`pcatmd_control.graph.network.apply_network`).
    """
    env = os.environ if env is None else env
    from pcatmd_control.graph.network import NETWORK_ENV, apply_network

    if env.get(NETWORK_ENV):
        apply_network(env)
    elif FAST_DISCOVERY_PROFILE.is_file():
        env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(FAST_DISCOVERY_PROFILE))


def process_age_s() -> float | None:
    """Seconds since this process started (Linux /proc), or None where that is not available."""
    try:
        start_ticks = int(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[19])
        uptime_s = float(Path("/proc/uptime").read_text().split()[0])
        return uptime_s - start_ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


#: Longest blocking wait of the spin loop (s): bounds how long a signal waits to be seen.
SPIN_TIMEOUT_S = 0.1

