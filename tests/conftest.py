"""Shared fixtures. Every test process keeps DDS on loopback with its own domain (scripts/test
sets both; these defaults cover a bare `pytest` run too)."""

from __future__ import annotations

import atexit
import contextlib
import itertools
import os
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(os.getpid() % 50 + 1))
# pytest-xdist: every worker its own domain (worker gwN: the run's domain + N; a run of n workers
# takes n domains from the one scripts/test chose), set here, before any test module imports
# rclpy, so two workers' graphs never meet.
# Once per worker: a pytest a test starts inherits the worker's environment, domain included.
_worker = os.environ.get("PYTEST_XDIST_WORKER", "")
if _worker.startswith("gw") and os.environ.get("PCATMD_WORKER_DOMAIN_OF") != _worker:
    os.environ["ROS_DOMAIN_ID"] = str(int(os.environ["ROS_DOMAIN_ID"]) + int(_worker[2:]))
    os.environ["PCATMD_WORKER_DOMAIN_OF"] = _worker
os.environ.setdefault("MPLBACKEND", "Agg")
# A suite started in the background of a non-interactive shell (`.ci/run &`, a helper script)
# inherits SIGINT ignored, and so would every process a test starts: a bash script then cannot
# trap Ctrl-C ("signals ignored upon entry to the shell cannot be trapped"), and the tests of the
# docs' Ctrl-C handling failed 4 of 4 that way. Tests emulate a terminal, where SIGINT is default:
# Python's handler here becomes SIG_DFL in every child at exec.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("PCATMD_ROOT", str(REPO))
# The nodes' Fast DDS profile for every ROS process a test starts, the `ros2` CLI and the daemon
# it spawns included (scripts/env.sh sets it; this covers a bare `pytest`): a participant on the
# default profile takes topics over shared memory, which could stall a node 333 ms.
os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE",
                      str(REPO / "pcatmd_control" / "pcatmd_control" / "nodes" / "fastdds_discovery.xml"))
# The design cache (pcatmd_control.design.design_cache) of this test run: its own, shared by the run's
# processes, removed at the end -- a test never reads nor leaves files in the user's ~/.cache.
if "PCATMD_CACHE_DIR" not in os.environ:
    os.environ["PCATMD_CACHE_DIR"] = tempfile.mkdtemp(prefix="pcatmd_test_cache_")
    atexit.register(shutil.rmtree, os.environ["PCATMD_CACHE_DIR"], True)


# --- the default run and the full one -------------------------------------------------------------
# Tests marked `full` (the whole lifecycle matrix, the fault table) and the full hypothesis
# profile run in CI (CI=true, as .ci/run has it) and with `./scripts/test --full`; the default run
# keeps one case of each kind and a quarter of the hypothesis examples.


def pytest_addoption(parser) -> None:
    parser.addoption("--full", action="store_true", default=False,
                     help="run the full matrices (marker `full`) and the full hypothesis profile, as CI does")


def full_run(config) -> bool:
    """Whether this run is the full one (CI=true or --full)."""
    return bool(config.getoption("--full")) or os.environ.get("CI", "").lower() == "true"


def pytest_configure(config) -> None:
    config.addinivalue_line("markers", "full: part of the full matrices, run by CI (CI=true) and --full")
    os.environ.setdefault("HYPOTHESIS_PROFILE", "ci" if full_run(config) else "quick")


#: Test files (under tests/ros) of long end-to-end runs: marker `slow` on each of their tests.
SLOW_FILES = {"test_lifecycle.py", "test_faults.py", "test_lockstep_lossless.py", "test_recorder_drain.py",
              "test_multi_nodes.py", "test_ros2_cli.py"}


#: The longest test files (seconds of their own, default and full run), in the order they are
#: handed out: pytest-xdist's `--dist loadfile` gives whole files to the workers in collection
#: order (scripts/test passes --no-loadscope-reorder to keep it), so a long file collected last
#: keeps one worker busy while the other has finished. Sent first, the long files are shared out
#: while the short ones fill the gaps (longest first).
LONG_FILES_FIRST = ("tests/cli/test_study.py", "tests/ros/test_faults.py", "tests/cli/test_multi_campaign.py",
                    "tests/ros/test_nodes_experiment.py", "tests/ros/test_lifecycle.py",
                    "tests/cli/test_input_fuzz.py", "tests/ros/test_run_claim.py",
                    "tests/cli/test_design_command.py", "tests/ros/test_ros2_cli.py",
                    "tests/unit/test_multi_atmd.py", "tests/cli/test_benchmark_smoke.py",
                    "tests/ros/test_interlock_faults.py", "tests/ros/test_network_hosts.py",
                    "tests/ros/test_recorder_node.py")


def _long_first(items: list) -> None:
    """Reorder ``items`` (stable): the files of :data:`LONG_FILES_FIRST` first, in that order."""
    rank = {name: i for i, name in enumerate(LONG_FILES_FIRST)}

    def key(item) -> int:
        path = Path(str(item.fspath)).resolve()
        rel = path.relative_to(REPO).as_posix() if path.is_relative_to(REPO) else ""
        return rank.get(rel, len(rank))

    items.sort(key=key)


def pytest_collection_modifyitems(config, items) -> None:
    _long_first(items)
    # The folder says what a test needs: tests/ros/ a live ROS graph (marker `ros`).
    for item in items:
        path = Path(str(item.fspath))
        if path.parent.name == "ros" and path.parent.parent.name == "tests":
            item.add_marker(pytest.mark.ros)
            if path.name in SLOW_FILES:
                item.add_marker(pytest.mark.slow)
    if full_run(config):
        return
    keep, left = [], []
    for item in items:
        (left if item.get_closest_marker("full") else keep).append(item)
    if left:
        config.hook.pytest_deselected(items=left)
        items[:] = keep


def pytest_report_header(config) -> str:
    kind = "full run" if full_run(config) else "default run (marker full deselected: --full or CI=true)"
    return (f"pcatmd: ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')}, {kind}, "
            f"HYPOTHESIS_PROFILE={os.environ.get('HYPOTHESIS_PROFILE')}")


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO


@pytest.fixture(scope="session")
def paper_config(repo_root: Path) -> Path:
    return repo_root / "config" / "paper_specimen.yaml"


@pytest.fixture(scope="session")
def specimen(paper_config: Path):
    from pcatmd_control.config.specimen import load_specimen

    return load_specimen(paper_config)


@pytest.fixture(scope="session")
def three_atmd_specimen(repo_root: Path):
    """The bundled 10-storey building with 3 ATMDs (config/sadek_10storey_3atmd.yaml)."""
    from pcatmd_control.config.specimen import load_specimen

    return load_specimen(repo_root / "config" / "sadek_10storey_3atmd.yaml")


@pytest.fixture(scope="session")
def three_atmd_design(three_atmd_specimen):
    """Its decentralised gain design (what ``simulate``/``design`` compute for it), once a session
    (per worker). Its gains go into the run's design cache, so the commands the tests run on this
    building (simulate, experiment, the campaign) read them instead of designing them again."""
    from pcatmd_control.design.decentralised_design import design_decentralised_gains
    from pcatmd_control.design.design_cache import designed_gains

    d = design_decentralised_gains(three_atmd_specimen)
    designed_gains(three_atmd_specimen, lambda: d.all_gains)
    return d


#: The skip reason of every test that needs the real ROS 2 command line (ros2cli); `.ci/run`
#: installs it from shared/vendor, a bare checkout may not have it.
NO_ROS2_CLI = ("the ROS 2 command line is not installed (`../shared/vendor/install-ros2cli .venv` "
               "installs it, as .ci/run does)")


@pytest.fixture(scope="session")
def ros2_cli() -> str:
    """Path of the real ``ros2`` executable (ros2cli, Jazzy), or skip the test."""
    path = shutil.which("ros2")
    if path is None:
        pytest.skip(NO_ROS2_CLI)
    return path


# --- the ros2 CLI's daemon ------------------------------------------------------------------------
# `ros2 node/topic/param` start a daemon (ros2cli.daemon.daemonize) in the caller's domain, which
# outlives the command. The session stops the ones it started, with its own environment (domain,
# profile), so a test run leaves no process behind; one that was there before is left alone.


def ros2_daemons(domain: str | None = None) -> list[int]:
    """PIDs of the live ``ros2`` CLI daemons serving ROS domain ``domain`` (default: this
    process's ``ROS_DOMAIN_ID``), read from /proc."""
    domain = str(domain if domain is not None else os.environ.get("ROS_DOMAIN_ID", "0"))
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            args = (d / "cmdline").read_bytes().split(b"\0")
            state = (d / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, IndexError):
            continue
        if state in ("Z", "X") or not any(b"ros2cli.daemon.daemonize" in a for a in args):
            continue
        for flag, value in itertools.pairwise(args):
            if flag == b"--ros-domain-id" and value.decode(errors="replace") == domain:
                out.append(int(d.name))
    return out


def stop_ros2_daemons(keep: set[int] = frozenset(), timeout_s: float = 10.0) -> list[int]:
    """Stop this domain's ``ros2`` daemons except ``keep``: ``ros2 daemon stop`` (this process's
    environment: its domain and profile), then SIGTERM by PID to any still there. Returns the
    PIDs that were stopped."""
    todo = [pid for pid in ros2_daemons() if pid not in keep]
    if not todo:
        return []
    ros2 = shutil.which("ros2")
    if ros2 is not None:
        with contextlib.suppress(subprocess.TimeoutExpired):
            subprocess.run([ros2, "daemon", "stop"], env=os.environ, capture_output=True, timeout=timeout_s)
    from helpers.wait import wait_until

    t0 = time.monotonic()

    def gone() -> bool:
        left = [p for p in ros2_daemons() if p in todo]
        if left and time.monotonic() > t0 + 3.0:  # `daemon stop` did not end it: signal it by PID
            for pid in left:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGTERM)
        return not left

    with contextlib.suppress(AssertionError):  # a daemon that outlives this is the caller's to report
        wait_until(gone, timeout_s, "the ros2 daemons stopped", poll_s=0.1)
    return todo


_DAEMONS_AT_START: set[int] = set()


def pytest_sessionstart(session) -> None:
    _DAEMONS_AT_START.update(ros2_daemons())


def pytest_sessionfinish(session, exitstatus) -> None:
    stop_ros2_daemons(keep=_DAEMONS_AT_START)


def run_pcatmd(*argv: str) -> tuple[int, str, str]:
    """``pcatmd ARGV`` in this process: (exit code, stdout, stderr), SystemExit taken as the code."""
    import contextlib
    import io

    from pcatmd_sim.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(list(argv))
        except SystemExit as exc:
            rc = int(exc.code or 0)
    return rc, out.getvalue(), err.getvalue()
