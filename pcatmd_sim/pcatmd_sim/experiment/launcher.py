"""Start the pcatmd node set, one process per node, run one record, and stop everything cleanly.

Each node is started as

* ``ros2 run PKG EXE --ros-args --params-file config/<specimen>.yaml --params-file <run>.yaml
  -r __ns:=<namespace>`` when the ROS 2 CLI is installed (``shutil.which("ros2")``);
* otherwise the same installed executable, ``<get_package_prefix(PKG)>/lib/PKG/EXE``, run with
  ``sys.executable`` so the venv's Python is used;
* or, with ``mode="modules"``, ``sys.executable -m <pkg>.nodes.<exe>`` (a source checkout whose
  installed copy may be older; tests use this).

Lifecycle (docs/lifecycle.md): every node is the leader of a process group
of its own (with ``ros2 run``, the wrapper and the node share it) and carries the run's marker in
its environment (:mod:`pcatmd_sim.experiment.processes`); it is stopped by group -- SIGINT, then
SIGTERM, then SIGKILL, each with a deadline -- and it dies with the launcher (parent-death signal).
The launcher's own SIGINT/SIGTERM/SIGHUP only set a flag (:mod:`.stop_signals`) that its waits
poll; it then stops every group before it returns. Before a run starts in a namespace given by the
caller, the graph is checked (:mod:`.graph_check`): a run never joins another. The scratch
directory the launcher made is removed after a successful run and kept (and named) otherwise.

The plant waits (with a deadline) until the graph is connected -- the subscriber counts it needs,
plus a handshake on sample 0 -- then plays the record and exits; the launcher then stops the others.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pcatmd_control.graph.topic_names import run_topic

from pcatmd_sim.experiment import processes
from pcatmd_sim.experiment.errors import LaunchError, NamespaceInUseError
from pcatmd_sim.experiment.recorder_drain import (
    PROGRESS_FILE,
    RECORDER_IDLE_S,
    DrainProgress,
    wait_while_progressing,
)
from pcatmd_sim.experiment.stop_signals import Interrupted, StopSignals
from pcatmd_sim.text import shell_quote

__all__ = ["LaunchError", "Launcher", "NamespaceInUseError", "NodeSpec", "load_result", "run_graph"]

MODES = ("installed", "modules")
RECORDER_MODULE = "pcatmd_sim.nodes.bag_recorder_node"
#: After the plant has finished, the recorder (``exit_on_run_end``) closes its bag by itself once it
#: holds every sample the plant played (and the topics are quiet). It is waited for as long as it
#: keeps writing (a loaded machine can take many seconds to drain its backlog; a fixed 1 s grace
#: cut 41 of 400 samples); once it has written nothing for RECORDER_IDLE_S it is stopped (SIGINT:
#: the bag is closed with what it has) and the launcher says how many samples the bag lacks
#: (pcatmd_sim.experiment.recorder_drain).
#: With a recorder the plant waits this long (s) once the graph looks connected: it sees only its
#: own matches, and the recorder's readers of the controllers' topics may match a moment later
#: (the fast lock-step's first commands follow sample 0 within a millisecond).
RECORDER_START_DELAY_S = 0.3
#: Longest wait between two looks at the stop flag (s).
POLL_S = 0.1


@dataclass(frozen=True)
class NodeSpec:
    """One node process: package, executable (= module ``<package>.nodes.<executable>``), its
    run-specific parameters (on top of the specimen params file) and ``namespace``, a child of the
    run's namespace it runs in ('' = the run's; an ATMD's node set: ``atmd_<name>``)."""

    package: str
    executable: str
    params: dict[str, Any] = field(default_factory=dict)
    namespace: str = ""
    #: several nodes in one process (``atmd_node_set``): ``params`` is {node name: its parameters},
    #: written as one ``/**/<node name>`` section each (every node refuses parameters it does not know)
    per_node: bool = False
    #: the executable's own options, before ``--ros-args``
    args: tuple[str, ...] = ()

    @property
    def key(self) -> str:
        """Its name in the launcher (processes, logs, run params): the executable, or
        ``<namespace>.<executable>`` in a child namespace (``atmd_floor8.phase_controller_node``)."""
        return f"{self.namespace}.{self.executable}" if self.namespace else self.executable


def recorder_available() -> bool:
    try:
        return importlib.util.find_spec(RECORDER_MODULE) is not None
    except ModuleNotFoundError:
        return False


def child_env() -> dict[str, str]:
    """The children's environment: this one, DDS on loopback (REFERENCE §5), our source tree on
    PYTHONPATH when running modules, and the ament index pointing at the venv."""
    env = dict(os.environ)
    from pcatmd_control.graph.network import apply_network

    apply_network(env)  # loopback unless PCATMD_NETWORK=subnet
    prefix = sys.prefix
    amp = env.get("AMENT_PREFIX_PATH", "")
    if prefix not in amp.split(":"):
        env["AMENT_PREFIX_PATH"] = f"{prefix}:{amp}" if amp else prefix
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


#: ``SET=COMMAND[;SET=COMMAND...]``: the node set ``SET`` (``atmd_<name>``, or ``plant`` for the
#: run's own nodes) is started behind ``COMMAND`` (split like a shell line), e.g.
#: ``atmd_floor9=ip netns exec host2`` (the network-namespace test) or a wrapper that starts it on
#: another computer with the same environment (docs/nodes.md, "An ATMD per computer").
LAUNCH_PREFIX_ENV = "PCATMD_LAUNCH_PREFIX"


def launch_prefixes(value: str | None = None) -> dict[str, list[str]]:
    """Node set (the NodeSpec namespace: '' for the plant's, ``atmd_<name>``) -> command prefix,
    from ``$PCATMD_LAUNCH_PREFIX`` (or ``value``); a malformed entry is a :class:`LaunchError`."""
    import shlex

    text = os.environ.get(LAUNCH_PREFIX_ENV, "") if value is None else value
    out: dict[str, list[str]] = {}
    for entry in filter(None, (e.strip() for e in text.split(";"))):
        name, sep, cmd = entry.partition("=")
        name = name.strip()
        words = shlex.split(cmd) if sep else []
        if not name or not words:
            raise LaunchError(f"{LAUNCH_PREFIX_ENV}: expected SET=COMMAND entries separated by ';' "
                              f"(SET: plant or atmd_<name>), got {entry!r}")
        out["" if name == "plant" else name] = words
    return out


def _source_paths() -> list[str]:
    """Directories holding the pcatmd packages this process imported (module mode runs them)."""
    import pcatmd_control
    import pcatmd_sim

    paths = [str(Path(pcatmd_control.__file__).resolve().parents[1]),
             str(Path(__file__).resolve().parents[2])]
    spec = importlib.util.find_spec("pcatmd_msgs_json")
    if spec is not None and spec.origin:
        paths.append(str(Path(spec.origin).resolve().parents[1]))
    del pcatmd_sim
    return paths


def _exit_text(code: int | None) -> str:
    if code is None:
        return "still running"
    if code < 0:
        return f"killed by {signal.Signals(-code).name}"
    return f"exit code {code}"


class Launcher:
    """Owns the node processes of one run.

    Args:
        params_file: the specimen ``--params-file`` (``config/paper_specimen.yaml``).
        namespace: topic namespace and ROS namespace of every node (unique per run in tests).
        mode: ``installed`` (``ros2 run`` or the installed executable) or ``modules``.
        run_dir: where run-specific params files and node logs go; None = a scratch directory this
            launcher makes (and :meth:`remove_scratch` removes).
        ros2: path of the ``ros2`` executable, ``False`` = never use it, None = ``ros2`` on PATH.

    Start children from a thread that outlives them: the parent-death signal they carry fires
    when the *thread* that forked them ends.
    """

    def __init__(self, params_file: str | Path, namespace: str = "/pcatmd", mode: str = "installed",
                 run_dir: str | Path | None = None, ros2: str | bool | None = None) -> None:
        if mode not in MODES:
            raise LaunchError(f"launch mode: expected one of {', '.join(MODES)}, got {mode!r}")
        self.params_file = Path(params_file).resolve()
        if not self.params_file.is_file():
            raise LaunchError(f"{self.params_file}: no such params file")
        self.namespace = namespace if namespace.startswith("/") else "/" + namespace
        self.mode = mode
        self.ros2 = ros2
        self.owns_run_dir = run_dir is None
        self.run_dir = Path(run_dir) if run_dir else Path(tempfile.mkdtemp(prefix="pcatmd_run_"))
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.procs: dict[str, subprocess.Popen] = {}
        self._logs: dict[str, Any] = {}
        # A marker inherited from the caller (a campaign, a test) is kept as a prefix, so both the
        # caller's and this run's processes can be found.
        own = f"{os.getpid()}-{uuid.uuid4().hex[:12]}"
        outer = os.environ.get(processes.RUN_MARKER_ENV, "")
        self.marker = f"{outer}/{own}" if outer else own
        self.env = child_env()
        self.env[processes.RUN_MARKER_ENV] = self.marker
        self.prefixes = launch_prefixes()
        if mode == "modules":
            old = [p for p in self.env.get("PYTHONPATH", "").split(os.pathsep) if p]
            self.env["PYTHONPATH"] = os.pathsep.join(dict.fromkeys([*_source_paths(), *old]))

    # --- commands -------------------------------------------------------------------------
    def _ros2(self) -> str | None:
        if self.ros2 is False:
            return None
        if isinstance(self.ros2, str):
            return self.ros2
        return shutil.which("ros2")

    def command(self, spec: NodeSpec) -> list[str]:
        run_params = self.run_dir / f"{spec.key}.params.yaml"
        sections = ({f"/**/{node}": {"ros__parameters": dict(p)} for node, p in spec.params.items()}
                    if spec.per_node else {"/**": {"ros__parameters": dict(spec.params)}})
        run_params.write_text(yaml.safe_dump(sections, sort_keys=True))
        ns = self.namespace.rstrip("/") + "/" + spec.namespace if spec.namespace else self.namespace
        ros_args = ["--ros-args", "--params-file", str(self.params_file), "--params-file", str(run_params),
                    "-r", f"__ns:={ns}"]
        ros_args = [*spec.args, *ros_args]
        if self.mode == "modules":
            return [sys.executable, "-m", f"{spec.package}.nodes.{spec.executable}", *ros_args]
        ros2 = self._ros2()
        if ros2:
            return [ros2, "run", spec.package, spec.executable, *ros_args]
        from ament_index_python.packages import PackageNotFoundError, get_package_prefix

        try:
            exe = Path(get_package_prefix(spec.package)) / "lib" / spec.package / spec.executable
        except PackageNotFoundError:
            raise LaunchError(f"{spec.package}: not installed in the ament index (AMENT_PREFIX_PATH="
                              f"{self.env.get('AMENT_PREFIX_PATH', '')}); run scripts/bootstrap") from None
        if not exe.is_file():
            raise LaunchError(f"{exe}: node executable not installed; run scripts/bootstrap")
        return [sys.executable, str(exe), *ros_args]

    def start(self, spec: NodeSpec) -> subprocess.Popen:
        """Start one node as the leader of a new process group (docs: Process lifecycle), behind
        its node set's launch prefix if there is one (:func:`launch_prefixes`)."""
        cmd = self.command(spec)
        prefix = self.prefixes.get(spec.namespace, [])
        cmd = [*prefix, *cmd]
        old = self._logs.pop(spec.key, None)
        if old is not None:
            old.close()
        log = open(self.run_dir / f"{spec.key}.log", "ab")  # noqa: SIM115 - closed in stop_all
        self._logs[spec.key] = log
        wrapper = (self.mode == "installed" and len(cmd) > len(prefix) + 1 and cmd[len(prefix) + 1] == "run"
                   and cmd[len(prefix)] == self._ros2())
        proc = processes.spawn(cmd, self.env, log, wrapper=wrapper)
        self.procs[spec.key] = proc
        return proc

    def log_tail(self, executable: str, lines: int = 15) -> str:
        p = self.run_dir / f"{executable}.log"
        if not p.is_file():
            return ""
        return "\n".join(p.read_text(errors="replace").splitlines()[-lines:])

    # --- signals and stopping -------------------------------------------------------------
    def stop(self, executable: str, sigint_s: float = 5.0, sigterm_s: float = 3.0,
             interrupted: bool = False) -> int | None:
        """Stop one node's group: SIGINT, then SIGTERM, then SIGKILL, each with a deadline.
        Returns the exit code of the group's leader. (``interrupted`` is kept for old callers:
        the launcher's children no longer share its terminal's process group.)"""
        proc = self.procs.get(executable)
        if proc is None:
            return None
        processes.stop_groups([proc], ((signal.SIGINT, sigint_s), (signal.SIGTERM, sigterm_s),
                                       (signal.SIGKILL, 5.0)))
        return proc.poll()

    def signal(self, executable: str, sig: int) -> bool:
        """Send ``sig`` to one node's process group (fault injection: SIGSTOP, SIGCONT, ...)."""
        proc = self.procs.get(executable)
        return proc is not None and processes.signal_group(proc.pid, sig)

    def kill(self, executable: str) -> None:
        """SIGKILL one node's group (tests: a controller crash)."""
        proc = self.procs.get(executable)
        if proc is not None and processes.group_members(proc.pid):
            processes.signal_group(proc.pid, signal.SIGKILL)
            processes.wait_groups([proc], 5.0)

    def alive(self, executable: str) -> bool:
        proc = self.procs.get(executable)
        return proc is not None and bool(processes.group_members(proc.pid))

    def wait_all(self, timeout_s: float) -> bool:
        """Wait (at most ``timeout_s`` in all) for every group to empty by itself."""
        return processes.wait_groups(self.procs.values(), timeout_s)

    def stop_all(self) -> dict[str, int | None]:
        """Stop every group still alive (all at once, stage by stage); exit codes by executable."""
        processes.stop_groups(self.procs.values())
        for log in self._logs.values():
            log.close()
        self._logs.clear()
        return {name: proc.poll() for name, proc in self.procs.items()}

    def leftovers(self) -> list[int]:
        """PIDs of processes of this run still alive, wherever they are now (run marker)."""
        return processes.marked_processes(self.marker)

    def remove_scratch(self) -> None:
        """Remove the scratch directory if this launcher made it."""
        if self.owns_run_dir:
            shutil.rmtree(self.run_dir, ignore_errors=True)

    def __enter__(self) -> Launcher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()


def wait_for_exit(proc: subprocess.Popen, timeout_s: float, stop: StopSignals | None = None) -> int | None:
    """``proc``'s exit code, or None after ``timeout_s``; raises :class:`Interrupted` when ``stop``
    is requested meanwhile."""
    end = time.monotonic() + timeout_s
    while True:
        if stop is not None:
            stop.check()
        try:
            return proc.wait(timeout=max(0.0, min(POLL_S, end - time.monotonic())))
        except subprocess.TimeoutExpired:
            if time.monotonic() >= end:
                return None


def pause(seconds: float, stop: StopSignals | None = None) -> None:
    """Sleep ``seconds``, looking at ``stop`` every :data:`POLL_S`."""
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        if stop is not None:
            stop.check()
        time.sleep(min(POLL_S, left))


def graph_nodes(case: str, actuator: str, recorder: bool) -> list[tuple[str, str]]:
    """(package, executable) of the nodes a case needs besides the plant."""
    nodes = []
    if case == "pca_atmd":
        nodes += [("pcatmd_control", "filter_node"), ("pcatmd_control", "phase_controller_node")]
        if actuator == "servo_velocity":
            nodes.append(("pcatmd_control", "velocity_predictor_node"))
    if recorder:
        nodes.append(("pcatmd_sim", "bag_recorder_node"))
    return nodes


def wait_list(case: str, actuator: str, recorder: bool, floor: int,
              channels: list[tuple[str, int]] | None = None, relays_read_events: bool = True) -> list[str]:
    """``wait_subscribers`` for the plant: who must be listening before sample 0 (the recorder on
    every topic the plant publishes, the controller nodes on their inputs). ``channels``: each
    ATMD's (topic prefix, floor), e.g. ``[("atmd_floor10/", 10), ...]``; None = one ATMD on
    ``floor`` with the documented names. ``relays_read_events``: the controller nodes subscribe to
    experiment/events (``exit_on_run_end``, one process each; composed, they are destroyed with the
    plant and do not)."""
    rec = int(recorder)
    ctrl = case == "pca_atmd"
    pred = int(ctrl and actuator == "servo_velocity")
    counts = {"ground/acceleration": rec, "structure/response": rec}
    for pre, j in channels or [("", floor)]:
        counts.update({run_topic("acceleration", j, pre): rec + (1 + pred if ctrl else 0),
                       run_topic("joint_states", j, pre): rec + (1 + pred if ctrl else 0)})
        if rec:
            # The recorder also takes what the controller nodes publish: wait until its readers
            # are on the graph too (with the fast lock-step the first commands follow sample 0
            # within a millisecond, so a reader discovered late would miss them). The base counts
            # are the subscribers that are there anyway (the plant's command input, the controller).
            force = actuator == "force"
            counts.update({run_topic("force_command", j, pre): rec + (1 if force else pred),
                           run_topic("velocity_reference", j, pre): 0 if force else rec + 1,
                           run_topic("filtered", j, pre): rec + int(ctrl)})
    if rec:
        # The recorder closes its bag on the plant's run_finished (exit_on_run_end): its events
        # reader must be matched before the run, or the end of the run is never seen. With one
        # ATMD the controller nodes (one process each, exit_on_run_end) read the events too; with
        # several only the recorder is counted (a relay that misses the end is stopped by group).
        relays = (2 + pred) if ctrl and relays_read_events and channels is None else 0
        counts["experiment/events"] = rec + relays
    # The one-ATMD order (ATMD topics first) is kept: it is what the plant has always been given.
    head = ("ground/acceleration", "structure/response", "experiment/events")
    first = [t for t in counts if t not in head]
    order = [*first[:2], "ground/acceleration", "structure/response", *first[2:]]
    if "experiment/events" in counts:
        order.insert(4, "experiment/events")
    return [f"{t}:{counts[t]}" for t in order if counts[t] > 0]


#: The executable hosting one ATMD's loop nodes in one process (launch shape ``per-atmd``).
NODE_SET = "atmd_node_set"

#: Nodes between the plant's samples and its command; each has one output topic.
RELAY_NODES = ("filter_node", "phase_controller_node", "velocity_predictor_node")

#: What the recorder records (relative names, resolved in its namespace), plus /diagnostics: the
#: run's topics, and every ATMD's (:data:`ATMD_TOPICS`, named by
#: :func:`pcatmd_control.graph.topic_names.run_topic`).
RUN_TOPICS = ("ground/acceleration", "structure/response", "experiment/events", "experiment/run_metadata")
#: The keys of one ATMD's recorded topics (:data:`pcatmd_control.graph.topic_names.KEYS`).
ATMD_TOPICS = ("acceleration", "filtered", "joint_states", "force_command", "velocity_reference",
               "applied_gains")


class GraphRun:
    """One run of the node graph, in steps: :meth:`start`, :meth:`wait`, :meth:`finish`,
    :meth:`close` (what :func:`run_graph` does in one call; the fault harness acts in between).

    Keyword arguments as :func:`run_graph`; nothing starts before :meth:`start`.
    """

    def __init__(self, *, params_file: str | Path, ground_accel: np.ndarray, case: str,
                 actuator: str = "force", clock: str = "lockstep", gains: tuple[float, float] | None = None,
                 noise_seed: int | None = None, noise_std: float | None = None, friction: bool = False,
                 quantize: bool = False, force_limit_n: float | None = None, bag: str | Path | None = None,
                 metadata_json: str = "", storage_id: str = "mcap", namespace: str | None = None,
                 mode: str = "installed", run_dir: str | Path | None = None,
                 command_timeout_s: float | None = None, floor: int = 3,
                 plant_params: dict[str, Any] | None = None, timeout_s: float | None = None,
                 executor: str | None = None, ros2: str | bool | None = None,
                 atmds: list[tuple[str, int]] | None = None,
                 controller_params: dict[str, Any] | None = None, node_sets: bool = False) -> None:
        from pcatmd_control.nodes.spin import use_fast_discovery

        from pcatmd_sim.experiment.run_claim import claim_run

        # This process's own participants (graph watch, probes) on the nodes' network and profile
        # (PCATMD_NETWORK=subnet: a probe must reach an ATMD's node set on another host).
        use_fast_discovery()
        if namespace is not None:
            namespace = namespace if namespace.startswith("/") else "/" + namespace
        # One run per namespace and /clock on this host, taken before the graph is looked at (two
        # runs started together both see a free graph); released by close().
        self.claim = claim_run(namespace, clock)
        try:
            if namespace is not None:
                from pcatmd_sim.experiment.graph_check import ensure_namespace_free

                ensure_namespace_free(namespace, clock=clock)
            self.namespace = namespace or f"/pcatmd_{uuid.uuid4().hex[:8]}"
            self.launcher = Launcher(params_file, self.namespace, mode, run_dir, ros2=ros2)
        except BaseException:
            self.claim.release()
            raise
        self.case, self.bag, self.floor = case, bag, floor
        #: Several ATMDs (a list-form config): (name, floor) each, one node set per ATMD in the
        #: child namespace atmd_<name>; None = one ATMD, the documented names.
        self.atmds = list(atmds) if atmds else None
        channels = None if self.atmds is None else [(f"atmd_{n}/", int(j)) for n, j in self.atmds]
        if self.atmds is not None and gains is not None and len(gains) != len(self.atmds):
            raise LaunchError(f"gains: expected one (Ga, ga) per ATMD ({len(self.atmds)}), got {len(gains)}")
        self.n_samples = len(ground_accel)
        self.timeout_s = timeout_s or (60.0 + 3.0 * self.n_samples * 0.005)
        record_file = self.launcher.run_dir / f"{case}.record.npy"
        np.save(record_file, np.asarray(ground_accel, dtype=float))
        self.result_file = self.launcher.run_dir / f"{case}.result.npz"
        if self.result_file.exists():
            self.result_file.unlink()
        self.recorder = bag is not None and recorder_available()
        plant = {"case": case, "actuator": actuator, "clock": clock, "record_file": str(record_file),
                 "result_file": str(self.result_file),
                 "noise_seed": -1 if noise_seed is None else int(noise_seed),
                 "friction": bool(friction), "quantize": bool(quantize),
                 "wait_subscribers": wait_list(case, actuator, self.recorder, floor, channels) or [""],
                 "start_delay_s": RECORDER_START_DELAY_S if self.recorder else 0.0}
        if metadata_json:
            plant["metadata_json"] = metadata_json  # the plant publishes it; the recorder stores it
        if noise_std is not None:
            plant["noise_std"] = float(noise_std)
        if command_timeout_s is not None:
            plant["command_timeout_s"] = float(command_timeout_s)
        plant.update(plant_params or {})
        # One time base (docs/topics.md): lock-step runs every node on the plant's /clock.
        common: dict[str, Any] = {"use_sim_time": clock == "lockstep"}
        if executor is not None:
            common["executor"] = str(executor)
        plant.update(common)
        #: The node specs in start order, plant last (a fault harness restarts one by its spec);
        #: keyed by NodeSpec.key (``atmd_<name>.<executable>`` for an ATMD's node set).
        self.specs: dict[str, NodeSpec] = {}
        sets = [("", None, gains)] if self.atmds is None else \
            [(f"atmd_{n}", n, None if gains is None else gains[i]) for i, (n, _) in enumerate(self.atmds)]
        for sub, name, pair in sets:
            ctrl: dict[str, Any] = {}
            if pair is not None:
                ctrl["gains.Ga"], ctrl["gains.ga"] = float(pair[0]), float(pair[1])
            if force_limit_n is not None:
                ctrl["force_limit_n"] = float(force_limit_n)
            ctrl.update(controller_params or {})  # e.g. interlock: false, for a study
            one_set: dict[str, dict[str, Any]] = {}
            for pkg, exe in graph_nodes(case, actuator, False):
                params: dict[str, Any] = dict(ctrl) if exe in ("phase_controller_node",) else {}
                if pair is not None:
                    params.setdefault("gains.Ga", float(pair[0]))
                    params.setdefault("gains.ga", float(pair[1]))
                if name is not None:
                    params["atmd"] = name  # the ATMD of the list-form config this set serves
                # Each relay answers its first sample only once all its readers are matched:
                # the next node of the loop, and the recorder when there is one.
                params["min_subscribers"] = 1 + int(self.recorder)
                params["clock"] = clock
                params["exit_on_run_end"] = True  # each ends by itself on the plant's run_finished
                if node_sets:
                    one_set[exe] = {**params, **common}
                    continue
                spec = NodeSpec(pkg, exe, {**params, **common}, sub)
                self.specs[spec.key] = spec
            if one_set:
                # The ATMD's nodes in one process on one executor (pcatmd_control.nodes.atmd_node_set).
                spec = NodeSpec("pcatmd_control", NODE_SET, one_set, sub, per_node=True,
                                args=("--with-predictor",) if "velocity_predictor_node" in one_set else ())
                self.specs[spec.key] = spec
        if self.recorder:
            params = recorder_params(bag, storage_id, floor, channels, actuator)  # type: ignore[arg-type]
            params["exit_on_run_end"] = True
            params["progress_file"] = str(self.launcher.run_dir / PROGRESS_FILE)
            self.specs["bag_recorder_node"] = NodeSpec("pcatmd_sim", "bag_recorder_node",
                                                       {**params, **common})
        self.specs["plant_node"] = NodeSpec("pcatmd_sim", "plant_node", plant)
        self.plant: subprocess.Popen | None = None
        #: executable -> (monotonic time it was seen gone, exit code), nodes other than the plant.
        self.deaths: dict[str, tuple[float, int]] = {}
        self._seen: dict[str, int] = {}

    @property
    def run_dir(self) -> Path:
        return self.launcher.run_dir

    def start(self, stop: StopSignals | None = None) -> None:
        """Start every node, the plant last."""
        for exe, spec in self.specs.items():
            if stop is not None:
                stop.check()
            proc = self.launcher.start(spec)
            if exe == "plant_node":
                self.plant = proc

    def wait(self, stop: StopSignals | None = None) -> int:
        """Wait for the plant to finish; its exit code 0, else :class:`LaunchError`. Meanwhile a
        node that dies is noted in :attr:`deaths` and said on stderr at once (the run goes on:
        the plant's fail-safe handles a lost controller, a lost recorder is reported at the end)."""
        assert self.plant is not None, "start() first"
        end = time.monotonic() + self.timeout_s
        code = None
        while code is None and time.monotonic() < end:
            code = wait_for_exit(self.plant, min(POLL_S, max(0.0, end - time.monotonic())), stop)
            self.watch_children()
        if code is None:
            raise LaunchError(f"plant_node: run did not finish within {self.timeout_s:.0f} s "
                              f"(node logs kept in {self.run_dir})")
        if code != 0 or not self.result_file.is_file():
            raise LaunchError(f"plant_node: {_exit_text(code)}: {self.launcher.log_tail('plant_node', 5)} "
                              f"(node logs kept in {self.run_dir})")
        return code

    def watch_children(self) -> dict[str, tuple[float, int]]:
        """Note (monotonic time, exit code) of every node other than the plant whose process has
        ended since the last look; a restarted node (new process) is watched afresh."""
        for exe, proc in self.launcher.procs.items():
            if exe == "plant_node":
                continue
            seen = self._seen.get(exe)
            if seen == proc.pid:
                continue
            code = proc.poll()
            if code is not None:
                self._seen[exe] = proc.pid
                if code == 0:  # exit_on_run_end: it saw the plant's run_finished and ended cleanly
                    continue
                self.deaths[exe] = (time.monotonic(), code)
                print(f"pcatmd: {exe} ({self.namespace}) ended during the run: {_exit_text(code)}",
                      file=sys.stderr, flush=True)
        return self.deaths

    def finish(self, stop: StopSignals | None = None, check_recorder: bool = True) -> dict[str, Any]:
        """After the plant: wait for the recorder to take every sample and close its bag (as long
        as it keeps writing: :func:`~pcatmd_sim.experiment.recorder_drain.wait_while_progressing`),
        stop every group, load the result; a bag that lacks samples the plant played is said in
        one line on stderr (and ``bag_missing_samples``)."""
        drained = True
        if self.recorder:
            rec = self.launcher.procs["bag_recorder_node"]
            progress = DrainProgress(self.launcher.run_dir / PROGRESS_FILE)
            drained = wait_while_progressing(lambda t: wait_for_exit(rec, t, stop), progress) is not None
            rc = rec.poll()
            if check_recorder and rc is not None and not recorder_closed_its_bag(rc, self.bag):
                repair = shell_quote("pcatmd", "bag", "repair", self.bag)
                raise LaunchError(f"bag_recorder_node: {_exit_text(rc)} during the run: {self.bag} is not "
                                  f"finished (pcatmd analyze reads it; {repair} "
                                  f"closes it; node logs kept in {self.run_dir})")
        codes = self.launcher.stop_all()
        out = load_result(self.result_file)
        out["bag"] = str(self.bag) if self.recorder else None
        out["exit_codes"] = codes
        out["run_dir"] = str(self.run_dir)
        if self.recorder:
            out["bag_missing_samples"] = report_bag_shortfall(self.bag, self.namespace, out["meta"], drained)
        return out

    def close(self, ok: bool) -> None:
        """Stop whatever still runs; remove the scratch directory after a successful run; give up
        the claim on the namespace and /clock."""
        try:
            self.launcher.stop_all()
            if ok:
                self.launcher.remove_scratch()
        finally:
            self.claim.release()


def run_graph(**kwargs: Any) -> dict[str, Any]:
    """Run one case of one record through the node graph and return the plant's measured result
    (the arrays of its ``result_file`` plus ``meta``), ``bag`` (path or None) and ``exit_codes``.

    Keywords: ``params_file``, ``ground_accel`` (m/s² at Δt), ``case``, ``actuator``, ``clock``,
    ``gains`` (Ga, ga), ``noise_seed``, ``noise_std``, ``friction``, ``quantize``, ``force_limit_n``,
    ``bag``, ``metadata_json``, ``storage_id``, ``namespace``, ``mode``, ``run_dir``,
    ``command_timeout_s``, ``floor``, ``plant_params``, ``timeout_s``, ``executor`` (``events`` |
    ``single``, None = the nodes' default, given to every node process), ``node_sets`` (each ATMD's
    nodes in one process, ``atmd_node_set``: the ``per-atmd`` launch), ``ros2`` (as for
    :class:`Launcher`). A ``namespace`` given by the caller is checked first
    (:func:`graph_check.ensure_namespace_free`); None = a fresh one, which nobody uses.
    Ctrl-C, SIGTERM or SIGHUP stop every node group and raise :class:`Interrupted`.
    """
    run = GraphRun(**kwargs)
    ok = False
    with StopSignals() as stop:
        try:
            run.start(stop)
            run.wait(stop)
            out = run.finish(stop)
            ok = True
            return out
        except Interrupted as err:
            run.launcher.stop_all()
            raise Interrupted(f"{err}; node logs kept in {run.run_dir}", err.signum) from None
        finally:
            run.close(ok)


def bag_missing_samples(bag: str | Path, namespace: str, played: int) -> int | None:
    """How many of the ``played`` samples ``<namespace>/structure/response`` lacks in the finished
    ``bag`` (metadata.yaml's message count; None when the bag has no readable metadata.yaml -- an
    unfinished bag, said elsewhere)."""
    from pcatmd_sim.bags.reader import message_counts

    counts = message_counts(Path(bag))
    if counts is None:
        return None
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return max(0, int(played) - counts.get(f"{ns}/structure/response", 0))


def report_bag_shortfall(bag: str | Path | None, namespace: str, meta: dict[str, Any],
                         drained: bool = True, stream: Any = None) -> int | None:
    """Say in one line on ``stream`` (stderr) when the finished ``bag`` holds fewer
    structure/response samples than the plant played (``meta['samples']``); returns the number
    missing (0 = none, None = unknown). ``drained`` False: the recorder had written nothing for
    :data:`~pcatmd_sim.experiment.recorder_drain.RECORDER_IDLE_S` without closing its bag and was
    stopped (said in the same line)."""
    if bag is None or "samples" not in meta:
        return None
    played = int(meta["samples"])
    missing = bag_missing_samples(bag, namespace, played)
    if missing:
        why = (f"the recorder had written nothing for {RECORDER_IDLE_S:g} s after the run's end and was "
               "stopped" if not drained else "the recorder did not receive them")
        print(f"pcatmd: warning: bag {bag} holds {played - missing} of the {played} samples the plant "
              f"played ({missing} missing: {why})", file=stream or sys.stderr, flush=True)
    return missing


def recorder_closed_its_bag(exit_code: int | None, bag: str | Path | None) -> bool:
    """A recorder that has ended by itself (``exit_on_run_end``) with code 0 and left a finished
    bag (``metadata.yaml``): a clean end, not a loss."""
    return exit_code == 0 and bag is not None and (Path(bag) / "metadata.yaml").is_file()


def recorder_params(bag: str | Path, storage_id: str, floor: int,
                    channels: list[tuple[str, int]] | None = None, actuator: str = "force") -> dict[str, Any]:
    """The recorder's run parameters: its bag, and every topic of the contract the run publishes
    (relative names, resolved in its namespace; with several ATMDs each ATMD's topics under its
    prefix ``atmd_<name>/``; ``atmd/velocity_reference`` only in servo-velocity mode, where the
    predictor publishes it: a force-mode run has no writer for it). The run metadata reaches it
    from the plant (``experiment/run_metadata``, transient-local)."""
    Path(bag).parent.mkdir(parents=True, exist_ok=True)
    keys = [k for k in ATMD_TOPICS if actuator != "force" or k != "velocity_reference"]
    topics = [*RUN_TOPICS, *(run_topic(k, j, pre) for pre, j in channels or [("", floor)] for k in keys)]
    return {"output": str(bag), "storage_id": storage_id, "topics": [*topics, "/diagnostics"]}


def load_result(path: str | Path) -> dict[str, Any]:
    """The plant's ``result_file``: arrays by name plus ``meta`` (dict)."""
    with np.load(path, allow_pickle=False) as z:
        out: dict[str, Any] = {k: z[k] for k in z.files if k != "meta"}
        out["meta"] = json.loads(str(z["meta"]))
    return out
