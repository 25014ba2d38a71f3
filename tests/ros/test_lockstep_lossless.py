"""A lock-step bag is complete however far the recorder falls behind (docs/lifecycle.md "The
recorder takes every sample").

In lock-step the plant paces itself on the controllers, not on the recorder, at 2000-7000 steps/s.
A recorder whose Fast DDS receive thread is not scheduled (a loaded machine) overflows its UDP
socket buffer and the kernel drops datagrams (measured: up to 3e5 drops at the recorder's sockets
in one el_centro run); a reliable writer can resend only what its history still holds. With the
loop writers 1000 deep (0.15-0.5 s of a lock-step run) the el_centro bags lacked up to 7088 of
6 x 10744 samples composed; with :data:`~pcatmd_control.nodes.qos.LOCKSTEP_PUBLISHER_DEPTH`
(as deep as the recorder's reader) none.

Pinned here, at the extreme of that load: the recorder is SIGSTOPped as the run starts and kept
stopped until the plant has played every sample (3 ATMDs, composed, 3000 samples: three times the
old history). When it runs again the writers resend everything, and the bag holds every sample of
every loop topic and equals the offline multi simulator. On the old depth this bag held at most
the last ~1000 samples of each topic.

The stop must stay inside the recorder's DDS participant lease: a participant silent for longer
(10 s in the nodes' Fast DDS profile, fastdds_discovery.xml) is dropped by the others, every writer
forgets its readers, and what was published meanwhile is never resent to it (docs/lifecycle.md:
"a recorder frozen past its 10 s lease"). A 3000-sample composed 3-ATMD run takes longer than
that on a slow or loaded 2-core machine (104 steps/s = 29 s seen): the bag then held 1 of 3000
samples, the same run with a 120 s lease all 3000 after a 49 s stop. So the run's processes get
the nodes' profile with a lease longer than this test's deadline: what is pinned is the writers'
depth, whatever the machine's speed, not the lease."""

from __future__ import annotations

import contextlib
import re
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
from helpers.paths import REPO, TALL3_NO_LIMITS
from helpers.runs import driver_result, killed_on_exit, recorder_stopped, start_driver
from helpers.wait import wait_until

# Held equal to the linear offline simulator: the 3-ATMD building without hardware limits (with them
# the ROS plant's motors saturate under these gains, the linear reference does not).
CONFIG = TALL3_NO_LIMITS
#: Moderate gains every ATMD is stable with (tests/ros/test_multi_nodes.py): every controller pushes.
GAINS = [(2e5, 5.0)] * 3
SEED = 5
N = 3000  # samples: three times the old writer history (1000)
#: Longest wait (s) for each stage of the run; the lease below outlasts the recorder's whole stop.
DEADLINE_S = 300.0
PROFILE = REPO / "pcatmd_control" / "pcatmd_control" / "nodes" / "fastdds_discovery.xml"


def _profile_with_lease(tmp_path: Path, lease_s: int) -> Path:
    """The nodes' Fast DDS profile with the participant lease set to ``lease_s`` (s)."""
    text, n = re.subn(r"<leaseDuration><sec>\d+</sec></leaseDuration>",
                      f"<leaseDuration><sec>{lease_s}</sec></leaseDuration>", PROFILE.read_text())
    assert n == 1, f"{PROFILE}: no single leaseDuration to change"
    out = tmp_path / "fastdds_long_lease.xml"
    out.write_text(text)
    return out


def _rel(got: np.ndarray, want: np.ndarray) -> float:
    return float(np.max(np.abs(np.asarray(got) - want)) / max(float(np.max(np.abs(want))), 1e-300))


def test_lockstep_writers_keep_what_a_recorder_may_still_need():
    """Lock-step loop writers are as deep as the recorder's reader; real time keeps 1000 (a stale
    sample must not queue) and its subscriptions the newest 2."""
    from pcatmd_control.nodes.qos import (
        LOCKSTEP_PUBLISHER_DEPTH,
        PUBLISHER_DEPTH,
        REALTIME_DEPTH,
        loop_qos,
        writer_qos,
    )
    from pcatmd_sim.nodes.bag_recorder_node import LOCKSTEP_DEPTH

    assert writer_qos("lockstep").depth == LOCKSTEP_PUBLISHER_DEPTH >= LOCKSTEP_DEPTH
    assert writer_qos("realtime").depth == PUBLISHER_DEPTH == 1000
    assert loop_qos("realtime").depth == REALTIME_DEPTH == 2


@pytest.mark.ros
def test_a_recorder_stopped_for_the_whole_lockstep_run_gets_every_sample(tmp_path, monkeypatch):
    from pcatmd_control.config.specimen import load_specimen
    from pcatmd_control.model.complete_model import PhaseGains
    from pcatmd_sim.bags.analysis import load_run
    from pcatmd_sim.bags.reader import load_bag
    from pcatmd_sim.experiment.processes import describe, marked_processes
    from pcatmd_sim.plant.offline import atmds_noise, simulate
    from pcatmd_sim.plant.run_inputs import load_input
    from pcatmd_sim.plant.sensor_noise import DEFAULT_NOISE_STD

    lease = _profile_with_lease(tmp_path, 3 * int(DEADLINE_S))
    monkeypatch.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", str(lease))
    marker = f"lossless-{uuid.uuid4().hex[:10]}"
    bag = tmp_path / "bag"
    spec = {"record": "el_centro", "pga_gal": 65.0, "case": "pca_atmd", "clock": "lockstep",
            "gains": [list(g) for g in GAINS], "config": str(CONFIG), "noise_seed": SEED,
            "duration_s": N * 0.005, "bag": str(bag), "launch": "composed",
            "run_dir": str(tmp_path / "run")}
    proc, log = start_driver(spec, marker, tmp_path)
    # the composed process's node lines go to composed.log in its run directory
    composed = tmp_path / "run" / "composed.log"
    text = lambda: log.read_text(errors="replace") + (  # noqa: E731
        composed.read_text(errors="replace") if composed.is_file() else "")
    with killed_on_exit(proc):
        # the plant's handshake
        wait_until(lambda: "graph connected" in text(), DEADLINE_S, "graph connected", alive=[proc],
                   poll_s=0.01)
        with recorder_stopped(marker):
            t0 = time.monotonic()
            # Stopped until the plant has played every sample: everything is sent while the
            # recorder does not read (the composed process keeps its writers until it exits).
            wait_until(lambda: f"finished {N} samples" in text(), DEADLINE_S, "every sample played",
                       alive=[proc])
            stopped_for = time.monotonic() - t0
        res, err = driver_result(proc, log, DEADLINE_S)
    print(f"recorder stopped {stopped_for:.2f} s; bag_missing_samples {res['bag_missing_samples']}")
    assert res["samples"] == N

    counts = {name: len(t) for name, t in load_bag(bag).topics.items()}
    loop = {name: c for name, c in counts.items()
            if name.endswith(("/acceleration", "/acceleration/filtered", "/joint_states",
                              "/force_command", "/structure/response"))}
    # 2 plant topics + 4 per ATMD in its namespace (its floor's acceleration, filtered, joint
    # states, command); velocity_reference is the servo actuator's only (empty here)
    assert len(loop) == 14, sorted(counts)
    assert all(c == N for c in loop.values()), {k: N - c for k, c in loop.items() if c != N}
    assert res["bag_missing_samples"] == 0, err[-3000:]
    assert "samples the plant played" not in err, err[-3000:]  # no shortfall line

    # The bag alone gives the offline simulator's run (seeded noise, the same gains).
    ms = load_specimen(CONFIG)
    xg = load_input(ms, "el_centro", 65.0).accel[:N]
    ref = simulate(ms, xg, "pca_atmd", [PhaseGains(*g) for g in GAINS],
                         noise=atmds_noise(N, ms.n_atmds, DEFAULT_NOISE_STD, SEED))
    run = load_run(bag)
    assert run.complete, run.warnings
    for key in ("floor_abs_accel", "floor_disp", "stroke", "rel_velocity", "force"):
        got = np.asarray(getattr(run.response, key))
        assert got.shape == np.asarray(getattr(ref, key)).shape, key
        assert _rel(got, getattr(ref, key)) <= 1e-9, (key, _rel(got, getattr(ref, key)))
    assert np.all(np.max(np.abs(ref.force), axis=0) > 100.0)  # every ATMD pushes
    with contextlib.suppress(AssertionError):
        wait_until(lambda: not marked_processes(marker), 15, "the run's processes gone")
    assert not marked_processes(marker), describe(marked_processes(marker))
